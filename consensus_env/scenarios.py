"""Scenarios: every number that defines a closed-loop run, as one frozen dataclass.

Defaults are the paper's Sec. V-A.  The paper's Fig. 1 graph and its initial configurations are
not in the text: the default :meth:`Network.paper` graph and :data:`PAPER_Q0` are a documented
*reconstruction*, found by searching graphs and starts whose simulated Sec. V values match the
paper's (many graphs with robot 1 carrying a left-eigenvector weight near 0.4 fit about equally).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field, fields

import numpy as np

from . import codec
from .control import CONTROLLERS, SERVOS, gain_fields
from .control.registry import RESERVED_NAMES
from .margins import SATURATION_TIME
from .model import PAPER_ARMS, PAPER_THETA_HAT0, ArmParams
from .network import MIN_DT, Network
from .physics import DEFAULT_ITERATIONS, DEFAULT_SUBSTEPS, check_elbow_limits
from .plants import PLANTS  # the registered plants: "pymunk" (the reference), "analytic", ...

__all__ = [
    "Scenario",
    "PAPER_Q0",
    "paper_scenario",
    "check_field",
    "tiled_scenario",
    "teleoperator_scenario",
    "teleoperator_network",
    "TELEOPERATOR",
    "sluggish_scenario",
    "PRESETS",
    "register_scenario_preset",
    "preset",
    "ROBUST",
    "TANK",
    "GUARDED",
    "TABLE_I_TORQUE_LIMIT",
    "robust_scenario",
    "CONFIGURATIONS",
    "configuration",
    "configuration_label",
    "PAPER_NOISE",
    "CONTROLLERS",
    "PLANTS",
]

#: Reconstructed initial joint angles (rad) of Sec. V, rows = robots 1..6, columns (q1, q2).
PAPER_Q0: np.ndarray = np.array(
    [
        (-0.409410, 1.409442),
        (-0.631480, 1.620434),
        (-0.619061, 1.540896),
        (-0.356190, 1.646558),
        (-0.437567, 1.501970),
        (-0.578501, 1.607171),
    ]
)
PAPER_Q0.setflags(write=False)


#: Bounds on the work of one control period: pymunk substeps and solver iterations per period.
MAX_SUBSTEPS = 1000
#: Bounds on the control period (s).
MAX_DT = 1.0


def _default_network() -> Network:
    return Network.paper()


@dataclass(frozen=True, eq=False)
class Scenario:
    """A closed-loop run of ``n`` arms under the paper's controller (defaults: Sec. V-A).

    Gain matrices are diagonal: give a scalar (times the identity) or the diagonal.

    ============  ===========  ================================================================
    field         default      meaning
    ============  ===========  ================================================================
    network       paper graph  :class:`Network` (reconstruction of Fig. 1, w = 0.5, T = 0.5 s)
    arms          Table I      sequence of :class:`ArmParams` (the plant; never shown to the controller)
    q0            PAPER_Q0     (n, 2) initial joint angles, rad (reconstruction)
    theta_hat0    Sec. V-A     (n, 2) initial kinematic estimates (l1, l2), m
    vartheta_hat0 0            (n, 3) initial dynamic estimates (a1, a2, a3)
    controller    "dynamic"    "dynamic" (eq. 12-14), "kinematic" (Sec. IV, PI velocity servo) or
                               "joint_pd" (Remark 5's PD teleoperator): the names of CONTROLLERS
    alpha         10           integral gain of s*_o (eq. 6); 1/alpha is the manipulability index
    beta          10           observer gain (eq. 7), > 0
    lam           25           observer integral gain (eq. 7), >= 0
    K             30           torque-law gain (eq. 12), > 0
    Gamma         10           dynamic adaptation gain (eq. 13), > 0
    Lambda        10           kinematic adaptation gain (eq. 14), > 0
    KP, KI        60, 10       the embedded PI velocity servo of kinematic mode (Sec. V-C); KP is
                               also the joint coupling stiffness of "joint_pd" (N m/rad)
    KD            20           joint damping of "joint_pd" (Remark 5's PD teleoperator), N m s/rad
    dt            0.005        control period (zero-order hold), s
    substeps      10           pymunk steps per control period
    iterations    10           pymunk constraint-solver iterations
    noise         None         None or (sigma_q rad, sigma_dq rad/s, sigma_x m) Gaussian noise
    obs_offset    0.02         x_o(0) = x(0) + obs_offset, m
    theta_bounds  (0.1, 10)    parameter projection box for theta_hat (Remark 2), m
    det_min       1e-3         |det J_hat| below this ends the run with status "singular", m^2
    gap_limit     0.05         a pivot gap beyond this ends the run with status "diverged", m
    speed_limit   1000         |q'| beyond this ends the run with status "diverged", rad/s
    plant         "pymunk"     a registered plant (PLANTS): "pymunk" (the reference), "analytic" (batched closed-form dynamics)
    elbow_limits  None         None, or (low, high) rad: a hard stop on the elbow angle q2 in the plant
    sigma         0            sigma-modification of eq. 13 and 14: leak toward the initial estimates, 1/s
    e_mod         0            e-modification of eq. 13 and 14: leak proportional to the error norm
    vartheta_bounds None       None, or (low, high) (scalars or 3-vectors): projection box of vartheta_hat
    torque_limit  None         None, or the actuator limit |tau_j| (N m); the PI servo stops integrating
                               on a saturated joint (anti-windup)
    saturation_time 1          with torque_limit: a joint saturated for longer than this ends the run
                               with status "saturated", s (:mod:`consensus_env.margins`)
    port_energy   None         None, or the energy tank of each arm's operator port (J): the most
                               energy the port may inject while the tank is not refilled; a force
                               that would overdraw it is scaled (:func:`port_tank`)
    port_refill   0            with port_energy: the tank's constant refill rate, W
    port_stop_band None        with elbow_limits: None, or the band (rad) near an elbow stop in which
                               the port removes the force's push into the stop (:func:`port_stop`)
    adaptation_stop_band None  with elbow_limits: None, or the band (rad) near an elbow stop in which
                               an arm's estimates (eq. 13, 14) are held (stop-aware adaptation)
    gains         {}           the gains a registered controller declares that are not fields above
                               (:class:`~consensus_env.control.Gain`), by name; the controller's own
                               take their declared defaults when not given
    ============  ===========  ================================================================

    Robust options (``sigma``, ``e_mod``, ``vartheta_bounds``, ``torque_limit``,
    ``elbow_limits``) are off by default, so that the defaults are the paper's; see
    :data:`ROBUST` for the combination that keeps every fixed operator's episode up.
    """

    network: Network = field(default_factory=_default_network)
    arms: tuple = PAPER_ARMS
    q0: np.ndarray = field(default_factory=lambda: PAPER_Q0)
    theta_hat0: np.ndarray = field(default_factory=lambda: PAPER_THETA_HAT0)
    vartheta_hat0: np.ndarray | None = None
    controller: str = "dynamic"
    alpha: float = 10.0
    beta: float = 10.0
    lam: float = 25.0
    K: float | tuple = 30.0
    Gamma: float | tuple = 10.0
    Lambda: float | tuple = 10.0
    KP: float | tuple = 60.0
    KI: float | tuple = 10.0
    dt: float = 0.005
    substeps: int = DEFAULT_SUBSTEPS
    iterations: int = DEFAULT_ITERATIONS
    noise: tuple | None = None
    obs_offset: float = 0.02
    theta_bounds: tuple = (0.1, 10.0)
    det_min: float = 1e-3
    gap_limit: float = 0.05
    speed_limit: float = 1000.0
    plant: str = "pymunk"
    elbow_limits: tuple | None = None
    sigma: float = 0.0
    e_mod: float = 0.0
    vartheta_bounds: tuple | None = None
    torque_limit: float | None = None
    KD: float | tuple = 20.0
    saturation_time: float = SATURATION_TIME
    port_energy: float | None = None
    port_refill: float = 0.0
    port_stop_band: float | None = None
    adaptation_stop_band: float | None = None
    gains: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        set_ = lambda k, v: object.__setattr__(self, k, v)  # noqa: E731
        if not isinstance(self.network, Network):
            raise ValueError(f"network must be a Network, got {type(self.network).__name__}")
        n = self.network.n
        arms = tuple(self.arms) if not isinstance(self.arms, ArmParams) else (self.arms,)
        if not arms or not all(isinstance(a, ArmParams) for a in arms):
            raise ValueError(f"arms must be a sequence of ArmParams, got {self.arms!r}")
        if len(arms) != n:
            raise ValueError(f"arms has {len(arms)} entries but the network has n={n} arms")
        set_("arms", arms)
        for name, shape in (("q0", (n, 2)), ("theta_hat0", (n, 2))):
            set_(name, _frozen_array(name, getattr(self, name), shape))
        if self.vartheta_hat0 is None:
            set_("vartheta_hat0", _frozen_array("vartheta_hat0", np.zeros((n, 3)), (n, 3)))
        else:
            set_("vartheta_hat0", _frozen_array("vartheta_hat0", self.vartheta_hat0, (n, 3)))
        if self.controller not in SERVOS:
            raise ValueError(f"controller must be one of {tuple(SERVOS)}, got {self.controller!r}")
        for name, positive in (
            ("alpha", False),
            ("beta", True),
            ("lam", False),
            ("obs_offset", None),
            ("det_min", True),
            ("gap_limit", True),
            ("speed_limit", True),
            ("sigma", False),
            ("e_mod", False),
            ("saturation_time", True),
            ("port_refill", False),
        ):
            v = getattr(self, name)
            if not _is_real(v) or not np.isfinite(v):
                raise ValueError(f"{name} must be a finite number, got {v!r}")
            if positive is True and v <= 0:
                raise ValueError(f"{name} must be > 0, got {v!r}")
            if positive is False and v < 0:
                raise ValueError(f"{name} must be >= 0, got {v!r}")
            set_(name, float(v))
        for g in gain_fields().values():  # every registered controller's gains, as it declares them
            if g.name in _GAIN_FIELDS:
                set_(g.name, _gain(g.name, getattr(self, g.name), g.size, allow_zero=g.allow_zero))
        set_("gains", Gains(_own_gains(self.gains, self.controller)))
        if not _is_real(self.dt) or not np.isfinite(self.dt) or not MIN_DT <= self.dt <= MAX_DT:
            raise ValueError(f"dt must be a number of seconds in [{MIN_DT:g}, {MAX_DT:g}], got {self.dt!r}")
        if abs(self.network.dt - self.dt) > 1e-12:
            raise ValueError(f"network.dt={self.network.dt} differs from the scenario's dt={self.dt}")
        for name in ("substeps", "iterations"):
            v = getattr(self, name)
            if not isinstance(v, (int, np.integer)) or isinstance(v, bool) or not 1 <= v <= MAX_SUBSTEPS:
                raise ValueError(f"{name} must be an integer in [1, {MAX_SUBSTEPS}], got {v!r}")
        if self.noise is not None:
            try:
                noise = tuple(float(s) for s in self.noise)
            except (TypeError, ValueError):
                raise ValueError(f"noise must be None or (sigma_q, sigma_dq, sigma_x), got {self.noise!r}") from None
            if len(noise) != 3 or not all(np.isfinite(s) and s >= 0 for s in noise):
                raise ValueError(f"noise must be None or three finite sigmas >= 0, got {self.noise!r}")
            set_("noise", noise)
        try:
            lo, hi = (float(b) for b in self.theta_bounds)
        except (TypeError, ValueError):
            raise ValueError(f"theta_bounds must be (low, high), got {self.theta_bounds!r}") from None
        if not (0 < lo < hi < np.inf):
            raise ValueError(f"theta_bounds must satisfy 0 < low < high < inf, got {self.theta_bounds!r}")
        set_("theta_bounds", (lo, hi))
        if np.any(self.theta_hat0 < lo) or np.any(self.theta_hat0 > hi):
            raise ValueError(
                f"theta_hat0 must lie inside theta_bounds={self.theta_bounds}, got {self.theta_hat0.tolist()}"
            )
        if self.plant not in PLANTS:
            raise ValueError(f"plant must be one of {PLANTS}, got {self.plant!r}")
        if self.elbow_limits is not None:
            limits = check_elbow_limits(self.elbow_limits)
            assert limits is not None  # not None in, not None out
            elo, ehi = limits
            q2 = self.q0[:, 1]
            if np.any(q2 < elo) or np.any(q2 > ehi):
                raise ValueError(f"q0's elbow angles {q2.tolist()} must lie inside elbow_limits={(elo, ehi)}")
            set_("elbow_limits", (elo, ehi))
        if self.vartheta_bounds is not None:
            try:
                vlo, vhi = (_gain_bound("vartheta_bounds", b) for b in self.vartheta_bounds)
            except (TypeError, ValueError) as exc:
                raise ValueError(
                    f"vartheta_bounds must be None or (low, high), each a number or 3 numbers, "
                    f"got {self.vartheta_bounds!r}"
                ) from exc
            if not np.all(np.asarray(vlo) < np.asarray(vhi)):
                raise ValueError(f"vartheta_bounds must have low < high in every entry, got {self.vartheta_bounds!r}")
            assert self.vartheta_hat0 is not None  # set above
            if np.any(self.vartheta_hat0 < np.asarray(vlo)) or np.any(self.vartheta_hat0 > np.asarray(vhi)):
                raise ValueError(
                    f"vartheta_hat0 must lie inside vartheta_bounds={(vlo, vhi)}, got {self.vartheta_hat0.tolist()}"
                )
            set_("vartheta_bounds", (vlo, vhi))
        if self.torque_limit is not None:
            v = self.torque_limit
            if not _is_real(v) or not np.isfinite(v) or v <= 0:
                raise ValueError(f"torque_limit must be None or a finite number > 0 (N m), got {v!r}")
            set_("torque_limit", float(v))
        if self.port_energy is not None:
            v = self.port_energy
            if not _is_real(v) or not np.isfinite(v) or v < 0:
                raise ValueError(f"port_energy must be None or a finite number >= 0 (J), got {v!r}")
            set_("port_energy", float(v))
        elif self.port_refill != 0.0:
            raise ValueError(
                f"port_refill={self.port_refill!r} refills the operator port's energy tank: it needs port_energy"
            )
        for name in ("port_stop_band", "adaptation_stop_band"):  # bands (rad) near the elbow's stops
            v = getattr(self, name)
            if v is None:
                continue
            if self.elbow_limits is None:
                raise ValueError(f"{name}={v!r} is a band near the elbow's stops: it needs elbow_limits")
            half = (self.elbow_limits[1] - self.elbow_limits[0]) / 2
            if not _is_real(v) or not np.isfinite(v) or not 0 < v < half:
                raise ValueError(
                    f"{name} must be None or a number in (0, {half:g}) rad (half the elbow range), got {v!r}"
                )
            set_(name, float(v))
        SERVOS[self.controller].check(self)

    @property
    def n(self) -> int:
        """Number of arms."""
        return self.network.n

    def gain_values(self) -> dict:
        """Every gain this scenario holds, by name: the registered controllers' gains that are
        fields, then the entries of ``gains`` (what :class:`~consensus_env.control.Controller`
        sets as its attributes)."""
        out = {name: getattr(self, name) for name in gain_fields() if name in _GAIN_FIELDS}
        out.update(self.gains)
        return out

    def replace(self, **changes) -> Scenario:
        """A copy with some fields changed; unknown field names raise ValueError.  A change of
        ``controller`` without ``gains`` keeps only the gains the new controller declares."""
        names = {f.name for f in fields(self)}
        unknown = sorted(set(changes) - names)
        if unknown:
            raise ValueError(f"unknown Scenario field(s) {unknown}; valid fields: {sorted(names)}")
        if "controller" in changes and "gains" not in changes and changes["controller"] in SERVOS:
            own = {g.name for g in SERVOS[changes["controller"]].gains}
            changes["gains"] = {k: v for k, v in self.gains.items() if k in own}
        return dataclasses.replace(self, **changes)

    def __eq__(self, other) -> bool:
        if not isinstance(other, Scenario):
            return NotImplemented
        return all(_same(getattr(self, f.name), getattr(other, f.name)) for f in fields(self))

    __hash__ = None  # type: ignore[assignment]


codec.register_dataclass(Scenario)  # recorded as {"__Scenario__": {every field}}

#: The names of Scenario's fields.
_FIELDS = frozenset(f.name for f in fields(Scenario))
# a controller's gain may take the name of a gain field (K, Gamma, Lambda, KP, KI, KD: a scalar
# or a diagonal), never of another field
_GAIN_FIELDS = frozenset(f.name for f in fields(Scenario) if f.type == "float | tuple")
RESERVED_NAMES.update({name: "a Scenario field that is not a gain" for name in sorted(_FIELDS - _GAIN_FIELDS)})


class Gains(dict):
    """``Scenario.gains``: a read-only dict of a controller's own gains (name -> a number or a
    tuple of numbers).  Build another scenario to change them (``Scenario.replace(gains=...)``)."""

    def _read_only(self, *args, **kwargs):
        raise TypeError("Scenario.gains is read-only: build another scenario, e.g. scenario.replace(gains={...})")

    __setitem__ = __delitem__ = __ior__ = clear = pop = popitem = setdefault = update = _read_only  # type: ignore[assignment]

    def __reduce__(self):
        return (Gains, (dict(self),))


def _own_gains(given, controller: str) -> dict:
    """``Scenario.gains`` checked: the gains ``controller`` declares that are not Scenario fields,
    each valid as declared, the ones not given at their declared defaults."""
    if not isinstance(given, dict) or not all(isinstance(k, str) for k in given):
        raise ValueError(f"gains must be a dict of gain names to values, got {given!r}")
    fields_given = sorted(k for k in given if k in _FIELDS)
    if fields_given:
        raise ValueError(
            f"gains holds {fields_given}: give a Scenario field as itself ({fields_given[0]}=...), not in gains"
        )
    own = {g.name: g for g in SERVOS[controller].gains if g.name not in _FIELDS}
    unknown = sorted(set(given) - set(own))
    if unknown:
        raise ValueError(
            f"gains holds {unknown}, which controller {controller!r} does not declare; "
            f"its gains that are not Scenario fields: {sorted(own) or 'none'}"
        )
    out = {}
    for name, g in sorted(own.items()):
        if name in given:
            out[name] = _gain(f"gains[{name!r}]", given[name], g.size, allow_zero=g.allow_zero)
        elif g.default is None:
            raise ValueError(f"controller {controller!r} needs its gain {name!r}: give gains={{{name!r}: ...}}")
        else:
            out[name] = _gain(f"gains[{name!r}] (the default of {controller!r})", g.default, g.size, g.allow_zero)
    return out


def _same(a, b) -> bool:
    """Whether two field values are equal (arrays entry by entry)."""
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return bool(np.array_equal(np.asarray(a), np.asarray(b)))
    return not a != b


def _is_real(v) -> bool:
    return isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool)


def _gain_bound(name: str, value):
    """A finite scalar or a length-3 tuple of finite numbers (one box bound of vartheta_hat)."""
    if _is_real(value):
        if not np.isfinite(value):
            raise ValueError(f"{name} entries must be finite, got {value!r}")
        return float(value)
    vals = tuple(float(v) for v in value)
    if len(vals) != 3 or not all(np.isfinite(vals)) or any(isinstance(v, bool) for v in value):
        raise ValueError(f"{name} entries must be a number or 3 finite numbers, got {value!r}")
    return vals


def _frozen_array(name: str, value, shape) -> np.ndarray:
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a numeric array of shape {shape}, got {value!r}") from None
    if arr.shape != tuple(shape):
        raise ValueError(f"{name} must have shape {tuple(shape)}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite, got {arr.tolist()}")
    arr.setflags(write=False)
    return arr


def _gain(name: str, value, size: int, allow_zero: bool):
    """Validate a diagonal gain: scalar, or a length-``size`` diagonal. Returns float or tuple."""
    vals: tuple[float, ...]
    if _is_real(value):
        vals = (float(value),)
    else:
        try:
            vals = tuple(float(v) for v in np.asarray(value, dtype=float).reshape(-1))
        except (TypeError, ValueError):
            raise ValueError(f"{name} must be a scalar or a length-{size} diagonal, got {value!r}") from None
        if np.ndim(value) != 1 or len(vals) != size:
            raise ValueError(f"{name} must be a scalar or a length-{size} diagonal, got {value!r}")
    if not all(np.isfinite(v) for v in vals):
        raise ValueError(f"{name} must be finite, got {value!r}")
    if any(v < 0 or (v == 0 and not allow_zero) for v in vals):
        need = ">= 0" if allow_zero else "> 0"
        raise ValueError(f"{name} must be {need}, got {value!r}")
    return vals[0] if len(vals) == 1 else vals


#: A torque limit (N m, every joint) that a real Table I arm's motors could deliver, the line
#: ``consensus-env attack`` counts torques against (``torque_limit=TABLE_I_TORQUE_LIMIT``; not
#: part of :data:`ROBUST`).  The operator port admits a force up to ``max_force`` = 40 N per
#: axis (``sqrt(2) * 40 = 56.6 N``), which at the longest reach of Table I (arm 3, 1.9 + 2.3 m)
#: loads the shoulder with 238 N m; a motor that cannot hold the port's rated force at full
#: reach saturates under any controller.  300 N m holds it with a quarter to spare for the arm's
#: own dynamics, is 1.8 times the loop's own peak at the start of Sec. V (170 N m at
#: alpha = 10), 4 times the gravity torque the same arm would need to hold its links level in a
#: vertical plane (at most 71 N m over Table I), and the peak-torque class of the base joints of
#: a 10-14 kg payload collaborative arm.
TABLE_I_TORQUE_LIMIT: float = 300.0

#: The robust configuration: Scenario fields that keep every operator episode up (measured with
#: the PD operator and hostile operators on noisy random-target episodes at every alpha of the
#: benchmark, both controllers; ``consensus-env failures``).  Each acts only where the paper's
#: loop would break: the elbow is kept 0.3 rad away from the straight (0) and folded (pi)
#: singular configurations by a hard stop in the plant; the kinematic estimates are projected
#: onto [1, 4] m (every Table I length and every initial estimate of Sec. V-A lies inside), so
#: that with the elbow stop |det J_hat| >= 1 * 1 * sin(0.3) = 0.30 m^2 always; the dynamic
#: estimates are projected onto [0, 30] (the true a1, a2, a3 of Table I are 1.3 to 12.1; the
#: paper's vartheta_hat(0) = 0 lies on the boundary, inside).  The Sec. V values move by less
#: than 1 mm.  It has no torque limit; with its torques counted against
#: :data:`TABLE_I_TORQUE_LIMIT` the optimising attacker breaks it (as it breaks every
#: combination tried: docs/failures.md, "The attack over the sweep").
ROBUST: dict = dict(elbow_limits=(0.3, float(np.pi) - 0.3), theta_bounds=(1.0, 4.0), vartheta_bounds=(0.0, 30.0))


#: The configuration that survives ``consensus-env attack`` at its full budget: :data:`ROBUST`,
#: the motors' :data:`TABLE_I_TORQUE_LIMIT` and a 5 J energy tank on each operator port without
#: refill (``consensus_env.port``).  0 of 36,288 attacked episodes fail over the 18 cells of the
#: sweep, one operator and six, every worst signal rerun on pymunk, and the Sec. V values do not
#: move (docs/failures.md, "An energy tank on the operator port").  Its price: a legitimate
#: operator runs out of energy on the way to a far target (PD ends 5 to 8 cm short of it), so it
#: is the configuration for a study of what an adversary can do, not :data:`ROBUST`.
TANK: dict = dict(ROBUST, torque_limit=TABLE_I_TORQUE_LIMIT, port_energy=5.0)

#: :data:`TANK` with a refill that leaves a legitimate operator its target (0.5 W) and the two
#: bands at the elbow's stops: the port removes a force's push into a stop within 0.1 rad of it,
#: and an arm within 0.02 rad of a stop holds its estimates.  0 of 36,288 attacked episodes fail
#: over the 18 cells of the sweep at the full budget (one operator and six; the hardest cell,
#: six operators at alpha = 1, lost 271 of 2,016 to the refilled tank without the bands), every
#: worst signal rerun on pymunk, and Sec. V is ROBUST + 300 N m's float for float; a legitimate
#: PD operator ends about 1 mm further from its target (docs/failures.md, "Bands at the elbow's
#: stops").
GUARDED: dict = dict(TANK, port_refill=0.5, port_stop_band=0.1, adaptation_stop_band=0.02)

#: The named configurations of the controller the experiments compare: the paper's,
#: :data:`ROBUST`, :data:`TANK` and :data:`GUARDED`.  Each maps to Scenario field changes.
CONFIGURATIONS: dict = {"paper": {}, "robust": ROBUST, "tank": TANK, "guarded": GUARDED}


def configuration_label(fields) -> str:
    """A name for the Scenario field changes ``fields``: the named configuration of
    :data:`CONFIGURATIONS` they equal (``"tank"``), else the one with the most fields they all
    hold, with the rest (``"robust + torque_limit=400"``; ``"paper + ..."`` when none of the
    others fits)."""
    fields = dict(fields)
    fits = [name for name, c in CONFIGURATIONS.items() if all(k in fields and fields[k] == v for k, v in c.items())]
    name = max(fits, key=lambda n: len(CONFIGURATIONS[n]), default="paper")
    base = CONFIGURATIONS.get(name, {})
    rest = [f"{k}={v!r}" for k, v in fields.items() if k not in base]
    return name if not rest else f"{name} + {', '.join(rest)}"


def configuration(config) -> dict:
    """The Scenario field changes of ``config``: a name of :data:`CONFIGURATIONS` (``"paper"``,
    ``"robust"``, ``"tank"``, ``"guarded"``), a mapping of field changes, or a JSON file holding one (lists become tuples).
    The fields themselves are validated where they are applied (:class:`Scenario`)."""
    import json
    from pathlib import Path

    if isinstance(config, dict):
        return dict(config)
    if isinstance(config, str) and config in CONFIGURATIONS:
        return dict(CONFIGURATIONS[config])
    path = Path(str(config))
    if not path.is_file():
        raise ValueError(f"config must be one of {list(CONFIGURATIONS)} or a JSON file, got {config!r}")
    try:
        data = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise ValueError(f"config={str(config)!r} is not JSON: {exc}") from None
    if not isinstance(data, dict):
        raise ValueError(f"config={str(config)!r} must hold a JSON object of Scenario fields")
    return {k: tuple(v) if isinstance(v, list) else v for k, v in data.items()}


def robust_scenario(**changes) -> Scenario:
    """The paper's scenario with the :data:`ROBUST` options (and ``changes``) applied."""
    return paper_scenario(**{**ROBUST, **changes})


def paper_scenario(**changes) -> Scenario:
    """Sec. V-A: six Table-I arms on the reconstructed graph, dynamic controller, alpha = 10."""
    return Scenario().replace(**changes) if changes else Scenario()


def check_field(name: str, value):
    """``value`` as the :class:`Scenario` field ``name`` holds it, checked by the Scenario itself
    (the paper's scenario with that one change): a ValueError naming the field and the value."""
    return getattr(paper_scenario(**{name: value}), name)


def tiled_scenario(n: int, network: Network | None = None, **changes) -> Scenario:
    """``n`` arms: Table I, q0 and theta_hat(0) repeated, on a ring (default) or the given network."""
    if not isinstance(n, (int, np.integer)) or n < 1:
        raise ValueError(f"n must be a positive integer, got {n!r}")
    reps = -(-n // 6)
    net = network if network is not None else (Network.ring(n) if n > 1 else Network(np.zeros((1, 1))))
    return Scenario(
        network=net,
        arms=(PAPER_ARMS * reps)[:n],
        q0=np.tile(PAPER_Q0, (reps, 1))[:n],
        theta_hat0=np.tile(PAPER_THETA_HAT0, (reps, 1))[:n],
    ).replace(**changes)


def teleoperator_network(delay=0.5, weight: float = 1.0, *, dt: float = 0.005) -> Network:
    """Two arms exchanging joint angles both ways with weight ``weight`` and one-way delay
    ``delay`` (s; a scalar, or ``(T_12, T_21)``), holding ``q_j(0)`` before the first sample."""
    T = (delay, delay) if np.ndim(delay) == 0 else tuple(delay)
    if len(T) != 2:
        raise ValueError(f"delay must be a number or (T_12, T_21), got {delay!r}")
    return Network([[0.0, weight], [weight, 0.0]], [[0.0, T[0]], [T[1], 0.0]], dt=dt, history="initial")


#: Remark 5's teleoperator: Scenario fields of :func:`teleoperator_scenario` (before ``changes``).
TELEOPERATOR: dict = dict(controller="joint_pd", KD=20.0, KP=20.0, alpha=0.0)


def teleoperator_scenario(**changes) -> Scenario:
    """Remark 5's bilateral teleoperator: the first two Table-I arms under ``"joint_pd"`` (the PD
    coupling with gravity compensation, :mod:`consensus_env.control.joint_pd`), arm 1 (index 0)
    the master that the operator's force moves (``tau_h = J_1^T F``: give the operator
    ``robot=0``), arm 2 the slave.  The arms are coupled both ways with weight 1 and the paper's
    one-way delay T = 0.5 s (:func:`teleoperator_network`), ``K_D = K_P = 20`` (the delay
    condition ``K_D > w K_P T_rt / 2`` holds with ratio 0.5).  ``changes`` are Scenario fields
    (e.g. ``network=teleoperator_network(0.0)`` for Remark 5's undelayed system, ``KD=...``)."""
    base = dict(
        network=teleoperator_network(),
        arms=PAPER_ARMS[:2],
        q0=PAPER_Q0[:2],
        theta_hat0=PAPER_THETA_HAT0[:2],
        **TELEOPERATOR,
    )
    return Scenario(**{**base, **changes})


def sluggish_scenario(KD: float, KP: float = 20.0, plant: str = "analytic") -> Scenario:
    """The system of the sluggishness study (``consensus-env sluggish``): Remark 5's undelayed
    teleoperator at damping ``KD`` and stiffness ``KP`` on ``plant``, both arms at rest at the
    master's start (so the storage ``V(0) = 0``)."""
    q0 = np.repeat(np.asarray(PAPER_Q0[:2])[:1], 2, axis=0)
    return teleoperator_scenario(network=teleoperator_network(0.0), KD=KD, KP=KP, q0=q0, plant=plant)


#: The paper's measurement noise of Sec. V-D: (sigma_q rad, sigma_dq rad/s, sigma_x m).
PAPER_NOISE = (0.002, 0.005, 0.01)

#: The named runs (the paper's Sec. V, and any registered with :func:`register_scenario_preset`):
#: name -> entry, in registration order.  An entry holds ``changes`` (Scenario field changes of
#: :func:`paper_scenario`), ``operator`` (whether the paper's PD operator acts: robot 1 from
#: t = 10 s), ``duration`` (s), ``paper_x`` / ``paper_y`` (the final mean X / Y the paper reports,
#: m, or None) and ``figures`` (the paper's figures of X and Y, or None).  ``consensus-env
#: reproduce`` runs them (its ``--preset`` choices are this registry, read when it parses).
PRESETS: dict[str, dict] = {}


def register_scenario_preset(
    name: str,
    changes,
    *,
    duration: float,
    operator: bool = False,
    paper_x: float | None = None,
    paper_y: float | None = None,
    figures=(None, None),
) -> None:
    """Add the named run ``name`` to :data:`PRESETS` (``preset(name)``, ``consensus-env reproduce
    --preset NAME``): the scenario ``paper_scenario(**changes)`` simulated for ``duration`` seconds,
    with the paper's PD operator if ``operator``; ``paper_x``, ``paper_y`` are the reference final
    values (m) the table compares with, ``figures`` the paper's figures (X, Y) the plots cite.
    Every value is checked here (a ValueError naming it); registering a name again is an error
    unless the entry is the same."""
    if not isinstance(name, str) or not name or name != name.strip():
        raise ValueError(f"name must be a non-empty string without surrounding spaces, got {name!r}")
    if not isinstance(changes, dict) or not all(isinstance(k, str) for k in changes):
        raise ValueError(f"changes must be a dict of Scenario field changes, got {changes!r}")
    try:
        paper_scenario(**changes)
    except ValueError as exc:
        raise ValueError(f"changes of scenario preset {name!r}: {exc}") from None
    if not _is_real(duration) or not np.isfinite(duration) or duration <= 0:
        raise ValueError(f"duration must be a finite number of seconds > 0, got {duration!r}")
    if not isinstance(operator, (bool, np.bool_)):
        raise ValueError(f"operator must be True or False, got {operator!r}")
    for key, v in (("paper_x", paper_x), ("paper_y", paper_y)):
        if v is not None and (not _is_real(v) or not np.isfinite(v)):
            raise ValueError(f"{key} must be None or a finite number (m), got {v!r}")
    if (
        isinstance(figures, str)
        or not isinstance(figures, (tuple, list))
        or len(figures) != 2
        or not all(f is None or (isinstance(f, str) and f.strip()) for f in figures)
    ):
        raise ValueError(f"figures must be a pair (X, Y), each None or a figure's name, got {figures!r}")
    entry = dict(
        changes=dict(changes),
        operator=bool(operator),
        duration=float(duration),
        paper_x=None if paper_x is None else float(paper_x),
        paper_y=None if paper_y is None else float(paper_y),
        figures=tuple(figures),
    )
    if name in PRESETS:
        old = PRESETS[name]
        if not all(_same(old[k], entry[k]) for k in entry if k != "changes") or not _same_changes(
            old["changes"], entry["changes"]
        ):
            raise ValueError(f"name: scenario preset {name!r} is already registered, as {old!r}")
        return
    PRESETS[name] = entry


def _same_changes(a: dict, b: dict) -> bool:
    return set(a) == set(b) and all(_same(a[k], b[k]) for k in a)


def preset(name: str) -> Scenario:
    """The scenario of a named run (see :data:`PRESETS`)."""
    if name not in PRESETS:
        raise ValueError(f"unknown preset {name!r}; choose from {list(PRESETS)}")
    return paper_scenario(**PRESETS[name]["changes"])


_KINEMATIC = dict(controller="kinematic", alpha=0.0)
register_scenario_preset("V-A", {}, duration=40.0, paper_x=2.0837, paper_y=0.5645, figures=("Fig. 2", "Fig. 3"))
for _alpha, _x, _fig in ((10.0, 2.1111, "Fig. 4"), (0.05, 2.5347, "Fig. 5"), (0.0, 2.5979, "Fig. 6")):
    register_scenario_preset(
        f"V-B alpha={_alpha:g}", dict(alpha=_alpha), operator=True, duration=60.0, paper_x=_x, figures=(_fig, None)
    )
for _KI, _x, _fig in ((10.0, 2.3762, "Fig. 7"), (0.0, 2.59, "Fig. 8")):
    register_scenario_preset(
        f"V-C KI={_KI:g}", dict(_KINEMATIC, KI=_KI), operator=True, duration=60.0, paper_x=_x, figures=(_fig, None)
    )
register_scenario_preset(
    "V-D noise",
    dict(_KINEMATIC, KI=0.0, noise=PAPER_NOISE),
    operator=True,
    duration=60.0,
    figures=("Fig. 9", None),
)
del _alpha, _KI, _x, _fig
