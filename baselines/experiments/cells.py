"""The benchmark's grid and its cells: the controller settings and operators swept, each cell's
settings (the record a cell file is checked against), the shipped trained models found per
setting, the evaluation of one cell and the reading back of a stored cell.

Besides the dynamic and kinematic settings, a grid can hold Remark 5's PD teleoperator
(``joint_pd_KDs``): a ``controller="joint_pd"`` cell per damping K_D runs
:func:`~consensus_env.scenarios.teleoperator_scenario` with that ``KD`` (two arms, the paper's
0.5 s delays each way, ``K_P = 20``; the operator on the master), in the paper configuration only
and without a trained operator (none ships for it).  With ``certificates=True`` every cell also
records each episode's worst gain-certificate ratio (``certificate_ratio`` of
:func:`baselines.experiments.evaluate.evaluate`; Theorem 1's rows, Remark 5's for ``joint_pd``).

:func:`grid` makes the cells' settings, :func:`run_cell` evaluates one (a pure function of its
settings, run by a worker), :func:`load_cell` reads a stored cell back if it was made with the
same settings.  Everything here is re-exported by :mod:`baselines.experiments.benchmark`.
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path

from consensus_env.cell import ALPHAS, DYNAMIC, KIS, Cell, sweep_cells
from consensus_env.network import Network
from consensus_env.recording import encode
from consensus_env.rewards import check_weights
from consensus_env.scenarios import CONFIGURATIONS, TELEOPERATOR, paper_scenario, teleoperator_scenario

from ..arguments import check_env_option, check_scenario_field, check_target
from ..policies import registry
from .evaluate import (
    check_episodes,
    check_seed,
    deterministic_episodes,
    evaluate,
    make_operator,
    operator_cell,
)
from .operator_choice import OPERATORS as _OPERATORS

__all__ = [
    "grid",
    "run_cell",
    "deterministic_cell",
    "evaluation_kwargs",
    "load_cell",
    "stored_cell",
    "cell_name",
    "trained_cells",
    "trained_alphas",
    "check_operators",
    "check_duration",
    "ALPHAS",
    "KIS",
    "SCRIPTED_OPERATORS",
    "OPERATORS",
    "DEFAULT_OPERATORS",
    "DEFAULT_EPISODES",
    "FORMAT",
    "CONFIGS",
    "ROBUST_OPERATORS",
    "check_joint_pd_KDs",
]

#: The registered scripted operators (:mod:`baselines.policies.registry`; a live view: one
#: registered later is in it).
SCRIPTED_OPERATORS = registry.registered_operators("scripted")
#: The operators a sweep accepts: the registered scripted, trained and human ones, as
#: :func:`~baselines.experiments.evaluate.evaluate` takes them (a live view).
OPERATORS = _OPERATORS
#: The operators of a sweep that names none: the package's scripted ones and ``trained`` where a
#: model ships (``cmaes``, ``ppo`` and ``sac``, each algorithm's own shipped models, run when
#: named).  Fixed when the module is imported: an operator registered later runs when named.
DEFAULT_OPERATORS = tuple(SCRIPTED_OPERATORS) + ("trained",)
#: Episodes (seeds) per cell of the default sweep.
DEFAULT_EPISODES = 4
#: Version of the cell-file layout; cells of another version are recomputed (4: the settings
#: say whether the certificates ran, and ``joint_pd`` cells exist; 5: a deterministic cell runs
#: one episode, its result saying ``deterministic`` and ``seeds_represented``).
FORMAT = 5
#: The configurations the benchmark reports (``consensus_env.scenarios.CONFIGURATIONS``): the
#: paper's for every operator, the robust one for the operators of :data:`ROBUST_OPERATORS`.
CONFIGS = ("paper", "robust")
ROBUST_OPERATORS = ("zero", "pd")


# --- the grid -------------------------------------------------------------------------------------
def _check_values(name: str, values, field: str) -> tuple[float, ...]:
    """A sequence of distinct values of the Scenario field ``field`` (the Scenario checks each)."""
    if isinstance(values, (str, bytes)) or not hasattr(values, "__iter__"):
        raise ValueError(f"{name} must be a sequence of numbers >= 0, got {values!r}")
    out = []
    for v in values:
        try:
            check_scenario_field(field, v)
        except ValueError as exc:
            raise ValueError(f"{name} contains {v!r}: {exc}") from None
        out.append(float(v))
    if len(set(out)) != len(out):
        raise ValueError(f"{name} contains a value more than once: {list(values)!r}")
    return tuple(out)


def check_operators(operators) -> tuple[str, ...]:
    names = tuple(OPERATORS)  # read now: one registered later counts
    if isinstance(operators, str) or not hasattr(operators, "__iter__"):
        raise ValueError(f"operators must be a sequence of operator names from {names}, got {operators!r}")
    ops = tuple(operators)
    bad = [o for o in ops if o not in names]
    if bad:
        raise ValueError(f"operators contains unknown operator(s) {bad}; choose from {names}")
    if not ops or len(set(ops)) != len(ops):
        raise ValueError(f"operators must name at least one operator, each once, got {list(ops)!r}")
    return ops


def check_joint_pd_KDs(KDs) -> tuple[float, ...]:
    """Distinct dampings K_D > 0 of ``joint_pd`` cells, each inside the teleoperator preset's delay
    condition (:func:`consensus_env.control.joint_pd.delay_condition` below 1: outside it the
    preset's stability argument does not hold)."""
    from consensus_env.control.joint_pd import delay_condition

    if isinstance(KDs, (str, bytes)) or not hasattr(KDs, "__iter__"):
        raise ValueError(f"joint_pd_KDs must be a sequence of numbers > 0, got {KDs!r}")
    out = []
    for v in KDs:
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
            raise ValueError(f"joint_pd_KDs contains {v!r}: each K_D must be a finite number > 0")
        sc = teleoperator_scenario()
        ratio = delay_condition(sc.network, float(v), sc.KP)
        if ratio >= 1.0:
            raise ValueError(
                f"joint_pd_KDs contains {v!r}: outside the teleoperator's delay condition K_D > c K_P "
                f"(max c K_P / K_D = {ratio:.3g}; the preset needs K_D > {float(v) * ratio:g})"
            )
        out.append(float(v))
    if len(set(out)) != len(out):
        raise ValueError(f"joint_pd_KDs contains a value more than once: {list(KDs)!r}")
    return tuple(out)


def _settings(
    controller: str,
    alpha: float | None,
    KI,
    operator: str,
    episodes: int,
    seed: int,
    duration,
    target,
    plant=None,
    config: str = "paper",
    network: str = "paper",
    certificates: bool = False,
    KD: float | None = None,
    weights: dict | None = None,
) -> dict:
    out = {
        "format": FORMAT,
        "config": config,
        "network": network,
        # what the names stand for: a cell made before ROBUST or a preset changed is recomputed
        "config_fields": encode(CONFIGURATIONS[config]),
        "network_model": encode(Network.preset(network)),
        "controller": controller,
        "alpha": None if alpha is None else float(alpha),
        "KI": None if KI is None else float(KI),
        "operator": operator,
        "episodes": int(episodes),
        "seed": int(seed),
        "duration": None if duration is None else float(duration),
        "target": target if isinstance(target, str) else [float(v) for v in target],
        "plant": plant,
        "certificates": bool(certificates),
    }
    if controller == "joint_pd":  # what the preset stands for: a cell made before it changed is recomputed
        out["KD"] = float(KD)
        out["network_model"] = encode(teleoperator_scenario(KD=float(KD)).network)
        out["scenario_fields"] = {k: encode(v) for k, v in TELEOPERATOR.items() if k != "KD"}
    if weights is not None:  # only when given: a cell of the default weights is the one it was
        out["weights"] = dict(weights)
    return out


def _model_record(policy) -> dict | None:
    """What a loaded trained operator stands for: its file's name and SHA-256 (so a cell made with
    another model file is recomputed), or None for a policy without a file."""
    import hashlib

    path = getattr(policy, "path", None)
    if path is None:
        return None
    path = Path(path)
    return {"file": path.name, "sha256": hashlib.sha256(path.read_bytes()).hexdigest()}


def trained_cells(settings, operator: str = "trained") -> tuple[dict, str]:
    """The cells ``(controller, alpha, KI)`` of ``settings`` (each a
    :class:`~consensus_env.cell.Cell` or so spelled) where the trained operator
    ``operator`` (``"trained"``, ``"cmaes"``, ``"ppo"`` or ``"sac"``) has a shipped model that
    loads (:func:`baselines.policies.trained.trained_policy` with the cell's KI, and for the
    algorithm's names ``algo=operator``), each mapped to its model record (file name and
    SHA-256), and a note on what was found and skipped."""
    found, note, _ = _trained_cells(settings, operator)
    return {tuple(cell): record for cell, record in found.items()}, note


def trained_alphas(alphas, operator: str = "trained") -> tuple[tuple[float, ...], str]:
    """The dynamic alphas where ``operator`` has a shipped model that loads, and a note (see :func:`trained_cells`)."""
    found, note, _ = _trained_cells([Cell(DYNAMIC, a) for a in alphas], operator)
    return tuple(a for _, a, _ in found), note


def _trained_operators(ops) -> tuple[str, ...]:
    """The trained operators among ``ops`` (registry kind ``"trained"``), in their order."""
    trained = registry.operator_names("trained")
    return tuple(o for o in ops if o in trained)


def _trained_cells(settings, operator: str = "trained") -> tuple[dict, str, bool]:
    """As :func:`trained_cells`, and whether ``operator``'s models cannot load at all."""
    if operator not in registry.operator_names("trained"):
        raise ValueError(f"operator must be a trained operator {registry.operator_names('trained')}, got {operator!r}")
    algo = None if operator == "trained" else operator
    what = f"{operator} operator"
    settings = [Cell.of(c) for c in settings]
    try:
        from ..policies.trained import trained_policy
    except ImportError as exc:
        return {}, f"{what} skipped: baselines.policies.trained is not importable ({exc})", True
    found: dict = {}
    unloadable = []
    for cell in settings:
        try:
            policy = trained_policy(cell.alpha, cell.controller, KI=cell.KI, algo=algo)
        except FileNotFoundError:
            continue
        except (ImportError, ValueError) as exc:  # an SB3 zip without stable-baselines3, a broken file
            unloadable.append(f"{cell.label} ({type(exc).__name__}: {exc})")
            continue
        found[cell] = _model_record(policy)
    missing = [cell.label for cell in settings if cell not in found]
    cannot = "; cannot load " + "; ".join(unloadable) if unloadable else ""
    if not found:
        if unloadable and len(unloadable) == len(settings):
            return {}, f"{what} skipped: no shipped model loads{cannot}", True
        return {}, f"{what} skipped: no shipped model for {', '.join(missing)}{cannot}", False
    have = ", ".join(cell.label + ("" if rec is None else f" ({rec['file']})") for cell, rec in found.items())
    note = f"{what}: shipped models for {have}" + (f"; none for {', '.join(missing)}" if missing else "")
    return found, note + cannot, False


def check_duration(duration) -> float | None:
    """The episode length after the warm-up: None (the env's) or a length the env accepts."""
    return None if duration is None else check_env_option("duration", duration)


def grid(
    *,
    alphas=ALPHAS,
    KIs=KIS,
    operators=None,
    episodes: int = DEFAULT_EPISODES,
    seed: int = 0,
    configs=("paper",),
    duration=None,
    target="paper",
    plant: str | None = None,
    network: str = "paper",
    joint_pd_KDs=(),
    certificates: bool = False,
    weights=None,
) -> tuple[list[dict], list[str]]:
    """The cells' settings, in table order (dynamic alphas, then kinematic KIs, then the
    ``joint_pd`` dampings ``joint_pd_KDs``; operators in the given order), and notes.
    ``certificates``: every cell also measures its episodes' gain certificates.
    ``operators=None``: the scripted ones plus ``trained`` where a model ships.  A trained
    operator's cells (``trained``, ``cmaes``, ``ppo``, ``sac``: the registry's kind
    ``"trained"``) exist only for the settings (controller, alpha, KI), dynamic or kinematic,
    where that operator has a shipped model that loads (:func:`trained_cells`); one note per
    trained operator names the others.  A trained cell's settings name its model file and the
    file's SHA-256.  ``plant``:
    None (the env's, pymunk) or one of :data:`consensus_env.scenarios.PLANTS`.  ``weights``: the
    reward terms' weights (a mapping term -> weight, checked by
    :func:`consensus_env.rewards.check_weights`; None: the env's), in every cell's settings."""
    alphas = _check_values("alphas", alphas, "alpha")
    KIs = _check_values("KIs", KIs, "KI")
    explicit = operators is not None
    ops = check_operators(operators if explicit else DEFAULT_OPERATORS)
    episodes = check_episodes(episodes)
    seed = check_seed(seed)
    duration = check_duration(duration)
    tgt = check_target(target)
    if plant is not None:
        paper_scenario(plant=plant)  # the Scenario owns the plant names: it rejects others
    Network.preset(network)  # the network module owns the preset names: it rejects others
    KDs = check_joint_pd_KDs(joint_pd_KDs)
    if weights is not None:
        check_weights(weights)
        weights = {k: float(v) for k, v in weights.items()}
    if not isinstance(certificates, bool):
        raise ValueError(f"certificates must be True or False, got {certificates!r}")
    if KDs and network != "paper":
        raise ValueError(
            f"network={network!r} applies to the six-arm network; joint_pd cells run the teleoperator's own "
            "(constant 0.5 s delays): give joint_pd_KDs with network='paper'"
        )
    if not alphas and not KIs and not KDs:
        raise ValueError("the grid is empty: give at least one alpha, one KI or one joint_pd K_D")
    notes = []
    settings = sweep_cells(alphas, KIs)
    trained_ops = _trained_operators(ops)
    with_model: dict = {}  # trained operator -> its cells with a model -> the model record
    for op in trained_ops:
        with_model[op], note, unavailable = _trained_cells(settings, op)
        if explicit and unavailable:
            raise ImportError(
                f"operator {op!r} needs baselines.policies.trained (and, for SB3 models, the 'train' extra): {note}"
            )
        notes.append(note)
    if (
        isinstance(configs, str)
        or not configs
        or any(c not in CONFIGURATIONS for c in configs)
        or len(set(configs)) != len(configs)
    ):
        raise ValueError(f"configs must name configurations from {list(CONFIGURATIONS)}, each once, got {configs!r}")
    cells = []
    for config in configs:
        for setting in settings:
            for op in ops:
                if op in with_model and setting not in with_model[op]:
                    continue
                if config != "paper" and op not in ROBUST_OPERATORS:
                    continue
                cell = _settings(
                    *setting, op, episodes, seed, duration, tgt, plant, config, network, certificates, weights=weights
                )
                if op in with_model:  # the model file: a cell made with another one is recomputed
                    cell["model"] = with_model[op][setting]
                cells.append(cell)
        if config != "paper":
            continue
        for KD in KDs:  # Remark 5's teleoperator: the paper configuration, no trained operator
            for op in ops:
                if op not in with_model:
                    cells.append(
                        _settings(
                            "joint_pd",
                            None,
                            None,
                            op,
                            episodes,
                            seed,
                            duration,
                            tgt,
                            plant,
                            config,
                            network,
                            certificates,
                            KD,
                            weights=weights,
                        )
                    )
    for op in trained_ops if KDs else ():
        notes.append(f"{op} operator skipped for the joint_pd cells: no model ships for Remark 5's teleoperator")
    return cells, notes


def cell_name(s: dict) -> str:
    """File-name stem of a cell: ``dynamic_alpha-0.05_pd``, ``kinematic_alpha-0_KI-10_zero``,
    ``robust_dynamic_alpha-10_pd``, ``joint_pd_KD-20_pd``; a cell of given reward weights
    ``weights-effort0.004_dynamic_alpha-0.05_pd`` (terms in name order), so that a weighted run
    into the same directory keeps the default cells' files beside its own."""
    weights = s.get("weights")
    name = (
        ("" if not weights else "weights-" + "-".join(f"{k}{weights[k]:.12g}" for k in sorted(weights)) + "_")
        + ("" if s.get("network", "paper") == "paper" else f"{s['network']}-network_")
        + ("" if s.get("config", "paper") == "paper" else f"{s['config']}_")
        + (
            f"joint_pd_KD-{s['KD']:.12g}"
            if s["controller"] == "joint_pd"
            else Cell(s["controller"], s["alpha"], s["KI"]).stem
        )
    )
    return f"{name}_{s['operator']}"


# --- one cell (executed by a worker) ----------------------------------------------------------------
def evaluation_kwargs(settings: dict) -> dict:
    """The :func:`~baselines.experiments.evaluate.evaluate` keywords of a cell (operator, model,
    target, controller and env keywords; not its seeds): ``evaluate(seeds=..., **evaluation_kwargs(s))``
    runs any of its seeds."""
    env_kwargs = {} if settings["duration"] is None else {"duration": settings["duration"]}
    if settings.get("plant") is not None:
        env_kwargs["plant"] = settings["plant"]
    env_kwargs.update(CONFIGURATIONS[settings.get("config", "paper")])
    if settings.get("network", "paper") != "paper":
        env_kwargs["network"] = Network.preset(settings["network"])
    if settings.get("weights") is not None:
        env_kwargs["weights"] = settings["weights"]
    model = None
    if settings.get("model") is not None:  # the very file grid() found, checked against its hash
        import hashlib

        from ..policies.trained import MODELS_DIR

        path = MODELS_DIR / settings["model"]["file"]
        if hashlib.sha256(path.read_bytes()).hexdigest() != settings["model"]["sha256"]:
            raise ValueError(f"{path} changed since the grid was made; rerun the benchmark")
        model = str(path)
    if settings["controller"] == "joint_pd":  # Remark 5's teleoperator: its preset with the cell's K_D
        env_kwargs["scenario"] = teleoperator_scenario(KD=settings["KD"])
        controls = dict(alpha=None, controller=None, KI=None)
    else:
        controls = dict(alpha=settings["alpha"], controller=settings["controller"], KI=settings["KI"])
    return dict(operator=settings["operator"], model=model, target=settings["target"], **controls, **env_kwargs)


def deterministic_cell(settings: dict) -> bool:
    """Whether the cell of ``settings`` is deterministic, every seed giving the same episode
    (:func:`baselines.experiments.evaluate.deterministic_episodes` on the env and operator the
    cell runs: no measurement noise, a fixed target, a network whose links draw nothing and an
    operator that declares itself deterministic); :func:`run_cell` then runs one episode."""
    import gymnasium

    from consensus_env.envs import GYM_ID

    kw = evaluation_kwargs(settings)
    operator, model = kw.pop("operator"), kw.pop("model")
    env = gymnasium.make(GYM_ID, **{k: v for k, v in kw.items() if v is not None})  # the cell's env
    try:
        cfg = env.unwrapped.config
        return deterministic_episodes(cfg, make_operator(operator, env, model=model, **operator_cell(cfg)))
    finally:
        env.close()


def run_cell(settings: dict) -> dict:
    """Evaluate one cell; a pure function of ``settings`` (as made by :func:`grid`).  A
    deterministic cell (:func:`deterministic_cell`) runs its first seed only: its result has
    ``deterministic`` True, ``episodes`` 1 and ``seeds_represented`` every seed of the settings."""
    start = time.perf_counter()
    result = evaluate(
        episodes=settings["episodes"],
        seed=settings["seed"],
        trajectories=True,
        certificates=bool(settings.get("certificates", False)),
        once_if_deterministic=True,
        **evaluation_kwargs(settings),
    )
    trajectory = result["per_episode"][0]["trajectory"]
    for ep in result["per_episode"]:
        del ep["trajectory"]
    return {
        "format": FORMAT,
        "settings": settings,
        "result": result,
        "trajectory": {"seed": settings["seed"], "target": result["per_episode"][0]["target"], **trajectory},
        "wall_time": time.perf_counter() - start,
    }


def load_cell(path: Path, settings: dict) -> dict | None:
    """The stored cell at ``path`` if it is readable and was made with ``settings``, else None."""
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return stored_cell(settings, data)


def stored_cell(settings: dict, data) -> dict | None:
    """``data`` (a cell file's JSON) if it is a cell of this :data:`FORMAT` made with ``settings``, else None."""
    if not isinstance(data, dict) or data.get("format") != FORMAT or data.get("settings") != settings:
        return None
    return data
