"""The closed loop: one control period = sense -> network -> controller -> operator -> physics."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import cast

import numpy as np

from . import _kernels, margins
from .control import Controller
from .model import jacobian, theta_of
from .plants import FusablePlant, Plant, plant_factory
from .plants.analytic import PARALLEL_WORLDS, fused_period
from .port import apply_port
from .scenarios import Scenario

__all__ = [
    "ClosedLoop",
    "PDOperator",
    "Recorder",
    "Trajectory",
    "simulate",
    "STATUSES",
    "make_world",
    "PARALLEL_WORLDS",
]

#: Run statuses: "ok" while running; "diverged" (non-finite or runaway state of the plant or of
#: the controller, joints pulling apart), "singular" (|det J_hat| below ``Scenario.det_min``,
#: or a sign change of det J_hat between two periods: the elbow passed through a singular
#: configuration between samples) and "saturated" (a torque request beyond
#: ``Scenario.torque_limit`` for longer than ``Scenario.saturation_time``) end a run.  Which
#: check fired, and every check's margin: :mod:`consensus_env.margins`.
STATUSES = ("ok", "diverged", "singular", "saturated")

#: The paper's operator target x_h of Sec. V-B (m): the PD human's, and the operator env's default.
PAPER_TARGET = (2.6, 0.9)

_TAU_LIMIT = margins.TAU_LIMIT  # N m; a torque beyond this is treated as divergence before it reaches pymunk
#: Longest ``simulate`` run (s) and most recorded values (samples x arms) it allocates.
MAX_DURATION = 3600.0
MAX_RECORDED = 2_000_000


def make_world(scenario: Scenario, copies: int = 1) -> Plant:
    """The plant of ``scenario`` (its registered ``plant``, :data:`consensus_env.plants.PLANTS`)
    for ``copies`` independent worlds, every arm at rest at ``q0``: for the built-ins the pymunk
    :class:`~consensus_env.physics.World` or the batched
    :class:`~consensus_env.plants.analytic.AnalyticWorld`."""
    return plant_factory(scenario.plant)(scenario, copies)


@dataclass(frozen=True)
class PDOperator:
    """The paper's human operator (Sec. V-B): ``F = -kd x' - kp (x - x_h)`` on arm ``robot``
    from time ``start`` on, applied at its end-effector (joint torques ``tau_h = J^T F``).

    ``robot`` is 0-based (the paper's robot 1 is ``robot=0``); ``target`` is ``x_h`` in that
    arm's base frame (m); ``kd`` in N s/m, ``kp`` in N/m, ``start`` in s.
    """

    robot: int = 0
    target: tuple = PAPER_TARGET
    kd: float = 15.0
    kp: float = 30.0
    start: float = 10.0

    def __post_init__(self) -> None:
        if not isinstance(self.robot, (int, np.integer)) or isinstance(self.robot, bool) or self.robot < 0:
            raise ValueError(f"robot must be a non-negative arm index, got {self.robot!r}")
        try:
            target = tuple(float(v) for v in self.target)
        except (TypeError, ValueError):
            raise ValueError(f"target must be an (x, y) pair in metres, got {self.target!r}") from None
        if len(target) != 2 or not all(np.isfinite(target)):
            raise ValueError(f"target must be a finite (x, y) pair in metres, got {self.target!r}")
        object.__setattr__(self, "target", target)
        for name in ("kd", "kp", "start"):
            v = getattr(self, name)
            if not isinstance(v, (int, float, np.integer, np.floating)) or not np.isfinite(v) or v < 0:
                raise ValueError(f"{name} must be a finite number >= 0, got {v!r}")

    def force(self, t: float, x: np.ndarray, dx: np.ndarray) -> np.ndarray:
        """Forces on all arms (n, 2) at time ``t`` given end-effector positions and velocities."""
        if self.robot >= x.shape[0]:
            raise ValueError(f"robot={self.robot} but the network has only {x.shape[0]} arms")
        F = np.zeros_like(x)
        if t >= self.start - 1e-12:
            F[self.robot] = -self.kd * dx[self.robot] - self.kp * (x[self.robot] - np.asarray(self.target))
        return F


class ClosedLoop:
    """The networked arms under the paper's controller, advanced one control period at a time.

    ``ClosedLoop(scenario, seed=0)`` builds a fresh pymunk world from the scenario; ``seeds``
    (a sequence) instead builds ``len(seeds)`` independent copies stepped together (a vector
    env's worlds): every array then has ``B * n`` rows, copy ``b`` at rows ``b*n:(b+1)*n``, and
    each copy's numbers are bit-identical to a loop of its own with that seed.

    Attributes (true plant state, for operators and metrics; the controller sees only the
    measured, possibly noisy, q, q', x): ``t``, ``q``, ``dq``, ``x``, ``dx``, ``xo``, ``xo0``,
    ``force`` (last applied operator force: the requested one scaled by the port's energy tank
    when ``Scenario.port_energy`` is set, :mod:`consensus_env.port`), ``port_level`` (N,) the
    tanks' levels (J; None without a tank), ``status``, ``max_gap``; ``failure`` (B,) the
    check that ended each copy's run (:data:`consensus_env.margins.FAILURE_CHECKS`, "" while
    it runs); ``margins`` ``{check: (B,)}`` the last period's failure margins and ``margin``
    their least, ``min_margin`` (B,) the least ``margin`` since the copy's reset
    (:mod:`consensus_env.margins`: 0 failing, 1 far).
    """

    def __init__(self, scenario: Scenario, seed=0, *, seeds: Sequence | None = None):
        if not isinstance(scenario, Scenario):
            raise ValueError(f"scenario must be a Scenario, got {type(scenario).__name__}")
        self.scenario = sc = scenario
        seeds = [seed] if seeds is None else list(seeds)
        if not seeds:
            raise ValueError("seeds must not be empty")
        self.n, self.B = sc.n, len(seeds)
        self.N = self.n * self.B
        self.dt = sc.dt
        self.world = make_world(sc, self.B)
        self.controller = Controller(sc, copies=self.B)
        self.rngs: list[np.random.Generator] = [None] * self.B  # type: ignore[list-item]
        self.status = np.array(["ok"] * self.B, dtype=object)
        self.steps = np.zeros(self.B, dtype=np.int64)
        self.q, self.dq = self.world.q.copy(), self.world.dq.copy()
        self.x, self.dx = self.world.x.copy(), self.world.dx.copy()
        self.force = np.zeros((self.N, 2))
        #: the operator ports' energy tanks (J), one per arm; None without Scenario.port_energy
        self.port_level = None if sc.port_energy is None else np.full(self.N, sc.port_energy)
        self._max_gap = np.zeros(self.B)
        self._forced = False
        self.tau = np.zeros((self.N, 2))
        self.xo0 = np.zeros((self.N, 2))
        self._det_sign = np.ones(self.N)
        self._codes = np.zeros(self.B, dtype=np.int64)
        #: None, or a callable ``recorder(loop)`` run after every control period (a :class:`Recorder`)
        self.recorder: Recorder | None = None
        self._saturated = np.zeros((self.N, 2), dtype=np.int64)  # saturated periods in a row, per joint
        self._det_ref = margins.det_reference(sc)
        self.failure = np.array([""] * self.B, dtype=object)
        # worst raw values behind the margins: of the last period, of the run, since window_margins()
        self._worst = {w: np.repeat(margins.NEUTRAL[:, None], self.B, axis=1) for w in ("last", "run", "win")}
        self._raw = np.zeros((len(margins.RAW), self.B))
        # the analytic plant with the compiled kernels: one call per period (controller, checks, plant)
        self._fused = None
        if (
            getattr(self.world, "fusable", False)
            and _kernels.AVAILABLE
            and self.controller.servo.kernel_mode is not None
        ):
            self._fused = fused_period
        for b, s in enumerate(seeds):
            self._reset_copy(b, s, rebuild=False)

    # --- lifecycle -------------------------------------------------------------------------------
    def _reset_copy(self, b: int, seed, rebuild: bool = True) -> None:
        sc, n = self.scenario, self.n
        sl = slice(b * n, (b + 1) * n)
        if rebuild:
            self.world.rebuild(b, sc.q0)
        self.rngs[b] = np.random.default_rng(seed)
        self.status[b] = "ok"
        self.failure[b] = ""
        for worst in self._worst.values():
            worst[:, b] = margins.NEUTRAL
        self._saturated[sl] = 0
        self.steps[b] = 0
        self._max_gap[b] = self.world.gap[b]
        self.q[sl], self.dq[sl] = self.world.q[sl], self.world.dq[sl]
        self.x[sl], self.dx[sl] = self.world.x[sl], self.world.dx[sl]
        self.force[sl] = 0.0
        self.tau[sl] = 0.0
        if self.port_level is not None:
            self.port_level[sl] = sc.port_energy
        self.controller.reset_copy(b, self.world.x[sl])
        self.controller.seed_links(b, self.rngs[b])  # a random network's draws: spawned, the noise stream is untouched
        self.xo0[sl] = self.controller.xo[sl]
        self._det_sign[sl] = 0.0  # unknown until the first period

    def reset_copy(self, b: int, seed) -> None:
        """Rebuild copy ``b`` from the scenario with a fresh space and generator ``seed``."""
        if not 0 <= b < self.B:
            raise ValueError(f"copy index must lie in [0, {self.B}), got {b!r}")
        self._reset_copy(b, seed)

    def snapshot(self, b: int = 0) -> dict:
        """Everything needed to continue copy ``b`` later (plant bodies, controller, clock).
        The noise generator is not included: a restored copy is given a new one."""
        return {
            "world": self.world.snapshot(b),
            "controller": self.controller.snapshot(b),
            "steps": int(self.steps[b]),
            "status": str(self.status[b]),
            "failure": str(self.failure[b]),
            "worst": {w: worst[:, b].copy() for w, worst in self._worst.items()},
            "saturated": self._saturated[b * self.n : (b + 1) * self.n].copy(),
            "max_gap": float(self._max_gap[b]),
            "xo0": self.xo0[b * self.n : (b + 1) * self.n].copy(),
            "port_level": None if self.port_level is None else self.port_level[b * self.n : (b + 1) * self.n].copy(),
        }

    def restore(self, b: int, snap: dict, seed) -> None:
        """Continue copy ``b`` from a :meth:`snapshot` in a fresh pymunk space, with a noise
        generator seeded by ``seed`` (or ``seed`` itself if it is a ``numpy.random.Generator``).
        Restoring the same snapshot is bit-identical every time."""
        sl = slice(b * self.n, (b + 1) * self.n)
        self.world.restore(b, snap["world"])
        self.controller.restore(b, snap["controller"])
        self.rngs[b] = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
        self.controller.seed_links(b, self.rngs[b])
        self.steps[b] = snap["steps"]
        self.status[b] = snap["status"]
        self.failure[b] = snap.get("failure", "")
        for w, worst in self._worst.items():
            worst[:, b] = snap.get("worst", {}).get(w, margins.NEUTRAL)
        self._saturated[sl] = snap.get("saturated", 0)
        self._max_gap[b] = snap.get("max_gap", self.world.gap[b])
        self.xo0[sl] = snap["xo0"]
        if self.port_level is not None:
            level = snap.get("port_level")
            self.port_level[sl] = self.scenario.port_energy if level is None else level
        self.force[sl] = 0.0
        self.tau[sl] = 0.0
        self._det_sign[sl] = np.sign(self.controller.det[sl])
        self._copy_state(np.arange(self.B) == b)

    @property
    def t(self):
        """Time since the start (s): a float for one copy, an array for several."""
        t = self.steps * self.dt
        return float(t[0]) if self.B == 1 else t

    @property
    def xo(self) -> np.ndarray:
        """Observer states x_o (N, 2)."""
        return self.controller.xo

    @property
    def theta_hat(self) -> np.ndarray:
        return self.controller.theta_hat

    @property
    def vartheta_hat(self) -> np.ndarray:
        return self.controller.vartheta_hat

    @property
    def max_gap(self):
        """Largest pivot gap (m) over the healthy states of the run: float for one copy, array
        for several.  (The state that ended a diverged run is not counted: it may be inf.)"""
        g = self._max_gap
        return float(g[0]) if self.B == 1 else g.copy()

    @property
    def max_gaps(self) -> np.ndarray:
        """:attr:`max_gap` of every copy as a read-only (B,) array (no copy)."""
        v = self._max_gap.view()
        v.flags.writeable = False
        return v

    @property
    def margins(self) -> dict:
        """The last period's failure margins ``{check: (B,)}``, their least ``"margin"`` and the
        estimates' ``"box"`` (:mod:`consensus_env.margins`: 0 failing, 1 far)."""
        out = margins.normalise(self.scenario, self._worst["last"], self._det_ref)
        out["box"] = margins.box_margin(self.scenario, self.B, self.controller.theta_hat, self.controller.vartheta_hat)
        return out

    @property
    def min_margins(self) -> dict:
        """The least failure margins ``{check: (B,)}`` (and ``"margin"``) since each copy's reset."""
        return margins.normalise(self.scenario, self._worst["run"], self._det_ref)

    @property
    def min_margin(self) -> np.ndarray:
        """The least failure margin since each copy's reset, (B,)."""
        return self.min_margins["margin"]

    def reset_margins(self, b: int) -> None:
        """Start copy ``b``'s margins afresh (its run and window minima), e.g. where an episode
        begins after a warm-up."""
        for worst in self._worst.values():
            worst[:, b] = margins.NEUTRAL

    def window_margins(self) -> dict:
        """The least failure margins ``{check: (B,)}`` (and ``"margin"``) over the periods since
        the last call (or the reset), plus ``"min_margin"`` (:attr:`min_margin`), and start a new
        window: an env's margins of one agent step."""
        win = self._worst["win"]
        both = margins.normalise(self.scenario, np.concatenate([win, self._worst["run"]], axis=1), self._det_ref)
        out = {k: v[: self.B] for k, v in both.items()}
        out["min_margin"] = both["margin"][self.B :]
        win[:] = margins.NEUTRAL[:, None]
        return out

    @property
    def ok(self) -> bool:
        """True while every copy is still running."""
        return bool(np.all(self.status == "ok"))

    # --- one control period --------------------------------------------------------------------------
    def _measure(self):
        noise = self.scenario.noise
        if noise is None:
            return self.q, self.dq, self.x
        n = self.n
        z = np.concatenate([r.standard_normal((n, 6)) for r in self.rngs])
        sq, sdq, sx = noise
        return self.q + sq * z[:, 0:2], self.dq + sdq * z[:, 2:4], self.x + sx * z[:, 4:6]

    def _check_forces(self, forces) -> np.ndarray | None:
        if forces is None:
            return None
        F = np.asarray(forces, dtype=float)
        if F.shape == (self.N, 2):
            pass
        elif F.shape == (self.B, self.n, 2):
            F = F.reshape(self.N, 2)
        else:
            raise ValueError(f"forces must have shape ({self.N}, 2) or ({self.B}, {self.n}, 2), got {F.shape}")
        if not np.all(np.isfinite(F)):
            raise ValueError(f"forces must be finite, got {F.tolist()}")
        return F

    def step(self, forces=None, *, active=None) -> np.ndarray | str:
        """Advance one control period (``dt``) with optional end-effector forces (N) on each arm,
        held constant over the period.  Copies whose run has ended, and copies left out of the
        boolean mask ``active`` (one entry per copy), stay frozen.

        Returns the status (a string for one copy, an array of strings for several).
        """
        return self.advance(self._check_forces(forces), active=active)

    def advance(self, F: np.ndarray | None, *, active=None) -> np.ndarray | str:
        """:meth:`step` without input validation: ``F`` is None or a finite (N, 2) float array.
        For callers that validated their forces once for many periods (the environments)."""
        running = self.status == "ok"
        if active is not None:
            mask = np.asarray(active)
            if mask.shape != (self.B,) or mask.dtype != bool:
                raise ValueError(
                    f"active must be a boolean mask of shape ({self.B},), one entry per copy, got {active!r}"
                )
            running = running & mask
        active = running
        if not active.any():
            return self._status_out()
        sc = self.scenario
        if self.port_level is not None or sc.port_stop_band is not None:  # the operator ports (consensus_env.port)
            F = apply_port(F, self, active)
        n = self.n
        qm, dqm, xm = self._measure()
        w = self.world
        if self._fused is not None and active.all():  # one compiled call: controller, checks, plant substeps
            w = cast(FusablePlant, w)
            ctl = self.controller
            ctrl_args, held = ctl.kernel_args(qm, dqm, xm), ctl.hold_estimates(qm)
            stepped = self._fused(
                ctrl_args,
                w.kernel_args(ctl._ktau, F),
                ctl._ktau,
                ctl._kdet,
                self._det_sign,
                sc.det_min,
                _TAU_LIMIT,
                n,
                (ctl.xo, ctl.int_s, ctl.int_dxo, ctl.int_sq, ctl.theta_hat),
                ctl.vartheta_hat,
                self._codes,
            )
            tau, _ = ctl.kernel_done()
            ctl.release_estimates(held)
            if stepped:
                w.kernel_done()
                return self._finish_period(tau, F, active, stepped=True)
            sing, runaway = self._codes == 1, self._codes == 2
        else:
            frozen = [] if active.all() else [(b, self.controller.snapshot(b)) for b in np.flatnonzero(~active)]
            tau, det = self.controller.step(qm, dqm, xm)
            for b, snap in frozen:  # stopped copies keep their controller state
                self.controller.restore(b, snap)
            sing, runaway = self._failed_checks(tau, det)
        sing &= active
        runaway &= active
        if sing.any() or runaway.any():
            self.status[sing] = "singular"
            self.status[runaway] = "diverged"
            self.failure[sing] = "det"
            big = ~(np.abs(tau) <= _TAU_LIMIT).reshape(self.B, -1).all(axis=1)  # NaN counts as big
            self.failure[runaway] = np.where(big[runaway] & self.controller.finite()[runaway], "torque", "finite")
            self._pin_failed(sing | runaway)
            active = active & ~(sing | runaway)
            keep = np.repeat(active, n)[:, None]
            tau = np.where(keep, tau, 0.0)
            if F is not None:
                F = np.where(keep, F, 0.0)
        return self._finish_period(tau, F, active, stepped=False)

    def _failed_checks(self, tau: np.ndarray, det: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Per copy: (singular, runaway).  Singular: the estimated Jacobian's determinant is below
        ``det_min`` or changed sign since the last period (the elbow passed through a singular
        configuration between samples).  Runaway: a torque beyond the limit or a controller
        state that is no longer finite (NaN fails every comparison, so it counts as runaway)."""
        sc, n, B = self.scenario, self.n, self.B
        sign = np.sign(det)
        crossed = sign * self._det_sign < 0
        self._det_sign[:] = sign
        sing = ((np.abs(det) < sc.det_min) | crossed).reshape(B, n).any(axis=1)
        runaway = ~(np.abs(tau) <= _TAU_LIMIT).reshape(B, n * 2).all(axis=1) & ~sing
        runaway |= ~self.controller.finite() & ~sing
        return sing, runaway

    def _finish_period(self, tau: np.ndarray, F, active: np.ndarray, *, stepped: bool):
        """Apply ``tau`` and ``F`` to the plant (unless the fused call ``stepped`` it already),
        advance the clocks of the ``active`` copies and check the plant's health."""
        sc, w = self.scenario, self.world
        self.tau[:] = tau
        if F is not None:
            self.force[:] = F
        elif self._forced:
            self.force[:] = 0.0
        self._forced = F is not None
        if not stepped:
            w.step(tau, F, None if active.all() else active)
        self.steps[active] += 1
        good = w.healthy(sc.gap_limit, sc.speed_limit)
        every = bool(active.all())
        bad = None
        if every and good.all():
            np.copyto(self.q, w.q)
            np.copyto(self.dq, w.dq)
            np.copyto(self.x, w.x)
            np.copyto(self.dx, w.dx)
            np.maximum(self._max_gap, w.gap, out=self._max_gap)
            live = active
        else:
            ok = active & good
            self._max_gap[ok] = np.maximum(self._max_gap[ok], w.gap[ok])
            bad = active & ~good
            self.status[bad] = "diverged"
            gap_bad = ~(w.gap <= sc.gap_limit)
            self.failure[bad] = np.where(~w.finite()[bad], "finite", np.where(gap_bad[bad], "gap", "speed"))
            self._copy_state(active & good)
            live = active & good
        over = self._check_saturation(live)
        self._update_margins(active, every)
        for failed in (bad, over):
            if failed is not None and failed.any():
                self._pin_failed(failed)
        if self.recorder is not None:
            self.recorder(self)
        return self._status_out()

    def _check_saturation(self, live: np.ndarray) -> np.ndarray | None:
        """Count each joint's saturated periods in a row (the applied torque on the limit: the
        request was beyond it) and end the ``live`` copies that exceed ``saturation_time``;
        returns those (None if none)."""
        limit = self.scenario.torque_limit
        if limit is None:
            return None
        on = np.abs(self.tau) >= limit
        if live.all():
            np.multiply(self._saturated + 1, on, out=self._saturated)
        else:
            rows = np.repeat(live, self.n)
            self._saturated[rows] = np.where(on[rows], self._saturated[rows] + 1, 0)
        allowed = margins.saturation_periods(self.scenario)
        if self._saturated.max() <= allowed:
            return None
        over = (self._saturated.reshape(self.B, -1).max(axis=1) > allowed) & live
        self.status[over] = "saturated"
        self.failure[over] = "torque_limit"
        return over

    def _update_margins(self, active: np.ndarray, every: bool) -> None:
        """Keep the worst raw values behind the margins for the ``active`` copies (``every``:
        all of them)."""
        w, worst = self.world, self._worst
        last = worst["last"] if every else self._raw
        margins.raw_period(self.scenario, self.B, self.tau, self._saturated, self.controller.det, w.gap, w.speed, last)
        if every:
            np.maximum(worst["run"], last, out=worst["run"])
            np.maximum(worst["win"], last, out=worst["win"])
        else:
            cols = np.broadcast_to(active, last.shape)
            np.copyto(worst["last"], last, where=cols)
            for acc in (worst["run"], worst["win"]):
                np.copyto(acc, np.maximum(acc, last), where=cols)

    def _pin_failed(self, failed: np.ndarray) -> None:
        """The copies that ``failed`` this period: the raw value of the check that fired is set
        to failing (its margin, and ``margin``, read 0)."""
        for b in np.flatnonzero(failed):
            k = margins.PINS[self.failure[b]]
            for worst in self._worst.values():
                worst[k, b] = margins.FAILING[k]

    def _copy_state(self, which: np.ndarray) -> None:
        rows = np.repeat(which, self.n)
        w = self.world
        for mine, theirs in ((self.q, w.q), (self.dq, w.dq), (self.x, w.x), (self.dx, w.dx)):
            mine[rows] = theirs[rows]

    def _status_out(self):
        return str(self.status[0]) if self.B == 1 else self.status.copy()


@dataclass(frozen=True)
class Trajectory:
    """Samples of a run, every ``record_every`` control periods from t = 0.

    ``t`` (T,); ``x``, ``xo``, ``q``, ``dq``, ``force``, ``tau``, ``theta_hat`` (T, n, 2);
    ``xo0`` (n, 2) the observers' initial values (Theorem 1's x_o(0)); ``status`` the final run
    status; ``max_gap`` the largest pivot gap of the run (m).

    With ``simulate(..., certificates=True)`` (every period recorded) it also carries what the
    gain certificates (:mod:`consensus_env.certificates`) need, else these are None:
    ``vartheta_hat`` (T, n, 3); ``int_s`` (int s*_o) and ``int_dxo`` (int Delta x_o), the
    controller's integral states at t[k]; ``dxo`` = x_o - x (the observation error Delta x_o);
    and, like ``force`` and ``tau``, for the period that ends at t[k] (row 0 is 0):
    ``qr_dot`` (the reference velocity q_r' of eq. 6), ``s`` = q'(t[k-1]) - q_r' (the sliding
    vector the torque law used) and ``tau_h`` = J(q(t[k-1]))^T F (the operator's joint torques,
    the true Jacobian of the plant: what the analytic plant applies over the period).
    """

    t: np.ndarray
    x: np.ndarray
    xo: np.ndarray
    q: np.ndarray
    dq: np.ndarray
    force: np.ndarray
    tau: np.ndarray
    theta_hat: np.ndarray
    xo0: np.ndarray
    status: str
    max_gap: float
    scenario: Scenario
    vartheta_hat: np.ndarray | None = None
    int_s: np.ndarray | None = None
    int_dxo: np.ndarray | None = None
    dxo: np.ndarray | None = None
    qr_dot: np.ndarray | None = None
    s: np.ndarray | None = None
    tau_h: np.ndarray | None = None

    @property
    def final_mean(self) -> np.ndarray:
        """Mean end-effector position over the arms at the last sample (m)."""
        return self.x[-1].mean(axis=0)


def simulate(
    scenario: Scenario,
    duration: float,
    operator=None,
    seed=0,
    *,
    record_every: int = 1,
    progress: bool = False,
    certificates: bool = False,
) -> Trajectory:
    """Run ``scenario`` for ``duration`` seconds and return the sampled :class:`Trajectory`.

    ``operator`` is None, an object with ``force(t, x, dx) -> (n, 2)`` (such as
    :class:`PDOperator`), or a sequence of them (their forces add).  A run that goes bad stops
    early; its trajectory ends at the last finite sample and carries the status.
    ``certificates=True`` also records the signals of the gain certificates (see
    :class:`Trajectory`); it needs ``record_every=1``.
    """
    if (
        not isinstance(duration, (int, float, np.integer, np.floating))
        or isinstance(duration, bool)
        or not np.isfinite(duration)
        or not 0 <= duration <= MAX_DURATION
    ):
        raise ValueError(f"duration must be a number of seconds in [0, {MAX_DURATION:g}], got {duration!r}")
    if not isinstance(record_every, (int, np.integer)) or isinstance(record_every, bool) or record_every < 1:
        raise ValueError(f"record_every must be a positive integer, got {record_every!r}")
    if not isinstance(scenario, Scenario):
        raise ValueError(f"scenario must be a Scenario, got {type(scenario).__name__}")
    if not isinstance(certificates, bool):
        raise ValueError(f"certificates must be True or False, got {certificates!r}")
    if certificates and record_every != 1:
        raise ValueError(
            f"certificates=True integrates over every control period: it needs record_every=1, got {record_every!r}"
        )
    samples = int(round(duration / scenario.dt)) // record_every + 1
    if samples * scenario.n > MAX_RECORDED:
        raise ValueError(
            f"duration={duration!r} s with record_every={record_every} would record {samples} samples of "
            f"{scenario.n} arms (more than {MAX_RECORDED} values); raise record_every"
        )
    ops = [] if operator is None else (list(operator) if isinstance(operator, (list, tuple)) else [operator])
    for op in ops:
        if not callable(getattr(op, "force", None)):
            raise ValueError(f"operator must have a force(t, x, dx) method, got {op!r}")
        if getattr(op, "robot", 0) >= scenario.n:
            raise ValueError(f"operator robot={op.robot} but the scenario has n={scenario.n} arms")
    loop = ClosedLoop(scenario, seed=seed)
    steps = int(round(duration / scenario.dt))
    T = steps // record_every + 1
    n = scenario.n
    rec = {k: np.zeros((T, n, 2)) for k in _SAMPLED}
    t = np.zeros(T)
    recorder = Recorder(loop) if certificates else None

    def record(i: int) -> None:
        t[i] = loop.t
        rec["x"][i], rec["xo"][i], rec["q"][i], rec["dq"][i] = loop.x, loop.xo, loop.q, loop.dq
        rec["force"][i], rec["tau"][i], rec["theta_hat"][i] = loop.force, loop.tau, loop.theta_hat

    record(0)
    it = range(1, steps + 1)
    if progress:
        from tqdm.auto import tqdm

        it = tqdm(it, desc="simulate", unit="step", mininterval=0.5, leave=False)
    last = 0
    for k in it:
        F = None
        if ops:
            F = ops[0].force(loop.t, loop.x, loop.dx)
            for op in ops[1:]:
                F = F + op.force(loop.t, loop.x, loop.dx)
        if loop.step(F) != "ok":
            break
        if recorder is None and k % record_every == 0:
            last = k // record_every
            record(last)
    if recorder is not None:
        return recorder.trajectory()
    T_used = last + 1
    return Trajectory(
        t=t[:T_used],
        xo0=loop.xo0.copy(),
        status=str(loop.status[0]),
        max_gap=loop.max_gap,
        scenario=scenario,
        **{k: v[:T_used] for k, v in rec.items()},
    )


#: The states every Trajectory samples.
_SAMPLED = ("x", "xo", "q", "dq", "force", "tau", "theta_hat")
#: The controller states a :class:`Recorder` adds (``qr_dot``: the reference velocity of the
#: period just run).
_CERTIFICATE_STATES = ("vartheta_hat", "int_s", "int_dxo", "qr_dot")


class Recorder:
    """Records a one-copy :class:`ClosedLoop` after every control period, with the signals of the
    gain certificates (:mod:`consensus_env.certificates`): ``Recorder(loop)`` takes the current
    state as the first sample and attaches itself (``loop.recorder``); :meth:`trajectory` returns
    the :class:`Trajectory` so far.  A failed period (status other than "ok") is not sampled."""

    def __init__(self, loop: ClosedLoop):
        if not isinstance(loop, ClosedLoop) or loop.B != 1:
            raise ValueError(f"loop must be a ClosedLoop of one copy, got {loop!r}")
        self.loop = loop
        self._t: list[float] = []
        self._rec: dict[str, list] = {k: [] for k in _SAMPLED + _CERTIFICATE_STATES}
        self(loop)
        loop.recorder = self

    def __call__(self, loop: ClosedLoop) -> None:
        if loop.status[0] != "ok":
            return
        self._t.append(loop.t)
        ctl = loop.controller
        for k in _SAMPLED:
            self._rec[k].append(np.array(getattr(loop, k)))
        for k in _CERTIFICATE_STATES:
            self._rec[k].append(np.array(getattr(ctl, k)))

    def trajectory(self) -> Trajectory:
        """The recorded :class:`Trajectory`, with the certificate signals."""
        loop = self.loop
        rec = {k: np.array(v) for k, v in self._rec.items()}
        s = np.zeros_like(rec["dq"])
        tau_h = np.zeros_like(rec["dq"])
        s[1:] = rec["dq"][:-1] - rec["qr_dot"][1:]
        J = jacobian(rec["q"][:-1], theta_of(loop.scenario.arms)[None])
        tau_h[1:] = np.einsum("knji,knj->kni", J, rec["force"][1:])
        return Trajectory(
            t=np.array(self._t),
            xo0=loop.xo0.copy(),
            status=str(loop.status[0]),
            max_gap=loop.max_gap,
            scenario=loop.scenario,
            dxo=rec["xo"] - rec["x"],
            s=s,
            tau_h=tau_h,
            **rec,
        )
