"""Plants the closed loop can run on, all with the interface of :class:`consensus_env.physics.World`.

* ``"pymunk"`` — :class:`consensus_env.physics.World`, the reference: rigid bodies held together
  by pymunk's (soft) pivot constraints.
* ``"analytic"`` — :class:`~consensus_env.plants.analytic.AnalyticWorld`: the closed-form arm
  dynamics ``M(q) q'' + C(q, q') q' = tau + J(q)^T F`` integrated by RK4 for every arm of every
  world in one compiled call per control period.

``Scenario(plant=...)`` picks one; :func:`consensus_env.simulation.make_world` builds it.
"""

from .analytic import AnalyticWorld

__all__ = ["AnalyticWorld"]
