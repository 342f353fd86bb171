"""The operator registry: the one list of operator names that ``evaluate``, the benchmark, the
failure study and the command line read.

An operator is registered once, with a factory and a description::

    register_operator("pd", factory, description="the paper's PD human", kind="scripted")

``factory(context, seed, **options)`` builds the policy for one env: ``context`` is an
:class:`OperatorContext` (the env, its task config and the controller setting it acts on),
``seed`` seeds whatever the policy draws at construction, and ``options`` are the keyword
arguments the entry declares (``options=("model", "algo")`` for ``trained``; others are refused).  The
policy maps observations ``(D,)`` or ``(B, D)`` to normalised actions ``(..., 2)``.  A stateful
policy (delays, filters, noise) also has ``reset(seeds)``: ``seeds`` an int (world ``i`` of the
next batch is seeded from ``(seed, i)``) or one seed per world; the evaluation calls it before
each batch of episodes, so a seeded run is reproducible however the episodes are batched.
A policy whose actions depend only on what its episode has shown (no draws, no seed: the
scripted laws, the trained models, a human model with its noise off) declares a true
attribute ``deterministic`` (:func:`deterministic_operator`); every other policy is taken to
draw from its seeds.

``kind`` groups the names: ``"scripted"`` (memoryless laws), ``"trained"`` (a shipped model:
``trained``, the first shipped of CMA-ES, PPO and SAC for the cell, or ``algo``'s; ``cmaes``,
``ppo`` and ``sac``, that algorithm's; each also loads a file you name with ``model``),
``"human"`` (the models of :mod:`baselines.policies.human`) and ``"hostile"`` (the policies of
:mod:`baselines.policies.hostile` that try to break the network).

A human operator model is registered with :func:`register_human_model`, which adds it to
:data:`baselines.policies.human.MODELS` and registers it here as an operator of kind ``"human"``
in one call (the model list lives in that module, which this one imports, so the call that
fills both is here).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from consensus_env._registry import Names
from consensus_env.cell import Cell, scenario_KI
from consensus_env.envs.core import OBS

from .hostile import hostile_policies
from .human import MODELS as HUMAN_MODELS
from .human import check_model
from .scripted import SCRIPTED, config_of

__all__ = [
    "OperatorContext",
    "OperatorEntry",
    "register_operator",
    "register_human_model",
    "operator_names",
    "registered_operators",
    "operator_entry",
    "make_operator",
    "reset_operator",
    "deterministic_operator",
    "episode_policy",
    "KINDS",
    "TRAINED_ALGOS",
]

#: The kinds an operator is registered under.
KINDS = ("scripted", "trained", "human", "hostile")
#: The trained operators named after their training algorithm (``baselines.policies.trained.ALGOS``,
#: not imported here: that module loads only when a trained operator is made): each loads the
#: shipped model of the evaluated cell for that algorithm, as ``trained`` with ``algo``.
TRAINED_ALGOS = ("cmaes", "ppo", "sac")


@dataclass(frozen=True)
class OperatorContext:
    """What a factory is told: the env (``env``), its operator-task config (``config``: reach,
    max_force, action_period, max_agent_steps, ...) and the controller setting the operator
    acts on (``alpha``, ``controller``, ``KI``: the PI servo's integral gain, None for the
    dynamic controller)."""

    env: object
    config: object
    alpha: float
    controller: str
    KI: float | None

    @property
    def cell(self) -> Cell:
        """The controller setting as a :class:`~consensus_env.cell.Cell` (checked on reading)."""
        return Cell(self.controller, self.alpha, self.KI)


@dataclass(frozen=True)
class OperatorEntry:
    """One registered operator."""

    name: str
    factory: Callable
    description: str
    kind: str
    options: tuple[str, ...] = ()


_REGISTRY: dict[str, OperatorEntry] = {}


def register_operator(name: str, factory: Callable, *, description: str, kind: str = "scripted", options=()) -> None:
    """Register the operator ``name`` (see the module doc); a name is registered once."""
    _REGISTRY[name] = _entry(name, factory, description, kind, options)


def _entry(name, factory, description, kind, options) -> OperatorEntry:
    """The checked entry of a name not yet registered."""
    if not isinstance(name, str) or not name or ":" in name or name != name.strip():
        raise ValueError(f"name must be a non-empty string without ':' or surrounding spaces, got {name!r}")
    if name in _REGISTRY:
        raise ValueError(f"name {name!r} is already a registered operator")
    if not callable(factory):
        raise ValueError(f"factory must be callable (context, seed, **options) -> policy, got {factory!r}")
    if not isinstance(description, str) or not description.strip():
        raise ValueError(f"description must be a non-empty string, got {description!r}")
    if kind not in KINDS:
        raise ValueError(f"kind must be one of {KINDS}, got {kind!r}")
    if isinstance(options, str) or not all(isinstance(o, str) and o.isidentifier() for o in options):
        raise ValueError(f"options must be a sequence of keyword names, got {options!r}")
    return OperatorEntry(name, factory, description, kind, tuple(options))


def register_human_model(name: str, cls: type, *, description: str) -> None:
    """Register the human operator model ``cls`` (a :class:`~baselines.policies.human.HumanModel`
    subclass, checked by :func:`~baselines.policies.human.check_model`) as ``name``: it joins
    :data:`baselines.policies.human.MODELS` (a fitted-model file may name it:
    ``evaluate --operator human:FILE``) and is the operator ``name`` of kind ``"human"``, its
    options the model's parameters (``make_operator(name, env, **parameters)``, ``evaluate``,
    the benchmark's ``--operators``).  One call fills both, so the two lists never differ.  A name
    is registered once; again only with the same class and description (nothing happens)."""
    if isinstance(name, str) and name in _REGISTRY:
        old = _REGISTRY[name]
        if old.kind == "human" and HUMAN_MODELS.get(name) is cls and old.description == description:
            return
        raise ValueError(f"name {name!r} is already a registered operator ({old.kind}: {old.description})")
    if isinstance(name, str) and HUMAN_MODELS.get(name, cls) is not cls:
        raise ValueError(f"name {name!r} is already the human model {HUMAN_MODELS[name]!r}")
    check_model(cls)
    entry = _entry(name, _human(name), description, "human", tuple(cls.PARAMETERS))
    HUMAN_MODELS[name] = cls
    _REGISTRY[name] = entry


def operator_names(*kinds: str) -> tuple[str, ...]:
    """The registered names of the given kinds (all kinds if none), in registration order."""
    bad = [k for k in kinds if k not in KINDS]
    if bad:
        raise ValueError(f"kinds must be among {KINDS}, got {bad}")
    return tuple(n for n, e in _REGISTRY.items() if not kinds or e.kind in kinds)


def registered_operators(*kinds: str, include=()) -> Names:
    """The names of the given kinds (all kinds if none), and the names ``include`` whatever their
    kind, as a live view in registration order: a name registered later is in it (command-line
    choices and help read it when they parse or print)."""
    operator_names(*kinds)  # checks the kinds
    if isinstance(include, str) or not all(isinstance(n, str) for n in include):
        raise ValueError(f"include must be a sequence of operator names, got {include!r}")
    named = frozenset(include)
    return Names(_REGISTRY, lambda e: not kinds or e.kind in kinds or e.name in named)


def operator_entry(name: str) -> OperatorEntry:
    """The entry of the registered operator ``name``."""
    if name not in _REGISTRY:
        raise ValueError(f"operator must be one of {operator_names()}, got {name!r}")
    return _REGISTRY[name]


def make_operator(name: str, env, *, seed: int = 0, cell: dict | None = None, **options):
    """The policy of the registered operator ``name`` for ``env``.  ``cell`` (``alpha``,
    ``controller``, ``KI``) overrides the controller setting read from the env's scenario;
    ``options`` must be among the entry's declared options."""
    entry = operator_entry(name)
    bad = sorted(set(options) - set(entry.options))
    if bad:
        raise ValueError(f"operator {name!r} takes no option(s) {bad}; its options are {list(entry.options)}")
    cfg = config_of(env)
    sc = cfg.scenario
    setting = dict(alpha=sc.alpha, controller=sc.controller, KI=scenario_KI(sc))
    if cell is not None:
        unknown = sorted(set(cell) - set(setting))
        if unknown:
            raise ValueError(f"cell takes alpha, controller and KI, got unknown key(s) {unknown}")
        setting.update(cell)
    return entry.factory(OperatorContext(env, cfg, **setting), seed, **options)


def reset_operator(policy, seeds) -> None:
    """``policy.reset(seeds)`` if the policy is stateful (has ``reset``), else nothing."""
    reset = getattr(policy, "reset", None)
    if callable(reset):
        reset(seeds)


def deterministic_operator(policy) -> bool:
    """Whether ``policy`` declares that it draws nothing (a true ``deterministic`` attribute: its
    actions are a function of its episode's observations, whatever the seeds of ``reset``).  A
    policy that does not declare it (a callable, a recording, a hostile random policy) is not."""
    return getattr(policy, "deterministic", False) is True


def episode_policy(policy, seeds):
    """A single-observation policy ``obs (D,) -> action (2,)`` running ``policy`` on the
    episodes of ``seeds`` in order (as :func:`consensus_env.recording.record_episodes` runs
    them): a stateful policy is reset with the next seed at each episode's first observation
    (elapsed fraction 0), so each episode is the one a batched evaluation of that seed runs."""
    queue = [int(s) for s in seeds]

    def single(obs):
        obs = np.asarray(obs)
        if obs[OBS.ELAPSED] == 0.0 and queue:
            reset_operator(policy, [queue.pop(0)])
        return np.asarray(policy(obs[None]))[0]

    return single


# --- the registrations --------------------------------------------------------------------------
def _scripted(name: str) -> Callable:
    def factory(context: OperatorContext, seed: int):
        return SCRIPTED[name].for_env(context.env)

    return factory


def _model_algo(path) -> str | None:
    """The algorithm of the model file ``path``, read without unpickling anything: ``"cmaes"``
    for a JSON linear operator, the SB3 zip's own record otherwise (None for a missing file)."""
    from pathlib import Path

    from .trained import read_model_zip

    path = Path(path)
    if not path.is_file():
        return None
    return "cmaes" if path.suffix == ".json" else read_model_zip(path)["algo"]


def _load_trained(name: str, context: OperatorContext, algo: str | None, model) -> object:
    """The trained operator ``name`` of the cell of ``context``: the file ``model``, or the shipped
    model of ``algo`` (None: the first shipped of cmaes, ppo, sac)."""
    try:
        from .trained import trained_policy

        if algo is not None and algo not in TRAINED_ALGOS:
            raise ValueError(f"algo must be one of {list(TRAINED_ALGOS)}, got {algo!r}")
        if model is not None:
            found = _model_algo(model)
            if name != "trained" and found is not None and found != name:
                raise ValueError(f"operator {name!r} loads {name} models; {model} is a {found} model")
            return trained_policy(path=model, algo=None if name == "trained" else name)
        return trained_policy(context.alpha, context.controller, KI=context.KI, algo=algo)
    except FileNotFoundError as exc:  # trained_policy names the algorithm, the cell and the train command
        raise FileNotFoundError(f"operator {name!r}: {exc}") from exc
    except ImportError as exc:
        raise ImportError(
            f"operator {name!r} needs baselines.policies.trained (and, for an SB3 model, "
            f"stable-baselines3: the 'train' extra, pip install 'consensus_env[train]'): {exc}"
        ) from exc


def _trained(context: OperatorContext, seed: int, *, model: str | None = None, algo: str | None = None):
    if model is not None and algo is not None:
        raise ValueError(
            f"give algo (which shipped model) or model (your own file), not both; got algo={algo!r}, model={model!r}"
        )
    return _load_trained("trained", context, algo, model)


def _trained_algo(algo: str) -> Callable:
    def factory(context: OperatorContext, seed: int, *, model: str | None = None):
        return _load_trained(algo, context, algo, model)

    return factory


def _hostile(name: str) -> Callable:
    def factory(context: OperatorContext, seed: int):
        return hostile_policies(context.config.max_agent_steps, seed=seed)[name]

    return factory


_SCRIPTED_DESCRIPTIONS = {
    "zero": "no force: the network's own consensus",
    "pd": "the paper's PD human, F = -kd x' - kp (x - x_h)",
    "proportional": "PD on the consensus, F = -kd x' - kp (c - x_h)",
}
for _name in SCRIPTED:
    register_operator(_name, _scripted(_name), description=_SCRIPTED_DESCRIPTIONS[_name])
register_operator(
    "trained",
    _trained,
    description="the shipped trained operator of the cell: the first shipped of cmaes, ppo, sac (or algo's)",
    kind="trained",
    options=("model", "algo"),
)
_TRAINED_DESCRIPTIONS = {
    "cmaes": "the shipped CMA-ES operator of the cell (a linear residual on PD, a JSON file)",
    "ppo": "the shipped PPO operator of the cell (an SB3 model zip)",
    "sac": "the shipped SAC operator of the cell (an SB3 model zip)",
}
for _name in TRAINED_ALGOS:
    register_operator(
        _name, _trained_algo(_name), description=_TRAINED_DESCRIPTIONS[_name], kind="trained", options=("model",)
    )
for _name in hostile_policies(1):
    register_operator(
        _name, _hostile(_name), description="a hostile policy (tries to break the network)", kind="hostile"
    )


def _human(name: str) -> Callable:
    def factory(context: OperatorContext, seed: int, **params):
        policy = HUMAN_MODELS[name].for_env(context.env, **params)
        policy.reset(seed)
        return policy

    return factory


_HUMAN_DESCRIPTIONS = {
    "delayed_pd": "the paper's PD human with a reaction delay and a neuromuscular lag",
    "crossover": "McRuer's crossover model with Levison's remnant",
    "impedance": "a mass-spring-damper hand on a minimum-jerk reference, signal-dependent noise",
}
for _name, _model in tuple(HUMAN_MODELS.items()):  # the shipped models: made operators (and checked)
    register_human_model(_name, _model, description=_HUMAN_DESCRIPTIONS[_name])
del _name, _model
