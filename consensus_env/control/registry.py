"""The controller registry: each controller describes itself, and every list of names reads it.

A controller (a :class:`Servo`) declares

* its **gain fields** (:class:`Gain`: the :class:`~consensus_env.scenarios.Scenario` field, its
  diagonal size, whether 0 is allowed, its meaning and unit), which ``Scenario`` validates and
  :class:`~consensus_env.control.Controller` reads;
* its **state arrays** (:class:`State`: name and width per arm), which the controller allocates,
  resets, snapshots, restores and checks for finiteness;
* whether it runs the paper's **kinematic loop** (observer eq. 7, reference velocity eq. 6,
  kinematic adaptation eq. 14) and, if so, its joint-level :meth:`Servo.torque`; otherwise its
  whole control period :meth:`Servo.step`;
* its number in the compiled kernel (``kernel_mode``), or None (readable path only).

:data:`SERVOS` maps controller names to servos; ``Scenario(controller=...)``, the command lines'
``--controller`` choices and the docs read it.  Adding a controller is one module that calls
:func:`register` and one import in :mod:`consensus_env.control`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["Gain", "State", "Servo", "SERVOS", "register", "gain_fields", "state_arrays", "KINEMATIC_STATE"]


@dataclass(frozen=True)
class Gain:
    """A diagonal gain a controller reads from its ``Scenario`` field ``name``: a scalar (times
    the identity) or its ``size`` diagonal entries, each finite and > 0 (>= 0 with
    ``allow_zero``).

    A gain whose name is not a ``Scenario`` field is the controller's own: the scenario holds it
    in its ``gains`` mapping (``Scenario(controller=..., gains={name: value})``), and ``default``
    is its value when ``gains`` does not give it (such a gain needs one).  ``default`` is not
    read for a gain that is a ``Scenario`` field: that field's default applies."""

    name: str
    size: int
    allow_zero: bool = False
    doc: str = ""
    default: float | tuple[float, ...] | None = None


@dataclass(frozen=True)
class State:
    """A per-arm state array of ``width`` columns.  At reset it takes the controller's attribute
    ``initial`` (an array broadcast to the arms, e.g. the initial estimates) or zeros; ``checked``:
    whether a non-finite entry ends the run as "diverged"."""

    name: str
    width: int = 2
    initial: str | None = None
    checked: bool = True


#: The kinematic loop's states (eq. 6-8, 14).  ``xo`` is reset to ``x(0) + obs_offset``; the
#: last observer rate and reference velocity are kept for the next period (not checked).
KINEMATIC_STATE: tuple[State, ...] = (
    State("xo"),
    State("int_s"),
    State("int_dxo"),
    State("theta_hat", initial="theta_hat0"),
    State("xo_rate", checked=False),
    State("qr_dot", checked=False),
)


class Servo:
    """Interface of a controller (its states are held by the
    :class:`~consensus_env.control.Controller`, vectorised over arms).

    ``gains``: the :class:`Gain` fields it reads; ``state``: its own :class:`State` arrays;
    ``kinematic_loop``: whether the paper's kinematic loop runs above it (then :meth:`torque`
    turns the loop's reference into torques) or it owns the whole period (:meth:`step`);
    ``needs_reference_acceleration``: whether :meth:`torque` uses ``q_r''`` (the controller then
    exchanges the observers' rates ``x_o'`` over the network as well); ``kernel_mode``: the
    servo's number in the compiled kernel, or None (readable path only).
    """

    name = ""
    gains: tuple[Gain, ...] = ()
    state: tuple[State, ...] = ()
    kinematic_loop = True
    needs_reference_acceleration = False
    kernel_mode: int | None = None

    def reset(self, ctl, sl: slice, x0: np.ndarray) -> None:
        """After the controller reset the arms ``sl`` (``x0`` their end-effector positions):
        anything the servo resets differently (default: nothing)."""

    def check(self, scenario) -> None:
        """Called at the end of ``Scenario`` validation: refuse (ValueError) or warn about what
        the controller's guarantees do not cover (default: nothing)."""

    def torque(self, ctl, q, dq, s, qr_dot, qr_ddot) -> np.ndarray:
        """Joint torques for the sliding vector ``s = q' - q_r'``; advances the servo's state."""
        raise NotImplementedError

    def step(self, ctl, q, dq, x) -> tuple[np.ndarray, np.ndarray]:
        """A whole control period for a servo without the kinematic loop: ``(tau, det)``."""
        raise NotImplementedError

    def rest_inverse(self, scenario) -> np.ndarray:
        """Per arm and joint, ``s_j / (J^T F)_j`` at a forced rest point (n, 2), for
        :mod:`consensus_env.equilibrium`; a ValueError where the controller has no rest point."""
        raise ValueError(f"controller {self.name!r} has no forced rest point to predict")


#: Controller name -> servo, in registration order.
SERVOS: dict[str, Servo] = {}

#: Names a gain may not take, with the reason (filled by the modules that own them: the
#: ``Scenario`` fields that are not gains).
RESERVED_NAMES: dict[str, str] = {}


def _check_gain(servo: Servo, g: Gain) -> None:
    if not isinstance(g.name, str) or not g.name.isidentifier() or g.name.startswith("_"):
        raise ValueError(f"gain name of {servo.name!r} must be a public Python identifier, got {g.name!r}")
    if g.name in RESERVED_NAMES:
        raise ValueError(f"gain {g.name!r} of {servo.name!r} is {RESERVED_NAMES[g.name]}: give it another name")
    states = {st.name for st in (*state_arrays(), *servo.state)}
    if g.name in states:
        raise ValueError(f"gain {g.name!r} of {servo.name!r} is the name of a controller state array")
    if g.default is not None:
        v = np.asarray(g.default, dtype=float) if np.ndim(g.default) <= 1 else None
        if v is None or v.shape not in ((), (g.size,)) or not np.all(np.isfinite(v)) or np.any(v < 0):
            raise ValueError(f"default of gain {g.name!r} must be a number or {g.size} numbers >= 0, got {g.default!r}")
        if not g.allow_zero and np.any(v == 0):
            raise ValueError(f"default of gain {g.name!r} must be > 0, got {g.default!r}")


def register(servo: Servo) -> Servo:
    """Add ``servo`` to :data:`SERVOS` under its name.  A gain declared by several controllers
    must be declared alike (size, sign rule, and default where both give one), since one
    ``Scenario`` entry holds it.  A gain's name must be a public identifier that is neither a
    state array's nor one of :data:`RESERVED_NAMES`, and its default valid."""
    if not servo.name or servo.name in SERVOS:
        raise ValueError(f"servo name must be new and non-empty, got {servo.name!r}")
    known = gain_fields()
    for g in servo.gains:
        _check_gain(servo, g)
        k = known.get(g.name)
        if k is not None and (
            (k.size, k.allow_zero) != (g.size, g.allow_zero)
            or (k.default is not None and g.default is not None and k.default != g.default)
        ):
            raise ValueError(f"gain {g.name!r} of {servo.name!r} conflicts with its declaration {known[g.name]}")
    SERVOS[servo.name] = servo
    return servo


def gain_fields() -> dict[str, Gain]:
    """Every registered controller's gain fields, by name (first declaration)."""
    out: dict[str, Gain] = {}
    for servo in SERVOS.values():
        for g in servo.gains:
            out.setdefault(g.name, g)
    return out


def state_arrays() -> tuple[State, ...]:
    """The kinematic loop's states and every registered servo's, each once: the controller holds
    them all (those of other controllers stay at their initial values), so that every state a
    recording or the compiled kernel reads exists whatever the controller."""
    out: dict[str, State] = {s.name: s for s in KINEMATIC_STATE}
    for servo in SERVOS.values():
        for s in servo.state:
            out.setdefault(s.name, s)
    return tuple(out.values())
