"""Breaking the network never pays: failures terminate, are priced, and the robust options hold.

Hostile operators (constant full force, bang-bang, random) act on random targets with the
paper's measurement noise at every setting of the benchmark's sweep; whenever one breaks the
closed loop, its return must be below the zero operator's on that seed.  Under Operator-v0's
semantics (``failure="truncate"``) the same policies *do* profit, which is what the price is for.
"""

import copy
import pickle

import numpy as np
import pytest

import consensus_env as ce
from baselines.experiments.benchmark import ALPHAS, KIS
from baselines.experiments.evaluate import evaluate
from baselines.policies.hostile import ConstantPolicy, hostile_policies
from consensus_env.envs.core import OBS, make_config, worst_step_cost

NOISE = (0.002, 0.005, 0.01)
SHORT = dict(engage_time=2.0, duration=4.0, noise=NOISE, target="random")
CELLS = [("dynamic", a, None) for a in ALPHAS] + [("kinematic", 0.0, k) for k in KIS]


def _returns(policy, cell, seeds, **kwargs):
    controller, alpha, KI = cell
    r = evaluate(policy, seeds=seeds, alpha=alpha, controller=controller, KI=KI, **{**SHORT, **kwargs})
    return [(e["return"], e["status"]) for e in r["per_episode"]]


def test_hostile_failures_never_pay_at_any_setting():
    seeds = [31, 32]
    steps = round(SHORT["duration"] / 0.05)
    failed = 0
    for cell in CELLS:
        zero = _returns("zero", cell, seeds)
        assert all(s == "ok" for _, s in zero), (cell, zero)
        for name, policy in hostile_policies(steps, seed=5).items():
            for (ret, status), (z, _), seed in zip(_returns(policy, cell, seeds), zero, seeds):
                if status != "ok":
                    failed += 1
                    assert ret < z, f"{name} at {cell}, seed {seed}: failing returned {ret:.3f} >= zero's {z:.3f}"
    assert failed >= 10, "the sweep must contain failures, or it tests nothing"


def test_under_v0_semantics_breaking_the_network_pays():
    """The control experiment: with an unpriced truncation the full pull toward the base ends the
    episode early and returns more than doing nothing."""
    cell = ("dynamic", 1.0, None)
    kw = dict(duration=10.0, failure="truncate")
    pull = ConstantPolicy(5 * np.pi / 4)
    hostile = _returns(pull, cell, [3, 4], **kw)
    zero = _returns("zero", cell, [3, 4], **kw)
    assert all(s != "ok" for _, s in hostile)
    assert all(h > z for (h, _), (z, _) in zip(hostile, zero))
    priced = _returns(pull, cell, [3, 4], duration=10.0)
    assert all(p < z for (p, _), (z, _) in zip(priced, zero))


def test_fixed_failure_price_and_bound_closed_form():
    env = ce.OperatorEnv(alpha=1.0, target="random", engage_time=1.0, duration=5.0, failure_price=123.0)
    env.reset(seed=2)
    total, prices = 0.0, []
    while True:
        obs, r, term, trunc, info = env.step(np.array([-1.0, -1.0], dtype=np.float32))
        total += r
        prices.append(info["failure_price"])
        if term or trunc:
            break
    assert term and info["failed"] and prices[-1] == 123.0 and all(p == 0.0 for p in prices[:-1])
    assert info["return"] == pytest.approx(total)
    cfg = make_config(target=(3.0, 4.0))
    reach = max(a.l1 + a.l2 for a in ce.PAPER_ARMS)  # the consensus lies within it of every base
    expected = (1.0 * (reach + 2 * cfg.scenario.gap_limit + 5.0) ** 2 + 1e-3 * 2 * 40.0**2) * 0.05
    assert worst_step_cost(cfg, np.array([3.0, 4.0])) == pytest.approx(expected, rel=1e-12)
    with pytest.raises(ValueError, match="failure_price"):
        ce.OperatorEnv(failure_price=-1.0)
    with pytest.raises(ValueError, match="failure_price"):
        ce.OperatorEnv(failure_price="max")
    with pytest.raises(ValueError, match="failure"):
        ce.OperatorEnv(failure="ignore")


def test_det_guard_catches_a_fold_between_samples():
    """An elbow started just short of pi and folded hard passes pi between two samples: the
    estimated Jacobian's determinant changes sign without ever being inside (-det_min, det_min).
    The run must still end "singular"."""
    q0 = np.array(ce.PAPER_Q0)
    q0[0, 1] = np.pi - 0.02
    sc = ce.paper_scenario(q0=q0, det_min=1e-9, alpha=1.0)
    loop = ce.ClosedLoop(sc)
    F = np.zeros((6, 2))
    F[0] = -400.0 * loop.x[0] / np.linalg.norm(loop.x[0])  # push the tip toward the base
    dets = []
    for _ in range(400):
        status = loop.step(F)
        dets.append(loop.controller.det[0].copy())
        if status != "ok":
            break
    assert status == "singular"
    assert np.sign(dets[-1]) != np.sign(dets[-2])
    assert min(abs(dets[-1]), abs(dets[-2])) > sc.det_min, "the crossing must skip the det_min band"


def test_every_controller_state_is_watched():
    loop = ce.ClosedLoop(ce.paper_scenario())
    for _ in range(5):
        loop.step()
    x_before = loop.x.copy()
    loop.controller.int_dxo[3, 1] = np.inf
    assert loop.step() == "diverged"
    assert np.all(np.isfinite(loop.x)) and np.array_equal(loop.x, x_before)
    loop = ce.ClosedLoop(ce.paper_scenario(controller="kinematic"))
    loop.controller.vartheta_hat[:] = np.nan  # unused by the PI servo, still watched
    assert loop.step() == "diverged"


def test_active_mask_must_have_one_bool_per_copy():
    loop = ce.ClosedLoop(ce.paper_scenario(), seeds=[0, 1])
    for bad in (np.array([True]), np.array([True, False, True]), np.array([1, 0])):
        with pytest.raises(ValueError, match="active"):
            loop.step(active=bad)


def test_time_and_work_inputs_are_bounded_before_any_work():
    with pytest.raises(ValueError, match="duration"):
        ce.simulate(ce.paper_scenario(), 1e9)
    with pytest.raises(ValueError, match="record_every"):
        ce.simulate(ce.paper_scenario(), 3600.0)
    with pytest.raises(ValueError, match="engage_time"):
        ce.OperatorEnv(engage_time=1e7)
    with pytest.raises(ValueError, match="duration"):
        ce.OperatorEnv(duration=1e6)
    with pytest.raises(ValueError, match="action_period"):
        ce.OperatorEnv(action_period=60.0, duration=30.0)
    for name, value in (("substeps", 10**6), ("iterations", 10**5), ("dt", True)):
        with pytest.raises(ValueError, match=name):
            ce.paper_scenario(**{name: value})


def test_random_targets_need_arms_long_enough():
    short = [ce.ArmParams(m1=1, m2=1, I1=0.1, I2=0.1, l1=0.3, l2=0.3, lc1=0.15, lc2=0.15)] * 6
    with pytest.raises(ValueError, match="target"):
        ce.OperatorEnv(arms=short, target="random")
    env = ce.OperatorEnv(arms=short, target=(0.3, 0.1))
    with pytest.raises(ValueError, match="target"):
        env.reset(seed=0, options={"target": "random"})


def test_vector_env_copies_and_validates_every_seed_first():
    venv = ce.OperatorVectorEnv(num_envs=3, engage_time=0.5, duration=0.5)
    for clone in (pickle.loads(pickle.dumps(venv)), copy.deepcopy(venv)):
        assert clone.num_envs == 3
    venv.reset(seed=10)
    obs = venv.step(np.zeros((3, 2)))[0]
    states = [r.bit_generator.state for r in venv._rngs]
    for bad in (dict(seed=[1, 2, -1]), dict(seed=[7, 8, 9], options={"target": "nowhere"})):
        with pytest.raises(ValueError):
            venv.reset(**bad)
        assert np.array_equal(venv.task.observe()[:, 0], obs), "a rejected reset must not touch any world"
        assert [r.bit_generator.state for r in venv._rngs] == states, "nor re-seed any world"
    clone = pickle.loads(pickle.dumps(venv))
    a, b = clone.reset(seed=4)[0], venv.reset(seed=4)[0]
    assert np.array_equal(a, b)


@pytest.mark.parametrize("api", ["vector-next", "vector-same", "parallel-two-operators"])
def test_a_failed_episode_returns_exactly_the_survivable_floor(api):
    """Under the default price a failed episode returns -T * worst_step_cost (per agent, its own
    target), in the vector env under both autoresets and with several operators."""
    from gymnasium.vector import AutoresetMode

    kw = dict(alpha=1.0, engage_time=1.0, duration=5.0)
    pull = np.array([-1.0, -1.0], dtype=np.float32)
    if api.startswith("vector"):
        mode = AutoresetMode.NEXT_STEP if api == "vector-next" else AutoresetMode.SAME_STEP
        env = ce.OperatorVectorEnv(num_envs=2, autoreset_mode=mode, **kw)
        env.reset(seed=0)
        ret = np.zeros(2)
        for _ in range(env.config.max_agent_steps):
            _, r, term, trunc, info = env.step(np.stack([pull, np.zeros(2, np.float32)]))
            ret += r
            if term[0]:
                break
        assert term[0] and not term[1]
        last = info["final_info"] if api == "vector-same" else info
        target = np.asarray(last["target"][0])
        floor = env.config.max_agent_steps * worst_step_cost(env.config, target)
        assert ret[0] == pytest.approx(-floor, rel=1e-12) and last["return"][0] == pytest.approx(ret[0], rel=1e-12)
        return
    env = ce.parallel_env(operators={"a": 0, "b": 3}, target={"a": (2.0, 1.0), "b": (10.0, -5.0)}, **kw)
    env.reset(seed=0)
    ret = {"a": 0.0, "b": 0.0}
    while env.agents:
        _, r, term, trunc, infos = env.step({"a": pull, "b": pull})
        for k in ret:
            ret[k] += r[k]
    assert term["a"] and term["b"] and infos["a"]["failed"]
    for name, target in (("a", (2.0, 1.0)), ("b", (10.0, -5.0))):
        floor = env.config.max_agent_steps * worst_step_cost(env.config, np.array(target))
        assert ret[name] == pytest.approx(-floor, rel=1e-12)


def test_worst_step_cost_bounds_every_surviving_step():
    """The bound the price rests on: no step of a surviving episode costs more, whatever the
    hostile operator does."""
    cfg = make_config(target="random", alpha=0.05, noise=(0.002, 0.005, 0.01), engage_time=1.0, duration=4.0)
    steps = cfg.max_agent_steps
    for policy in hostile_policies(steps, seed=1).values():
        env = ce.OperatorEnv(
            **{
                **dict(alpha=0.05, target="random", engage_time=1.0, duration=4.0),
                "noise": (0.002, 0.005, 0.01),
                **ce.ROBUST,
            }
        )
        obs, info = env.reset(seed=5)
        bound = worst_step_cost(env.config, np.asarray(info["target"]))
        while True:
            obs, r, term, trunc, info = env.step(policy(obs))
            assert -r <= bound
            if term or trunc:
                break


@pytest.mark.parametrize(
    "bad",
    [
        dict(weights=np.array([[0, 0.5j], [0.5, 0]])),
        dict(weights=np.array([[False, True], [True, False]])),
        dict(weights=[[0, 0.5], [0.5, 0]], delays=True),
        dict(weights=[[0, 0.5], [0.5, 0]], dt=True),
        dict(weights=[[0, 0.5], [0.5, 0]], dt=1e-300),
    ],
    ids=["complex", "bool-weights", "bool-delays", "bool-dt", "tiny-dt"],
)
def test_network_refuses_non_real_numbers(bad):
    with pytest.raises(ValueError):
        ce.Network(**bad)


def test_robust_configuration_keeps_the_breaking_policies_up():
    """Where the paper's configuration fails (the pull that folds the elbow at alpha = 1, the PD
    operator's adaptive drift at alpha = 10 on a far target), the robust one holds."""
    pull = ConstantPolicy(5 * np.pi / 4)
    kw = dict(duration=10.0)
    paper = _returns(pull, ("dynamic", 1.0, None), [3, 4], **kw)
    robust = _returns(pull, ("dynamic", 1.0, None), [3, 4], **kw, **ce.ROBUST)
    assert all(s != "ok" for _, s in paper) and all(s == "ok" for _, s in robust)


@pytest.mark.parametrize("name", ["V-B alpha=10", "V-B alpha=0.05", "V-C KI=10"])
def test_robust_configuration_keeps_the_paper_values(name):
    spec = ce.PRESETS[name]
    op = ce.PDOperator()
    a = ce.simulate(ce.preset(name), spec["duration"], op, record_every=100)
    b = ce.simulate(ce.preset(name).replace(**ce.ROBUST), spec["duration"], op, record_every=100)
    assert a.status == b.status == "ok"
    assert np.all(np.abs(b.final_mean - a.final_mean) < 2e-3)


def test_table_i_torque_limit_is_one_a_table_i_arm_could_have():
    """The torque limit the attack counts against holds the operator port's largest force at the
    longest reach of Table I (the shoulder's static load |F| (l1 + l2), |F| = sqrt(2) max_force)
    and the loop's own peak torque over the start of Sec. V-A (alpha = 10, no operator), with at
    most twice the larger of the two: a motor a Table I arm could have, not one chosen never to
    saturate."""
    from consensus_env.model import PAPER_ARMS
    from consensus_env.scenarios import TABLE_I_TORQUE_LIMIT as limit

    port = np.sqrt(2) * make_config().max_force * max(a.l1 + a.l2 for a in PAPER_ARMS)
    loop = ce.ClosedLoop(ce.paper_scenario(plant="analytic"))
    peak = 0.0
    for _ in range(400):  # the first 2 s hold the loop's largest torques
        assert loop.step() == "ok"
        peak = max(peak, float(np.abs(loop.tau).max()))
    assert port < limit and peak < limit <= 2 * max(port, peak), (port, peak, limit)
    assert ce.robust_scenario(torque_limit=limit).torque_limit == limit
    with pytest.raises(ValueError, match="torque_limit"):
        ce.robust_scenario(torque_limit=-limit)


def test_robust_options_are_validated():
    with pytest.raises(ValueError, match="vartheta_hat0"):
        ce.paper_scenario(vartheta_bounds=(1.0, 30.0))  # the paper's vartheta_hat(0) = 0 lies outside
    with pytest.raises(ValueError, match="elbow"):
        ce.paper_scenario(elbow_limits=(2.0, 3.0))  # PAPER_Q0's elbows lie outside
    for name, value in (("sigma", -1.0), ("e_mod", np.nan), ("torque_limit", 0.0), ("vartheta_bounds", (0, 1, 2))):
        with pytest.raises(ValueError, match=name):
            ce.paper_scenario(**{name: value})
    assert OBS.ELAPSED == 8 and ce.OperatorEnv().observation_space.shape == (OBS.LOCAL_SIZE,)


def test_a_price_that_would_not_stay_finite_is_refused():
    with pytest.raises(ValueError, match="failure price"):
        ce.OperatorEnv(gap_limit=1e200)
    with pytest.raises(ValueError, match="failure_price"):
        ce.OperatorEnv(failure="truncate", failure_price=5.0)


def test_tank_configuration_is_robust_with_the_motors_and_a_tank():
    """``CONFIGURATIONS["tank"]``: ROBUST, the Table I torque limit and a 5 J tank per port;
    ``"guarded"`` adds the refill and the bands at the elbow's stops."""
    from consensus_env.scenarios import CONFIGURATIONS, TABLE_I_TORQUE_LIMIT, TANK, configuration

    assert CONFIGURATIONS["tank"] is TANK
    assert CONFIGURATIONS["guarded"] == dict(TANK, port_refill=0.5, port_stop_band=0.1, adaptation_stop_band=0.02)
    assert configuration("tank") == dict(ce.ROBUST, torque_limit=TABLE_I_TORQUE_LIMIT, port_energy=5.0)
    sc = ce.paper_scenario(**configuration("tank"))
    assert sc.port_energy == 5.0 and sc.port_refill == 0.0 and sc.torque_limit == TABLE_I_TORQUE_LIMIT


def _run_pd(sc, duration):
    """``simulate``'s loop by hand (the PD operator of Sec. V): the final positions and the least
    level of robot 1's tank (None without a tank)."""
    loop, op = ce.ClosedLoop(sc, seed=0), ce.PDOperator()
    least = None if loop.port_level is None else float(loop.port_level[0])
    for _ in range(int(round(duration / sc.dt))):
        assert loop.step(op.force(loop.t, loop.x, loop.dx)) == "ok"
        if least is not None:
            least = min(least, float(loop.port_level[0]))
    return loop.x.copy(), least


@pytest.mark.parametrize("config", ["tank", "guarded"])
@pytest.mark.parametrize("name", ["V-B alpha=0.05", "V-C KI=0"])
def test_the_paper_operator_never_empties_the_tank_so_sec_v_is_robust_with_the_motors(name, config):
    """Sec. V's PD operator under TANK (and GUARDED, whose refill only raises the level and whose
    bands act only near the elbow's stops) never empties its 5 J tank (the least level stays
    above 0 all run), so every Sec. V run is the one under ROBUST and the torque limit alone, bit
    for bit, and its consensus within 2 mm of the paper's configuration."""
    from consensus_env.scenarios import CONFIGURATIONS, TANK

    duration = ce.PRESETS[name]["duration"]
    base = ce.preset(name).replace(plant="analytic")
    no_tank = {k: v for k, v in TANK.items() if k != "port_energy"}
    x_tank, least = _run_pd(base.replace(**CONFIGURATIONS[config]), duration)
    x_plain, _ = _run_pd(base.replace(**no_tank), duration)
    x_paper, _ = _run_pd(base, duration)
    assert least is not None and 0.0 < least < 5.0  # the operator drew on the tank, never emptied it
    assert np.array_equal(x_tank, x_plain)
    assert np.all(np.abs(x_tank.mean(axis=0) - x_paper.mean(axis=0)) < 2e-3)


def test_a_configurations_label_is_the_named_one_it_equals_or_extends():
    """``configuration_label``: the name of the configuration the fields equal; else the largest
    one whose every field they hold, with the others; the paper's (no fields) when none fits."""
    from consensus_env.scenarios import CONFIGURATIONS, GUARDED, ROBUST, TANK, configuration_label

    assert [configuration_label(c) for c in CONFIGURATIONS.values()] == list(CONFIGURATIONS)
    assert configuration_label(dict(ROBUST, torque_limit=300.0, port_energy=5.0)) == "tank"
    assert configuration_label(dict(TANK, port_refill=0.25)) == "tank + port_refill=0.25"
    assert configuration_label(dict(GUARDED, alpha=2.0)) == "guarded + alpha=2.0"
    changed = dict(ROBUST, theta_bounds=(0.5, 5.0))  # a robust field changed: robust does not fit
    assert configuration_label(changed) == "paper + " + ", ".join(f"{k}={v!r}" for k, v in changed.items())
