"""The gain certificates of Theorem 1's proof (consensus_env.certificates) against the paper's bounds.

Every bound must hold on every run that meets its assumptions (hostile operators, random
actions, random graphs, delays and gains); runs that break them report None; the sampled
kinematic-loop balance and the observers' delay invariant behind c* hold to rounding; a
controller that does not run the law the certificate assumes is caught; the integral part of the
composite gains grows with the episode at alpha = 0 and shrinks like 1/alpha for alpha > 0.
"""

import dataclasses

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from baselines.policies.hostile import hostile_policies
from consensus_env.certificates import NAMES, gains, worst_ratio
from consensus_env.envs.core import OBS
from consensus_env.model import PAPER_ARMS, jacobian, theta_of, vartheta_of
from consensus_env.network import Network
from consensus_env.scenarios import PAPER_Q0, paper_scenario, tiled_scenario
from consensus_env.simulation import ClosedLoop, Recorder, simulate

AGENT_PERIOD = 0.05  # s, the env's default action period


class PolicyOperator:
    """An env policy (obs -> action in [-1, 1]^2) as a ``simulate`` operator on arm ``robot``:
    the action is taken every agent period from ``start`` on and scaled by ``max_force``."""

    def __init__(self, policy, robot, start, duration, max_force=40.0):
        self.policy, self.robot, self.start, self.max_force = policy, robot, start, max_force
        self.steps = max(1, int(round((duration - start) / AGENT_PERIOD)))
        self._step, self._action = -1, np.zeros(2)

    def force(self, t, x, dx):
        F = np.zeros_like(x)
        if t < self.start - 1e-12:
            return F
        k = int((t - self.start + 1e-9) // AGENT_PERIOD)
        if k != self._step:
            obs = np.zeros(OBS.LOCAL_SIZE, dtype=np.float32)
            obs[OBS.ELAPSED] = k / self.steps
            self._step, self._action = k, np.clip(np.asarray(self.policy(obs), dtype=float), -1.0, 1.0)
        F[self.robot] = self.max_force * self._action
        return F


class ConstantForce:
    robot = 0

    def __init__(self, F, start):
        self.F, self.start = np.asarray(F, dtype=float), start

    def force(self, t, x, dx):
        out = np.zeros_like(x)
        if t >= self.start - 1e-12:
            out[0] = self.F
        return out


def exact(n=6):
    """The true parameters as initial estimates (the arms of Table I, repeated)."""
    arms = (PAPER_ARMS * 2)[:n]
    return dict(theta_hat0=theta_of(arms), vartheta_hat0=vartheta_of(arms))


def by_name(rows):
    return {r["name"]: r for r in rows}


@st.composite
def runs(draw):
    n = draw(st.integers(2, 4))
    steps = draw(st.sampled_from([0, 10, 40]))
    seed = draw(st.integers(0, 2**16))
    w = draw(st.floats(0.2, 1.5))
    net = Network.random(n, seed, p=0.6, weight_range=(0.2, w), delay_steps_range=(0, steps))
    changes = dict(
        alpha=draw(st.sampled_from([0.0, 0.5, 3.0, 20.0])),
        beta=draw(st.floats(4.0, 20.0)),
        lam=draw(st.floats(2.0, 40.0)),
        K=draw(st.floats(10.0, 60.0)),
        Gamma=draw(st.floats(1.0, 20.0)),
        Lambda=draw(st.floats(1.0, 20.0)),
        plant="analytic",
    )
    if draw(st.booleans()):
        changes.update(exact(n))
    sc = tiled_scenario(n, network=net, **changes)
    robot = draw(st.integers(0, n - 1))
    name = draw(st.sampled_from(sorted(hostile_policies(10))))
    return sc, robot, name, seed


@settings(max_examples=16, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(runs())
def test_every_bound_holds_on_hostile_random_runs(run):
    sc, robot, name, seed = run
    duration, start = 1.5, sc.network.max_delay_steps * sc.dt + 0.1
    policy = hostile_policies(int(round((duration - start) / AGENT_PERIOD)), seed=seed)[name]
    traj = simulate(sc, duration, PolicyOperator(policy, robot, start, duration), certificates=True)
    rows = gains(traj)
    assert [r["name"] for r in rows] == list(NAMES) and {r["arm"] for r in rows} == {robot}
    for r in rows:
        assert (r["holds"] is None) == bool(r["reason"])  # None exactly where an assumption breaks
        assert r["holds"] in (True, None), r
        if r["holds"]:
            assert r["measured"] <= r["bound"]
    assert worst_ratio(rows) is None or worst_ratio(rows) <= 1.0


def test_kinematic_loop_balance_is_exact_and_pd_run_meets_every_bound():
    """W_{k+1} - W_k = dt (-beta |dx|^2 - dx^T u) + R_k holds to rounding (eq. 7, 14, Property 1)
    whatever the plant; the dynamic loop's defect is of second order."""
    from consensus_env.simulation import PDOperator

    traj = simulate(paper_scenario(alpha=1.0, plant="analytic"), 12.0, PDOperator(start=10.0), certificates=True)
    rows = by_name(gains(traj))
    kin = rows["L2 Js->dxo"]
    assert abs(kin["defect"]) <= 1e-9 * max(kin["tolerance"], kin["bias"], 1e-12) * 1e3
    assert rows["L2 tau_h->s"]["second_order"]
    assert all(r["holds"] for r in rows.values())


def test_delay_invariant_behind_c_star():
    """Phi_k = sum gamma x_o(t_k) + sum gamma_k w_kl dt sum_{m=k-d_kl}^{k-1} x_o,l[m] moves exactly by
    sum gamma_k int s*_o,k (the sampled telescoping behind c* = Network.delay_scale)."""
    net = Network.random(4, 3, p=0.7, weight_range=(0.3, 0.9), delay_steps_range=(5, 20))
    sc = tiled_scenario(4, network=net, alpha=2.0, plant="analytic")
    traj = simulate(sc, 1.0, ConstantForce([10.0, -5.0], 0.2), certificates=True)
    g, W, d = net.gamma, net.weights, net.delay_steps
    xo = traj.xo
    padded = np.concatenate([np.zeros((int(d.max()),) + xo.shape[1:]), xo])
    off = int(d.max())
    for k in (0, 50, 120, len(traj.t) - 1):
        phi = g @ xo[k]
        for a in range(4):
            for b in range(4):
                if W[a, b] > 0:
                    phi = phi + g[a] * W[a, b] * sc.dt * padded[off + k - d[a, b] : off + k, b].sum(axis=0)
        phi0 = g @ xo[0]
        np.testing.assert_allclose(phi - phi0, g @ traj.int_s[k], atol=1e-9)
    assert net.delay_scale == pytest.approx(1.0 / (1.0 + float(np.sum(g[:, None] * W * net.delays))))


def test_a_controller_other_than_the_certified_one_is_caught():
    """A certificate computed for a torque gain K the controller did not use fails (the sampled
    defect of the dynamic loop is then of first order), and the kinematic balance breaks when the
    observer gain differs."""
    sc = paper_scenario(alpha=5.0, plant="analytic", **exact())
    traj = simulate(sc, 2.0, ConstantForce([20.0, 0.0], 0.6), certificates=True)
    assert all(r["holds"] for r in gains(traj))
    wrong_K = by_name(gains(dataclasses.replace(traj, scenario=sc.replace(K=20.0))))
    assert wrong_K["L2 tau_h->s"]["holds"] is False
    wrong_beta = by_name(gains(dataclasses.replace(traj, scenario=sc.replace(beta=5.0))))
    assert abs(wrong_beta["L2 Js->dxo"]["defect"]) > 1e3 * abs(by_name(gains(traj))["L2 Js->dxo"]["defect"]) + 1e-9


@pytest.mark.parametrize(
    "changes, broken",
    [
        (dict(controller="kinematic"), set(NAMES)),
        (dict(noise=(0.002, 0.005, 0.01)), set(NAMES)),
        (dict(torque_limit=5.0), {"L2 tau_h->s", "mu L2", "mu L2-Linf"}),
        (dict(vartheta_bounds=(0.0, 30.0)), {"L2 tau_h->s", "mu L2", "mu L2-Linf"}),
        (dict(lam=0.0), {"L2-Linf Js->int dxo", "mu L2", "mu L2-Linf"}),
        (dict(plant="pymunk"), {"L2 tau_h->s", "mu L2", "mu L2-Linf"}),
    ],
)
def test_runs_that_break_assumptions_report_none(changes, broken):
    sc = paper_scenario(alpha=5.0, **{"plant": "analytic", **changes})
    traj = simulate(sc, 0.8, ConstantForce([20.0, 0.0], 0.5), certificates=True)
    rows = by_name(gains(traj))
    assert {n for n, r in rows.items() if r["holds"] is None} == broken
    assert all(rows[n]["reason"] for n in broken)
    assert all(rows[n]["holds"] for n in set(NAMES) - broken)


def test_integral_part_grows_at_alpha_zero_and_shrinks_like_one_over_alpha():
    """A constant push: at alpha = 0 the consensus integrator's part of the L2 -> L-infinity
    gain grows with the episode (infinite manipulability); for alpha > 0 it settles at
    c* gamma_i |J K^-1 tau_h| / alpha / ||tau_h|| (s*_o = 0 in steady state) and so shrinks like 1/alpha."""
    push = ConstantForce([15.0, 5.0], 0.6)

    def part(alpha, duration):
        sc = paper_scenario(alpha=alpha, plant="analytic", **exact())
        return by_name(gains(simulate(sc, duration, push, certificates=True)))["mu L2-Linf"]["integral_part"]

    a0 = [part(0.0, T) for T in (2.0, 4.0, 8.0)]
    assert a0[0] < a0[1] < a0[2] and a0[2] > 1.8 * a0[0]
    scaled = [alpha * part(alpha, 4.0) for alpha in (2.0, 4.0, 8.0)]
    assert max(scaled) / min(scaled) < 1.3
    assert part(4.0, 8.0) <= part(4.0, 4.0)


def test_bad_input():
    sc = paper_scenario(plant="analytic")
    with pytest.raises(ValueError, match="trajectory"):
        gains("run")
    with pytest.raises(ValueError, match="certificates=True"):
        gains(simulate(sc, 0.6, ConstantForce([1.0, 0.0], 0.0)))
    with pytest.raises(ValueError, match="record_every"):
        simulate(sc, 0.6, certificates=True, record_every=2)
    with pytest.raises(ValueError, match="certificates"):
        simulate(sc, 0.6, certificates="yes")
    assert gains(simulate(sc, 0.6, certificates=True)) == []  # nobody pushes: no operated arm
    with pytest.raises(ValueError, match="one copy"):
        Recorder(ClosedLoop(sc, seeds=[0, 1]))


def test_recording_the_certificate_signals_changes_nothing_else():
    """simulate(certificates=True) samples the same states bit for bit as the default path, and
    its s and tau_h are q'(t_k) - q_r'_k and J(q_k)^T F_k of each period."""
    sc = paper_scenario(alpha=2.0, plant="analytic")
    push = ConstantForce([5.0, 3.0], 0.2)
    plain, rec = simulate(sc, 0.7, push), simulate(sc, 0.7, push, certificates=True)
    for name in ("t", "x", "xo", "q", "dq", "force", "tau", "theta_hat"):
        np.testing.assert_array_equal(getattr(plain, name), getattr(rec, name))
    assert plain.s is None and plain.tau_h is None
    k = 100
    np.testing.assert_allclose(rec.s[k + 1], rec.dq[k] - rec.qr_dot[k + 1], rtol=0, atol=0)
    J = jacobian(rec.q[k], theta_of(sc.arms))
    np.testing.assert_allclose(rec.tau_h[k + 1], np.einsum("nji,nj->ni", J, rec.force[k + 1]), atol=1e-12)
    np.testing.assert_allclose(rec.dxo, rec.xo - rec.x, atol=0)


def test_dynamic_loop_defect_is_of_second_order_per_period():
    """The sampled-data defect D of the dynamic loop is O(dt^2) per period for eq. 12-13 (its sum
    over a fixed horizon halves with dt), and O(1) over the horizon, whatever dt, for a torque
    gain other than the certified one."""
    defects, wrong = [], []
    for dt in (0.01, 0.005):
        sc = paper_scenario(alpha=2.0, plant="analytic", dt=dt, network=Network.paper(dt=dt), **exact())
        traj = simulate(sc, 2.0, ConstantForce([20.0, 0.0], 1.0), certificates=True)
        defects.append(by_name(gains(traj))["L2 tau_h->s"]["defect"])
        wrong.append(by_name(gains(dataclasses.replace(traj, scenario=sc.replace(K=20.0))))["L2 tau_h->s"]["defect"])
    assert 1.7 < defects[0] / defects[1] < 2.3
    assert abs(wrong[1]) > 0.8 * abs(wrong[0]) > 1e3 * abs(defects[0])


# --- Remark 5's bounds for the PD teleoperator (controller="joint_pd") -------------------------


@st.composite
def joint_pd_runs(draw):
    """Two or three arms under joint_pd on a symmetric graph with constant delays inside the
    delay condition K_D > c_i K_P (c_i = sum_j w_ij T_ij for symmetric delays)."""
    n = draw(st.integers(2, 3))
    KD = draw(st.floats(5.0, 60.0))
    KP = draw(st.floats(5.0, 40.0))
    dt = 0.005
    W = np.zeros((n, n))
    for a in range(n):
        for b in range(a + 1, n):
            if b == a + 1 or draw(st.booleans()):
                W[a, b] = W[b, a] = draw(st.floats(0.3, 1.2))
    c_max = draw(st.sampled_from([0.0, 0.3, 0.9])) * KD / KP  # the largest c_i allowed
    T = np.zeros((n, n))
    for a in range(n):
        for b in range(a + 1, n):
            if W[a, b] > 0:
                # over the larger of the two rows' weights, so that c_i <= c_max at both ends
                T[a, b] = T[b, a] = draw(st.floats(0.0, 1.0)) * c_max / max(W[a].sum(), W[b].sum())
    T = np.floor(np.minimum(T, 0.4) / dt) * dt  # whole periods, at most 0.4 s
    net = Network(W, T, dt=dt, history=draw(st.sampled_from(["zero", "initial"])))
    sc = tiled_scenario(n, network=net, controller="joint_pd", KD=KD, KP=KP, alpha=0.0, plant="analytic")
    robot = draw(st.integers(0, n - 1))
    name = draw(st.sampled_from(sorted(hostile_policies(10))))
    return sc, robot, name, draw(st.integers(0, 2**16))


@settings(max_examples=14, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(joint_pd_runs())
def test_remark5_bounds_hold_on_hostile_random_joint_pd_runs(run):
    from consensus_env.certificates import JOINT_PD_NAMES
    from consensus_env.control.joint_pd import delay_condition

    sc, robot, name, seed = run
    assert delay_condition(sc.network, sc.KD, sc.KP) < 1.0
    duration, start = 2.0, sc.network.max_delay_steps * sc.dt + 0.1
    policy = hostile_policies(int(round((duration - start) / AGENT_PERIOD)), seed=seed)[name]
    traj = simulate(sc, duration, PolicyOperator(policy, robot, start, duration), certificates=True)
    rows = gains(traj)
    assert [r["name"] for r in rows] == list(JOINT_PD_NAMES) and {r["arm"] for r in rows} == {robot}
    for r in rows:
        assert r["reason"] == "" and r["holds"] is True, r
        assert r["measured"] <= r["bound"] and r["second_order"]


class ShoulderTorque:
    """A constant shoulder torque ``tau`` (N m) on arm 0 from t = 1 s: ``F = J^-T (tau, 0)``."""

    robot = 0

    def __init__(self, arms, tau=2.0):
        self.theta, self.tau = theta_of(arms), tau

    def force(self, t, x, dx):
        F = np.zeros_like(x)
        if t >= 1.0 - 1e-12:
            F[0] = np.linalg.solve(jacobian(self.q, self.theta)[0].T, [self.tau, 0.0])
        return F


def _constant_push_run(KD=20.0, delay=0.0, duration=8.0, **changes):
    """The teleoperator under a constant shoulder torque on the master (the operator reads the
    joint angles through a loop hook: ``simulate`` passes it x only)."""
    from consensus_env.scenarios import teleoperator_network, teleoperator_scenario

    changes = {"plant": "analytic", **changes}
    sc = teleoperator_scenario(network=teleoperator_network(delay), KD=KD, **changes)
    loop = ClosedLoop(sc, seed=0)
    rec = Recorder(loop)
    op = ShoulderTorque(sc.arms)
    for _ in range(int(round(duration / sc.dt))):
        op.q = loop.q
        if loop.step(op.force(loop.t, loop.x, loop.dx)) != "ok":
            break
    return sc, rec.trajectory()


def test_remark5_bound_is_the_papers_and_a_wrong_bound_is_caught(monkeypatch):
    """Without delay the q_c' row's bound is Remark 5's ((1 + sqrt 2) / (2 sqrt 2)) / lambda_min(K_D);
    a constant shoulder torque drives q_c' to tau_h1 / (2 K_D), 0.59 of it, so a bound half as
    large, or a certificate for twice the damping the controller used, is caught as False."""
    from consensus_env import remark5
    from consensus_env.certificates import remark5_bound

    sc, traj = _constant_push_run(q0=np.repeat(np.asarray(PAPER_Q0)[:1], 2, axis=0), duration=12.0)
    rows = by_name(gains(traj))
    qc = rows["L2 tau_h->q_c'"]
    assert qc["bound"] == pytest.approx((1 + np.sqrt(2)) / (2 * np.sqrt(2)) / 20.0)
    assert remark5_bound((20.0, 40.0)) == qc["bound"] and remark5_bound(20.0, n=3) < qc["bound"]
    assert rows["L2 tau_h->q'"]["bound"] == pytest.approx(1 / 20.0)
    assert rows["L2 tau_h->q_others'"]["bound"] == pytest.approx(1 / (np.sqrt(2) * 20.0))
    assert all(r["holds"] for r in rows.values()) and qc["ratio"] > 0.5
    doubled = gains(dataclasses.replace(traj, scenario=sc.replace(KD=40.0)))
    assert all(r["holds"] is False for r in doubled)
    real = remark5._qc_bound
    monkeypatch.setattr(remark5, "_qc_bound", lambda *a: 0.5 * real(*a))
    assert by_name(gains(traj))["L2 tau_h->q_c'"]["holds"] is False


def test_remark5_bias_is_the_initial_storage():
    """Both arms at rest at the same configuration: V(t0) = 0 before the push, no bias; pushed
    from t0 = 1 s after the preset's start (the arms apart) the bias is 2 V(t0) / lambda with V(t0) the spring
    energy and the kinetic energy left at t0."""
    from consensus_env.model import inertia

    sc, traj = _constant_push_run(q0=np.repeat(np.asarray(PAPER_Q0)[:1], 2, axis=0))
    assert all(r["bias"] == 0.0 for r in gains(traj))
    sc, traj = _constant_push_run()
    k0 = int(round(1.0 / sc.dt))
    M = inertia(traj.q[k0], vartheta_of(sc.arms))
    e = traj.q[k0, 0] - traj.q[k0, 1]
    V0 = 0.5 * np.einsum("ni,nij,nj->", traj.dq[k0], M, traj.dq[k0]) + 0.5 * sc.KP * e @ e
    assert by_name(gains(traj))["L2 tau_h->q'"]["bias"] == pytest.approx(2 * V0 / sc.KD, rel=1e-9)


@pytest.mark.parametrize(
    "changes, warns",
    [
        (dict(torque_limit=5.0), False),
        (dict(noise=(0.002, 0.005, 0.01)), False),
        (dict(plant="pymunk"), False),
        (dict(KD=5.0, delay=0.3), True),  # c K_P / K_D = 0.3 * 20 / 5 > 1
    ],
)
def test_joint_pd_runs_that_break_assumptions_report_none(changes, warns):
    changes = {"delay": 0.0, **changes}
    if warns:
        with pytest.warns(UserWarning, match="delay-stability"):
            sc, traj = _constant_push_run(duration=3.0, **changes)
    else:
        sc, traj = _constant_push_run(duration=3.0, **changes)
    rows = gains(traj)
    assert rows and all(r["holds"] is None and r["reason"] for r in rows)
