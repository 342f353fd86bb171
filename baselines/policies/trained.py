"""Trained operators: SB3 model files as policies, the shipped models, and the checks that come
before any model file is unpickled.

* :func:`trained_policy` loads a shipped operator (``baselines/models/``: one
  ``cmaes_*.json`` linear residual operator per cell of the benchmark's sweep, and the
  ``ppo_*.zip``/``sac_*.zip`` deep operators of the cells where they passed PD; the retired
  fixed-target PPO zips are in :data:`FIXED_TARGET_DIR`) or a file you name, as a
  :class:`~baselines.policies.linear.LinearOperator` (JSON, no pickle) or a
  :class:`TrainedPolicy` (an SB3 zip); :func:`shipped_models` lists the shipped ones.
* :func:`read_model_zip` checks that a file is an SB3 model zip (its ``data`` and
  ``policy.pth`` members) and reads its plain-JSON members without unpickling anything;
  :func:`load_model` is the one function of the package that unpickles a model.

**Security.** SB3 model files are pickles: loading one can run arbitrary code.  Load only files
you trust (the shipped ones, or ones you trained yourself).  Nothing is loaded from the current
directory or from a directory named by an environment variable.

Needs stable-baselines3 (the ``train`` extra) only to load a model; listing and checking do not.
"""

from __future__ import annotations

import io
import json
import os
import pickle
import re
import zipfile
from pathlib import Path

import numpy as np

from consensus_env.cell import DYNAMIC, Cell

from . import scripted
from .linear import LinearOperator

__all__ = [
    "ALGOS",
    "MODELS_DIR",
    "FIXED_TARGET_DIR",
    "MAX_MODEL_BYTES",
    "METADATA_MEMBER",
    "TrainedPolicy",
    "deterministic_actions",
    "operator_actions",
    "base_policy",
    "base_record",
    "BASES",
    "trained_policy",
    "shipped_models",
    "shipped_name",
    "read_model_zip",
    "read_metadata",
    "with_metadata",
    "load_model",
]

#: Training algorithms: CMA-ES of a linear residual operator (a JSON file), SB3's PPO and SAC (model zips).
ALGOS = ("cmaes", "ppo", "sac")
#: Where the shipped models live (inside the package).
MODELS_DIR = Path(__file__).resolve().parents[1] / "models"
#: The three retired PPO operators trained on the paper's fixed target only (dynamic
#: controller, alpha in {10, 0.05, 0}: ``ppo_dynamic_alpha<A>.zip``).  Not shipped models of a
#: cell (``trained_policy(algo="ppo")`` finds the random-target ones); load one with
#: ``trained_policy(path=FIXED_TARGET_DIR / "ppo_dynamic_alpha0.05.zip")``.
FIXED_TARGET_DIR = MODELS_DIR / "fixed_target"
#: Size limit of a shipped model, bytes.
MAX_MODEL_BYTES = 2_000_000
#: Base operators a residual model adds its action to (``TrainConfig.base``): the paper's PD
#: human, the cell's shipped CMA-ES operator (a linear correction of PD: the deep model then
#: corrects the best linear operator, and starts as it), or none (the model's action is the
#: operator's).
BASES = ("pd", "cmaes", "none")
#: The plain-JSON member of a model zip that holds the run's settings.
METADATA_MEMBER = "consensus_env.json"
_SHIPPED_RE = re.compile(
    r"^(?P<algo>[a-z]+)_(?P<controller>[a-z]+)_alpha(?P<alpha>[^_]+?)(?:_KI(?P<KI>[^_]+))?\.(?P<ext>zip|json)$"
)
#: File suffix of each algorithm's model files.
SUFFIX = {"cmaes": ".json", "ppo": ".zip", "sac": ".zip"}


def shipped_name(
    algo: str = "cmaes", controller: str | Cell = DYNAMIC, alpha: float = 0.05, KI: float | None = None
) -> str:
    """File name of a shipped model, ``<algo>_<cell name>`` (:attr:`consensus_env.cell.Cell.name`),
    e.g. ``cmaes_dynamic_alpha0.05.json``, ``ppo_kinematic_alpha0_KI10.zip``.  ``controller`` is
    a :class:`~consensus_env.cell.Cell` or a controller name (then the cell of ``controller``,
    ``alpha`` and ``KI``: a kinematic cell without KI is the scenario's default KI's)."""
    if algo not in SUFFIX:
        raise ValueError(f"unknown algo {algo!r}; choose from {list(ALGOS)}")
    cell = controller if isinstance(controller, Cell) else Cell(controller, alpha, KI)
    return f"{algo}_{cell.name}{SUFFIX[algo]}"


def read_model_zip(source, label: str | None = None) -> dict:
    """Check that ``source`` (a path, or the bytes of a file) is an SB3 model zip, without
    unpickling anything.  Returns ``{"metadata": <our JSON member or {}>, "data": <SB3's JSON
    record>, "algo": "ppo" | "sac" | None}``; raises ValueError naming the file (``label``,
    default the path) when it is not a zip or lacks SB3's ``data`` and ``policy.pth`` members."""
    name = label if label is not None else os.fspath(source) if not isinstance(source, bytes) else "<bytes>"
    try:
        with zipfile.ZipFile(io.BytesIO(source) if isinstance(source, bytes) else source) as zf:
            names = set(zf.namelist())
            meta = json.loads(zf.read(METADATA_MEMBER)) if METADATA_MEMBER in names else {}
            data = json.loads(zf.read("data")) if "data" in names else None
    except (zipfile.BadZipFile, ValueError, UnicodeDecodeError):
        raise ValueError(f"{name} is not an SB3 model zip") from None
    if data is None or "policy.pth" not in names:
        raise ValueError(f"{name} is not an SB3 model zip (no 'data' and 'policy.pth' members)")
    if not isinstance(meta, dict) or not isinstance(data, dict):
        raise ValueError(f"{name} is not an SB3 model zip (its JSON members are not objects)")
    policy_class = data.get("policy_class")
    module = str(policy_class.get("__module__", "")) if isinstance(policy_class, dict) else ""
    # our metadata names the algorithm; without it, SB3's record of the policy class does
    algo = meta.get("config", {}).get("algo") or ("sac" if ".sac." in module else "ppo" if module else None)
    return {"metadata": meta, "data": data, "algo": algo}


def with_metadata(data: bytes, extra: dict) -> bytes:
    """The SB3 model zip ``data`` with ``extra`` merged into its ``consensus_env.json`` member
    (:data:`METADATA_MEMBER`; every other member copied byte for byte).  ValueError if ``data``
    is not an SB3 model zip."""
    meta = {**read_model_zip(data)["metadata"], **extra}
    buf = io.BytesIO()
    with zipfile.ZipFile(io.BytesIO(data)) as src, zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as dst:
        for info in src.infolist():
            if info.filename != METADATA_MEMBER:
                dst.writestr(info, src.read(info.filename))
        dst.writestr(METADATA_MEMBER, json.dumps(meta, indent=2, sort_keys=True))
    return buf.getvalue()


def read_metadata(path) -> dict:
    """The ``consensus_env.json`` member of a model zip ({} if it has none); ValueError if the
    file is not an SB3 model zip."""
    return read_model_zip(path)["metadata"]


def _algo_class(algo: str):
    if algo == "ppo":
        from stable_baselines3 import PPO

        return PPO
    if algo == "sac":
        from stable_baselines3 import SAC

        return SAC
    raise ValueError(f"unknown algo {algo!r}; choose from {list(ALGOS)}")


def load_model(source, algo: str, *, label: str, **load_kwargs):
    """Unpickle the SB3 ``algo`` model in ``source`` (a path or the bytes of a file, already
    checked by :func:`read_model_zip`) with ``cls.load(..., device="cpu", **load_kwargs)``.  A
    file SB3 cannot load raises ValueError naming ``label``.  Only files you trust."""
    cls = _algo_class(algo)
    try:
        return cls.load(io.BytesIO(source) if isinstance(source, bytes) else source, device="cpu", **load_kwargs)
    except (
        AssertionError,
        KeyError,
        IndexError,
        TypeError,
        RuntimeError,
        ValueError,
        AttributeError,
        EOFError,
        pickle.UnpicklingError,
        zipfile.BadZipFile,
    ) as e:
        raise ValueError(f"{label} is not a compatible {algo} model: {type(e).__name__}: {e}") from None


def _shipped_files(algo: str | None = None):
    """``(path, match)`` of every file in ``baselines/models/`` named as a shipped model (of
    ``algo``, or of any algorithm) with its algorithm's suffix, in name order."""
    for path in sorted(MODELS_DIR.glob("*.*" if algo is None else f"{algo}_*{SUFFIX[algo]}")):
        m = _SHIPPED_RE.match(path.name)
        if m is not None and SUFFIX.get(m["algo"]) == "." + m["ext"] and algo in (None, m["algo"]):
            yield path, m


def _shipped_cells(algo: str) -> str:
    """``"sac ships for dynamic alpha = 10, 0.1; kinematic KI = 1"``: the cells of ``algo``'s
    shipped files, read from their names only (short enough for an error message)."""
    cells: dict[str, list[str]] = {}
    for _, m in _shipped_files(algo):
        key, value = ("KI", m["KI"]) if m["KI"] is not None else ("alpha", m["alpha"])
        cells.setdefault(f"{m['controller']} {key}", []).append(value)
    if not cells:
        return f"no {algo} operator ships"
    by_value = {k: sorted(v, key=float, reverse=True) for k, v in cells.items()}
    return f"{algo} ships for " + "; ".join(f"{k} = {', '.join(v)}" for k, v in by_value.items())


def base_policy(spec: dict | None):
    """The operator a residual model's actions are added to, rebuilt from its record in the
    model's metadata: a scripted operator (:func:`baselines.policies.scripted.base_policy`), or
    a linear one (``{"name": "cmaes", "weights", "bias", "base", "file"}``, the weights and bias
    in the record, so the model file needs nothing else); None (a plain model) gives None."""
    if isinstance(spec, dict) and spec.get("name") == "cmaes":
        try:
            return LinearOperator(spec["weights"], spec["bias"], scripted.base_policy(spec["base"]))
        except (KeyError, TypeError):
            raise ValueError(f"a residual model's cmaes base needs weights, bias and base: {spec!r}") from None
    return scripted.base_policy(spec)


def base_record(base) -> dict | None:
    """The metadata record of a base operator (the inverse of :func:`base_policy`)."""
    if isinstance(base, LinearOperator):
        return {
            "name": "cmaes",
            "weights": base.weights.tolist(),
            "bias": base.bias.tolist(),
            "base": scripted.base_record(base.base),
            "file": None if base.path is None else Path(base.path).name,
        }
    return scripted.base_record(base)


def shipped_models() -> dict:
    """The models shipped in ``baselines/models/``: file stem -> path, algo, controller, alpha,
    KI, size in bytes, and (from the model's JSON member) the command that regenerates it and
    its final evaluation."""
    found = {}
    for path, m in _shipped_files():
        if m["ext"] == "json":
            from .linear import load_operator

            meta = load_operator(path).metadata
        else:
            meta = read_metadata(path)
        found[path.stem] = {
            "path": str(path),
            "algo": m["algo"],
            "controller": m["controller"],
            "alpha": float(m["alpha"]),
            "KI": None if m["KI"] is None else float(m["KI"]),
            "bytes": path.stat().st_size,
            "command": meta.get("command"),
            "final_eval": meta.get("final_eval"),
            "pd_reference": meta.get("pd_reference"),
            "acceptance": meta.get("acceptance"),
        }
    return found


def deterministic_actions(model, obs) -> np.ndarray:
    """An SB3 model's deterministic actions for one observation (D,) or a batch (B, D), float32.
    A batch is evaluated row by row: torch's batched matmul rounds a row by its position in the
    batch, and a world's action must not depend on the batch it is evaluated in."""
    obs = np.asarray(obs, dtype=np.float32)
    if obs.ndim == 2:
        rows = [np.asarray(model.predict(row, deterministic=True)[0], dtype=np.float32) for row in obs]
        return np.stack(rows) if rows else np.zeros((0, 2), np.float32)
    return np.asarray(model.predict(obs, deterministic=True)[0], dtype=np.float32)


def operator_actions(model, obs, base=None, transform=None) -> np.ndarray:
    """The operator's deterministic actions for ``obs`` (D,) or (B, D): the model's
    (:func:`deterministic_actions` of ``transform(obs)``, the observation normalisation if
    any), plus ``base(obs)`` for a residual model, clipped to [-1, 1].  The one definition of
    what a trained SB3 operator does, used in its training evaluations and by
    :class:`TrainedPolicy` (the residual vector env of training adds the same base)."""
    actions = deterministic_actions(model, obs if transform is None else transform(obs))
    if base is not None:
        actions = actions + base(obs)
    return np.clip(actions, -1.0, 1.0).astype(np.float32)


class TrainedPolicy:
    """A loaded SB3 operator as a policy: ``policy(obs)`` maps an observation (D,) or a batch
    (B, D) to deterministic normalised forces (2,) or (B, 2), float32 in [-1, 1].  A batch is
    evaluated row by row, so each row's action is the one its observation gets alone.  A
    residual model (trained with ``base="pd"``) acts as the base operator plus its own action
    (:func:`operator_actions`); the base is rebuilt from the model's metadata."""

    #: The model's deterministic actions: no draws (``baselines.policies.registry.deterministic_operator``).
    deterministic = True

    def __init__(self, model, path: Path, metadata: dict):
        self.model, self.path, self.metadata = model, path, metadata
        self.base = base_policy(metadata.get("base"))
        norm = metadata.get("obs_normalization")
        self._norm = (
            None
            if norm is None
            else (np.asarray(norm["mean"]), np.sqrt(np.asarray(norm["var"]) + norm["epsilon"]), float(norm["clip_obs"]))
        )

    def __call__(self, obs):
        obs = np.asarray(obs, dtype=np.float32)
        if obs.ndim not in (1, 2):
            raise ValueError(f"obs must have shape (D,) or (B, D), got {obs.shape}")
        return self._act(obs)

    def _normalise(self, obs: np.ndarray) -> np.ndarray:
        mean, std, clip = self._norm  # as SB3's VecNormalize.normalize_obs with the training statistics
        return np.clip((obs - mean) / std, -clip, clip).astype(np.float32)

    def _act(self, obs: np.ndarray) -> np.ndarray:
        return operator_actions(self.model, obs, self.base, None if self._norm is None else self._normalise)

    def __repr__(self):
        return f"TrainedPolicy({str(self.path)!r})"


def _train_command(algo: str | None, cell: Cell) -> str:
    """The ``consensus-env train`` command that ships the model of a cell (``algo`` None: CMA-ES,
    the first of :data:`ALGOS`)."""
    args = f"--alpha {cell.alpha:g}" + ("" if cell.controller == DYNAMIC else f" --controller {cell.controller}")
    args += "" if cell.KI is None else f" --KI {cell.KI:g}"
    return f"consensus-env train --algo {algo or ALGOS[0]} {args} --timesteps T --seed S --ship"


def trained_policy(
    alpha: float | Cell | None = None,
    controller: str = DYNAMIC,
    path: str | os.PathLike | None = None,
    *,
    KI: float | None = None,
    algo: str | None = None,
):
    """A trained operator as a policy: a :class:`~baselines.policies.linear.LinearOperator`
    (a ``.json`` file, ``algo="cmaes"``) or a :class:`TrainedPolicy` (an SB3 ``.zip``).

    With ``path``: that file, and nothing else.  Without: the shipped model of the cell
    ``controller``, ``alpha`` (and ``KI``, kinematic cells; or a :class:`~consensus_env.cell.Cell`
    in place of ``alpha``: ``trained_policy(Cell("kinematic", 0.0, 1.0))``) in ``baselines/models/`` (see
    :func:`shipped_models`): of ``algo`` if given, else the first shipped of :data:`ALGOS`
    (cmaes, ppo, sac); FileNotFoundError (naming the cell) when none is shipped.  A file that is
    not a model raises ValueError naming it, before anything is unpickled.

    SB3 model files are pickles and loading one can run arbitrary code: load only files you
    trust (the shipped ones, or your own).  The JSON files run no code.  An SB3 model needs
    stable-baselines3 (the ``train`` extra)."""
    if path is None:
        if alpha is None:
            raise ValueError("trained_policy needs alpha (for a shipped model) or path (for your own file)")
        if algo is not None and algo not in ALGOS:
            raise ValueError(f"unknown algo {algo!r}; choose from {list(ALGOS)}")
        cell = alpha if isinstance(alpha, Cell) else Cell(controller, alpha, KI)
        candidates = [MODELS_DIR / shipped_name(a, cell) for a in ((algo,) if algo else ALGOS)]
        found = [p for p in candidates if p.is_file()]
        if not found:
            raise FileNotFoundError(
                f"no shipped {algo or 'trained'} operator for alpha={cell.alpha:g} (controller={cell.controller!r}"
                + ("" if cell.KI is None else f", KI={cell.KI:g}")
                + f"): {', '.join(p.name for p in candidates)} not in {MODELS_DIR}; "
                + "; ".join(_shipped_cells(a) for a in ((algo,) if algo else ALGOS))
                + f". Train one with `{_train_command(algo, cell)}` or pass path="
            )
        path = found[0]
    else:
        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(f"no model file {path}")
    if path.suffix == ".json":
        from .linear import load_operator

        return load_operator(path)
    info = read_model_zip(path)
    algo = info["algo"] or algo or "ppo"
    if algo not in ("ppo", "sac"):
        raise ValueError(f"unknown algo {algo!r} in {path}; an SB3 model zip holds ppo or sac")
    # schedules are pickled closures: replace them (inference does not use them)
    custom = {"learning_rate": 0.0, "lr_schedule": lambda _: 0.0, "clip_range": lambda _: 0.0}
    model = load_model(path, algo, label=str(path), custom_objects=custom)
    return TrainedPolicy(model, path, info["metadata"])
