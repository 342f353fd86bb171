"""Registration of the environments with Gymnasium (and PettingZoo's registry where it exists)."""

from __future__ import annotations

#: The operator env's id: a closed-loop failure terminates the episode, priced.
GYM_ID = "consensus_env/Operator-v1"
#: The first version: a failure truncates, unpriced (kept to reproduce results made with it).
GYM_ID_V0 = "consensus_env/Operator-v0"
PZ_ID = GYM_ID
#: Keyword arguments that make the current env behave as v0.
V0_KWARGS = {"failure": "truncate"}


def register_envs() -> None:
    """Register ``consensus_env/Operator-v1`` and ``-v0`` (idempotent).  Called on
    ``import consensus_env``.

    Gymnasium 1.x no longer scans package entry points for environments, so without a prior
    ``import consensus_env`` use the module-prefixed id, which imports the package first:
    ``gymnasium.make("consensus_env:consensus_env/Operator-v1")``."""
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
    try:  # PettingZoo >= 1.27 has a registry of its own
        import pettingzoo
    except ImportError:  # pragma: no cover
        return
    registries = (
        ("parallel", getattr(pettingzoo, "parallel_registry", None), "consensus_env.envs.parallel:parallel_env"),
        ("aec", getattr(pettingzoo, "aec_registry", None), "consensus_env.envs.parallel:env"),
    )
    for kind, registry, entry in registries:
        if registry is not None and PZ_ID not in registry:
            pettingzoo.register(kind, PZ_ID, entry_point=entry)
