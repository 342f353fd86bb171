"""Human input devices for an operator: mouse (virtual coupling), keyboard and gamepad.

Every device turns what the person does into a task-space force ``F`` (N) on the operated
end-effector.  The play loop asks for the force once per agent step (``action_period``) and
hands the env the normalised action ``a = F / max_force`` (float32, clipped to [-1, 1]), so a
played episode is an ordinary action sequence that can be recorded and replayed.

Devices read pygame events only through :meth:`handle` (positions from the events themselves,
``event.pos``), so scripted events drive them exactly like a person does.

* :class:`MouseCoupling` — the person grabs the arm with the left button and drags: a virtual
  coupling (spring-damper) between the cursor ``p`` and the end-effector ``x``,
  ``F = sat(k (p - x) - d x', max_force)``, where ``sat`` scales a force longer than
  ``max_force`` back to that length along its own direction (as a haptic device renders it).
  Defaults ``k = 60 N/m``, ``d = 15 N s/m``: at the default ``max_force = 40 N`` the spring
  saturates 0.67 m from the end-effector, and ``d / k = 0.25 s`` damps the arm's motion.
  Releasing the button (or a cursor outside the view) lets go: ``F = 0``.
  The cursor's pixel maps to metres in the shared task frame by the renderer's
  :meth:`~consensus_env.envs.rendering.Renderer.pixel_to_task`.
* :class:`KeyboardForce` — arrows or WASD: the unit direction of the keys held (diagonals
  normalised) times ``fraction * max_force`` (default ``fraction = 0.5``); with Shift held,
  the full ``max_force``.
* :class:`GamepadForce` — the left stick (axes 0 and 1, screen y down): ``F = max_force * s``
  with ``s`` the stick vector, zero inside ``deadzone`` and at most unit length.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = [
    "saturate",
    "coupling_force",
    "MouseCoupling",
    "KeyboardForce",
    "GamepadForce",
    "make_device",
    "force_to_action",
    "DEVICES",
    "DEFAULT_STIFFNESS",
    "DEFAULT_DAMPING",
]

#: Virtual-coupling stiffness (N/m) and damping (N s/m) of the mouse device.
DEFAULT_STIFFNESS = 60.0
DEFAULT_DAMPING = 15.0
DEVICES = ("mouse", "keyboard", "gamepad")


def _positive(name: str, value, *, allow_zero: bool = False) -> float:
    ok = isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool)
    if not ok or not math.isfinite(value) or value < 0 or (value == 0 and not allow_zero):
        need = ">= 0" if allow_zero else "> 0"
        raise ValueError(f"{name} must be a finite number {need}, got {value!r}")
    return float(value)


def saturate(F, max_force: float) -> np.ndarray:
    """``F`` scaled back to length ``max_force`` along its own direction if it is longer."""
    F = np.asarray(F, dtype=np.float64)
    norm = math.hypot(F[0], F[1])
    if norm > max_force:
        return F * (max_force / norm)
    return F.copy()


def coupling_force(cursor, x, dx, *, k: float, d: float, max_force: float) -> np.ndarray:
    """The virtual coupling ``sat(k (cursor - x) - d dx, max_force)`` (N); points in metres."""
    F = k * (np.asarray(cursor, dtype=np.float64) - np.asarray(x, dtype=np.float64)) - d * np.asarray(
        dx, dtype=np.float64
    )
    return saturate(F, max_force)


def force_to_action(F, max_force: float) -> np.ndarray:
    """The env action of the force ``F``: ``clip(F / max_force, -1, 1)`` as float32."""
    return np.clip(np.asarray(F, dtype=np.float64) / max_force, -1.0, 1.0).astype(np.float32)


class _Device:
    name = "device"

    def __init__(self, max_force: float):
        self.max_force = _positive("max_force", max_force)

    def handle(self, event) -> None:
        """Take one pygame event into account."""

    def reset(self) -> None:
        """Forget held buttons and keys (a new episode)."""

    def force(self, x, dx) -> np.ndarray:
        """The force (N) to apply now, given the operated end-effector's position ``x`` (m, shared
        frame) and velocity ``dx`` (m/s)."""
        raise NotImplementedError

    def cursor(self):
        """The task-space point the device pulls toward, if any (drawn as the coupling spring)."""
        return None


class MouseCoupling(_Device):
    """Mouse as a virtual coupling (see the module doc).  ``to_task`` maps a pixel
    ``(column, row)`` to metres in the shared frame; ``inside`` (optional) tells whether a pixel
    is in the task view (a press outside it does not grab)."""

    name = "mouse"

    def __init__(
        self, max_force: float, to_task, *, k: float = DEFAULT_STIFFNESS, d: float = DEFAULT_DAMPING, inside=None
    ):
        super().__init__(max_force)
        if not callable(to_task):
            raise ValueError(f"to_task must map a pixel to task-space metres, got {to_task!r}")
        self.k = _positive("k", k)
        self.d = _positive("d", d, allow_zero=True)
        self.to_task = to_task
        self.inside = inside
        self.held = False
        self.pos: tuple[int, ...] | None = None  # last cursor pixel seen in an event

    def handle(self, event) -> None:
        import pygame

        if event.type in (pygame.MOUSEMOTION, pygame.MOUSEBUTTONDOWN, pygame.MOUSEBUTTONUP):
            self.pos = tuple(event.pos)
        if event.type == pygame.MOUSEBUTTONDOWN and event.button == 1:
            self.held = self.inside is None or bool(self.inside(self.pos))
        elif event.type == pygame.MOUSEBUTTONUP and event.button == 1:
            self.held = False
        elif event.type == pygame.WINDOWLEAVE:
            self.held = False

    def reset(self) -> None:
        self.held = False

    def cursor(self):
        if not self.held or self.pos is None:
            return None
        return self.to_task(self.pos)

    def force(self, x, dx) -> np.ndarray:
        p = self.cursor()
        if p is None:
            return np.zeros(2)
        return coupling_force(p, x, dx, k=self.k, d=self.d, max_force=self.max_force)


class KeyboardForce(_Device):
    """Arrows/WASD push with ``fraction * max_force`` along the held direction (Shift: full)."""

    name = "keyboard"

    def __init__(self, max_force: float, *, fraction: float = 0.5):
        super().__init__(max_force)
        self.fraction = _positive("fraction", fraction)
        if self.fraction > 1.0:
            raise ValueError(f"fraction must be in (0, 1], got {fraction!r}")
        self.held: set = set()
        self.shift = False

    def _directions(self):
        import pygame

        return {
            pygame.K_LEFT: (-1, 0),
            pygame.K_a: (-1, 0),
            pygame.K_RIGHT: (1, 0),
            pygame.K_d: (1, 0),
            pygame.K_UP: (0, 1),
            pygame.K_w: (0, 1),
            pygame.K_DOWN: (0, -1),
            pygame.K_s: (0, -1),
        }

    def handle(self, event) -> None:
        import pygame

        if event.type not in (pygame.KEYDOWN, pygame.KEYUP):
            return
        if event.key in (pygame.K_LSHIFT, pygame.K_RSHIFT):
            self.shift = event.type == pygame.KEYDOWN
        elif event.key in self._directions():
            (self.held.add if event.type == pygame.KEYDOWN else self.held.discard)(event.key)

    def reset(self) -> None:
        self.held.clear()
        self.shift = False

    def force(self, x=None, dx=None) -> np.ndarray:
        dirs = self._directions()
        v = np.zeros(2)
        for key in self.held:
            v += dirs[key]
        norm = math.hypot(v[0], v[1])
        if norm == 0:
            return np.zeros(2)
        return v / norm * ((1.0 if self.shift else self.fraction) * self.max_force)


class GamepadForce(_Device):
    """The left stick of ``joystick`` (a ``pygame.joystick.Joystick`` or any object with
    ``get_axis(i)``; default: the first joystick pygame finds) sets the force."""

    name = "gamepad"

    def __init__(self, max_force: float, joystick=None, *, deadzone: float = 0.1):
        super().__init__(max_force)
        self.deadzone = _positive("deadzone", deadzone, allow_zero=True)
        if self.deadzone >= 1.0:
            raise ValueError(f"deadzone must be in [0, 1), got {deadzone!r}")
        if joystick is None:
            import pygame

            pygame.joystick.init()
            if pygame.joystick.get_count() == 0:
                raise ValueError("device='gamepad' but no joystick is connected (pygame.joystick.get_count() == 0)")
            joystick = pygame.joystick.Joystick(0)
        if not callable(getattr(joystick, "get_axis", None)):
            raise ValueError(f"joystick must have get_axis(i), got {joystick!r}")
        self.joystick = joystick

    def stick(self) -> np.ndarray:
        """The left stick as (right, up), at most unit length, zero inside the dead zone."""
        s = np.array([float(self.joystick.get_axis(0)), -float(self.joystick.get_axis(1))])
        norm = math.hypot(s[0], s[1])
        if norm <= self.deadzone:
            return np.zeros(2)
        return s / norm if norm > 1.0 else s

    def force(self, x=None, dx=None) -> np.ndarray:
        return self.stick() * self.max_force


def make_device(
    name: str,
    max_force: float,
    *,
    to_task=None,
    inside=None,
    joystick=None,
    k: float = DEFAULT_STIFFNESS,
    d: float = DEFAULT_DAMPING,
    fraction: float = 0.5,
):
    """A device by name: ``"mouse"``, ``"keyboard"`` or ``"gamepad"``."""
    if name == "mouse":
        return MouseCoupling(max_force, to_task, k=k, d=d, inside=inside)
    if name == "keyboard":
        return KeyboardForce(max_force, fraction=fraction)
    if name == "gamepad":
        return GamepadForce(max_force, joystick)
    raise ValueError(f"device must be one of {DEVICES}, got {name!r}")
