"""A new controller in one file: the paper's kinematic loop over a proportional servo with a torque lag.

Below the kinematic loop (observer eq. 7, reference velocity eq. 6, kinematic adaptation eq. 14,
run by :class:`consensus_env.control.Controller` for every servo that keeps it), this servo turns
the sliding vector ``s = q' - q_r'`` into torques through an actuator with a first-order lag of
time constant ``lag``:

    tau_c = -K s,        tau' = (tau_c - tau) / lag        (forward Euler: tau += dt / lag (tau_c - tau))

with ``K`` the scenario's diagonal gain ``KP`` (the field the PI servo reads too, declared
alike), ``lag`` its own gain (not a ``Scenario`` field: the scenario holds it in ``gains``, 0.02 s
unless ``Scenario(controller="lagged", gains={"lag": ...})`` gives it, per joint or one for
both) and ``tau`` its own state, one row of two torques per arm, reset to 0 with the copy, kept in
snapshots and checked for finiteness.  Unlike eq. 12 it has no model term
``Y vartheta_hat``: at rest (``q' = 0``, ``q_r'' = 0``, horizontal plane) that term vanishes
anyway, so the rest point is eq. 12's: ``tau = -K s = -J^T F``, ``s = K^{-1} J^T F`` (its
:meth:`rest_inverse` is ``1/K``), and :func:`consensus_env.equilibrium.forced_equilibrium`
predicts where constant operator forces move the consensus (Theorem 1's shift, ``1/alpha``
times the compliance-mapped forces).  The test checks the closed loop comes to rest there.

One :func:`~consensus_env.control.register` call; after it ``Scenario(controller="lagged")``,
``gymnasium.make("consensus_env/Operator-v1", controller="lagged")`` and the benchmark's cells
know it.  It runs on the readable path (no ``kernel_mode``: the compiled kernel knows the
paper's servos only).

Run it: ``python examples/extending/lagged_servo.py`` passes the env on this controller through
Gymnasium's env checker and prints the consensus after 60 s of a constant push on arm 0 next to
the predicted rest point.
"""

from __future__ import annotations

import numpy as np

from consensus_env.control import Gain, Servo, State, register


class LaggedServo(Servo):
    """``tau += dt / lag (-K s - tau)``: a proportional servo behind a first-order actuator lag."""

    name = "lagged"
    gains = (
        Gain("KP", 2, doc="proportional gain of the PI velocity servo, N m s/rad"),
        Gain("Lambda", 2, doc="kinematic adaptation gain of eq. 14"),
        Gain("lag", 2, default=0.02, doc="time constant of the actuator lag, s"),  # its own: in Scenario.gains
    )
    state = (State("tau_lag"),)  # the lagged torque (N m), per arm and joint

    def check(self, scenario) -> None:
        """Forward Euler is stable for ``dt / lag <= 2`` and monotone for ``dt / lag <= 1``."""
        lag = np.asarray(scenario.gains["lag"], dtype=float)
        if np.any(lag < scenario.dt):
            raise ValueError(
                f"gains['lag'] must be >= dt={scenario.dt:g} s (forward Euler), got {scenario.gains['lag']!r}"
            )

    def torque(self, ctl, q, dq, s, qr_dot, qr_ddot):
        command = -ctl.KP * s
        ctl.tau_lag += (ctl.dt / ctl.lag) * (command - ctl.tau_lag)
        if ctl.torque_limit is not None:
            np.clip(ctl.tau_lag, -ctl.torque_limit, ctl.torque_limit, out=ctl.tau_lag)
        return ctl.tau_lag.copy()

    def rest_inverse(self, scenario) -> np.ndarray:
        """``1/K``: at rest ``tau = -K s = -J^T F``."""
        return np.broadcast_to(1.0 / np.asarray(scenario.KP, dtype=float), (scenario.n, 2)).copy()


register(LaggedServo())


def main() -> None:
    import gymnasium as gym
    from gymnasium.utils.env_checker import check_env

    import consensus_env as ce
    from consensus_env.envs import GYM_ID
    from consensus_env.equilibrium import forced_equilibrium

    env = gym.make(GYM_ID, controller="lagged", engage_time=0.5, duration=2.0)
    check_env(env.unwrapped, skip_render_check=True)
    sc = ce.paper_scenario(controller="lagged", plant="analytic", alpha=10.0)
    loop = ce.ClosedLoop(sc)
    F = np.zeros((sc.n, 2))
    F[0] = (8.0, -3.0)
    for _ in range(int(round(60.0 / sc.dt))):
        loop.advance(F)
    eq = forced_equilibrium(sc, {0: F[0]}, xo0=loop.xo0, theta_hat=loop.theta_hat)
    print(f"status {loop.status[0]}; consensus {loop.x.mean(axis=0).round(5).tolist()}")
    print(f"predicted rest point {np.asarray(eq['consensus']).round(5).tolist()}")


if __name__ == "__main__":
    main()
