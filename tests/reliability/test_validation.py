"""Input validation (every ValueError names its parameter), failure statuses, and determinism."""

import numpy as np
import pytest

import consensus_env as ce
from consensus_env import ClosedLoop, Network, PDOperator, Scenario, simulate

RING3 = Network.ring(3).weights


# --- Network ----------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "weights, delays, kwargs, match",
    [
        (np.zeros((2, 3)), 0.0, {}, "weights"),
        (-RING3, 0.0, {}, "weights must be non-negative"),
        (np.where(RING3 > 0, np.nan, 0.0), 0.0, {}, "weights must be finite"),
        (RING3 + np.eye(3), 0.0, {}, "weights must have a zero diagonal"),
        (RING3, 0.0123, {}, "delays must be whole numbers of control periods"),
        (RING3, -0.5, {}, "delays must be non-negative"),
        (RING3, np.zeros((3, 2)), {}, "delays must be a scalar or an"),
        (RING3, np.inf, {}, "delays must be finite"),
        (RING3, 0.5, {"dt": 0.0}, "dt"),
        (np.array([[0, 1, 0, 0], [1, 0, 0, 0], [0, 0, 0, 1], [0, 0, 1, 0.0]]), 0.5, {}, "spanning tree"),
    ],
)
def test_network_errors(weights, delays, kwargs, match):
    with pytest.raises(ValueError, match=match):
        Network(weights, delays, **kwargs)


# --- Scenario -----------------------------------------------------------------------------------

NET5 = Network.ring(5)
BAD_SCENARIO = [
    (dict(network=RING3), "network must be a Network"),
    (dict(arms=()), "arms"),
    (dict(arms=(1.0,) * 6), "arms"),
    (dict(arms=ce.PAPER_ARMS[:5]), "arms has 5 entries.*n=6"),
    (dict(network=NET5), "arms has 6 entries.*n=5"),
    (dict(network=NET5, arms=ce.PAPER_ARMS[:5]), "q0 must have shape \\(5, 2\\)"),
    (dict(network=NET5, arms=ce.PAPER_ARMS[:5], q0=np.zeros((5, 2))), "theta_hat0 must have shape \\(5, 2\\)"),
    (dict(q0=np.zeros((6, 3))), "q0 must have shape"),
    (dict(q0=np.full((6, 2), np.nan)), "q0 must be finite"),
    (dict(q0="abc"), "q0"),
    (dict(theta_hat0=np.ones((6,))), "theta_hat0 must have shape"),
    (dict(vartheta_hat0=np.zeros((6, 2))), "vartheta_hat0 must have shape \\(6, 3\\)"),
    (dict(vartheta_hat0=np.full((6, 3), np.inf)), "vartheta_hat0 must be finite"),
    (dict(controller="torque"), "controller must be one of"),
    (dict(controller=None), "controller"),
    (dict(alpha=-1.0), "alpha must be >= 0"),
    (dict(alpha=np.nan), "alpha must be a finite number"),
    (dict(alpha=True), "alpha must be a finite number"),
    (dict(alpha="10"), "alpha"),
    (dict(beta=0.0), "beta must be > 0"),
    (dict(beta=-1.0), "beta must be > 0"),
    (dict(lam=-25.0), "lam must be >= 0"),
    (dict(obs_offset=np.inf), "obs_offset must be a finite number"),
    (dict(det_min=0.0), "det_min must be > 0"),
    (dict(gap_limit=-1.0), "gap_limit must be > 0"),
    (dict(speed_limit=0.0), "speed_limit must be > 0"),
    (dict(K=-30.0), "K must be > 0"),
    (dict(K=0.0), "K must be > 0"),
    (dict(K=(30.0, 30.0, 30.0)), "K must be a scalar or a length-2 diagonal"),
    (dict(K=np.eye(2)), "K must be a scalar or a length-2 diagonal"),
    (dict(K=np.nan), "K must be finite"),
    (dict(Gamma=(10.0, 10.0)), "Gamma must be a scalar or a length-3 diagonal"),
    (dict(Gamma=-10.0), "Gamma must be > 0"),
    (dict(Lambda=(10.0, -1.0)), "Lambda must be > 0"),
    (dict(KP=0.0), "KP must be > 0"),
    (dict(KI=-10.0), "KI must be >= 0"),
    (dict(KI="x"), "KI must be a scalar"),
    (dict(dt=0.0), "dt must be a number of seconds"),
    (dict(dt=-0.005), "dt must be"),
    (dict(dt=0.01), "network.dt=0.005 differs from the scenario's dt=0.01"),
    (dict(substeps=0), "substeps must be an integer in"),
    (dict(substeps=2.5), "substeps must be an integer in"),
    (dict(iterations=0), "iterations must be an integer in"),
    (dict(noise=(0.1, 0.1)), "noise"),
    (dict(noise=(0.1, -0.1, 0.1)), "noise"),
    (dict(noise=(0.1, np.nan, 0.1)), "noise"),
    (dict(noise=0.1), "noise"),
    (dict(noise=("a", "b", "c")), "noise"),
    (dict(theta_bounds=(1.0,)), "theta_bounds"),
    (dict(theta_bounds=(0.0, 10.0)), "theta_bounds must satisfy 0 < low < high"),
    (dict(theta_bounds=(5.0, 1.0)), "theta_bounds must satisfy"),
    (dict(theta_bounds=(2.0, 10.0)), "theta_hat0 must lie inside theta_bounds"),
    (dict(theta_hat0=np.full((6, 2), 20.0)), "theta_hat0 must lie inside theta_bounds"),
]


@pytest.mark.parametrize(
    "changes, match", BAD_SCENARIO, ids=[f"{list(c)[0]}-{i}" for i, (c, _) in enumerate(BAD_SCENARIO)]
)
def test_scenario_errors(changes, match):
    with pytest.raises(ValueError, match=match):
        Scenario(**changes)


def test_scenario_network_dt_can_match():
    net = Network.ring(6, delay=0.5, dt=0.01)
    sc = Scenario(network=net, dt=0.01)
    assert sc.dt == 0.01 and sc.network.dt == 0.01


def test_scenario_accepts_valid_variants():
    sc = Scenario(K=(30.0, 20.0), Gamma=(1.0, 2.0, 3.0), KI=0.0, alpha=0, lam=0.0, noise=(0, 0, 0))
    assert sc.K == (30.0, 20.0) and sc.Gamma == (1.0, 2.0, 3.0) and sc.KI == 0.0
    assert sc.noise == (0.0, 0.0, 0.0)
    assert not sc.q0.flags.writeable


def test_scenario_replace_unknown_field_names_it():
    sc = ce.paper_scenario()
    with pytest.raises(ValueError, match="alpah"):
        sc.replace(alpah=1.0)
    with pytest.raises(ValueError, match="bogus"):
        ce.paper_scenario(bogus=1)
    with pytest.raises(ValueError, match="bogus"):
        ce.tiled_scenario(3, bogus=1)
    # replace validates what it changes
    with pytest.raises(ValueError, match="beta"):
        sc.replace(beta=-1.0)
    assert sc.replace(alpha=0.05).alpha == 0.05 and sc.alpha == 10.0


def test_scenario_is_frozen():
    sc = ce.paper_scenario()
    with pytest.raises(Exception):
        sc.alpha = 1.0  # type: ignore[misc]


def test_preset_and_tiled_errors():
    with pytest.raises(ValueError, match="unknown preset 'V-Z'"):
        ce.preset("V-Z")
    with pytest.raises(ValueError, match="n must be a positive integer"):
        ce.tiled_scenario(0)
    sc = ce.tiled_scenario(8)
    assert sc.n == 8 and sc.arms[6] == ce.PAPER_ARMS[0]


# --- PDOperator, simulate, ClosedLoop --------------------------------------------------------------


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(robot=-1), "robot"),
        (dict(robot=True), "robot"),
        (dict(robot=0.5), "robot"),
        (dict(target=(1.0,)), "target"),
        (dict(target=(1.0, np.nan)), "target"),
        (dict(target="ab"), "target"),
        (dict(target=None), "target"),
        (dict(kd=-1.0), "kd"),
        (dict(kd=np.nan), "kd"),
        (dict(kp=-30.0), "kp"),
        (dict(kp="30"), "kp"),
        (dict(start=-1.0), "start"),
        (dict(start=np.inf), "start"),
    ],
)
def test_pdoperator_errors(kwargs, match):
    with pytest.raises(ValueError, match=match):
        PDOperator(**kwargs)


def test_pdoperator_force_law():
    op = PDOperator(robot=1, target=(2.0, 1.0), kd=3.0, kp=7.0, start=1.0)
    rng = np.random.default_rng(0)
    x, dx = rng.normal(size=(3, 2)), rng.normal(size=(3, 2))
    assert np.all(op.force(0.5, x, dx) == 0)
    F = op.force(1.0, x, dx)
    np.testing.assert_allclose(F[1], -3.0 * dx[1] - 7.0 * (x[1] - np.array([2.0, 1.0])))
    assert np.all(F[[0, 2]] == 0)
    with pytest.raises(ValueError, match="robot=1"):
        op.force(1.0, x[:1], dx[:1])


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(duration=-1.0), "duration"),
        (dict(duration=np.nan), "duration"),
        (dict(duration="1"), "duration"),
        (dict(duration=0.1, record_every=0), "record_every"),
        (dict(duration=0.1, record_every=1.5), "record_every"),
        (dict(duration=0.1, operator=object()), "operator"),
        (dict(duration=0.1, operator=PDOperator(robot=6)), "robot=6"),
        (dict(duration=0.1, operator=[PDOperator(), PDOperator(robot=9)]), "robot=9"),
    ],
)
def test_simulate_errors(kwargs, match):
    with pytest.raises(ValueError, match=match):
        simulate(ce.paper_scenario(), **kwargs)


def test_simulate_sampling():
    traj = simulate(ce.paper_scenario(), 0.1, record_every=4)
    assert traj.t.shape == (6,)  # 20 periods, sampled at 0, 4, ..., 20
    np.testing.assert_allclose(traj.t, np.arange(6) * 0.02, atol=1e-12)
    assert traj.x.shape == traj.xo.shape == traj.force.shape == (6, 6, 2)
    full = simulate(ce.paper_scenario(), 0.1)
    assert full.t.shape == (21,)
    assert np.array_equal(full.x[::4], traj.x)
    assert simulate(ce.paper_scenario(), 0.0).t.shape == (1,)


def test_closedloop_errors():
    with pytest.raises(ValueError, match="scenario"):
        ClosedLoop("paper")
    with pytest.raises(ValueError, match="seeds"):
        ClosedLoop(ce.paper_scenario(), seeds=[])
    loop = ClosedLoop(ce.paper_scenario(), seeds=[0, 1])
    with pytest.raises(ValueError, match="forces must have shape"):
        loop.step(np.zeros((6, 2)))  # two copies need (2, 6, 2)
    with pytest.raises(ValueError, match="forces must be finite"):
        loop.step(np.full((2, 6, 2), np.nan))
    with pytest.raises(ValueError, match="copy index"):
        loop.reset_copy(2, 0)


# --- failure statuses ------------------------------------------------------------------------------

TRAJ_FIELDS = ("t", "x", "xo", "q", "dq", "force", "tau", "theta_hat", "xo0")


@pytest.mark.parametrize(
    "changes, expected",
    [
        (dict(K=1e9), "diverged"),  # torques beyond any physical limit on the first period
        (dict(Gamma=1e3), "diverged"),  # the dynamic adaptation blows up within ~0.2 s
        (dict(Lambda=1e3), "diverged"),
        (dict(alpha=1e3), "diverged"),
    ],
)
def test_diverging_run_stops_cleanly(changes, expected):
    sc = ce.paper_scenario(**changes)
    traj = simulate(sc, 5.0, operator=PDOperator(start=0.0))
    assert traj.status in ("diverged", "singular")
    assert traj.status == expected
    assert traj.t[-1] < 5.0
    for f in TRAJ_FIELDS:
        assert np.all(np.isfinite(getattr(traj, f))), f
    # a ClosedLoop that has stopped stays stopped and frozen
    loop = ClosedLoop(sc)
    while loop.step() == "ok":
        assert loop.t < 5.0
    frozen = loop.q.copy(), loop.t
    assert loop.step() == expected
    assert np.array_equal(loop.q, frozen[0]) and loop.t == frozen[1]
    for a in (loop.q, loop.dq, loop.x, loop.dx, loop.xo):
        assert np.all(np.isfinite(a))


def test_singular_estimate_stops_with_status():
    """Arm 3 starts stretched (q2 = 1e-4): det J_hat = l1_hat l2_hat sin q2 < det_min."""
    q0 = np.array(ce.PAPER_Q0)
    q0[2, 1] = 1e-4
    traj = simulate(ce.paper_scenario(q0=q0), 1.0)
    assert traj.status == "singular"
    for f in TRAJ_FIELDS:
        assert np.all(np.isfinite(getattr(traj, f))), f


def test_one_diverging_copy_does_not_stop_the_others():
    """In a batched loop, a copy that is pushed by an absurd force diverges alone; the other copy
    carries on exactly like a loop of its own."""
    sc = ce.paper_scenario()
    loop = ClosedLoop(sc, seeds=[0, 1])
    alone = ClosedLoop(sc, seed=1)
    F = np.zeros((2, 6, 2))
    F[0, 0] = 1e6
    for _ in range(40):
        st = loop.step(F)
        alone.step(F[1])
    assert st[0] in ("diverged", "singular") and st[1] == "ok"
    assert np.array_equal(loop.q[6:], alone.q) and np.array_equal(loop.xo[6:], alone.xo)
    assert np.all(np.isfinite(loop.q))


# --- determinism ---------------------------------------------------------------------------------

NOISY = ce.preset("V-D noise")


def _noisy_run(seed, steps=300):
    loop = ClosedLoop(NOISY, seed=seed)
    op = PDOperator(start=0.5)
    for _ in range(steps):
        loop.step(op.force(loop.t, loop.x, loop.dx))
    return loop


def test_noisy_runs_same_seed_bit_identical():
    a, b = _noisy_run(7), _noisy_run(7)
    for f in ("q", "dq", "x", "dx", "xo", "theta_hat", "tau", "force"):
        assert np.array_equal(getattr(a, f), getattr(b, f)), f


def test_noisy_runs_differ_between_seeds():
    a, b = _noisy_run(7, 50), _noisy_run(8, 50)
    assert not np.array_equal(a.q, b.q)
    assert not np.array_equal(a.xo, b.xo)
    # ... but without noise the seed is irrelevant
    c = ClosedLoop(ce.paper_scenario(), seed=7)
    d = ClosedLoop(ce.paper_scenario(), seed=8)
    for _ in range(50):
        c.step()
        d.step()
    assert np.array_equal(c.q, d.q)


def test_simulate_noisy_is_seeded():
    a = simulate(NOISY, 0.5, seed=3)
    b = simulate(NOISY, 0.5, seed=3)
    c = simulate(NOISY, 0.5, seed=4)
    assert np.array_equal(a.x, b.x) and np.array_equal(a.tau, b.tau)
    assert not np.array_equal(a.x, c.x)


def test_batched_closedloop_equals_single_loops():
    """seeds=[0, 1, 2] with noise and per-copy forces equals three single ClosedLoops bit for bit."""
    seeds = [0, 1, 2]
    big = ClosedLoop(NOISY, seeds=seeds)
    singles = [ClosedLoop(NOISY, seed=s) for s in seeds]
    rng = np.random.default_rng(99)
    for k in range(300):
        F = rng.uniform(-5, 5, (3, 6, 2)) * (k > 50)
        st = big.step(F)
        for b, loop in enumerate(singles):
            assert loop.step(F[b]) == "ok"
        assert list(st) == ["ok"] * 3
    for b, loop in enumerate(singles):
        sl = slice(6 * b, 6 * b + 6)
        for f in ("q", "dq", "x", "dx", "xo", "theta_hat", "vartheta_hat", "tau", "force", "xo0"):
            assert np.array_equal(getattr(big, f)[sl], getattr(loop, f)), (b, f)
        assert big.max_gap[b] == loop.max_gap
    assert np.array_equal(big.t, np.full(3, singles[0].t))


def test_reset_copy_is_a_fresh_start():
    loop = ClosedLoop(NOISY, seeds=[5, 6])
    for _ in range(100):
        loop.step()
    loop.reset_copy(0, 6)
    fresh = ClosedLoop(NOISY, seed=6)
    for _ in range(100):
        loop.step()
        fresh.step()
    assert np.array_equal(loop.q[:6], fresh.q) and np.array_equal(loop.xo[:6], fresh.xo)
