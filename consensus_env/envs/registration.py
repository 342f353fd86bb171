"""Registration of the environments with Gymnasium (and PettingZoo's registry where it exists)."""

from __future__ import annotations

GYM_ID = "consensus_env/Operator-v0"
PZ_ID = "consensus_env/Operator-v0"


def register_envs() -> None:
    """Register ``consensus_env/Operator-v0`` (idempotent).  Called on ``import consensus_env``.

    Gymnasium 1.x no longer scans package entry points for environments, so without a prior
    ``import consensus_env`` use the module-prefixed id, which imports the package first:
    ``gymnasium.make("consensus_env:consensus_env/Operator-v0")``."""
    import gymnasium

    if GYM_ID not in gymnasium.registry:
        gymnasium.register(
            id=GYM_ID,
            entry_point="consensus_env.envs.gym_env:OperatorEnv",
            vector_entry_point="consensus_env.envs.gym_env:OperatorVectorEnv",
            disable_env_checker=False,
        )
    try:  # PettingZoo >= 1.27 has a registry of its own
        import pettingzoo
    except ImportError:  # pragma: no cover
        return
    registries = (("parallel", getattr(pettingzoo, "parallel_registry", None), "consensus_env.envs.parallel:parallel_env"),
                  ("aec", getattr(pettingzoo, "aec_registry", None), "consensus_env.envs.parallel:env"))
    for kind, registry, entry in registries:
        if registry is not None and PZ_ID not in registry:
            pettingzoo.register(kind, PZ_ID, entry_point=entry)
