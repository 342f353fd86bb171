"""The analytic plant (``Scenario(plant="analytic")``) against closed forms and the pymunk plant.

The yardstick is an independent RK4 integration of ``M(q) q'' + C(q, q') q' = tau``
(:func:`consensus_env.plants.accuracy.reference_period`, written from
:func:`consensus_env.model.inertia` and :func:`~consensus_env.model.coriolis` with a LAPACK
solve, at a quarter of the plant's step).  Every comparison with the pymunk plant measures both
plants in the same test.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from numpy.testing import assert_allclose

import consensus_env as ce
from consensus_env import _kernels
from consensus_env.envs.registration import GYM_ID
from consensus_env.model import (
    forward_kinematics,
    inertia,
    jacobian,
    theta_of,
    vartheta_of,
)
from consensus_env.physics import World
from consensus_env.plants import analytic
from consensus_env.plants.accuracy import kinetic_energy, reference_period
from consensus_env.plants.analytic import AnalyticWorld
from consensus_env.scenarios import PRESETS
from consensus_env.simulation import make_world

ARMS = ce.PAPER_ARMS
Q0 = np.array(ce.PAPER_Q0)
DT = 0.005
BACKENDS = ["numpy"] + (["numba"] if _kernels.AVAILABLE else [])
needs_numba = pytest.mark.skipif(not _kernels.AVAILABLE, reason="numba kernels unavailable")


# --- inputs -----------------------------------------------------------------------------------------
def torque_schedule(seed, periods, hold=20, amplitude=3.0, n=6):
    """Random joint torques, uniform in +-amplitude, each held for ``hold`` control periods."""
    rng = np.random.default_rng(seed)
    return np.repeat(rng.uniform(-amplitude, amplitude, (-(-periods // hold), n, 2)), hold, axis=0)[:periods]


def set_pymunk_velocities(world, dq):
    """Give the pymunk arms joint velocities ``dq`` (n, 2) at their current angles (group 0)."""
    bodies = list(world.spaces[0].bodies)
    for i, a in enumerate(world.arms):
        b1, b2 = bodies[2 * i], bodies[2 * i + 1]
        w1, w12 = dq[i, 0], dq[i, 0] + dq[i, 1]
        q1, q12 = world.q[i, 0], world.q[i, 0] + world.q[i, 1]
        u1, u12 = np.array([-np.sin(q1), np.cos(q1)]), np.array([-np.sin(q12), np.cos(q12)])
        b1.angular_velocity, b2.angular_velocity = w1, w12
        b1.velocity = tuple(a.lc1 * w1 * u1)
        b2.velocity = tuple(a.l1 * w1 * u1 + a.lc2 * w12 * u12)
    world.read()


# --- accuracy ----------------------------------------------------------------------------------------
@pytest.mark.parametrize("seed", [0, 1])
def test_matches_reference_better_than_pymunk(seed):
    """1 s of random held torques: the analytic plant stays closer to the reference than pymunk
    at the same substeps (and far closer than the motion itself)."""
    vt = vartheta_of(ARMS)
    taus = torque_schedule(seed, 200)
    a, p = AnalyticWorld(ARMS, Q0), World(ARMS, Q0)
    q, dq = Q0.copy(), np.zeros_like(Q0)
    err_a = err_p = 0.0
    for tau in taus:
        q, dq = reference_period(q, dq, tau, vt)
        a.step(tau)
        p.step(tau)
        err_a = max(err_a, float(np.abs(a.q - q).max()))
        err_p = max(err_p, float(np.abs(p.q - q).max()))
    motion = float(np.abs(q - Q0).max())
    assert motion > 0.2, "the test must actually move the arms"
    assert err_a <= err_p
    assert err_a < 1e-6 * motion
    assert_allclose(a.dq, dq, rtol=0, atol=1e-6 * np.abs(dq).max())


def test_rk4_is_fourth_order():
    """Halving the step divides the error by about 2^4 (coarse steps, so roundoff stays out)."""
    vt = vartheta_of(ARMS)
    dt, periods = 0.04, 25
    taus = torque_schedule(2, periods, hold=5)
    q, dq = Q0.copy(), np.zeros_like(Q0)
    for tau in taus:
        q, dq = reference_period(q, dq, tau, vt, dt=dt, steps=64)
    errs = []
    for sub in (1, 2, 4):
        w = AnalyticWorld(ARMS, Q0, dt=dt, substeps=sub)
        for tau in taus:
            w.step(tau)
        errs.append(float(np.abs(w.q - q).max()))
    assert np.abs(q - Q0).max() > 0.2
    for coarse, fine in zip(errs, errs[1:]):
        assert 10.0 < coarse / fine < 25.0, errs


def test_force_enters_as_jacobian_transpose_at_period_start():
    rng = np.random.default_rng(3)
    th = theta_of(ARMS)
    a, b = AnalyticWorld(ARMS, Q0), AnalyticWorld(ARMS, Q0)
    for _ in range(50):
        tau, F = rng.uniform(-2, 2, (6, 2)), rng.uniform(-5, 5, (6, 2))
        tau_f = tau + np.einsum("nji,nj->ni", jacobian(b.q, th), F)
        a.step(tau, force=F)
        b.step(tau_f)
        assert_allclose(a.q, b.q, rtol=0, atol=1e-12)
        assert_allclose(a.dq, b.dq, rtol=0, atol=1e-11)
    assert np.abs(a.q - Q0).max() > 1e-2


def test_state_and_kinematics():
    """x = f(q), x' = J(q) q', gap 0 and speed = max |q'| at every step."""
    th = theta_of(ARMS)
    w = AnalyticWorld(ARMS, Q0)
    assert np.array_equal(w.q, Q0) and np.all(w.dq == 0) and np.all(w.gap == 0)
    for tau in torque_schedule(4, 60, hold=10):
        w.step(tau)
        assert_allclose(w.x, forward_kinematics(w.q, th), rtol=0, atol=1e-12)
        assert_allclose(w.dx, np.einsum("nij,nj->ni", jacobian(w.q, th), w.dq), rtol=0, atol=1e-12)
        assert w.speed[0] == np.abs(w.dq).max()
    assert np.all(w.gap == 0) and np.all(w.max_gap == 0)
    assert w.t[0] == pytest.approx(60 * DT)


def test_energy_is_conserved_without_torque(capsys):
    """No torque, nonzero joint velocities: 0.5 q'^T M q' stays within 1e-3 relative over 60 s.
    pymunk's figure is measured and printed, not bounded."""
    vt = vartheta_of(ARMS)
    dq0 = np.random.default_rng(5).uniform(-1.5, 1.5, (6, 2))
    a = AnalyticWorld(ARMS, Q0)
    a.restore(0, np.concatenate([Q0, dq0], axis=1))
    p = World(ARMS, Q0)
    set_pymunk_velocities(p, dq0)
    assert_allclose(p.dq, dq0, atol=1e-12)
    e0 = kinetic_energy(Q0, dq0, vt)
    zero = np.zeros((6, 2))
    drift_a = drift_p = 0.0
    for k in range(12_000):
        a.step(zero)
        p.step(zero)
        if k % 100 == 99:
            drift_a = max(drift_a, float(np.abs(kinetic_energy(a.q, a.dq, vt) / e0 - 1).max()))
            drift_p = max(drift_p, float(np.abs(kinetic_energy(p.q, p.dq, vt) / e0 - 1).max()))
    assert np.abs(a.q - Q0).max() > 10.0, "the arms must actually turn"
    assert drift_a < 1e-3
    with capsys.disabled():
        print(f"\n[energy, 60 s] relative kinetic-energy drift: analytic {drift_a:.2e}, pymunk {drift_p:.2e}")


# --- implementations and determinism -----------------------------------------------------------------
def _draws(seed, periods, N, B, hold=10):
    """Random torques and forces, each held for ``hold`` periods; a force every third period;
    a random mask (about 80 % of the groups active) every period."""
    rng = np.random.default_rng(seed)
    blocks = -(-periods // hold)
    taus = np.repeat(rng.uniform(-4, 4, (blocks, N, 2)), hold, axis=0)[:periods]
    forces = np.repeat(rng.uniform(-8, 8, (blocks, N, 2)), hold, axis=0)[:periods]
    masks = rng.random((periods, B)) < 0.8
    return taus, forces, masks


def _random_run(world, seed, periods=200, masks=False):
    taus, forces, act = _draws(seed, periods, world.N, world.B)
    for k in range(periods):
        world.step(taus[k], force=forces[k] if k % 3 else None, active=act[k] if masks else None)
    return world


@needs_numba
@pytest.mark.parametrize("limits", [None, (1.3, 1.8)])
def test_kernel_matches_numpy_reference(limits):
    q0s = Q0[None] + np.random.default_rng(6).uniform(-0.2, 0.2, (4, 6, 2))
    ref = AnalyticWorld(ARMS, q0s, elbow_limits=limits, backend="numpy")
    fast = AnalyticWorld(ARMS, q0s, elbow_limits=limits, backend="numba")
    taus, forces, masks = _draws(7, 200, ref.N, ref.B)
    stops = 0
    for k in range(200):
        for w in (ref, fast):
            w.step(taus[k], force=forces[k] if k % 3 else None, active=masks[k])
        stops += 0 if limits is None else int(np.isin(ref.q[:, 1], limits).sum())
    assert np.abs(ref.q - q0s.reshape(-1, 2)).max() > 0.1
    assert limits is None or stops > 20, "the run must press arms against the stops"
    for f in ("q", "dq", "x", "dx"):
        assert_allclose(getattr(fast, f), getattr(ref, f), rtol=0, atol=1e-12, err_msg=f)
    assert_allclose(fast.speed, ref.speed, rtol=1e-12)
    assert np.array_equal(fast.t, ref.t)


@needs_numba
def test_threaded_and_serial_kernels_are_bit_identical():
    q0s = Q0[None] + np.random.default_rng(8).uniform(-0.2, 0.2, (20, 6, 2))
    a = AnalyticWorld(ARMS, q0s, elbow_limits=(0.4, 2.2), backend="numba")
    b = AnalyticWorld(ARMS, q0s, elbow_limits=(0.4, 2.2), backend="numba", parallel=True)
    assert (a._kernel, b._kernel) == (analytic.step_serial, analytic.step_parallel)
    _random_run(a, 9, masks=True)
    _random_run(b, 9, masks=True)
    for f in ("q", "dq", "x", "dx", "speed"):
        assert np.array_equal(getattr(a, f), getattr(b, f)), f


@pytest.mark.parametrize("backend", BACKENDS)
def test_world_numbers_do_not_depend_on_batch_position(backend):
    """World 3 of 5 is bit-identical to the same world alone (torques, forces, masks alike)."""
    rng = np.random.default_rng(10)
    q0s = Q0[None] + rng.uniform(-0.2, 0.2, (5, 6, 2))
    taus, forces = rng.uniform(-4, 4, (150, 5, 6, 2)), rng.uniform(-8, 8, (150, 5, 6, 2))
    masks = rng.random((150, 5)) < 0.7
    masks[:, 3] = True
    big = AnalyticWorld(ARMS, q0s, elbow_limits=(0.4, 2.2), backend=backend)
    one = AnalyticWorld(ARMS, q0s[3], elbow_limits=(0.4, 2.2), backend=backend)
    sl = slice(18, 24)
    for k in range(150):
        big.step(taus[k].reshape(30, 2), force=forces[k].reshape(30, 2), active=masks[k])
        one.step(taus[k, 3], force=forces[k, 3])
        for f in ("q", "dq", "x", "dx"):
            assert np.array_equal(getattr(big, f)[sl], getattr(one, f)), (k, f)
        assert big.speed[3] == one.speed[0]
    assert np.abs(one.q - q0s[3]).max() > 0.1


@pytest.mark.parametrize("backend", BACKENDS)
def test_inactive_group_is_frozen(backend):
    w = AnalyticWorld(ARMS, np.stack([Q0, Q0]), backend=backend)
    before = w.q.copy(), w.dq.copy(), w.x.copy()
    w.step(np.ones((12, 2)), force=np.ones((12, 2)), active=np.array([True, False]))
    assert np.abs(w.q[:6] - before[0][:6]).max() > 0
    assert np.array_equal(w.q[6:], before[0][6:]) and np.array_equal(w.dq[6:], before[1][6:])
    assert np.array_equal(w.x[6:], before[2][6:])
    assert w.t[0] == pytest.approx(DT) and w.t[1] == 0.0


@pytest.mark.parametrize("backend", BACKENDS)
def test_snapshot_restore_and_rebuild_are_bit_identical(backend):
    a = _random_run(AnalyticWorld(ARMS, Q0, backend=backend), 11, periods=80)
    snap = a.snapshot(0)
    assert snap.shape == (6, 4) and np.array_equal(snap[:, :2], a.q) and np.array_equal(snap[:, 2:], a.dq)
    _random_run(a, 12, periods=80)
    b = AnalyticWorld(ARMS, np.stack([Q0, Q0]), backend=backend)
    b.restore(1, snap)
    assert np.array_equal(b.q[6:], snap[:, :2]) and np.array_equal(b.dq[6:], snap[:, 2:])
    taus, forces, _ = _draws(12, 80, 6, 1)  # the draws of _random_run(a, 12), routed to group 1
    for k in range(80):
        pad = np.zeros((6, 2))
        b.step(np.concatenate([pad, taus[k]]), force=np.concatenate([pad, forces[k]]) if k % 3 else None)
    for f in ("q", "dq", "x", "dx"):
        assert np.array_equal(getattr(b, f)[6:], getattr(a, f)), f
    a.rebuild(0, Q0)
    fresh = AnalyticWorld(ARMS, Q0, backend=backend)
    assert a.t[0] == 0.0
    _random_run(a, 13, periods=50)
    _random_run(fresh, 13, periods=50)
    assert np.array_equal(a.q, fresh.q) and np.array_equal(a.dq, fresh.dq)


@pytest.mark.parametrize("backend", BACKENDS)
def test_nonfinite_state_fails_healthy(backend):
    w = AnalyticWorld(ARMS, np.stack([Q0, Q0]), backend=backend)
    assert w.healthy(0.05, 1000.0).all() and w.finite().all()
    tau = np.zeros((12, 2))
    tau[8, 0] = np.nan
    w.step(tau)
    assert np.isnan(w.speed[1]) and not np.isnan(w.speed[0])
    assert list(w.healthy(0.05, 1000.0)) == [True, False]
    assert list(w.finite()) == [True, False]
    w.step(np.zeros((12, 2)))
    assert list(w.healthy(0.05, 1000.0)) == [True, False]
    # a runaway speed fails too, and the gap limit has nothing to catch on this plant
    w.restore(0, np.concatenate([Q0, np.full((6, 2), 50.0)], axis=1))
    assert not w.healthy(0.05, 10.0)[0] and w.healthy(0.0, 1000.0)[0]


# --- elbow limits --------------------------------------------------------------------------------------
@pytest.mark.parametrize("backend", BACKENDS)
def test_elbow_stop_is_inelastic_and_keeps_joint1_momentum(backend):
    """Torque-free, q1 is cyclic, so (M q')_1 is conserved by the free motion and by the stop's
    joint-2 impulse alike; the stop zeroes q2' and takes kinetic energy out."""
    vt = vartheta_of(ARMS)
    hi = 2.0
    q = np.column_stack([Q0[:, 0], np.full(6, hi - 0.01)])
    dq = np.column_stack([np.full(6, -0.5), np.full(6, 2.0)])
    p1 = np.einsum("nj,nj->n", inertia(q, vt)[:, 0], dq)
    e0 = kinetic_energy(q, dq, vt)
    # one 10 ms substep that crosses the stop ends on it, at rest relative to link 1
    one = AnalyticWorld(ARMS, q, dt=0.01, substeps=1, elbow_limits=(0.3, hi), backend=backend)
    one.restore(0, np.concatenate([q, dq], axis=1))
    one.step(np.zeros((6, 2)))
    assert np.all(one.q[:, 1] == hi) and np.all(one.dq[:, 1] == 0.0)
    # through the stop with the default substeps: q2 held, momentum kept, energy lost
    w = AnalyticWorld(ARMS, q, elbow_limits=(0.3, hi), backend=backend)
    w.restore(0, np.concatenate([q, dq], axis=1))
    for _ in range(4):
        w.step(np.zeros((6, 2)))
        assert w.q[:, 1].max() <= hi
    assert np.all(w.q[:, 1] > hi - 1e-3) and np.abs(w.dq[:, 1]).max() < 0.1
    for world in (one, w):  # to RK4's truncation error of the free flight (the stop itself is exact)
        assert_allclose(np.einsum("nj,nj->n", inertia(world.q, vt)[:, 0], world.dq), p1, rtol=1e-9)
        assert np.all(kinetic_energy(world.q, world.dq, vt) < e0 * (1 - 1e-3))


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_elbow_limits_like_pymunk_rotary_limit(sign):
    """A large folding (or unfolding) torque: both plants hold q2 at the stop and end close."""
    lo, hi = 0.3, 2.0
    tau = np.tile([0.0, 6.0 * sign], (6, 1))
    a, p = AnalyticWorld(ARMS, Q0, elbow_limits=(lo, hi)), World(ARMS, Q0, elbow_limits=(lo, hi))
    free = AnalyticWorld(ARMS, Q0)
    for _ in range(600):
        a.step(tau)
        p.step(tau)
        free.step(tau)
        assert lo <= a.q[:, 1].min() and a.q[:, 1].max() <= hi
        assert lo - 1e-2 <= p.q[:, 1].min() and p.q[:, 1].max() <= hi + 1e-2
    bound = hi if sign > 0 else lo
    assert np.abs(free.q[:, 1] - bound).min() > 0.5, "without the stop the elbow goes past it"
    assert_allclose(a.q[:, 1], bound, atol=0)
    assert_allclose(a.q, p.q, atol=2e-2)


# --- closed loop, Theorem 1 and Sec. V ------------------------------------------------------------------
def test_interface_matches_the_pymunk_world():
    """Every public attribute and method of the pymunk World exists here with the same shape."""
    q0s = np.stack([Q0, Q0, Q0])
    a, p = AnalyticWorld(ARMS, q0s), World(ARMS, q0s)
    public = {name for name in dir(p) if not name.startswith("_")} - {"spaces"}
    assert public <= set(dir(a)), public - set(dir(a))
    for name in public:
        va, vp = getattr(a, name), getattr(p, name)
        if isinstance(vp, np.ndarray):
            assert va.shape == vp.shape and va.dtype == vp.dtype, name
        elif not callable(vp):
            assert va == vp, name
    assert a.snapshot(1).shape == (6, 4)


def test_make_world_builds_the_analytic_plant():
    sc = ce.paper_scenario(plant="analytic")
    w = make_world(sc, 3)
    assert isinstance(w, AnalyticWorld) and (w.B, w.n, w.N) == (3, 6, 18)
    assert (w.dt, w.substeps, w.h) == (sc.dt, sc.substeps, sc.dt / sc.substeps)
    assert np.array_equal(w.q, np.tile(sc.q0, (3, 1)))
    assert np.array_equal(w.base, World(ARMS, Q0).base)


def test_theorem1_paper_scenario():
    sc = ce.paper_scenario(plant="analytic")
    traj = ce.simulate(sc, 40.0, record_every=50)
    pred = sc.network.predicted_consensus(traj.xo0)
    assert traj.status == "ok" and traj.max_gap == 0.0
    assert np.abs(traj.x[0] - pred).max() > 0.1
    assert np.abs(traj.x[-1] - pred).max() < 5e-3


@pytest.mark.parametrize("seed, controller", [(3, "dynamic"), (7, "kinematic")])
def test_theorem1_random_digraphs(seed, controller):
    net = ce.Network.random(6, seed, delay_steps_range=(2, 60))
    q0 = Q0 + np.random.default_rng(100 + seed).uniform(-0.1, 0.1, (6, 2))
    sc = ce.Scenario(
        network=net,
        arms=ARMS,
        q0=q0,
        theta_hat0=ce.PAPER_THETA_HAT0,
        alpha=10.0,
        controller=controller,
        plant="analytic",
    )
    traj = ce.simulate(sc, 30.0, record_every=50)
    pred = net.predicted_consensus(traj.xo0)
    assert traj.status == "ok"
    assert np.abs(traj.x[0] - pred).max() > 0.1
    assert np.abs(traj.x[-1] - pred).max() < 5e-3
    assert np.abs(traj.dq[-1]).max() < 1e-2


@pytest.mark.slow
@pytest.mark.parametrize("name", list(PRESETS))
def test_section_v_values_match_pymunk(name):
    """The Sec. V run of each preset ends within 2 mm of the pymunk plant's end point."""
    p = PRESETS[name]
    op = ce.PDOperator() if p["operator"] else None
    ends = {}
    for plant in ("pymunk", "analytic"):
        traj = ce.simulate(ce.preset(name).replace(plant=plant), p["duration"], operator=op, record_every=100)
        assert traj.status == "ok", plant
        ends[plant] = traj.final_mean
    assert np.abs(ends["analytic"] - ends["pymunk"]).max() < 2e-3, ends


def test_closed_loop_snapshot_restore_round_trip():
    sc = ce.paper_scenario(plant="analytic")
    loop = ce.ClosedLoop(sc, seed=0)
    op = ce.PDOperator(start=0.0)
    for _ in range(300):
        loop.step(op.force(loop.t, loop.x, loop.dx))
    snap = loop.snapshot(0)
    other = ce.ClosedLoop(sc, seeds=[1, 2])
    other.restore(1, snap, seed=0)
    for _ in range(200):
        loop.step(op.force(loop.t, loop.x, loop.dx))
        F = np.concatenate([np.zeros((6, 2)), op.force(loop.t, other.x[6:], other.dx[6:])])
        other.step(F)
    for f in ("q", "dq", "x", "dx", "xo", "tau"):
        assert np.array_equal(getattr(other, f)[6:], getattr(loop, f)), f


# --- environments ------------------------------------------------------------------------------------------
@pytest.mark.parametrize("env_id", sorted({GYM_ID, "consensus_env/Operator-v0"}))
def test_gymnasium_env_passes_check_env(env_id):
    from gymnasium.utils.env_checker import check_env

    env = gym.make(env_id, plant="analytic")
    check_env(env.unwrapped)
    assert isinstance(env.unwrapped.task.loop.world, AnalyticWorld)
    env.close()


def test_vector_env_world_equals_single_env():
    N, seed = 3, 40
    venv = gym.make_vec(GYM_ID, num_envs=N, vectorization_mode="vector_entry_point", plant="analytic", engage_time=1.0)
    assert isinstance(venv.unwrapped.task.loop.world, AnalyticWorld)
    acts = np.random.default_rng(14).uniform(-1, 1, (6, N, 2)).astype(np.float32)
    vobs, _ = venv.reset(seed=seed)
    vrecs = [vobs]
    for a in acts:
        o, r, *_ = venv.step(a)
        vrecs += [o, r]
    for i in range(N):
        env = gym.make(GYM_ID, plant="analytic", engage_time=1.0)
        obs, _ = env.reset(seed=seed + i)
        assert np.array_equal(obs, vrecs[0][i])
        for k, a in enumerate(acts):
            o, r, *_ = env.step(a[i])
            assert np.array_equal(o, vrecs[1 + 2 * k][i]), (i, k)
            assert r == vrecs[2 + 2 * k][i], (i, k)
        env.close()
    venv.close()


# --- validation ------------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(q0=np.zeros((5, 2))), "q0"),
        (dict(q0=np.full((6, 2), np.nan)), "q0"),
        (dict(q0=np.zeros((0, 6, 2))), "q0"),
        (dict(substeps=0), "substeps"),
        (dict(substeps=2.5), "substeps"),
        (dict(iterations=0), "iterations"),
        (dict(dt=0.0), "dt"),
        (dict(dt=float("nan")), "dt"),
        (dict(elbow_limits=(2.0, 1.0)), "elbow_limits"),
        (dict(elbow_limits=(0.0, 4.0)), "elbow_limits"),
        (dict(elbow_limits="wide"), "elbow_limits"),
        (dict(backend="cuda"), "backend"),
        (dict(parallel="yes"), "parallel"),
    ],
)
def test_validation(kwargs, match):
    args = dict(q0=Q0)
    args.update(kwargs)
    q0 = args.pop("q0")
    with pytest.raises(ValueError, match=match):
        AnalyticWorld(ARMS, q0, **args)


def test_method_validation():
    w = AnalyticWorld(ARMS, np.stack([Q0, Q0]))
    with pytest.raises(ValueError, match="b must"):
        w.rebuild(2, Q0)
    with pytest.raises(ValueError, match="q0"):
        w.rebuild(0, np.zeros((6, 3)))
    with pytest.raises(ValueError, match="state"):
        w.restore(0, np.zeros((6, 2)))
    with pytest.raises(ValueError, match="tau"):
        w.step(np.zeros((6, 2)))
    with pytest.raises(ValueError, match="force"):
        w.step(np.zeros((12, 2)), force=np.zeros((12, 3)))
    with pytest.raises(ValueError, match="active"):
        w.step(np.zeros((12, 2)), active=[True])


@pytest.mark.skipif(not _kernels.AVAILABLE, reason="numba not installed (the 'fast' extra)")
@pytest.mark.parametrize(
    "changes",
    [dict(), dict(controller="kinematic", alpha=0.05), dict(alpha=1.0, noise=(0.002, 0.005, 0.01))],
    ids=["dynamic", "kinematic", "noisy-failing"],
)
def test_fused_period_equals_the_two_calls_bit_for_bit(changes):
    """The analytic plant's one-call period (controller kernel, the closed loop's checks, plant
    substeps) gives the same bits and statuses as the controller and the plant called apart,
    including the periods where a world fails (a full pull toward the base in world 2)."""
    sc = ce.paper_scenario(plant="analytic", **changes)
    fused, apart = ce.ClosedLoop(sc, seeds=[0, 1, 2]), ce.ClosedLoop(sc, seeds=[0, 1, 2])
    assert fused._fused is not None
    apart._fused = None
    F = np.zeros((18, 2))
    F[0] = (10.0, -5.0)
    F[12] = (-40.0, -40.0)
    for _ in range(1500):
        assert list(fused.step(F)) == list(apart.step(F))
    for name in ("x", "dx", "q", "dq", "tau", "force"):
        assert np.array_equal(getattr(fused, name), getattr(apart, name)), name
    for name in ("xo", "int_s", "theta_hat", "vartheta_hat", "int_sq"):
        assert np.array_equal(getattr(fused.controller, name), getattr(apart.controller, name)), name
    assert np.array_equal(fused.steps, apart.steps)


@pytest.mark.skipif(not _kernels.AVAILABLE, reason="numba not installed (the 'fast' extra)")
def test_fused_period_catches_a_fold_between_samples():
    """The det J_hat sign guard runs inside the fused call too."""
    q0 = np.array(ce.PAPER_Q0)
    q0[0, 1] = np.pi - 0.02
    sc = ce.paper_scenario(q0=q0, det_min=1e-9, alpha=1.0, plant="analytic")
    loop = ce.ClosedLoop(sc)
    assert loop._fused is not None
    F = np.zeros((6, 2))
    F[0] = -400.0 * loop.x[0] / np.linalg.norm(loop.x[0])
    for _ in range(400):
        status = loop.step(F)
        if status != "ok":
            break
    assert status == "singular"


@pytest.mark.skipif(not _kernels.AVAILABLE, reason="numba not installed (the 'fast' extra)")
def test_many_worlds_run_threaded_with_the_same_bits():
    """From PARALLEL_WORLDS worlds on the plant runs over numba's threads; world i's numbers are
    still those of a loop of its own."""
    from consensus_env.simulation import PARALLEL_WORLDS

    sc = ce.paper_scenario(plant="analytic", alpha=0.05)
    many = ce.ClosedLoop(sc, seeds=list(range(PARALLEL_WORLDS)))
    one = ce.ClosedLoop(sc, seed=3)
    assert many.world._kernel is not one.world._kernel, "the batch must take the threaded kernel"
    F = np.zeros((6 * PARALLEL_WORLDS, 2))
    F[3 * 6] = (12.0, -4.0)
    for _ in range(400):
        many.step(F)
        one.step(F[18:24])
    assert np.array_equal(many.x[18:24], one.x) and np.array_equal(many.dq[18:24], one.dq)
    assert np.array_equal(many.controller.vartheta_hat[18:24], one.controller.vartheta_hat)
