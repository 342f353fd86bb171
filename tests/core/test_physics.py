"""The pymunk plant against the analytic model M(q) q'' + C(q, q') q' = tau (paper eq. 3, g = 0).

The analytic model is integrated here with a classical RK4 at 0.5 ms; M and C are the textbook
two-link formulas in the raw Table I fields (independent of ``consensus_env.model``).
"""

import numpy as np
import pytest
from numpy.testing import assert_allclose

import consensus_env as ce
from consensus_env.model import forward_kinematics, jacobian, stack_arms, theta_of
from consensus_env.physics import DEFAULT_SUBSTEPS, World

DT = 0.005
RK4_H = 5e-4  # 10 RK4 steps per control period; RK4's own error is ~1e-12 rad here


class Analytic:
    """RK4 integration of M q'' + C q' = tau for a stack of arms."""

    def __init__(self, arms):
        self.p = stack_arms(arms)

    def accel(self, q, dq, tau):
        p = self.p
        c2, s2 = np.cos(q[:, 1]), np.sin(q[:, 1])
        m11 = (
            p["m1"] * p["lc1"] ** 2
            + p["m2"] * (p["l1"] ** 2 + p["lc2"] ** 2 + 2 * p["l1"] * p["lc2"] * c2)
            + p["I1"]
            + p["I2"]
        )
        m12 = p["m2"] * (p["lc2"] ** 2 + p["l1"] * p["lc2"] * c2) + p["I2"]
        m22 = p["m2"] * p["lc2"] ** 2 + p["I2"]
        h = -p["m2"] * p["l1"] * p["lc2"] * s2
        # C q' with C = [[h q2', h (q1' + q2')], [-h q1', 0]]
        cq0 = h * dq[:, 1] * dq[:, 0] + h * (dq[:, 0] + dq[:, 1]) * dq[:, 1]
        cq1 = -h * dq[:, 0] ** 2
        r0, r1 = tau[:, 0] - cq0, tau[:, 1] - cq1
        det = m11 * m22 - m12**2
        return np.stack([(m22 * r0 - m12 * r1) / det, (m11 * r1 - m12 * r0) / det], axis=1)

    def period(self, q, dq, tau, dt=DT, h=RK4_H):
        """Advance one control period with tau held constant."""
        s = np.concatenate([q, dq], axis=1)
        f = lambda s: np.concatenate([s[:, 2:], self.accel(s[:, :2], s[:, 2:], tau)], axis=1)  # noqa: E731
        for _ in range(int(round(dt / h))):
            k1 = f(s)
            k2 = f(s + h / 2 * k1)
            k3 = f(s + h / 2 * k2)
            k4 = f(s + h * k3)
            s = s + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        return s[:, :2], s[:, 2:]


def run_constant_torque(tau, seconds=1.0, substeps=DEFAULT_SUBSTEPS):
    arms, q0 = ce.PAPER_ARMS, np.array(ce.PAPER_Q0)
    world = World(arms, q0, dt=DT, substeps=substeps)
    model = Analytic(arms)
    q, dq = q0.copy(), np.zeros_like(q0)
    err = 0.0
    for _ in range(int(round(seconds / DT))):
        q, dq = model.period(q, dq, tau)
        world.step(tau)
        err = max(err, float(np.abs(world.q - q).max()))
    return err, world, q, dq


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_constant_torque_matches_analytic_model(seed):
    """1 s of constant joint torques from PAPER_Q0: |q_pymunk - q_model| < 2e-3 rad throughout.

    Torques uniform in +-2 N m move the arms by up to ~1 rad and ~2.5 rad/s, faster than the
    Sec. V runs (peak |q'| about 2 rad/s).
    """
    tau = np.random.default_rng(seed).uniform(-2.0, 2.0, (6, 2))
    err, world, q, dq = run_constant_torque(tau)
    assert np.abs(q - ce.PAPER_Q0).max() > 0.2, "the test must actually move the arms"
    assert err < 2e-3
    assert world.max_gap[0] < 1e-3
    assert_allclose(world.dq, dq, atol=1e-2)
    # x and x' read from pymunk are the kinematics of the pymunk state
    th = theta_of(ce.PAPER_ARMS)
    assert_allclose(world.x, forward_kinematics(world.q, th), atol=1e-3)
    assert_allclose(world.dx, np.einsum("nij,nj->ni", jacobian(world.q, th), world.dq), atol=1e-2)


def test_plant_converges_to_model_with_more_substeps():
    """pymunk's integrator is first order in the substep: doubling substeps roughly halves the
    error against the analytic model (so the agreement above is not a coincidence)."""
    tau = np.random.default_rng(3).uniform(-2.0, 2.0, (6, 2))
    e10, *_ = run_constant_torque(tau, 0.5, substeps=10)
    e20, *_ = run_constant_torque(tau, 0.5, substeps=20)
    assert e20 < 0.65 * e10


def test_end_effector_force_equals_joint_torque_jacobian_transpose():
    """World.step(tau=0, force=F) against the analytic model with tau = J(q_k)^T F held over each
    5 ms period (q_k the state at the start of the period)."""
    rng = np.random.default_rng(4)
    F = rng.uniform(-5.0, 5.0, (6, 2))
    arms, q0 = ce.PAPER_ARMS, np.array(ce.PAPER_Q0)
    th = theta_of(arms)
    world = World(arms, q0)
    model = Analytic(arms)
    q, dq = q0.copy(), np.zeros_like(q0)
    err = 0.0
    for _ in range(100):  # 0.5 s
        tau = np.einsum("nji,nj->ni", jacobian(q, th), F)
        q, dq = model.period(q, dq, tau)
        world.step(np.zeros((6, 2)), force=F)
        err = max(err, float(np.abs(world.q - q).max()))
    assert np.abs(q - q0).max() > 0.1
    assert err < 2e-3
    assert world.max_gap[0] < 1e-3


def test_force_and_torque_superpose():
    """A force F together with a torque tau gives the same motion as tau + J^T F, to first order
    within a period (one period from rest)."""
    arms, q0 = ce.PAPER_ARMS, np.array(ce.PAPER_Q0)
    th = theta_of(arms)
    rng = np.random.default_rng(5)
    F, tau = rng.uniform(-5, 5, (6, 2)), rng.uniform(-2, 2, (6, 2))
    a, b = World(arms, q0), World(arms, q0)
    a.step(tau, force=F)
    b.step(tau + np.einsum("nji,nj->ni", jacobian(q0, th), F))
    moved = np.abs(b.q - q0).max()
    assert moved > 1e-6
    assert np.abs(a.q - b.q).max() < 1e-2 * moved


def test_initial_state_is_forward_kinematics():
    arms = ce.PAPER_ARMS
    q0 = np.array(ce.PAPER_Q0)
    world = World(arms, q0)
    assert_allclose(world.q, q0, atol=1e-12)
    assert_allclose(world.dq, 0.0, atol=0)
    assert_allclose(world.x, forward_kinematics(q0, theta_of(arms)), atol=1e-6)
    assert_allclose(world.gap, 0.0, atol=1e-9)


def test_bases_far_apart():
    """Bases lie further apart than two reaches, so the arms can never touch."""
    from consensus_env.physics import base_positions

    b = base_positions(ce.PAPER_ARMS)
    reach = max(a.l1 + a.l2 for a in ce.PAPER_ARMS)
    d = np.linalg.norm(b[:, None] - b[None], axis=-1) + np.eye(6) * 1e9
    assert d.min() > 2 * reach


def test_zero_input_stays_at_rest():
    world = World(ce.PAPER_ARMS, ce.PAPER_Q0)
    for _ in range(50):
        world.step(np.zeros((6, 2)))
    assert_allclose(world.q, ce.PAPER_Q0, atol=1e-12)
    assert_allclose(world.dq, 0.0, atol=1e-12)


def _drive(world, steps, seed):
    rng = np.random.default_rng(seed)
    for _ in range(steps):
        world.step(rng.uniform(-3, 3, (world.N, 2)), force=rng.uniform(-5, 5, (world.N, 2)))
    return world


def test_identical_worlds_are_bit_identical():
    a = _drive(World(ce.PAPER_ARMS, ce.PAPER_Q0), 200, seed=6)
    b = _drive(World(ce.PAPER_ARMS, ce.PAPER_Q0), 200, seed=6)
    for f in ("q", "dq", "x", "dx"):
        assert np.array_equal(getattr(a, f), getattr(b, f)), f
    assert np.array_equal(a.max_gap, b.max_gap)


def test_batched_world_equals_single_worlds():
    rng = np.random.default_rng(7)
    q0s = np.array(ce.PAPER_Q0)[None] + rng.uniform(-0.1, 0.1, (3, 6, 2))
    taus = rng.uniform(-3, 3, (150, 3, 6, 2))
    forces = rng.uniform(-5, 5, (150, 3, 6, 2))
    big = World(ce.PAPER_ARMS, q0s)
    singles = [World(ce.PAPER_ARMS, q0s[b]) for b in range(3)]
    assert big.N == 18 and big.B == 3
    for k in range(150):
        big.step(taus[k].reshape(18, 2), force=forces[k].reshape(18, 2))
        for b, w in enumerate(singles):
            w.step(taus[k, b], force=forces[k, b])
    for b, w in enumerate(singles):
        sl = slice(6 * b, 6 * b + 6)
        for f in ("q", "dq", "x", "dx"):
            assert np.array_equal(getattr(big, f)[sl], getattr(w, f)), (b, f)
        assert big.max_gap[b] == w.max_gap[0]


def test_inactive_group_is_frozen():
    q0s = np.stack([ce.PAPER_Q0, ce.PAPER_Q0])
    w = World(ce.PAPER_ARMS, q0s)
    before = w.q.copy(), w.dq.copy()
    tau = np.ones((12, 2))
    w.step(tau, active=np.array([True, False]))
    assert np.abs(w.q[:6] - before[0][:6]).max() > 0
    assert np.array_equal(w.q[6:], before[0][6:]) and np.array_equal(w.dq[6:], before[1][6:])
    assert w.t[0] == pytest.approx(DT) and w.t[1] == 0.0


def test_rebuild_is_bit_identical_to_fresh_world():
    a = _drive(World(ce.PAPER_ARMS, ce.PAPER_Q0), 50, seed=8)
    a.rebuild(0, ce.PAPER_Q0)
    _drive(a, 50, seed=9)
    b = _drive(World(ce.PAPER_ARMS, ce.PAPER_Q0), 50, seed=9)
    assert np.array_equal(a.q, b.q) and np.array_equal(a.dq, b.dq)


def test_nonfinite_state_detected():
    w = World(ce.PAPER_ARMS, ce.PAPER_Q0)
    assert w.finite().all()
    tau = np.zeros((6, 2))
    tau[2, 0] = np.nan
    w.step(tau)
    w.step(np.zeros((6, 2)))
    assert not w.finite()[0]


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(q0=np.zeros((5, 2))), "q0"),
        (dict(q0=np.full((6, 2), np.nan)), "q0"),
        (dict(substeps=0), "substeps"),
        (dict(substeps=2.5), "substeps"),
        (dict(iterations=0), "iterations"),
        (dict(dt=0.0), "dt"),
        (dict(dt=float("inf")), "dt"),
    ],
)
def test_world_validation(kwargs, match):
    args = dict(q0=ce.PAPER_Q0)
    args.update(kwargs)
    q0 = args.pop("q0")
    with pytest.raises(ValueError, match=match):
        World(ce.PAPER_ARMS, q0, **args)


def test_reported_gap_is_the_pivot_joint_separation():
    """World's pivot gap equals the distance between each PivotJoint's two anchors as pymunk
    places them, and max_gap is the running maximum."""
    world = _drive(World(ce.PAPER_ARMS, ce.PAPER_Q0), 60, seed=10)
    seps = []
    for c in world.spaces[0].constraints:
        pa = c.a.local_to_world(c.anchor_a)
        pb = c.b.local_to_world(c.anchor_b)
        seps.append(np.hypot(pa.x - pb.x, pa.y - pb.y))
    assert len(seps) == 12
    assert max(seps) > 1e-7  # the driven arms do pull their joints apart a little
    assert np.max(world.gap) == pytest.approx(max(seps), rel=1e-6, abs=1e-12)
    assert world.max_gap[0] >= np.max(world.gap)
