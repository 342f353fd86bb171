"""The controller's equations (paper eq. 6-8, 12-14, Sec. IV) and the controller's state.

The pure functions are checked against the equations written out here; the state machine is
checked against relations that its discrete (forward-Euler, zero-order-hold) update satisfies
exactly, up to floating-point rounding.
"""

import dataclasses

import numpy as np
import pytest
from numpy.testing import assert_allclose

import consensus_env as ce
from consensus_env import control as c
from consensus_env.control import Controller
from consensus_env.model import ArmParams, dynamic_regressor, jacobian, kinematic_regressor, theta_of, vartheta_of

N = 50


def mv(A, x):
    return np.einsum("...ij,...j->...i", A, x)


def well_conditioned(rng, k=N):
    """Joint angles with |sin q2| > 0.3 and estimates in [1, 3] m, so J_hat is invertible."""
    q = np.stack([rng.uniform(-np.pi, np.pi, k), rng.choice([-1, 1], k) * rng.uniform(0.4, 2.7, k)], 1)
    th = rng.uniform(1.0, 3.0, (k, 2))
    return q, th


# --- pure functions ---------------------------------------------------------------------------


def test_consensus_error_against_sum(rng):
    xo = rng.normal(size=(4, 2))
    xd = rng.normal(size=(4, 3, 2))
    w = rng.uniform(0, 1, (4, 3))
    w[2, 1:] = 0.0  # padding slots
    expected = np.array([sum(w[i, k] * (xo[i] - xd[i, k]) for k in range(3)) for i in range(4)])
    assert_allclose(c.consensus_error(xo, xd, w), expected, atol=1e-14)


def test_reference_velocity_eq6(rng):
    q, th = well_conditioned(rng)
    J = jacobian(q, th)
    e, int_s = rng.normal(size=(N, 2)), rng.normal(size=(N, 2))
    qr, v = c.reference_velocity(J, e, int_s, 3.0)
    assert_allclose(v, -e - 3.0 * int_s, atol=1e-14)
    assert_allclose(mv(J, qr), v, atol=1e-10)  # J_hat q_r' = v
    assert_allclose(qr, np.linalg.solve(J, v[..., None])[..., 0], rtol=1e-9, atol=1e-10)


def test_observer_rate_and_sliding_star_eq7_eq8(rng):
    v, dxo, idxo, e = (rng.normal(size=(N, 2)) for _ in range(4))
    beta, lam = 10.0, 25.0
    xo_rate = c.observer_rate(v, dxo, idxo, beta, lam)
    assert_allclose(xo_rate, v - beta * dxo - lam * idxo, atol=1e-13)
    assert_allclose(c.sliding_star(xo_rate, e), xo_rate + e, atol=0)


def test_observer_relation_a2_algebra(rng):
    """With v = -e - alpha int s*: s* = -alpha int s* - beta dxo - lambda int dxo (eq. a2)."""
    q, th = well_conditioned(rng)
    e, int_s, dxo, idxo = (rng.normal(size=(N, 2)) for _ in range(4))
    alpha, beta, lam = 2.0, 10.0, 25.0
    _, v = c.reference_velocity(jacobian(q, th), e, int_s, alpha)
    s_star = c.sliding_star(c.observer_rate(v, dxo, idxo, beta, lam), e)
    assert_allclose(beta * dxo + lam * idxo, -(s_star + alpha * int_s), atol=1e-12)


def smooth_path(rng):
    """q(t), theta_hat(t) and their first derivatives for a batch of arms."""
    q0, th0 = well_conditioned(rng)
    a, b, w = rng.normal(size=(N, 2)), rng.normal(size=(N, 2)), rng.uniform(0.5, 2, (N, 2))
    cth, dth = rng.normal(0, 0.3, (N, 2)), rng.uniform(0.5, 2, (N, 2))
    q = lambda t: q0 + a * t + 0.3 * np.sin(w * t) * b  # noqa: E731
    dq = lambda t: a + 0.3 * w * np.cos(w * t) * b  # noqa: E731
    th = lambda t: th0 + cth * np.sin(dth * t)  # noqa: E731
    dth_ = lambda t: cth * dth * np.cos(dth * t)  # noqa: E731
    return q, dq, th, dth_


def test_jacobian_rate_times_against_finite_difference(rng):
    q, dq, th, dth = smooth_path(rng)
    xi = rng.normal(size=(N, 2))
    h = 1e-6
    for t in (0.0, 0.37, 1.9):
        fd = (mv(jacobian(q(t + h), th(t + h)), xi) - mv(jacobian(q(t - h), th(t - h)), xi)) / (2 * h)
        got = c.jacobian_rate_times(q(t), dq(t), th(t), dth(t), xi)
        assert_allclose(got, fd, atol=1e-6)
    # with theta_hat' = 0 only the q-part remains; with q' = 0 only Z(q, xi) theta_hat'
    t = 0.5
    assert_allclose(
        c.jacobian_rate_times(q(t), np.zeros((N, 2)), th(t), dth(t), xi),
        mv(kinematic_regressor(q(t), xi), dth(t)),
        atol=1e-13,
    )


def test_reference_acceleration_is_derivative_of_eq6(rng):
    """q_r(t) = J_hat(q(t), theta_hat(t))^{-1} v(t): its time derivative (central difference) is
    J_hat^{-1} (v' - J_hat' q_r')."""
    q, dq, th, dth = smooth_path(rng)
    v0, v1 = rng.normal(size=(N, 2)), rng.normal(size=(N, 2))
    v = lambda t: v0 + v1 * np.sin(t)  # noqa: E731
    dv = lambda t: v1 * np.cos(t)  # noqa: E731
    qr = lambda t: np.linalg.solve(jacobian(q(t), th(t)), v(t)[..., None])[..., 0]  # noqa: E731
    h = 1e-6
    for t in (0.1, 0.8):
        J = jacobian(q(t), th(t))
        det = np.linalg.det(J)
        Jdot_qr = c.jacobian_rate_times(q(t), dq(t), th(t), dth(t), qr(t))
        got = c.reference_acceleration(J, det, dv(t), Jdot_qr)
        fd = (qr(t + h) - qr(t - h)) / (2 * h)
        scale = 1 + np.abs(fd)
        assert np.all(np.abs(got - fd) / scale < 1e-5)


@pytest.mark.parametrize("K", [30.0, (30.0, 12.0)])
def test_torque_law_eq12(rng, K):
    q, dq, z, dz, s = (rng.normal(size=(N, 2)) for _ in range(5))
    Y = dynamic_regressor(q, dq, z, dz)
    vh = rng.normal(size=(N, 3))
    Kmat = np.diag(np.broadcast_to(K, 2))
    expected = -(s @ Kmat.T) + np.einsum("kij,kj->ki", Y, vh)
    assert_allclose(c.torque_law(s, Y, vh, K), expected, atol=1e-12)


@pytest.mark.parametrize("Gamma", [10.0, (1.0, 2.0, 3.0)])
def test_dynamic_adaptation_eq13(rng, Gamma):
    q, dq, z, dz, s = (rng.normal(size=(N, 2)) for _ in range(5))
    Y = dynamic_regressor(q, dq, z, dz)
    G = np.diag(np.broadcast_to(Gamma, 3))
    expected = -np.einsum("ij,kmj,km->ki", G, Y, s)
    assert_allclose(c.dynamic_adaptation(Y, s, Gamma), expected, atol=1e-12)


@pytest.mark.parametrize("Lambda", [10.0, (4.0, 7.0)])
def test_kinematic_adaptation_eq14(rng, Lambda):
    q, qr, dxo = (rng.normal(size=(N, 2)) for _ in range(3))
    Z = kinematic_regressor(q, qr)
    L = np.diag(np.broadcast_to(Lambda, 2))
    expected = -np.einsum("ij,kmj,km->ki", L, Z, dxo)
    assert_allclose(c.kinematic_adaptation(Z, dxo, Lambda), expected, atol=1e-12)


def test_pi_servo(rng):
    s, int_s = rng.normal(size=(N, 2)), rng.normal(size=(N, 2))
    assert_allclose(c.pi_servo(s, int_s, 60.0, 10.0), -60 * s - 10 * int_s, atol=1e-12)
    assert_allclose(c.pi_servo(s, int_s, (60.0, 30.0), 0.0), -s * [60.0, 30.0], atol=1e-12)


def test_project_theta_clips_to_bounds(rng):
    th = rng.uniform(-5, 15, (200, 2))
    out = c.project_theta(th, (0.1, 10.0))
    assert np.all((out >= 0.1) & (out <= 10.0))
    inside = (th >= 0.1) & (th <= 10.0)
    assert np.array_equal(out[inside], th[inside])
    assert np.all(out[th < 0.1] == 0.1) and np.all(out[th > 10.0] == 10.0)


# --- the controller state machine ---------------------------------------------------------------

# Controller.step may dispatch to a fused fast path; every implementation present is held to the
# same equations.
IMPLS = ["step", "step_reference"]


@pytest.fixture(params=IMPLS)
def impl(request, monkeypatch):
    name = request.param
    if not hasattr(Controller, name):
        pytest.skip(f"Controller has no {name}")
    if name != "step":
        monkeypatch.setattr(Controller, "step", getattr(Controller, name))
    return name


def _run_and_check_a2(sc, steps, skip):
    """Run a ClosedLoop; at every period after ``skip`` compare the controller's discrete update
    against eq. a2.

    In the discrete update s*_k = xo'_k + e_k with xo'_k = v_k - beta dxo_k - lam int_dxo_k and
    v_k = -e_k - alpha int_s_k, so s*_k + alpha int_s_k + beta dxo_k + lam int_dxo_k = 0 holds
    exactly in real arithmetic; s*_k and dxo_k are recovered from the forward-Euler integrators as
    (int_{k+1} - int_k) / dt.  Rounding: int_s and int_dxo are O(1e-1) and the difference quotient
    amplifies their ~1e-17 rounding by 1/dt = 200, so 1e-9 is a generous bound (a wrong sign or
    a missing term gives O(1e-2) or more).
    """
    loop = ce.ClosedLoop(sc)
    ctl = loop.controller
    dt = sc.dt
    worst, scale = 0.0, 0.0
    for k in range(steps):
        if k >= skip:
            int_s0, int_dxo0, xo0, x0 = ctl.int_s.copy(), ctl.int_dxo.copy(), ctl.xo.copy(), loop.x.copy()
        assert loop.step() == "ok"
        if k >= skip:
            s_star = (ctl.int_s - int_s0) / dt
            dxo = (ctl.int_dxo - int_dxo0) / dt
            assert_allclose(dxo, xo0 - x0, atol=1e-10)  # int_dxo integrates x_o - x (measured)
            lhs = sc.beta * (xo0 - x0) + sc.lam * int_dxo0
            rhs = -(s_star + sc.alpha * int_s0)
            worst = max(worst, float(np.abs(lhs - rhs).max()))
            scale = max(scale, float(np.abs(lhs).max()))
            # x_o advances by its rate (forward Euler)
            assert_allclose(ctl.xo, xo0 + dt * ctl.xo_rate, atol=1e-14)
    assert scale > 1e-3, "the check must run while the observer error is non-trivial"
    assert worst < 1e-9


@pytest.mark.parametrize(
    "changes",
    [dict(), dict(alpha=0.05), dict(controller="kinematic", alpha=2.0)],
    ids=["dynamic_alpha10", "dynamic_alpha0.05", "kinematic_alpha2"],
)
def test_observer_relation_a2_in_closed_loop(impl, changes):
    _run_and_check_a2(ce.paper_scenario(**changes), steps=260, skip=90)


def test_delayed_neighbour_is_zero_before_delay(impl):
    """e_k = sum_j w_ij [x_oi(k) - x_oj(k - d_ij)] with x_oj = 0 while k < d_ij.

    Two arms: arm 0 receives from arm 1 with a 10-period delay (w = 0.5), arm 1 from arm 0 with no
    delay (w = 0.8).  e_k is recovered as s*_k - x_o'_k from the integrator increment.
    """
    net = ce.Network.from_edges(2, [(0, 1, 0.5, 0.05), (1, 0, 0.8, 0.0)])
    sc = ce.tiled_scenario(2, network=net)
    loop = ce.ClosedLoop(sc)
    ctl = loop.controller
    hist = []
    for k in range(30):
        hist.append(ctl.xo.copy())
        int_s0 = ctl.int_s.copy()
        loop.step()
        e = (ctl.int_s - int_s0) / sc.dt - ctl.xo_rate
        xo_k = hist[k]
        delayed = hist[k - 10][1] if k >= 10 else np.zeros(2)
        assert_allclose(e[0], 0.5 * (xo_k[0] - delayed), atol=1e-9)
        assert_allclose(e[1], 0.8 * (xo_k[1] - xo_k[0]), atol=1e-9)


@pytest.mark.parametrize("mode", ["dynamic", "kinematic"])
def test_first_period_torque_closed_form(impl, mode):
    """At t = 0 the integrals and vartheta_hat are 0, q' = 0 and every neighbour is still delayed
    (T = 0.5 s), so v_i = -d_i x_oi(0), q_r' = J_hat(q0)^{-1} v, s = -q_r' and tau = K q_r'
    (dynamic, eq. 12) or KP q_r' (kinematic, PI servo)."""
    sc = ce.paper_scenario(controller=mode, K=(30.0, 20.0), KP=(60.0, 45.0))
    loop = ce.ClosedLoop(sc)
    d = sc.network.weights.sum(axis=1)
    xo0 = loop.xo0.copy()
    assert_allclose(xo0, loop.x + sc.obs_offset, atol=0)
    v = -d[:, None] * xo0
    J_hat = jacobian(np.asarray(sc.q0), np.asarray(sc.theta_hat0))
    qr = np.linalg.solve(J_hat, v[..., None])[..., 0]
    loop.step()
    assert_allclose(loop.controller.qr_dot, qr, rtol=1e-10, atol=1e-12)
    gain = np.array(sc.K if mode == "dynamic" else sc.KP)
    assert_allclose(loop.tau, gain * qr, rtol=1e-10, atol=1e-12)
    assert_allclose(loop.controller.det, np.linalg.det(J_hat), rtol=1e-12)


def test_kinematic_servo_integrates_joint_velocity_error(impl):
    """Kinematic mode: tau_k = -KP s_k - KI dt sum_{m<k} s_m with s = q' - q_r' (Sec. IV)."""
    sc = ce.paper_scenario(controller="kinematic", KI=(10.0, 5.0))
    loop = ce.ClosedLoop(sc)
    ctl = loop.controller
    int_s = np.zeros((6, 2))
    for _ in range(40):
        dq = loop.dq.copy()
        loop.step()
        s = dq - ctl.qr_dot
        assert_allclose(loop.tau, -np.array(sc.KP) * s - np.array(sc.KI) * int_s, rtol=1e-10, atol=1e-10)
        int_s = int_s + sc.dt * s
        assert_allclose(ctl.int_sq, int_s, atol=1e-12)


def test_theta_hat_stays_in_projection_box(impl):
    """theta_hat_6(0) = (1.3, 2.8) adapts downwards in l1 within the first 2 s; a box with lower
    bound 1.25 must stop it there."""
    lo, hi = 1.25, 3.55
    sc = ce.paper_scenario(theta_bounds=(lo, hi))
    loop = ce.ClosedLoop(sc)
    hit = False
    for _ in range(400):
        assert loop.step() == "ok"
        th = loop.theta_hat
        assert np.all((th >= lo) & (th <= hi))
        hit |= bool(np.any(th == lo))
    assert hit, "the projection must have been active in this run"


def _reachable(obj, path="controller", seen=None, depth=0):
    """``(path, object)`` for everything reachable from ``obj`` through attributes, dataclass
    fields and containers."""
    seen = set() if seen is None else seen
    if id(obj) in seen or depth > 6:
        return
    seen.add(id(obj))
    yield path, obj
    if isinstance(obj, (str, bytes, int, float, np.ndarray, np.generic)) or obj is None:
        return
    children = []
    if isinstance(obj, dict):
        children = [(f"{path}[{k!r}]", v) for k, v in obj.items()]
    elif isinstance(obj, (list, tuple, set, frozenset)):
        children = [(f"{path}[{i}]", v) for i, v in enumerate(obj)]
    else:
        if dataclasses.is_dataclass(obj):
            children += [(f"{path}.{f.name}", getattr(obj, f.name)) for f in dataclasses.fields(obj)]
        children += [(f"{path}.{k}", v) for k, v in getattr(obj, "__dict__", {}).items()]
    for p, ch in children:
        yield from _reachable(ch, p, seen, depth + 1)


def test_controller_does_not_hold_true_parameters():
    """The controller reads only measured q, q', x: nothing reachable from it is an ArmParams or an
    array carrying the true theta or vartheta."""
    sc = ce.paper_scenario()
    ctl = Controller(sc)
    true_theta, true_vartheta = theta_of(sc.arms), vartheta_of(sc.arms)
    for path, obj in _reachable(ctl):
        assert not isinstance(obj, ArmParams), f"the controller can reach the plant's arm parameters at {path}"
        if isinstance(obj, np.ndarray) and obj.dtype.kind == "f":
            assert not (obj.shape == true_theta.shape and np.array_equal(obj, true_theta)), path
            assert not (obj.shape == true_vartheta.shape and np.array_equal(obj, true_vartheta)), path


@pytest.mark.parametrize("mode", ["dynamic", "kinematic"])
def test_controller_output_independent_of_true_parameters(impl, mode):
    """Two controllers built from scenarios that differ only in the plant's arms (other lengths and
    masses) produce bit-identical torques for the same measurements."""
    sc_a = ce.paper_scenario(controller=mode)
    other = tuple(
        ArmParams(
            m1=a.m1 * 1.7,
            m2=a.m2 * 0.6,
            I1=a.I1 * 2,
            I2=a.I2 * 0.5,
            l1=a.l1 * 0.8,
            l2=a.l2 * 1.25,
            lc1=a.lc1 * 0.5,
            lc2=a.lc2 * 0.9,
        )
        for a in sc_a.arms
    )
    sc_b = sc_a.replace(arms=other)
    # measurements from a real run of sc_a
    loop = ce.ClosedLoop(sc_a)
    meas = []
    for _ in range(150):
        meas.append((loop.q.copy(), loop.dq.copy(), loop.x.copy()))
        loop.step()
    ca, cb = Controller(sc_a), Controller(sc_b)
    x0 = meas[0][2]
    ca.reset_copy(0, x0)
    cb.reset_copy(0, x0)
    for q, dq, x in meas:
        ta, da = ca.step(q, dq, x)
        tb, db = cb.step(q, dq, x)
        assert np.array_equal(ta, tb) and np.array_equal(da, db)
    assert np.array_equal(ca.theta_hat, cb.theta_hat) and np.array_equal(ca.vartheta_hat, cb.vartheta_hat)
    # and the replayed controller reproduces the closed loop's own controller exactly
    assert np.array_equal(ca.xo, loop.xo)


def test_controller_copies_are_independent(impl):
    """A Controller of 3 copies fed three measurement streams equals three single controllers."""
    sc = ce.paper_scenario()
    rng = np.random.default_rng(11)
    big = Controller(sc, copies=3)
    singles = [Controller(sc) for _ in range(3)]
    x0 = np.asarray(ce.model.forward_kinematics(np.asarray(sc.q0), theta_of(sc.arms)))
    for b in range(3):
        big.reset_copy(b, x0 + 0.01 * b)
        singles[b].reset_copy(0, x0 + 0.01 * b)
    for _ in range(120):
        q = np.asarray(sc.q0)[None] + rng.normal(0, 0.05, (3, 6, 2))
        dq, x = rng.normal(0, 0.1, (3, 6, 2)), x0[None] + rng.normal(0, 0.05, (3, 6, 2))
        tb, _ = big.step(q.reshape(18, 2), dq.reshape(18, 2), x.reshape(18, 2))
        for b in range(3):
            ts, _ = singles[b].step(q[b], dq[b], x[b])
            assert np.array_equal(tb[6 * b : 6 * b + 6], ts)
