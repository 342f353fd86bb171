"""Registration of the environments with Gymnasium (and PettingZoo's registry where it exists)."""

from __future__ import annotations

import sys
from collections.abc import Callable

#: The operator env's id: a closed-loop failure terminates the episode, priced.
GYM_ID = "consensus_env/Operator-v1"
#: The first version: a failure truncates, unpriced (kept to reproduce results made with it).
GYM_ID_V0 = "consensus_env/Operator-v0"
PZ_ID = GYM_ID
#: Keyword arguments that make the current env behave as v0.
V0_KWARGS = {"failure": "truncate"}


def register_envs() -> None:
    """Register ``consensus_env/Operator-v1`` and ``-v0`` (idempotent) with Gymnasium, and with
    PettingZoo's registries where it has them.

    Gymnasium 1.x no longer scans package entry points for environments, so without a prior
    ``import consensus_env`` use the module-prefixed id, which imports the package first:
    ``gymnasium.make("consensus_env:consensus_env/Operator-v1")``."""
    _register_gymnasium()
    try:
        import pettingzoo  # noqa: F401
    except ImportError:  # pragma: no cover
        return
    _register_pettingzoo()


def register_on_import() -> None:
    """What ``import consensus_env`` calls: register with each registry now if its package is
    imported already, else the moment it is (at the end of ``import gymnasium`` or ``import
    pettingzoo``).  Either way no program can see a registry without the ids, and importing
    ``consensus_env`` costs no Gymnasium/NumPy start-up to a program that never uses them (the
    ``consensus-env --help`` command)."""
    pending = {}
    for package, register in (("gymnasium", _register_gymnasium), ("pettingzoo", _register_pettingzoo)):
        if package in sys.modules:
            register()
        else:
            pending[package] = register
    if pending and not any(isinstance(f, _AfterImport) for f in sys.meta_path):
        sys.meta_path.insert(0, _AfterImport(pending))


def _register_gymnasium() -> None:
    import gymnasium

    for env_id, kwargs in ((GYM_ID_V0, V0_KWARGS), (GYM_ID, {})):
        if env_id not in gymnasium.registry:
            gymnasium.register(
                id=env_id,
                entry_point="consensus_env.envs.gym_env:OperatorEnv",
                vector_entry_point="consensus_env.envs.gym_env:OperatorVectorEnv",
                disable_env_checker=False,
                kwargs=dict(kwargs),
            )


def _register_pettingzoo() -> None:
    import pettingzoo  # >= 1.27 has a registry of its own

    registries = (
        ("parallel", getattr(pettingzoo, "parallel_registry", None), "consensus_env.envs.parallel:parallel_env"),
        ("aec", getattr(pettingzoo, "aec_registry", None), "consensus_env.envs.parallel:env"),
    )
    for kind, registry, entry in registries:
        if registry is not None and PZ_ID not in registry:
            pettingzoo.register(kind, PZ_ID, entry_point=entry)


# The finder and the loader below are duck-typed (``find_spec``; ``create_module`` and
# ``exec_module``), not subclasses of importlib.abc's: importing importlib.abc imports
# importlib.resources, tempfile, weakref and random, a third of what ``import consensus_env`` costs.


class _AfterImport:
    """A meta path finder that finds nothing itself: for each package named in ``pending`` it asks
    the rest of ``sys.meta_path`` for the package's spec and hands it back with a loader that runs
    the package's action once the package has executed (then forgets the package)."""

    def __init__(self, pending: dict[str, Callable[[], None]]):
        self._pending = dict(pending)

    def find_spec(self, fullname, path=None, target=None):
        action = self._pending.pop(fullname, None)
        if action is None:
            return None
        if not self._pending:
            sys.meta_path.remove(self)
        import importlib.util

        spec = importlib.util.find_spec(fullname)  # the real finders' answer (this one no longer matches)
        if spec is not None and spec.loader is not None:
            spec.loader = _ThenRun(spec.loader, action)
        return spec


class _ThenRun:
    """``loader``, followed by ``action()`` once the module has executed."""

    def __init__(self, loader, action: Callable[[], None]):
        self._loader, self._action = loader, action

    def create_module(self, spec):
        return self._loader.create_module(spec)

    def exec_module(self, module) -> None:
        module.__loader__ = module.__spec__.loader = self._loader  # the module sees its own loader
        self._loader.exec_module(module)
        self._action()
