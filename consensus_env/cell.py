"""A controller setting of the sweeps: :class:`Cell` (controller, alpha and, for a controller
with a PI servo, KI), its names, and the sweep's cells.

    from consensus_env.cell import Cell, sweep_cells
    Cell("dynamic", 0.05).name                 # 'dynamic_alpha0.05'
    Cell("kinematic", 0.0).name                # 'kinematic_alpha0_KI10' (the scenario's KI)
    Cell.from_name("kinematic_alpha0_KI10")    # Cell('kinematic', 0.0, 10.0)
    sweep_cells((10, 0.05), (10, 0))           # dynamic at each alpha, then kinematic at alpha 0

A cell's values are checked by the :class:`~consensus_env.scenarios.Scenario`'s own rules (a
registered controller, ``alpha >= 0``, ``KI`` as the controller declares its gain); ``KI``
belongs to the controllers that declare a ``KI`` gain (the kinematic controller's PI servo), and
such a cell without one takes the scenario's default, so ``Cell("kinematic", 0)`` and
``Cell("kinematic", 0, 10)`` are one cell with one name.  The names:

* :attr:`Cell.name`, ``dynamic_alpha0.05``, ``kinematic_alpha0_KI10``: the shipped models'
  file names (``cmaes_<name>.json``), the frontier's runs and rows;
* :attr:`Cell.stem`, ``dynamic_alpha-0.05``, ``kinematic_alpha-0_KI-10``: the benchmark's and
  the failure study's cell files, the delay margins' rows;
* :attr:`Cell.label`, ``dynamic alpha = 0.05``, ``kinematic alpha = 0 KI = 10``: prose.

:meth:`Cell.from_name` reads a name or a stem back; a name keeps 6 significant digits of each
value (``:g``), a stem 12 (``:.12g``).
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from .control.registry import SERVOS
from .control.servos import AdaptiveTorqueServo, PIVelocityServo
from .scenarios import Scenario, check_field

__all__ = ["Cell", "sweep_cells", "takes_KI", "scenario_KI", "DYNAMIC", "KINEMATIC", "ALPHAS", "KIS"]

#: The controller of the dynamic sweep (Sec. III: the adaptive torque law).
DYNAMIC: str = AdaptiveTorqueServo.name
#: The controller of the kinematic sweep (Sec. IV: the embedded PI velocity servo), at alpha = 0.
KINEMATIC: str = PIVelocityServo.name

#: Integral gains of the dynamic sweep.
ALPHAS = (10.0, 1.0, 0.1, 0.05, 0.01, 0.0)
#: PI-servo integral gains of the kinematic sweep (alpha = 0).
KIS = (10.0, 1.0, 0.0)

_NAME = re.compile(r"^(?P<controller>[a-z_]+?)_alpha-?(?P<alpha>[^_]+?)(?:_KI-?(?P<KI>[^_]+))?$")


def takes_KI(controller: str) -> bool:
    """Whether the registered ``controller`` declares a ``KI`` gain (a PI servo's integral gain)."""
    if not isinstance(controller, str) or controller not in SERVOS:
        raise ValueError(f"controller must be one of {tuple(SERVOS)}, got {controller!r}")
    return any(g.name == "KI" for g in SERVOS[controller].gains)


def scenario_KI(scenario):
    """The scenario's ``KI`` if its controller takes one, else None (the value a cell, a result
    record or a title reports)."""
    return scenario.KI if takes_KI(scenario.controller) else None


@dataclass(frozen=True)
class Cell:
    """A controller setting: ``controller`` (a registered one), ``alpha`` (eq. 6's integral gain)
    and ``KI`` (the PI servo's integral gain: a number for a controller that takes one, the
    scenario's default if None; None for the others).  Equal settings are equal cells."""

    controller: str
    alpha: float
    KI: float | None = None

    def __post_init__(self) -> None:
        set_ = lambda k, v: object.__setattr__(self, k, v)  # noqa: E731
        with_KI = takes_KI(self.controller)
        set_("alpha", check_field("alpha", self.alpha))
        if with_KI:
            KI = check_field("KI", Scenario.KI if self.KI is None else self.KI)
            if not isinstance(KI, float):
                raise ValueError(f"KI of a cell must be one number, got {self.KI!r}")
            set_("KI", KI)
        elif self.KI is not None:
            raise ValueError(
                f"KI (a PI servo's integral gain) applies only to a controller with one "
                f"({', '.join(c for c in SERVOS if takes_KI(c))}), got KI={self.KI!r} with controller={self.controller!r}"
            )

    def __iter__(self):
        """``controller, alpha, KI = cell``; ``tuple(cell)`` is the old ``(controller, alpha, KI)``."""
        return iter((self.controller, self.alpha, self.KI))

    @property
    def name(self) -> str:
        """``dynamic_alpha0.05``, ``kinematic_alpha0_KI10`` (the shipped models' file names)."""
        return f"{self.controller}_alpha{self.alpha:g}" + ("" if self.KI is None else f"_KI{self.KI:g}")

    @property
    def stem(self) -> str:
        """``dynamic_alpha-0.05``, ``kinematic_alpha-0_KI-10`` (the benchmark's cell files)."""
        return f"{self.controller}_alpha-{self.alpha:.12g}" + ("" if self.KI is None else f"_KI-{self.KI:.12g}")

    @property
    def label(self) -> str:
        """``dynamic alpha = 0.05``, ``kinematic alpha = 0 KI = 10``."""
        return f"{self.controller} alpha = {self.alpha:g}" + ("" if self.KI is None else f" KI = {self.KI:g}")

    def options(self) -> dict:
        """The env (and ``Scenario``) options of the cell: ``alpha``, ``controller`` and ``KI`` if any."""
        return {"alpha": self.alpha, "controller": self.controller, **({} if self.KI is None else {"KI": self.KI})}

    @classmethod
    def from_name(cls, name: str) -> Cell:
        """The cell of a :attr:`name` or a :attr:`stem`; ValueError if ``name`` is neither."""
        m = _NAME.match(name) if isinstance(name, str) else None
        if m is None:
            raise ValueError(
                f"name must be a cell name such as 'dynamic_alpha0.05' or 'kinematic_alpha0_KI10', got {name!r}"
            )
        try:
            alpha = float(m["alpha"])
            KI = None if m["KI"] is None else float(m["KI"])
        except ValueError:
            raise ValueError(f"name must be a cell name with numbers for alpha and KI, got {name!r}") from None
        cell = cls(m["controller"], alpha, KI)
        if KI is None and cell.KI is not None:  # a name always carries the KI of a controller with one
            raise ValueError(f"name {name!r} lacks the KI of controller {cell.controller!r}")
        return cell

    @classmethod
    def of(cls, value) -> Cell:
        """A cell from a :class:`Cell`, a name (:meth:`from_name`), a ``(controller, alpha, KI)``
        sequence or a mapping of :meth:`options`."""
        if isinstance(value, Cell):
            return value
        if isinstance(value, str):
            return cls.from_name(value)
        if isinstance(value, dict):
            unknown = sorted(set(value) - {"controller", "alpha", "KI"})
            if unknown:
                raise ValueError(f"a cell takes controller, alpha and KI, got unknown key(s) {unknown}")
            return cls(value.get("controller", DYNAMIC), value.get("alpha"), value.get("KI"))
        if isinstance(value, (tuple, list)) and len(value) == 3:
            return cls(*value)
        raise ValueError(f"cell must be a Cell, a cell name or (controller, alpha, KI), got {value!r}")


def _values(name: str, values) -> tuple:
    if isinstance(values, (str, bytes)) or not hasattr(values, "__iter__"):
        raise ValueError(f"{name} must be a sequence of numbers >= 0, got {values!r}")
    return tuple(values)


def sweep_cells(alphas=ALPHAS, KIs=KIS) -> list[Cell]:
    """The sweep's cells, in table order: the dynamic controller at each of ``alphas``, then the
    kinematic controller at alpha = 0 at each of ``KIs``."""
    return [Cell(DYNAMIC, a) for a in _values("alphas", alphas)] + [
        Cell(KINEMATIC, 0.0, k) for k in _values("KIs", KIs)
    ]
