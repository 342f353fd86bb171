"""All arms' embedded controllers as one vectorised state machine (Sec. III and IV).

Once per control period (zero-order hold; the controller states are integrated with forward
Euler at the control period ``dt``) :meth:`Controller.step` runs the kinematic loop shared by
every controller — the delayed consensus error, eq. 6 (``q_r'``), eq. 7 (observer), eq. 8
(``s*_o``), eq. 14 (kinematic adaptation) — and then the servo of the scenario's controller
(:data:`~consensus_env.control.registry.SERVOS`).  A controller without the kinematic loop (Remark
5's ``"joint_pd"``) owns the whole period instead and exchanges its own signal (the joint angles)
through the same delay buffers and link process (:meth:`Controller.exchange`).  The state arrays
and gains are the registry's declarations.

How ``q_r''`` is obtained (eq. 12-13 need it): analytically, by differentiating eq. 6,

    q_r'' = J_hat^{-1} (v' - J_hat' q_r'),   v = -sum_j w_ij [x_oi - x_oj(t - T_ij)] - alpha int s*_o,
    v' = -sum_j w_ij [x_oi' - x_oj'(t - T_ij)] - alpha s*_o,
    J_hat' xi = (dJ_hat/dq q') xi + Z(q, xi) theta_hat',

with the measured ``q'`` and the observer's own ``x_o'`` (eq. 7), exchanged with the same delays
as ``x_o``.  No task-space velocity is used (Remark 1).  Like ``x_oj(t - T_ij)``, the delayed
``x_oj'(t - T_ij)`` is 0 while ``t < T_ij``; the jump of the delayed signal at ``t = T_ij`` is not
differentiated (its impulse is not fed forward).

Network models other than the paper's (jitter, loss, switching, the held initial history; see
:mod:`consensus_env.network`) run through a :class:`~consensus_env.links.LinkProcess`: each
period it says which sample (send period) each in-edge holds and the active weights ``w_ij(k)``;
when a new sample arrives its value and rate are copied from the delay buffers into per-edge
held values, which the controller then uses until a newer one arrives (value and rate of the
same sample; before the first, the history's value and a zero rate).  The paper's network keeps
the original delay line (``hist[k - d_ij]``), and the general path reproduces it bit for bit
when the model degenerates to it (e.g. ``Jitter(T, T)``).

There is one readable implementation, :meth:`Controller.step_reference`, composed of the cited
pure functions of :mod:`consensus_env.control.laws`; the compiled kernel of
:mod:`consensus_env._kernels` (when numba is installed) computes the same equations arm by arm
and is checked against it in the tests.
"""

from __future__ import annotations

import numpy as np

from .. import _kernels
from ..links import LinkProcess
from ..model import det2, jacobian, kinematic_regressor
from .laws import (
    consensus_error,
    jacobian_rate_times,
    kinematic_adaptation,
    leakage,
    observer_rate,
    project,
    reference_acceleration,
    reference_velocity,
    sliding_star,
)
from .registry import SERVOS, state_arrays

__all__ = ["Controller"]


class Controller:
    """All arms' embedded controllers, as one vectorised state machine.

    Built from a :class:`~consensus_env.scenarios.Scenario` for ``copies`` independent copies
    of its network (a vector env's worlds): arms are indexed ``b * n + i``.  It reads only
    measured ``q, q', x`` and never the true theta or vartheta.
    """

    # The registry's state arrays and gains (control/registry.py) are attributes set from the
    # declarations in __init__ and reset_all; the ones this module and the kernels use by name
    # are declared here for the type checker.
    xo: np.ndarray
    int_s: np.ndarray
    int_dxo: np.ndarray
    theta_hat: np.ndarray
    xo_rate: np.ndarray
    qr_dot: np.ndarray
    int_sq: np.ndarray
    vartheta_hat: np.ndarray
    K: np.ndarray
    Gamma: np.ndarray
    Lambda: np.ndarray
    KP: np.ndarray
    KI: np.ndarray
    KD: np.ndarray

    def __init__(self, scenario, copies: int = 1):
        sc = scenario
        net = sc.network
        n, B = net.n, copies
        self.n, self.B, self.N = n, B, n * B
        self.servo = SERVOS[sc.controller]
        self.alpha, self.beta, self.lam = sc.alpha, sc.beta, sc.lam
        self.dt = sc.dt
        self.theta_bounds = sc.theta_bounds
        self.vartheta_bounds = sc.vartheta_bounds
        self.det_min = sc.det_min
        self.sigma, self.e_mod = sc.sigma, sc.e_mod
        self.robust = sc.sigma > 0 or sc.e_mod > 0
        self.torque_limit = sc.torque_limit
        self.elbow_limits, self.adaptation_stop_band = sc.elbow_limits, sc.adaptation_stop_band
        for g, value in sc.gain_values().items():  # every gain it holds, as an array (the kernel packs them)
            if g in sc.gains and (g in vars(self) or hasattr(type(self), g)):
                raise ValueError(f"gain {g!r} of controller {sc.controller!r} is the name of a Controller attribute")
            setattr(self, g, np.asarray(value))
        # a controller's own gain may not take the name of an attribute set below either
        own = {g: getattr(self, g) for g in sc.gains}
        self.links = None if net.is_paper else LinkProcess(net, B)
        self.history_initial = net.history == "initial"
        # padded neighbour tables (n, K) -> stacked for the copies with index offsets
        W, D = net.weights, net.delay_steps
        Kmax = max(1, int((W > 0).sum(axis=1).max()))
        nb = np.tile(np.arange(n)[:, None], (1, Kmax))
        w = np.zeros((n, Kmax))
        d = np.zeros((n, Kmax), dtype=np.int64)
        for i in range(n):
            js = np.flatnonzero(W[i] > 0)
            nb[i, : js.size], w[i, : js.size], d[i, : js.size] = js, W[i, js], D[i, js]
        offs = (np.arange(B) * n)[:, None, None]
        self.nb = (nb[None] + offs).reshape(self.N, Kmax)
        self.w = np.tile(w, (B, 1))
        self.d = np.tile(d, (B, 1))
        self.L = int(D.max()) + 1  # ring-buffer length
        if self.links is not None:  # neighbours of the union graph, weights of the active one
            self.nb, self.w = self.links.nb, self.links.w
            self.d = np.zeros_like(self.links.held)
            self.L = self.links.R
        # only what the controller may know: its initial estimates and the observer offset
        self.q0 = np.array(sc.q0)
        self.theta_hat0 = np.array(sc.theta_hat0)
        self.vartheta_hat0 = np.array(sc.vartheta_hat0)
        self.theta_nominal = np.tile(self.theta_hat0, (B, 1))
        self.vartheta_nominal = np.tile(self.vartheta_hat0, (B, 1))
        self._obs_offset = float(sc.obs_offset)
        clash = sorted(g for g, v in own.items() if vars(self)[g] is not v)
        if clash:
            raise ValueError(f"gain {clash[0]!r} of controller {sc.controller!r} is the name of a Controller attribute")
        self.reset_all()

    # --- state ----------------------------------------------------------------------------------
    def reset_all(self) -> None:
        N = self.N
        self._states = state_arrays()  # the registry's declarations (kinematic loop and servos)
        self.k = np.zeros(self.B, dtype=np.int64)
        for st in self._states:
            init = np.zeros(st.width) if st.initial is None else getattr(self, st.initial)
            setattr(self, st.name, np.tile(init, (self.B, 1)) if init.ndim == 2 else np.zeros((N, st.width)) + init)
        self.hist = np.zeros((self.L, N, 2))  # history of the exchanged signal (x_o; q for joint_pd)
        self.hist_rate = np.zeros((self.L, N, 2))  # x_o' history
        self.det = np.ones(N)
        Kn = self.nb.shape[1]
        self.held_x = np.zeros((N, Kn, 2))  # per edge: value and rate of the held sample
        self.held_rate = np.zeros((N, Kn, 2))
        self.xo_init = np.zeros((N, 2))  # x_o(0), the "initial" history

    def reset_copy(self, b: int, x0: np.ndarray) -> None:
        """Reset copy ``b`` (its arms' states) with ``x_o(0) = x0 + obs_offset``."""
        sl = slice(b * self.n, (b + 1) * self.n)
        self.k[b] = 0
        for st in self._states:
            getattr(self, st.name)[sl] = self._reset_value(st)
        self.hist[:, sl] = 0.0
        self.hist_rate[:, sl] = 0.0
        self.xo[sl] = x0 + self._obs_offset
        self.det[sl] = 1.0
        if self.links is not None:
            self.links.reset_copy(b)
            self.held_x[sl] = 0.0
            self.held_rate[sl] = 0.0
            self.xo_init[sl] = self.xo[sl]
        self.servo.reset(self, sl, x0)

    def seed_links(self, b: int, rng: np.random.Generator) -> None:
        """Copy ``b``'s link process draws from a generator spawned from ``rng`` (see
        :meth:`consensus_env.links.LinkProcess.reseed`); nothing for a network without randomness."""
        if self.links is not None and self.links.net.is_random:
            self.links.reseed(b, rng)

    def snapshot(self, b: int) -> dict:
        """Copy ``b``'s controller state (integrators, estimates, delay buffers, period count)."""
        sl = slice(b * self.n, (b + 1) * self.n)
        snap = {st.name: getattr(self, st.name)[sl].copy() for st in self._states}
        snap["det"] = self.det[sl].copy()
        snap["hist"], snap["hist_rate"] = self.hist[:, sl].copy(), self.hist_rate[:, sl].copy()
        snap["k"] = int(self.k[b])
        if self.links is not None:
            snap["links"] = self.links.snapshot(b)
            snap["held_x"], snap["held_rate"] = self.held_x[sl].copy(), self.held_rate[sl].copy()
            snap["xo_init"] = self.xo_init[sl].copy()
        return snap

    def _reset_value(self, st):
        """What the state ``st`` is reset to: its declared initial attribute, or 0."""
        return 0.0 if st.initial is None else getattr(self, st.initial)

    def restore(self, b: int, snap: dict) -> None:
        """Put a :meth:`snapshot` back into copy ``b``.  A state the snapshot lacks (that of a
        controller registered after it was taken) takes its reset value."""
        sl = slice(b * self.n, (b + 1) * self.n)
        for st in self._states:
            getattr(self, st.name)[sl] = snap[st.name] if st.name in snap else self._reset_value(st)
        self.det[sl] = snap["det"]
        self.hist[:, sl], self.hist_rate[:, sl] = snap["hist"], snap["hist_rate"]
        self.k[b] = snap["k"]
        if self.links is not None:
            self.links.restore(b, snap["links"])
            self.held_x[sl], self.held_rate[sl] = snap["held_x"], snap["held_rate"]
            self.xo_init[sl] = snap["xo_init"]

    def finite(self) -> np.ndarray:
        """Per copy: whether every controller state (observers, integrators, estimates) is finite."""
        names = [st.name for st in self._states if st.checked]
        with np.errstate(over="ignore", invalid="ignore"):
            total = sum(float(getattr(self, name).sum()) for name in names)
        if np.isfinite(total):  # the common case, decided by one sum per state (inf - inf is NaN too)
            return np.ones(self.B, dtype=bool)
        ok = np.ones(self.N, dtype=bool)
        for name in names:
            ok &= np.isfinite(getattr(self, name)).all(axis=1)
        return ok.reshape(self.B, self.n).all(axis=1)

    def exchange(self, signal: np.ndarray) -> np.ndarray:
        """This period's network exchange: send every arm's ``signal`` (N, 2) (x_o for the
        paper's controllers) into the delay buffer and return the neighbours' delayed values
        ``signal_j(t - T_ij)`` (N, K, 2) as the network model delivers them (before an edge's
        first sample: 0, or the initial value ``xo_init`` under the "initial" history).  Advances
        the link process, if any, to this period."""
        self.hist[np.repeat(self.k % self.L, self.n), np.arange(self.N)] = signal
        links = self.links
        if links is None:
            return self._delayed(self.hist, np.repeat(self.k, self.n))
        links.advance(self.k)
        fr = links.fresh
        self.held_x[fr] = self.hist[links.held[fr] % self.L, self.nb[fr]]
        before = self.xo_init[self.nb] if self.history_initial else None
        return self._held(self.held_x, before)

    def _delayed(self, buf: np.ndarray, k_arm: np.ndarray) -> np.ndarray:
        """Delayed neighbour values ``buf_j(t - T_ij)``, 0 while ``t < T_ij``: (N, K, 2)."""
        steps = k_arm[:, None] - self.d
        out = buf[steps % self.L, self.nb]
        out[steps < 0] = 0.0
        return out

    def _held(self, held: np.ndarray, before: np.ndarray | None) -> np.ndarray:
        """The held neighbour samples (N, K, 2); ``before`` (N, K, 2) or None (zeros) where none
        has arrived yet."""
        assert self.links is not None  # only a link process holds samples
        none = self.links.held < 0
        if not none.any():
            return held
        return np.where(none[..., None], 0.0 if before is None else before, held)

    # --- one control period ----------------------------------------------------------------------
    def step(self, q: np.ndarray, dq: np.ndarray, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Compute the joint torques for measured ``q, q', x`` (N, 2) and advance the controller
        states by one period.  Returns ``(tau, det_J_hat)``.

        Runs the compiled kernel when numba is available and the servo has one (see
        :mod:`consensus_env._kernels`), else :meth:`step_reference`."""
        held = self.hold_estimates(q)
        if _kernels.AVAILABLE and self.servo.kernel_mode is not None:
            out = self.step_compiled(q, dq, x)
        else:
            out = self.step_reference(q, dq, x)
        self.release_estimates(held)
        return out

    def hold_estimates(self, q: np.ndarray):
        """Stop-aware adaptation (``Scenario.adaptation_stop_band``): the arms whose measured elbow
        angle in ``q`` (N, 2) lies within the band of an elbow stop, with their estimates
        ``theta_hat`` and ``vartheta_hat`` (eq. 14, 13) before the period, or None (no band, or no
        arm near a stop).  :meth:`release_estimates` puts them back after the period, so that an
        arm pressed against a stop (where it cannot follow its reference and the adaptation
        drifts toward its boxes) keeps what it had learnt while it could move."""
        band = self.adaptation_stop_band
        if band is None:
            return None
        lo, hi = self.elbow_limits
        rows = np.flatnonzero((q[:, 1] >= hi - band) | (q[:, 1] <= lo + band))
        if not rows.size:
            return None
        return rows, self.theta_hat[rows].copy(), self.vartheta_hat[rows].copy()

    def release_estimates(self, held) -> None:
        """Undo this period's adaptation of the arms :meth:`hold_estimates` held (None: nothing)."""
        if held is not None:
            rows, theta, vartheta = held
            self.theta_hat[rows] = theta
            self.vartheta_hat[rows] = vartheta

    def step_compiled(self, q, dq, x):
        """The compiled fast path of :meth:`step` (same equations as :meth:`step_reference`)."""
        _kernels.controller_kernel(*self.kernel_args(q, dq, x))
        return self.kernel_done()

    def kernel_args(self, q, dq, x) -> tuple:
        """The arguments of one call of the compiled kernel for measured ``q, q', x`` (the link
        process, if any, advanced to this period); after the call, :meth:`kernel_done`."""
        if not hasattr(self, "_kpar"):
            self._kpar = _kernels.controller_parameters(self)
            self._ktau = np.zeros((self.N, 2))
            self._kdet = np.zeros(self.N)
            if self.links is None:
                self._kheld = np.zeros((1, 1), dtype=np.int64)
                self._kfresh = np.zeros((1, 1), dtype=np.bool_)
        general = self.links is not None
        if self.links is not None:
            self.links.advance(self.k)
            held, fresh = self.links.held, self.links.fresh
        else:
            held, fresh = self._kheld, self._kfresh
        return (
            np.ascontiguousarray(q),
            np.ascontiguousarray(dq),
            np.ascontiguousarray(x),
            self.k,
            self.n,
            self.L,
            self.servo.kernel_mode,
            self.nb,
            self.w,
            self.d,
            self._kpar,
            self.theta_nominal,
            self.vartheta_nominal,
            self.xo,
            self.int_s,
            self.int_dxo,
            self.int_sq,
            self.theta_hat,
            self.vartheta_hat,
            self.hist,
            self.hist_rate,
            self.xo_rate,
            self.qr_dot,
            self._ktau,
            self._kdet,
            general,
            self.history_initial,
            held,
            fresh,
            self.held_x,
            self.held_rate,
            self.xo_init,
        )

    def kernel_done(self) -> tuple[np.ndarray, np.ndarray]:
        """The bookkeeping after a call of the compiled kernel; returns ``(tau, det_J_hat)``."""
        self.det = self._kdet
        self.k += 1
        return self._ktau, self._kdet

    def step_reference(self, q: np.ndarray, dq: np.ndarray, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """One control period written with the cited pure functions, one equation per call."""
        if not self.servo.kinematic_loop:  # a controller that owns the whole period
            return self.servo.step(self, q, dq, x)
        xo_d = self.exchange(self.xo)
        e = consensus_error(self.xo, xo_d, self.w)
        J_hat = jacobian(q, self.theta_hat)
        det = det2(J_hat)
        self.det = det
        safe = np.where(np.abs(det) >= self.det_min, det, np.where(det < 0, -self.det_min, self.det_min))
        qr_dot, v = reference_velocity(J_hat, e, self.int_s, self.alpha, safe)  # eq. 6
        dxo = self.xo - x
        xo_rate = observer_rate(v, dxo, self.int_dxo, self.beta, self.lam)  # eq. 7
        s_star = sliding_star(xo_rate, e)  # eq. 8
        Z = kinematic_regressor(q, qr_dot)
        theta_rate = kinematic_adaptation(Z, dxo, self.Lambda)  # eq. 14
        if self.robust:
            theta_rate = theta_rate + leakage(
                self.theta_hat, self.theta_nominal, self.Lambda, self.sigma, self.e_mod, np.linalg.norm(dxo, axis=-1)
            )
        s = dq - qr_dot
        qr_ddot = None
        if self.servo.needs_reference_acceleration:
            links = self.links
            self.hist_rate[np.repeat(self.k % self.L, self.n), np.arange(self.N)] = xo_rate
            if links is None:
                rate_d = self._delayed(self.hist_rate, np.repeat(self.k, self.n))
            else:
                fr = links.fresh
                self.held_rate[fr] = self.hist_rate[links.held[fr] % self.L, self.nb[fr]]
                rate_d = self._held(self.held_rate, None)
            de = consensus_error(xo_rate, rate_d, self.w)
            dv = -de - self.alpha * s_star
            Jdot_qr = jacobian_rate_times(q, dq, self.theta_hat, theta_rate, qr_dot)
            qr_ddot = reference_acceleration(J_hat, safe, dv, Jdot_qr)
        tau = self.servo.torque(self, q, dq, s, qr_dot, qr_ddot)  # eq. 12-13 or PI
        # forward-Euler integration of the kinematic loop's states (zero-order hold)
        dt = self.dt
        self.xo += dt * xo_rate
        self.int_s += dt * s_star
        self.int_dxo += dt * dxo
        self.theta_hat[:] = project(self.theta_hat + dt * theta_rate, self.theta_bounds)
        self.xo_rate = xo_rate
        self.qr_dot = qr_dot
        self.k += 1
        return tau, det
