"""The paper's embedded controller, vectorised over arms (Sec. III and IV).

Small pure functions implement the equations and use the paper's symbols; :class:`Controller`
holds the integral states and runs them once per control period (zero-order hold, forward-Euler
integration of the controller states at the control period ``dt``).

How ``q_r''`` is obtained (eq. 12-13 need it): analytically, by differentiating eq. 6,

    q_r'' = J_hat^{-1} (v' - J_hat' q_r'),   v = -sum_j w_ij [x_oi - x_oj(t - T_ij)] - alpha int s*_o,
    v' = -sum_j w_ij [x_oi' - x_oj'(t - T_ij)] - alpha s*_o,
    J_hat' xi = (dJ_hat/dq q') xi + Z(q, xi) theta_hat',

with the measured ``q'`` and the observer's own ``x_o'`` (eq. 7), exchanged with the same delays
as ``x_o``.  No task-space velocity is used (Remark 1).  Like ``x_oj(t - T_ij)``, the delayed
``x_oj'(t - T_ij)`` is 0 while ``t < T_ij``; the jump of the delayed signal at ``t = T_ij`` is not
differentiated (its impulse is not fed forward).
"""

from __future__ import annotations

import numpy as np

from . import _kernels
from .model import det2, dynamic_regressor, jacobian, kinematic_regressor, solve2

__all__ = [
    "consensus_error",
    "reference_velocity",
    "observer_rate",
    "sliding_star",
    "jacobian_rate_times",
    "reference_acceleration",
    "torque_law",
    "dynamic_adaptation",
    "kinematic_adaptation",
    "pi_servo",
    "project_theta",
    "Controller",
]


def consensus_error(xo: np.ndarray, xo_delayed: np.ndarray, w: np.ndarray) -> np.ndarray:
    """``sum_j w_ij [x_oi - x_oj(t - T_ij)]`` (eq. 6-8) from padded neighbour tables.

    ``xo`` (N, 2); ``xo_delayed`` (N, K, 2) the delayed neighbour values; ``w`` (N, K) weights (0
    in padding slots).  Summed slot by slot, so each arm's result is independent of the batch.
    """
    e = np.zeros_like(xo)
    for k in range(w.shape[1]):
        e += w[:, k, None] * (xo - xo_delayed[:, k])
    return e


def reference_velocity(J_hat: np.ndarray, e: np.ndarray, int_s: np.ndarray, alpha: float,
                       det: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Eq. 6: ``q_r' = J_hat^{-1} {-e - alpha int s*_o}``. Returns ``(q_r', v)``."""
    v = -e - alpha * int_s
    return solve2(J_hat, v, det), v


def observer_rate(v: np.ndarray, dxo: np.ndarray, int_dxo: np.ndarray, beta: float, lam: float) -> np.ndarray:
    """Eq. 7: ``x_o' = J_hat q_r' - beta (x_o - x) - lambda int (x_o - x)`` with ``J_hat q_r' = v``."""
    return v - beta * dxo - lam * int_dxo


def sliding_star(xo_rate: np.ndarray, e: np.ndarray) -> np.ndarray:
    """Eq. 8: ``s*_o = x_o' + sum_j w_ij [x_oi - x_oj(t - T_ij)]``."""
    return xo_rate + e


def jacobian_rate_times(q: np.ndarray, dq: np.ndarray, theta_hat: np.ndarray, theta_hat_rate: np.ndarray,
                        xi: np.ndarray) -> np.ndarray:
    """``J_hat'(q, theta_hat) xi`` for a fixed vector ``xi``: the q-part plus ``Z(q, xi) theta_hat'``."""
    q1, q12 = q[..., 0], q[..., 0] + q[..., 1]
    dq1, dq12 = dq[..., 0], dq[..., 0] + dq[..., 1]
    l1, l2 = theta_hat[..., 0], theta_hat[..., 1]
    xi1, xi12 = xi[..., 0], xi[..., 0] + xi[..., 1]
    a = l1 * xi1 * dq1
    b = l2 * xi12 * dq12
    by_q = np.stack([-a * np.cos(q1) - b * np.cos(q12), -a * np.sin(q1) - b * np.sin(q12)], axis=-1)
    Z = kinematic_regressor(q, xi)
    return by_q + np.einsum("...ij,...j->...i", Z, theta_hat_rate)


def reference_acceleration(J_hat: np.ndarray, det: np.ndarray, dv: np.ndarray, Jdot_qr: np.ndarray) -> np.ndarray:
    """``q_r'' = J_hat^{-1} (v' - J_hat' q_r')`` (derivative of eq. 6)."""
    return solve2(J_hat, dv - Jdot_qr, det)


def torque_law(s: np.ndarray, Y: np.ndarray, vartheta_hat: np.ndarray, K) -> np.ndarray:
    """Eq. 12: ``tau = -K s + Y(q, q', q_r', q_r'') vartheta_hat``."""
    return -np.asarray(K) * s + np.einsum("...ij,...j->...i", Y, vartheta_hat)


def dynamic_adaptation(Y: np.ndarray, s: np.ndarray, Gamma) -> np.ndarray:
    """Eq. 13: ``vartheta_hat' = -Gamma Y^T s``."""
    return -np.asarray(Gamma) * np.einsum("...ij,...i->...j", Y, s)


def kinematic_adaptation(Z: np.ndarray, dxo: np.ndarray, Lambda) -> np.ndarray:
    """Eq. 14: ``theta_hat' = -Lambda Z^T(q, q_r') (x_o - x)``."""
    return -np.asarray(Lambda) * np.einsum("...ij,...i->...j", Z, dxo)


def pi_servo(s: np.ndarray, int_s: np.ndarray, KP, KI) -> np.ndarray:
    """Sec. IV/V-C embedded joint-velocity servo: ``tau = -KP s - KI int s`` with ``s = q' - q_r'``."""
    return -np.asarray(KP) * s - np.asarray(KI) * int_s


def project_theta(theta_hat: np.ndarray, bounds: tuple[float, float]) -> np.ndarray:
    """Parameter projection onto the box ``bounds`` (Remark 2): keeps l1_hat, l2_hat > 0 so that
    ``det J_hat = l1_hat l2_hat sin q2`` vanishes only at the arm's own singular configurations."""
    return np.clip(theta_hat, bounds[0], bounds[1])


class Controller:
    """All arms' embedded controllers, as one vectorised state machine.

    Built from a :class:`~consensus_env.scenarios.Scenario` for ``copies`` independent copies
    of its network (a vector env's worlds): arms are indexed ``b * n + i``.  It reads only
    measured ``q, q', x`` and never the true theta or vartheta.
    """

    def __init__(self, scenario, copies: int = 1):
        sc = scenario
        net = sc.network
        n, B = net.n, copies
        self.n, self.B, self.N = n, B, n * B
        self.dynamic = sc.controller == "dynamic"
        self.alpha, self.beta, self.lam = sc.alpha, sc.beta, sc.lam
        self.dt = sc.dt
        self.theta_bounds = sc.theta_bounds
        self.det_min = sc.det_min
        self.K, self.Gamma, self.Lambda, self.KP, self.KI = (np.asarray(getattr(sc, g)) for g in
                                                               ("K", "Gamma", "Lambda", "KP", "KI"))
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
        # only what the controller may know: its initial estimates and the observer offset
        self._theta_hat0 = np.array(sc.theta_hat0)
        self._vartheta_hat0 = np.array(sc.vartheta_hat0)
        self._obs_offset = float(sc.obs_offset)
        self.reset_all()

    # --- state ---------------------------------------------------------------------------------
    def reset_all(self) -> None:
        N = self.N
        self.k = np.zeros(self.B, dtype=np.int64)
        self.xo = np.zeros((N, 2))
        self.int_s = np.zeros((N, 2))      # int s*_o
        self.int_dxo = np.zeros((N, 2))    # int (x_o - x)
        self.int_sq = np.zeros((N, 2))     # PI servo's int s
        self.theta_hat = np.tile(self._theta_hat0, (self.B, 1))
        self.vartheta_hat = np.tile(self._vartheta_hat0, (self.B, 1))
        self.hist = np.zeros((self.L, N, 2))       # x_o history
        self.hist_rate = np.zeros((self.L, N, 2))  # x_o' history
        self.xo_rate = np.zeros((N, 2))
        self.qr_dot = np.zeros((N, 2))
        self.det = np.ones(N)

    def reset_copy(self, b: int, x0: np.ndarray) -> None:
        """Reset copy ``b`` (its arms' states) with ``x_o(0) = x0 + obs_offset``."""
        sl = slice(b * self.n, (b + 1) * self.n)
        self.k[b] = 0
        for a in (self.int_s, self.int_dxo, self.int_sq, self.xo_rate, self.qr_dot):
            a[sl] = 0.0
        self.hist[:, sl] = 0.0
        self.hist_rate[:, sl] = 0.0
        self.theta_hat[sl] = self._theta_hat0
        self.vartheta_hat[sl] = self._vartheta_hat0
        self.xo[sl] = x0 + self._obs_offset
        self.det[sl] = 1.0

    _STATE = ("xo", "int_s", "int_dxo", "int_sq", "theta_hat", "vartheta_hat", "xo_rate", "qr_dot", "det")

    def snapshot(self, b: int) -> dict:
        """Copy ``b``'s controller state (integrators, estimates, delay buffers, period count)."""
        sl = slice(b * self.n, (b + 1) * self.n)
        snap = {name: getattr(self, name)[sl].copy() for name in self._STATE}
        snap["hist"], snap["hist_rate"] = self.hist[:, sl].copy(), self.hist_rate[:, sl].copy()
        snap["k"] = int(self.k[b])
        return snap

    def restore(self, b: int, snap: dict) -> None:
        """Put a :meth:`snapshot` back into copy ``b``."""
        sl = slice(b * self.n, (b + 1) * self.n)
        for name in self._STATE:
            getattr(self, name)[sl] = snap[name]
        self.hist[:, sl], self.hist_rate[:, sl] = snap["hist"], snap["hist_rate"]
        self.k[b] = snap["k"]

    def _delayed(self, buf: np.ndarray, k_arm: np.ndarray) -> np.ndarray:
        """Delayed neighbour values ``buf_j(t - T_ij)``, 0 while ``t < T_ij``: (N, K, 2)."""
        steps = k_arm[:, None] - self.d
        out = buf[steps % self.L, self.nb]
        out[steps < 0] = 0.0
        return out

    # --- one control period ----------------------------------------------------------------------
    def _work(self):
        N = self.N
        z = lambda *shape: np.zeros(shape)  # noqa: E731
        self._ang = z(N, 3)          # q1, q1 + q2, q2
        self._S, self._C = z(N, 3), z(N, 3)
        self._Adj = z(N, 2, 2)       # J_hat^{-1}
        self._deg = self.w.sum(axis=1, keepdims=True)
        self._dmax = int(self.d.max())
        self._arange = np.arange(N)

    def step(self, q: np.ndarray, dq: np.ndarray, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Compute the joint torques for measured ``q, q', x`` (N, 2) and advance the controller
        states by one period.  Returns ``(tau, det_J_hat)``.

        Runs the compiled kernel when numba is available (see :mod:`consensus_env._kernels`),
        else :meth:`step_numpy`; both compute the equations of :meth:`step_reference`."""
        if _kernels.AVAILABLE:
            return self.step_numba(q, dq, x)
        return self.step_numpy(q, dq, x)

    def step_numba(self, q, dq, x):
        """The compiled fast path of :meth:`step`."""
        if not hasattr(self, "_kargs"):
            diag = lambda g, m: np.ascontiguousarray(np.broadcast_to(np.asarray(g, float), (m,)))  # noqa: E731
            self._kargs = (diag(self.K, 2), diag(self.Gamma, 3), diag(self.Lambda, 2), diag(self.KP, 2),
                           diag(self.KI, 2))
            self._ktau = np.zeros((self.N, 2))
            self._kdet = np.zeros(self.N)
        K, Gamma, Lambda, KP, KI = self._kargs
        tau, det = self._ktau, self._kdet
        _kernels.controller_kernel(
            np.ascontiguousarray(q), np.ascontiguousarray(dq), np.ascontiguousarray(x), self.k, self.n, self.L,
            self.nb, self.w, self.d, self.dynamic, self.alpha, self.beta, self.lam, K, Gamma, Lambda, KP, KI,
            self.dt, self.det_min, self.theta_bounds[0], self.theta_bounds[1], self.xo, self.int_s, self.int_dxo,
            self.int_sq, self.theta_hat, self.vartheta_hat, self.hist, self.hist_rate, self.xo_rate, self.qr_dot,
            tau, det)
        self.det = det
        self.k += 1
        return tau, det

    def step_numpy(self, q: np.ndarray, dq: np.ndarray, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The numpy implementation of :meth:`step`: the equations of :meth:`step_reference`,
        fused into few numpy calls on preallocated arrays (the 2x2 algebra written out)."""
        if not hasattr(self, "_ang"):
            self._work()
        dt, alpha = self.dt, self.alpha
        ang, S, C = self._ang, self._S, self._C
        ang[:, 0] = q[:, 0]
        np.add(q[:, 0], q[:, 1], out=ang[:, 1])
        ang[:, 2] = q[:, 1]
        np.sin(ang, out=S)
        np.cos(ang, out=C)
        S2, C2 = S[:, :2], C[:, :2]
        th = self.theta_hat
        A = th * S2                      # (l1 s1, l2 s12)
        Cc = th * C2                     # (l1 c1, l2 c12)
        # J_hat = [[-(A0 + A1), -A1], [Cc0 + Cc1, Cc1]];  det J_hat = l1 l2 sin q2
        det = th[:, 0] * th[:, 1] * S[:, 2]
        self.det = det
        small = np.abs(det) < self.det_min
        safe = np.where(small, np.where(det < 0, -self.det_min, self.det_min), det) if small.any() else det
        Adj = self._Adj
        Adj[:, 0, 0] = Cc[:, 1]
        Adj[:, 0, 1] = A[:, 1]
        np.add(Cc[:, 0], Cc[:, 1], out=Adj[:, 1, 0])
        np.add(A[:, 0], A[:, 1], out=Adj[:, 1, 1])
        Adj[:, 1] *= -1.0
        Adj /= safe[:, None, None]
        # network terms with delayed observer states (0 while t < T_ij)
        B, n = self.B, self.n
        slot = self.k % self.L
        if B == 1:
            self.hist[slot[0]] = self.xo
        else:
            self.hist[np.repeat(slot, n), self._arange] = self.xo
        k_arm = self.k[0] if B == 1 else np.repeat(self.k, n)[:, None]
        steps = k_arm - self.d
        rows = steps % self.L
        young = bool(self.k.min() < self._dmax)
        xo_d = self.hist[rows, self.nb]
        if young:
            xo_d[steps < 0] = 0.0
        w3 = self.w[:, :, None]
        e = self._deg * self.xo - (w3 * xo_d).sum(axis=1)                        # eq. 6-8
        v = -e - alpha * self.int_s
        qr = (Adj * v[:, None, :]).sum(axis=2)                                    # eq. 6
        dxo = self.xo - x
        xo_rate = v - self.beta * dxo - self.lam * self.int_dxo                  # eq. 7
        s_star = xo_rate + e                                                      # eq. 8
        r = np.empty_like(qr)                                                     # (qr1, qr1 + qr2)
        r[:, 0] = qr[:, 0]
        np.add(qr[:, 0], qr[:, 1], out=r[:, 1])
        theta_rate = (C2 * dxo[:, 1:2] - S2 * dxo[:, 0:1]) * r * (-self.Lambda)  # eq. 14
        s = dq - qr
        if self.dynamic:
            if B == 1:
                self.hist_rate[slot[0]] = xo_rate
            else:
                self.hist_rate[np.repeat(slot, n), self._arange] = xo_rate
            rate_d = self.hist_rate[rows, self.nb]
            if young:
                rate_d[steps < 0] = 0.0
            de = self._deg * xo_rate - (w3 * rate_d).sum(axis=1)
            dv = -de - alpha * s_star
            dang = np.empty_like(dq)
            dang[:, 0] = dq[:, 0]
            np.add(dq[:, 0], dq[:, 1], out=dang[:, 1])
            ab = th * r * dang                                                    # (l1 qr1 dq1, l2 qr12 dq12)
            rt = r * theta_rate
            Jdot_qr = np.empty_like(qr)
            np.sum(ab * C2 + S2 * rt, axis=1, out=Jdot_qr[:, 0])
            np.sum(C2 * rt - ab * S2, axis=1, out=Jdot_qr[:, 1])
            Jdot_qr[:, 0] *= -1.0
            qr_dd = (Adj * (dv - Jdot_qr)[:, None, :]).sum(axis=2)                # q_r''
            # dynamic regressor Y(q, q', q_r', q_r'') of Property 4, written out
            c2, s2 = C[:, 2], S[:, 2]
            z1, z2 = qr[:, 0], qr[:, 1]
            dz1, dz2 = qr_dd[:, 0], qr_dd[:, 1]
            y12 = c2 * (2.0 * dz1 + dz2) - s2 * (dq[:, 1] * z1 + dang[:, 1] * z2)
            y22 = c2 * dz1 + s2 * dq[:, 0] * z1
            y23 = dz1 + dz2
            a = self.vartheta_hat
            K = self.K
            tau = np.empty_like(qr)
            np.multiply(s, -K, out=tau)
            tau[:, 0] += dz1 * a[:, 0] + y12 * a[:, 1] + dz2 * a[:, 2]           # eq. 12
            tau[:, 1] += y22 * a[:, 1] + y23 * a[:, 2]
            s1, s2_ = s[:, 0], s[:, 1]
            g = np.empty_like(a)                                                   # Y^T s
            np.multiply(dz1, s1, out=g[:, 0])
            g[:, 1] = y12 * s1 + y22 * s2_
            g[:, 2] = dz2 * s1 + y23 * s2_
            g *= -dt * self.Gamma                                                  # eq. 13
            a += g
        else:
            tau = -self.KP * s - self.KI * self.int_sq                             # PI servo
            self.int_sq += dt * s
        # forward-Euler integration of the controller states (zero-order hold)
        self.xo += dt * xo_rate
        self.int_s += dt * s_star
        self.int_dxo += dt * dxo
        th += dt * theta_rate
        np.clip(th, self.theta_bounds[0], self.theta_bounds[1], out=th)
        self.xo_rate = xo_rate
        self.qr_dot = qr
        self.k += 1
        return tau, det

    # --- one control period ----------------------------------------------------------------------
    def step_reference(self, q: np.ndarray, dq: np.ndarray, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The reference implementation of :meth:`step`, written with the small pure functions
        above, one equation per call.  :meth:`step` computes the same numbers fused for speed;
        the tests compare the two."""
        k_arm = np.repeat(self.k, self.n)
        slot = self.k % self.L
        rows = np.repeat(slot, self.n)
        idx = np.arange(self.N)
        self.hist[rows, idx] = self.xo
        xo_d = self._delayed(self.hist, k_arm)
        e = consensus_error(self.xo, xo_d, self.w)
        J_hat = jacobian(q, self.theta_hat)
        det = det2(J_hat)
        self.det = det
        safe = np.where(np.abs(det) >= self.det_min, det, np.where(det < 0, -self.det_min, self.det_min))
        qr_dot, v = reference_velocity(J_hat, e, self.int_s, self.alpha, safe)
        dxo = self.xo - x
        xo_rate = observer_rate(v, dxo, self.int_dxo, self.beta, self.lam)
        s_star = sliding_star(xo_rate, e)
        Z = kinematic_regressor(q, qr_dot)
        theta_rate = kinematic_adaptation(Z, dxo, self.Lambda)
        s = dq - qr_dot
        if self.dynamic:
            self.hist_rate[rows, idx] = xo_rate
            rate_d = self._delayed(self.hist_rate, k_arm)
            de = consensus_error(xo_rate, rate_d, self.w)
            dv = -de - self.alpha * s_star
            Jdot_qr = jacobian_rate_times(q, dq, self.theta_hat, theta_rate, qr_dot)
            qr_ddot = reference_acceleration(J_hat, safe, dv, Jdot_qr)
            Y = dynamic_regressor(q, dq, qr_dot, qr_ddot)
            tau = torque_law(s, Y, self.vartheta_hat, self.K)
            self.vartheta_hat += self.dt * dynamic_adaptation(Y, s, self.Gamma)
        else:
            tau = pi_servo(s, self.int_sq, self.KP, self.KI)
            self.int_sq += self.dt * s
        # forward-Euler integration of the controller states (zero-order hold)
        dt = self.dt
        self.xo += dt * xo_rate
        self.int_s += dt * s_star
        self.int_dxo += dt * dxo
        self.theta_hat[:] = project_theta(self.theta_hat + dt * theta_rate, self.theta_bounds)
        self.xo_rate = xo_rate
        self.qr_dot = qr_dot
        self.k += 1
        return tau, det
