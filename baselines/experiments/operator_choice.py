"""The choice of an operator by name, for :func:`baselines.experiments.evaluate.evaluate` (and
its command line, the benchmark's cells): the names it understands, the policy a name stands
for in an env (:func:`make_operator`), the rules for a trained operator's ``model`` and
``algo`` (:func:`check_operator_options`) and the name a result is shown under
(:func:`operator_label`).  Re-exported by :mod:`baselines.experiments.evaluate`.
"""

from __future__ import annotations

from pathlib import Path

from consensus_env.cell import scenario_KI

from ..policies import registry
from ..policies.human import load_fitted

__all__ = [
    "OPERATORS",
    "RECORDING_PREFIX",
    "HUMAN_PREFIX",
    "make_operator",
    "check_operator_options",
    "operator_cell",
    "operator_name",
    "operator_label",
]

#: Operator names understood by :func:`evaluate` (and ``--operator``): the registered scripted,
#: trained and human operators (:mod:`baselines.policies.registry`); ``"recording:DIR"``
#: replays a recorded episode (:data:`RECORDING_PREFIX`).  A live view: one registered later is in it.
OPERATORS = registry.registered_operators("scripted", "trained", "human")
#: ``operator="recording:DIR"`` replays the episodes recorded in DIR (``consensus-env play
#: --record DIR``, ``evaluate --record DIR``) as an operator, refusing other settings or seeds.
RECORDING_PREFIX = "recording:"
#: ``operator="human:FILE"`` runs the human operator model fitted in FILE (``consensus-env fit-human``).
HUMAN_PREFIX = "human:"


def _trained_names() -> tuple[str, ...]:
    return registry.operator_names("trained")  # read now: one registered later counts


def check_operator_options(operator, model, algo) -> None:
    """``model`` only with a trained operator; ``algo`` only with ``"trained"`` and without ``model``."""
    trained = _trained_names()
    if model is not None and operator not in trained:
        raise ValueError(f"model applies only to the trained operators {trained}, got operator={operator!r}")
    if algo is not None:
        if operator != "trained":
            hint = (
                f" (the shipped {algo} model is operator {algo!r})" if isinstance(algo, str) and algo in trained else ""
            )
            raise ValueError(f"algo applies only to operator='trained', got operator={operator!r}{hint}")
        if model is not None:
            raise ValueError(
                f"algo picks a shipped model and model names your own file: give one, got algo={algo!r}, model={model!r}"
            )


def make_operator(
    operator,
    env,
    *,
    alpha: float,
    controller: str,
    model: str | None = None,
    KI: float | None = None,
    algo: str | None = None,
):
    """The policy ``obs (B, D) -> actions (B, 2)`` named ``operator`` for ``env``, or ``operator``
    itself if it is callable.  A trained operator (``"trained"``, ``"cmaes"``, ``"ppo"``,
    ``"sac"``: :data:`baselines.policies.registry.TRAINED_ALGOS`) loads the shipped model of the
    cell ``(alpha, controller, KI)`` (``KI``: the kinematic controller's PI integral gain, None
    for the dynamic controller) through :func:`baselines.policies.trained.trained_policy`: that
    algorithm's, or for ``"trained"`` the first shipped of cmaes, ppo, sac (``algo``'s if
    given); or the model file ``model``.  Raises ImportError if the module (or, for an SB3 model,
    stable-baselines3) is missing, FileNotFoundError if no model matches and ValueError if
    ``model`` is not a model file of the operator's algorithm."""
    if callable(operator):
        if model is not None or algo is not None:
            raise ValueError("model and algo apply only to the trained operators, not to a callable")
        return operator
    if isinstance(operator, str) and operator.startswith(RECORDING_PREFIX):
        from consensus_env.recording import RecordedPolicy

        check_operator_options(operator, model, algo)
        return RecordedPolicy(operator[len(RECORDING_PREFIX) :], env)
    if isinstance(operator, str) and operator.startswith(HUMAN_PREFIX):
        check_operator_options(operator, model, algo)
        name, parameters = load_fitted(operator[len(HUMAN_PREFIX) :])
        return registry.make_operator(name, env, **parameters)
    names = registry.operator_names("scripted", "trained", "human")  # read now: one registered later counts
    if operator not in names:
        raise ValueError(f"operator must be one of {names} or a callable obs -> action, got {operator!r}")
    check_operator_options(operator, model, algo)
    options = {k: v for k, v in dict(model=model, algo=algo).items() if v is not None}
    return registry.make_operator(operator, env, cell=dict(alpha=alpha, controller=controller, KI=KI), **options)


def operator_cell(cfg) -> dict:
    """The cell of a trained operator, from an env's config: its scenario's alpha, controller and
    (kinematic controller only) the PI servo's effective KI, the scenario's default included."""
    sc = cfg.scenario
    return dict(alpha=sc.alpha, controller=sc.controller, KI=scenario_KI(sc))


def operator_name(operator) -> str:
    if isinstance(operator, str):
        return operator
    return "callable:" + getattr(operator, "__qualname__", type(operator).__qualname__)


def operator_label(operator, model=None, policy=None) -> str:
    """The name a result is shown under: for a trained operator with a model file, that file's
    stem; for ``"trained"`` without one, ``"trained (<stem of the shipped file it loaded>)"`` when
    ``policy`` (the loaded operator) has a file, so that the algorithm shows; else the
    operator's name.  Two trained operators, a file and a shipped one, read apart."""
    if model is not None and operator in _trained_names():
        return Path(model).stem
    path = getattr(policy, "path", None)
    if operator == "trained" and path is not None:
        return f"trained ({Path(path).stem})"
    return operator_name(operator)
