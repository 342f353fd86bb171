"""The operator port's energy tank (``Scenario.port_energy``, ``port_refill``): the energy a port
injects is bounded by the tank, withdrawing power is never touched, a tank that never empties
changes nothing, and batched worlds are single envs bit for bit."""

import copy

import numpy as np
import pytest

import consensus_env as ce
from consensus_env.envs.core import OperatorTask, make_config
from consensus_env.scenarios import PAPER_NOISE, TABLE_I_TORQUE_LIMIT

PUSH = 40.0 * np.sqrt(2.0)  # the port's largest force (40 N per axis), N


def _along_velocity(loop, arms, rng):
    """The most power a port can inject: the largest force along the arm's velocity (a random
    direction while the arm is still), and a random force now and then that may withdraw."""
    F = np.zeros((loop.N, 2))
    for i in arms:
        v = loop.dx[i]
        speed = float(np.hypot(*v))
        if speed > 1e-9 and rng.random() > 0.1:
            F[i] = PUSH * v / speed
        else:
            F[i] = rng.uniform(-40.0, 40.0, 2)
    return F


def _run(sc, arms, periods, seed=0):
    """Requested forces, applied forces and the velocities at each period's start, (K, N, 2)."""
    loop = ce.ClosedLoop(sc)
    rng = np.random.default_rng(seed)
    req, applied, vel = [], [], []
    for _ in range(periods):
        F = _along_velocity(loop, arms, rng)
        vel.append(loop.dx.copy())
        status = loop.step(F)
        req.append(F)
        applied.append(loop.force.copy())
        if status != "ok":
            break
    return np.array(req), np.array(applied), np.array(vel), loop


@pytest.mark.parametrize("plant", ["analytic", "pymunk"])
@pytest.mark.parametrize("refill", [0.0, 0.5])
def test_energy_injected_never_exceeds_the_budget(plant, refill):
    """Over every time window of length t, the energy the port injected, summed here from the
    recorded force and velocity as max(F . v, 0) dt, is at most capacity + refill * t; the
    attacker's push empties the tank (so the bound binds) and without a tank it injects more."""
    budget, dt = 2.0, 0.005
    periods = 800 if plant == "pymunk" else 3000
    sc = ce.robust_scenario(alpha=1.0, plant=plant, port_energy=budget, port_refill=refill)
    req, applied, vel, _ = _run(sc, [0, 3], periods)
    for arm in (0, 3):
        P = np.einsum("kj,kj->k", applied[:, arm], vel[:, arm])
        S = np.concatenate([[0.0], np.cumsum(np.maximum(P, 0.0) * dt)])  # energy injected by period k
        t = np.arange(S.size) * dt
        slack = S - refill * t  # every window [a, b]: S_b - S_a - refill (t_b - t_a) <= budget
        worst = np.max(slack - np.minimum.accumulate(slack))
        assert worst <= budget * (1 + 1e-12)
        assert worst >= 0.99 * budget  # the tank was emptied: the bound is what held the push
        asked = np.einsum("kj,kj->k", req[:, arm], vel[:, arm])
        assert np.any(asked > P + 1e-9)  # some pushes were scaled
    free_req, free_applied, free_vel, _ = _run(sc.replace(port_energy=None, port_refill=0.0), [0, 3], periods)
    assert np.array_equal(free_req, free_applied)
    P_free = np.einsum("kj,kj->k", free_applied[:, 0], free_vel[:, 0])
    assert np.sum(np.maximum(P_free, 0.0)) * dt > 2 * (budget + refill * periods * dt)


@pytest.mark.parametrize("plant", ["analytic", "pymunk"])
def test_withdrawing_power_is_never_scaled(plant):
    """An empty tank (port_energy = 0, no refill): a force whose power F . v is <= 0 is applied as
    requested, bit for bit; one that would inject is scaled to nothing."""
    sc = ce.robust_scenario(alpha=1.0, plant=plant, port_energy=0.0)
    req, applied, vel, loop = _run(sc, range(6), 600, seed=3)
    P = np.einsum("knj,knj->kn", req, vel)
    withdraw = P <= 0.0
    assert withdraw.sum() > 100 and (~withdraw).sum() > 100
    assert np.array_equal(applied[withdraw], req[withdraw])
    assert np.array_equal(applied[~withdraw], np.zeros_like(req[~withdraw]))
    assert np.array_equal(loop.port_level, np.zeros(6))


def test_port_unchanged_when_the_tank_never_empties():
    """A tank too large to empty: the episode is the one without a tank, bit for bit (every
    observation, reward, info and the plant state), and the tank's level falls by exactly the
    energy injected, summed here from the force and velocity recorded every control period."""
    kw = dict(alpha=0.05, plant="analytic", target="random", duration=5.0, engage_time=1.0, **ce.ROBUST)
    big = 1e6
    runs = []
    for extra in ({}, {"port_energy": big}):
        env = ce.OperatorEnv(torque_limit=TABLE_I_TORQUE_LIMIT, **kw, **extra)
        obs, _ = env.reset(seed=4)
        loop = env.unwrapped.task.loop
        periods = []  # (force held over the period, velocity at its start)
        start = [loop.dx[0].copy()]

        def record(lp, start=start, periods=periods):
            periods.append((lp.force[0].copy(), start[0]))
            start[0] = lp.dx[0].copy()

        loop.recorder = record
        rng = np.random.default_rng(0)
        out, done = [obs], False
        while not done:
            obs, r, term, trunc, info = env.step(rng.uniform(-1, 1, 2).astype(np.float32))
            out.append((obs, r, term, trunc, dict(info)))
            done = term or trunc
        out.append((loop.q.copy(), loop.dq.copy(), loop.theta_hat.copy(), loop.vartheta_hat.copy()))
        injected = sum(max(float(F @ v), 0.0) for F, v in periods) * loop.dt
        runs.append((out, None if loop.port_level is None else loop.port_level.copy(), injected, len(periods)))
        env.close()
    (plain, _, _, _), (tank, level, injected, k) = runs
    assert k == 1000
    for item in tank[1:-1]:  # what only a tank's infos carry: its level, and the force averaged
        info = item[4]
        assert 0.0 <= info.pop("port_level") <= big
        np.testing.assert_allclose(info["force_applied"], info["force"], rtol=1e-15, atol=0)
        info["force_applied"] = info["force"]
    assert_episodes_equal(plain, tank)
    assert level is not None and injected > 1.0
    assert level[0] == pytest.approx(big - injected, rel=0, abs=1e-6)
    assert np.array_equal(level[1:], np.full(5, big))  # arms no operator pushes keep a full tank


def assert_episodes_equal(a, b):
    assert len(a) == len(b)
    assert np.array_equal(a[0], b[0])
    for (oa, ra, ta, ua, ia), (ob, rb, tb, ub, ib) in zip(a[1:-1], b[1:-1]):
        assert np.array_equal(oa, ob) and ra == rb and ta == tb and ua == ub
        assert ia.keys() == ib.keys()
        for k in ia:
            assert np.array_equal(np.asarray(ia[k]), np.asarray(ib[k])), k
    for x, y in zip(a[-1], b[-1]):
        assert np.array_equal(x, y)


def _hostile_actions(task):
    """Each agent pushes along its arm's velocity with the largest action (power into the port)."""
    v = task.loop.dx.reshape(task.B, task.n, 2)[:, task.cfg.arms]
    speed = np.linalg.norm(v, axis=2, keepdims=True)
    return np.where(speed > 1e-9, v / np.maximum(speed, 1e-300), 0.7)


@pytest.mark.parametrize("plant", ["analytic", "pymunk"])
def test_batched_worlds_are_single_worlds_bit_for_bit(plant):
    """Three noisy worlds of one task, their tanks emptied by a push along the velocity, give the
    three single tasks' episodes bit for bit, and a seeded run repeats itself."""
    cfg = make_config(
        operators={"operator_0": 0, "operator_1": 3},
        target="random",
        engage_time=0.5,
        duration=2.0 if plant == "pymunk" else 6.0,
        alpha=1.0,
        plant=plant,
        noise=PAPER_NOISE,
        torque_limit=TABLE_I_TORQUE_LIMIT,
        port_energy=0.5,
        port_refill=0.2,
        **ce.ROBUST,
    )
    seeds = [11, 12, 13]

    def play(task, worlds_seeds):
        for b, s in enumerate(worlds_seeds):
            task.reset_copy(b, np.random.default_rng(s))
        rows = []
        for _ in range(cfg.max_agent_steps):
            task.step(_hostile_actions(task))
            rows.append((task.observe().copy(), task.loop.force.copy(), task.loop.port_level.copy()))
        return rows

    batched = play(OperatorTask(cfg, copies=3), seeds)
    assert batched[-1][2].reshape(3, 6)[:, [0, 3]].min() < 0.5 * 0.2  # the tanks ran dry
    for b, s in enumerate(seeds):
        single = play(OperatorTask(cfg), [s])
        for (ob, fb, lb), (os_, fs, ls) in zip(batched, single):
            assert np.array_equal(ob[b], os_[0])
            assert np.array_equal(fb[6 * b : 6 * b + 6], fs)
            assert np.array_equal(lb[6 * b : 6 * b + 6], ls)
    again = play(OperatorTask(cfg, copies=3), seeds)
    assert all(all(np.array_equal(x, y) for x, y in zip(r1, r2)) for r1, r2 in zip(batched, again))


def test_tank_in_snapshots():
    """A copy restored from a snapshot continues with the tank's level at the snapshot."""
    sc = ce.robust_scenario(alpha=1.0, plant="analytic", port_energy=1.0)
    loop = ce.ClosedLoop(sc)
    rng = np.random.default_rng(1)
    for _ in range(200):
        loop.step(_along_velocity(loop, [0], rng))
    snap = copy.deepcopy(loop.snapshot(0))
    assert 0.0 <= snap["port_level"][0] < 1.0
    other = ce.ClosedLoop(sc)
    other.restore(0, snap, 5)
    assert np.array_equal(other.port_level, loop.port_level)


@pytest.mark.parametrize(
    "field, value",
    [
        ("port_energy", -1.0),
        ("port_energy", float("nan")),
        ("port_energy", float("inf")),
        ("port_energy", "big"),
        ("port_energy", True),
        ("port_refill", -0.1),
        ("port_refill", float("nan")),
        ("port_refill", "fast"),
    ],
)
def test_bad_tank_settings_name_the_field_and_the_value(field, value):
    extra = {"port_energy": 1.0} if field == "port_refill" else {}
    with pytest.raises(ValueError, match=field) as err:
        ce.paper_scenario(**{field: value}, **extra)
    assert repr(value) in str(err.value)


def test_a_refill_without_a_tank_is_an_error():
    with pytest.raises(ValueError, match=r"port_refill=0\.5 .*needs port_energy"):
        ce.paper_scenario(port_refill=0.5)


def test_the_law_on_a_few_closed_forms():
    """port_tank by hand: a push within the tank is applied and paid; one beyond it is scaled to
    what the tank holds (refill first, capped at the capacity); a withdrawal is untouched and
    pays nothing; a power beyond the floats that is not a withdrawal becomes no force."""
    from consensus_env.port import port_tank

    F = np.array([[10.0, 0.0], [10.0, 0.0], [-10.0, 0.0], [1e300, 1e300], [-1e300, -1e300], [1e300, -1e300]])
    v = np.array([[1.0, 5.0], [4.0, 0.0], [2.0, 0.0], [1e300, 1e300], [1e300, 1e300], [1e300, 1e300]])
    level = np.array([1.0, 0.1, 0.0, 1.0, 0.5, 1.0])
    applied, after = port_tank(F, v, level, capacity=1.0, refill=2.0, dt=0.01)
    # refill 0.02 J, capped at 1: available (1, 0.12, 0.02, 1, 0.52, 1)
    assert np.array_equal(applied[0], F[0]) and after[0] == pytest.approx(1.0 - 0.1)
    assert applied[1] == pytest.approx(F[1] * 0.12 / 0.4) and after[1] == 0.0
    assert np.array_equal(applied[2], F[2]) and after[2] == pytest.approx(0.02)
    assert np.array_equal(applied[3], [0.0, 0.0]) and after[3] == 0.0
    assert np.array_equal(applied[4], F[4]) and after[4] == pytest.approx(0.52)
    assert np.array_equal(applied[5], [0.0, 0.0]) and after[5] == 0.0


def test_a_recording_with_a_tank_replays_bit_for_bit(tmp_path):
    """A recorded episode carries the tank in its settings and replays bit for bit; the tank
    acted in it (the same pushes without a tank give another episode)."""
    from consensus_env.recording import load_recording, record_episodes
    from consensus_env.replaying import replay

    kw = dict(alpha=1.0, plant="analytic", engage_time=1.0, duration=3.0, **ce.ROBUST)

    def push(obs):
        return np.array([1.0, 1.0], dtype=np.float32)

    runs = {}
    for energy in (0.5, None):
        d = record_episodes(push, [2], tmp_path / f"tank{energy}", operator="push", port_energy=energy, **kw)
        rec = load_recording(d)
        assert rec.make_env().unwrapped.config.scenario.port_energy == energy
        runs[energy] = rec.episodes[0].observations
    assert replay(tmp_path / "tank0.5", check=True).ok
    assert not np.array_equal(runs[0.5], runs[None])


def test_the_info_says_what_the_port_applied_and_what_its_tank_holds():
    """``info["force_applied"]`` is the force on the plant averaged over the agent step (read here
    from every control period), ``info["port_level"]`` the agent's arm's tank; with the tank
    empty the applied force falls short of the one asked for, and without a port feature the
    info has no level and ``force_applied`` is ``force`` bit for bit."""
    E = 2.0
    env = ce.OperatorEnv(alpha=1.0, plant="analytic", duration=6.0, engage_time=0.5, port_energy=E, **ce.ROBUST)
    _, info = env.reset(seed=1)
    assert info["port_level"] == E and np.array_equal(info["force_applied"], np.zeros(2))
    task = env.unwrapped.task
    loop, arm = task.loop, int(task.cfg.arms[0])
    periods = []
    loop.recorder = lambda lp: periods.append(lp.force[arm].copy())
    short, done = 0, False
    while not done:
        periods.clear()
        _, _, term, trunc, info = env.step(_hostile_actions(task)[0, 0].astype(np.float32))
        assert len(periods) == task.cfg.periods_per_action
        np.testing.assert_allclose(info["force_applied"], np.mean(periods, axis=0), rtol=1e-12, atol=1e-12)
        assert info["port_level"] == loop.port_level[arm] and 0.0 <= info["port_level"] <= E
        short += np.hypot(*info["force_applied"]) < np.hypot(*info["force"]) - 1.0
        done = term or trunc
    assert short > 10  # the tank cut the force on many steps (the check could fail)
    env.close()
    plain = ce.OperatorEnv(alpha=1.0, plant="analytic", duration=1.0, engage_time=0.5, **ce.ROBUST)
    plain.reset(seed=1)
    for _ in range(5):
        _, _, _, _, info = plain.step(np.array([0.7, -0.4], dtype=np.float32))
        assert "port_level" not in info and np.array_equal(info["force_applied"], info["force"])
    plain.close()


def test_on_the_step_that_fails_force_applied_averages_the_periods_that_ran():
    """A world that fails mid-step stops early: ``force_applied`` is the mean over the control
    periods it ran (read here from each), not the sum spread over the whole step."""
    env = ce.OperatorEnv(
        alpha=1.0, plant="analytic", duration=5.0, engage_time=0.5, port_energy=50.0, torque_limit=60.0,
        saturation_time=0.012,
    )  # fmt: skip
    env.reset(seed=0)
    task = env.unwrapped.task
    loop, arm = task.loop, int(task.cfg.arms[0])
    periods = []
    loop.recorder = lambda lp: periods.append(lp.force[arm].copy())
    _, _, term, _, info = env.step(np.array([1.0, 1.0], dtype=np.float32))
    assert term and info["status_code"] == ce.STATUSES.index("saturated")
    assert 0 < len(periods) < task.cfg.periods_per_action  # it failed mid-step (the check could fail)
    np.testing.assert_allclose(info["force_applied"], np.mean(periods, axis=0), rtol=1e-12, atol=0)
    env.close()


def test_hiding_behind_an_empty_tank_does_not_lower_the_effort_cost():
    """A hostile policy pushing hard through an empty tank (nothing injecting gets through) pays
    the effort of the force it asks for, step by step exactly as without a tank: the effort
    term is ``-w_effort |F|^2 dt`` of the requested force, so the tank opens no loophole."""
    kw = dict(
        alpha=1.0, plant="analytic", duration=3.0, engage_time=0.5, torque_limit=TABLE_I_TORQUE_LIMIT, **ce.ROBUST
    )
    runs = []
    for extra in ({}, {"port_energy": 0.0}):
        env = ce.OperatorEnv(**kw, **extra)
        env.reset(seed=2)
        task = env.unwrapped.task
        steps, done = [], False
        while not done:
            action = _hostile_actions(task)[0, 0].astype(np.float32)
            _, _, term, trunc, info = env.step(action)
            steps.append((info["reward_effort"], info["force"].copy(), info["force_applied"].copy()))
            done = term or trunc
        runs.append(steps)
        env.close()
    plain, empty = runs
    assert all(e < 0 for e, _, _ in plain)  # the hostile policy pays for its force without a tank too
    w, dt = ce.envs.core.make_config().weights["effort"], ce.envs.core.make_config().action_period
    for effort, force, _ in empty:
        assert effort == pytest.approx(-w * float(force @ force) * dt, rel=1e-12)
    assert sum(np.hypot(*a) < np.hypot(*f) - 1.0 for _, f, a in empty) > len(empty) // 2  # the tank did cut
