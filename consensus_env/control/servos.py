"""The joint-level laws that turn the kinematic loop's reference velocity into torques.

The kinematic loop (observer eq. 7, reference velocity eq. 6, kinematic adaptation eq. 14) is
the same for every controller; what differs is the servo below it:

``"dynamic"`` (Sec. III)
    the adaptive torque law eq. 12 with the dynamic adaptation eq. 13.
``"kinematic"`` (Sec. IV)
    the robot's embedded, unmodifiable PI joint-velocity servo; only the reference velocity is
    designed (Theorem 2).

:data:`SERVOS` is the registry of controller names: ``Scenario(controller=...)`` accepts its keys
and the command lines read them.  A new servo is one class with the :class:`Servo` interface and
one entry here; it runs on the readable path of :class:`~consensus_env.control.Controller` and,
if it names a ``kernel_mode``, on the compiled fast path too.
"""

from __future__ import annotations

import numpy as np

from ..model import dynamic_regressor
from .laws import dynamic_adaptation, leakage, pi_servo, project, saturate, torque_law

__all__ = ["Servo", "AdaptiveTorqueServo", "PIVelocityServo", "SERVOS", "CONTROLLERS"]


class Servo:
    """Interface of a servo law (its states, ``vartheta_hat`` or ``int_sq``, are held by the
    controller, vectorised over arms).

    ``needs_reference_acceleration``: whether :meth:`torque` uses ``q_r''`` (the controller then
    exchanges the observers' rates ``x_o'`` over the network as well);
    ``kernel_mode``: the servo's number in the compiled kernel, or None (readable path only).
    """

    name = ""
    needs_reference_acceleration = False
    kernel_mode: int | None = None

    def torque(self, ctl, q, dq, s, qr_dot, qr_ddot) -> np.ndarray:
        """Joint torques for the sliding vector ``s = q' - q_r'``; advances the servo's state."""
        raise NotImplementedError


class AdaptiveTorqueServo(Servo):
    """Eq. 12 ``tau = -K s + Y(q, q', q_r', q_r'') vartheta_hat`` and eq. 13
    ``vartheta_hat' = -Gamma Y^T s``, with the optional robust modifications (leakage toward
    ``vartheta_hat(0)``, projection onto ``vartheta_bounds``) and actuator saturation."""

    name = "dynamic"
    needs_reference_acceleration = True
    kernel_mode = 0

    def torque(self, ctl, q, dq, s, qr_dot, qr_ddot):
        Y = dynamic_regressor(q, dq, qr_dot, qr_ddot)
        tau = saturate(torque_law(s, Y, ctl.vartheta_hat, ctl.K), ctl.torque_limit)
        rate = dynamic_adaptation(Y, s, ctl.Gamma)
        if ctl.robust:
            rate = rate + leakage(
                ctl.vartheta_hat, ctl.vartheta_nominal, ctl.Gamma, ctl.sigma, ctl.e_mod, np.linalg.norm(s, axis=-1)
            )
        ctl.vartheta_hat[:] = project(ctl.vartheta_hat + ctl.dt * rate, ctl.vartheta_bounds)
        return tau


class PIVelocityServo(Servo):
    """The embedded PI joint-velocity servo of Sec. IV/V-C, ``tau = -KP s - KI int s``.  With a
    torque limit its integrator stops on a saturated joint (clamping anti-windup)."""

    name = "kinematic"
    kernel_mode = 1

    def torque(self, ctl, q, dq, s, qr_dot, qr_ddot):
        raw = pi_servo(s, ctl.int_sq, ctl.KP, ctl.KI)
        if ctl.torque_limit is None:
            ctl.int_sq += ctl.dt * s
            return raw
        tau = saturate(raw, ctl.torque_limit)
        ctl.int_sq += np.where(tau == raw, ctl.dt * s, 0.0)
        return tau


#: Controller name -> servo law.  ``Scenario.controller`` takes these names.
SERVOS: dict[str, Servo] = {s.name: s for s in (AdaptiveTorqueServo(), PIVelocityServo())}
#: The controller names, in registry order.
CONTROLLERS: tuple[str, ...] = tuple(SERVOS)
