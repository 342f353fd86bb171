"""The extension points of the plants and the network links: every registered plant meets the
written Plant protocol (checked by behaviour, not only by member names), the registries are the
one list their names come from, a link model registered outside the package runs and is
recorded, and the serialised forms (including the first form of recordings and of pickles) still
read."""

from __future__ import annotations

import copy
import json
import pickle

import numpy as np
import pytest
from extension_examples import restoring_registries

import consensus_env as ce
from consensus_env import codec, link_models
from consensus_env.graph import NETWORK_KINDS
from consensus_env.link_models import LINK_MODELS, LOSS_MODELS, Bernoulli, GilbertElliott, Jitter
from consensus_env.links import LinkProcess
from consensus_env.network import Network, SwitchingNetwork, paper_split
from consensus_env.plants import PLANT_MEMBERS, PLANTS, Plant, base, plant_factory, register_plant
from consensus_env.plants.analytic import AnalyticWorld
from consensus_env.recording import decode, encode
from consensus_env.simulation import make_world


def _json(value):
    return decode(json.loads(json.dumps(encode(value))))


# --- plants --------------------------------------------------------------------------------------
@pytest.mark.parametrize("name", list(PLANTS))
def test_every_registered_plant_meets_the_protocol(name):
    check_plant(name)


def check_plant(name):
    """The Plant protocol of the plant ``name``, by behaviour."""
    sc = ce.paper_scenario(plant=name)
    B, n = 2, sc.n
    w = make_world(sc, B)
    assert isinstance(w, Plant) and all(hasattr(w, m) for m in PLANT_MEMBERS)
    assert (w.n, w.B) == (n, B)
    for a in (w.q, w.dq, w.x, w.dx):
        assert a.shape == (B * n, 2)
    np.testing.assert_allclose(w.q, np.tile(sc.q0, (B, 1)), atol=1e-9)  # at rest at q0
    np.testing.assert_allclose(w.dq, 0.0, atol=1e-9)
    l1, l2 = sc.arms[0].l1, sc.arms[0].l2  # x = f(q) of arm 0 (eq. 2)
    q1, q2 = w.q[0]
    np.testing.assert_allclose(w.x[0], [l1 * np.cos(q1) + l2 * np.cos(q1 + q2), l1 * np.sin(q1) + l2 * np.sin(q1 + q2)])
    assert w.gap.shape == (B,)
    ok = w.healthy(sc.gap_limit, sc.speed_limit)
    assert ok.shape == (B,) and ok.all()
    assert not w.healthy(sc.gap_limit, -1.0).any()  # a speed limit no state meets
    tau = np.tile([[0.5, -0.2]], (B * n, 1))
    snap = w.snapshot(0)
    w.step(tau)
    moved = w.q[:n].copy()
    assert not np.array_equal(moved, sc.q0)
    frozen = w.q[n:].copy()
    w.step(tau, np.ones((B * n, 2)), np.array([True, False]))  # world 1 stopped: frozen
    np.testing.assert_array_equal(w.q[n:], frozen)
    w.restore(0, snap)
    np.testing.assert_array_equal(w.q[:n], make_world(sc, 1).q)
    w.step(tau, None, np.array([True, False]))
    np.testing.assert_array_equal(w.q[:n], moved)  # the restored world repeats its period bit for bit
    w.rebuild(1, sc.q0)
    np.testing.assert_allclose(w.q[n:], sc.q0, atol=1e-9)
    np.testing.assert_allclose(w.dq[n:], 0.0, atol=1e-9)


def test_the_protocol_check_catches_a_plant_that_steps_stopped_worlds(monkeypatch):
    class Careless(AnalyticWorld):
        def step(self, tau, force=None, active=None):
            super().step(tau, force, None)  # ignores active: stopped worlds move on

    monkeypatch.setitem(base._FACTORIES, "careless", (Careless.from_scenario, ""))
    with pytest.raises(AssertionError):
        check_plant("careless")


def test_an_unknown_plant_names_the_registered_ones():
    with pytest.raises(ValueError, match=r"unknown plant 'wheeled'; registered plants: \('pymunk', 'analytic'"):
        plant_factory("wheeled")
    with pytest.raises(ValueError, match=r"plant must be one of \('pymunk', 'analytic'.*got 'wheeled'"):
        ce.paper_scenario(plant="wheeled")


def test_registering_a_plant_is_what_a_scenario_and_make_world_read(monkeypatch):
    monkeypatch.setitem(base._FACTORIES, "analytic_copy", (AnalyticWorld.from_scenario, "the same plant"))
    assert "analytic_copy" in PLANTS and "analytic_copy" in ce.scenarios.PLANTS
    sc = ce.paper_scenario(plant="analytic_copy")
    mine, ref = ce.ClosedLoop(sc), ce.ClosedLoop(sc.replace(plant="analytic"))
    for _ in range(50):
        mine.step(), ref.step()
    np.testing.assert_array_equal(mine.x, ref.x)  # built by the registered factory: the same plant


def test_plant_registration_is_validated(monkeypatch):
    with pytest.raises(ValueError, match="already registered"):
        register_plant("pymunk", AnalyticWorld.from_scenario)
    with pytest.raises(ValueError, match="name must be a plant name"):
        register_plant("two words", AnalyticWorld.from_scenario)
    with pytest.raises(ValueError, match="factory must be a callable"):
        register_plant("nothing", None)  # type: ignore[arg-type]
    monkeypatch.setitem(base._FACTORIES, "broken", (lambda sc, copies: object(), ""))
    with pytest.raises(ValueError, match=r"lacks the Plant members \['n', 'B', 'q'"):
        make_world(ce.paper_scenario(plant="broken"))


# --- link models ------------------------------------------------------------------------------------
MODELS = [Jitter(0.1, 0.3), Jitter(0.1, 0.3, "walk", step=2), Bernoulli(0.25), GilbertElliott(0.1, 0.4, 0.05, 0.9)]


@pytest.mark.parametrize("model", MODELS, ids=repr)
def test_each_link_model_serialises_its_own_fields(model):
    fields = model.to_dict()
    assert fields == {f: getattr(model, f) for f in type(model).__dataclass_fields__}
    assert type(model).from_dict(fields) == model
    assert _json(model) == model and type(_json(model)) is type(model)
    assert encode(model) == {"__link__": type(model).__name__, "fields": fields}


def test_the_registries_are_the_lists_of_names():
    assert tuple(LINK_MODELS) == ("Jitter", "Bernoulli", "GilbertElliott")
    assert LOSS_MODELS == ("Bernoulli", "GilbertElliott") and ce.network.DELAY_MODELS == ("Jitter",)
    assert tuple(NETWORK_KINDS) == ("network", "switching")
    with pytest.raises(ValueError, match=r"unknown link model 'Pareto'; registered: \('Jitter', 'Bernoulli'"):
        decode({"__link__": "Pareto", "fields": {}})
    with pytest.raises(ValueError, match=r"unknown network kind 'mesh'; registered: \('network', 'switching'\)"):
        decode({"__Network__": {"kind": "mesh", "args": []}})


class _EveryOther(link_models.LossState):
    def __init__(self, shape):
        super().__init__(shape)
        self.count = np.zeros(shape, dtype=np.int64)

    STATE = ("count",)

    def lost(self, send):
        self.count += send
        return send & (self.count % 2 == 0)


def test_a_loss_model_registered_outside_the_package_runs_and_is_recorded(monkeypatch):
    from dataclasses import dataclass

    @dataclass(frozen=True)
    class EveryOther(link_models.LossModel):
        tag: str = "x"

        @property
        def mean_loss(self) -> float:
            return 0.5

        def start(self, shape, dt):
            return _EveryOther(shape)

    monkeypatch.setitem(LINK_MODELS, "EveryOther", EveryOther)
    net = Network.paper(delay=0.0, loss=EveryOther())
    assert _json(net) == net
    lp = LinkProcess(net, 1)
    edge = lp.Wg[0] > 0
    k = np.zeros(1, dtype=np.int64)
    for step in range(6):
        k[0] = step
        lp.advance(k)
        # zero delay: the packets of even periods arrive, each odd period's is the second and lost
        assert np.all(lp.held[edge] == step - step % 2)
    monkeypatch.delitem(LINK_MODELS, "EveryOther")
    with pytest.raises(ValueError, match="registered loss model"):
        Network.paper(loss=EveryOther())


# --- serialised forms ----------------------------------------------------------------------------------
def test_a_network_is_written_as_its_rebuild_arguments():
    net = Network.paper(loss=Bernoulli(0.2), seed=3)
    assert net.to_dict()["kind"] == "network" and Network.from_dict(net.to_dict()) == net
    assert encode(net) == {
        "__Network__": {
            "kind": "network",
            "args": [
                {"__ndarray__": net.weights.tolist(), "dtype": "float64"},
                {"__ndarray__": net.delays.tolist(), "dtype": "float64"},
                net.dt,
                {"history": "zero", "loss": {"__link__": "Bernoulli", "fields": {"p": 0.2}}, "seed": 3},
            ],
        }
    }
    sw = SwitchingNetwork([(W, 0.1) for W in paper_split()], 0.5, order="random", max_dwell=1.0)
    assert _json(sw) == sw and type(_json(sw)) is SwitchingNetwork


def test_the_first_form_of_recorded_networks_and_old_pickles_still_read():
    net = Network.ring(4, delay=0.25)
    first = {"__Network__": {"weights": encode(net.weights), "delays": encode(net.delays), "dt": net.dt}}
    assert decode(json.loads(json.dumps(first))) == net

    class Old:  # what a pickle of a network made before the models had modules of their own holds
        def __reduce__(self):
            return (ce.network._rebuild_network, net.rebuild_args())

    assert pickle.loads(pickle.dumps(Old())) == net
    sw = Network.preset("switching")

    class OldSwitching:
        def __reduce__(self):
            return (ce.network._rebuild_switching, sw.rebuild_args())

    assert pickle.loads(pickle.dumps(OldSwitching())) == sw


def test_every_settings_class_registers_its_codec_beside_it():
    owners = {tag: c.cls.__module__ for tag, c in codec.CODECS.items()}
    assert owners == {
        "__ArmParams__": "consensus_env.model",
        "__link__": "consensus_env.link_models",
        "__Network__": "consensus_env.graph",
        "__Scenario__": "consensus_env.scenarios",
    }
    sc = ce.paper_scenario(network=Network.preset("lossy"), plant="analytic", noise=(0.01, 0.02, 0.03))
    assert _json(sc) == sc


# --- the worked examples of docs/extending.md ---------------------------------------------------------
@pytest.fixture
def example(monkeypatch):
    """Import an example file; what it registers is unregistered afterwards."""
    yield from restoring_registries(monkeypatch)


def _check_env(**kwargs):
    import gymnasium as gym
    from gymnasium.utils.env_checker import check_env

    from consensus_env.envs import GYM_ID

    env = gym.make(GYM_ID, engage_time=0.5, duration=1.0, **kwargs)
    check_env(env.unwrapped, skip_render_check=True)
    env.close()


def _check_parallel_env(**kwargs):
    from pettingzoo.test import parallel_api_test

    env = ce.parallel_env(operators={"a": 0, "b": 3}, engage_time=0.5, duration=1.0, **kwargs)
    parallel_api_test(env, num_cycles=25)
    env.close()


def _cell(operator="pd", controller="dynamic", alpha=10.0, KI=None, duration=2.0, plant="analytic"):
    """One benchmark cell (one episode, ``duration`` s), run as the benchmark runs it."""
    from baselines.experiments import cells

    settings = cells._settings(controller, alpha, KI, operator, 1, 0, duration, "paper", plant)
    out = cells.run_cell(settings)
    assert out["settings"] == settings and len(out["result"]["per_episode"]) == 1
    return out["result"]["per_episode"][0]


def test_the_plant_example_is_a_plant_of_first_order(example):
    module = example("euler_plant")
    assert "euler" in PLANTS and "euler" in ce.scenarios.PLANTS
    check_plant("euler")
    _check_env(plant="euler")
    assert _cell(plant="euler")["status"] == "ok"
    # first order: against the RK4 plant, the error of one second halves when the step halves
    sc = ce.paper_scenario(plant="analytic", substeps=40)
    ref = make_world(sc, 1)
    tau = np.tile([[0.8, -0.5]], (6, 1))
    errors = []
    for substeps in (10, 20, 40):
        w = module.EulerWorld.from_scenario(sc.replace(substeps=substeps), 1)
        for _ in range(200):
            w.step(tau)
        errors.append(w.q)
    for _ in range(200):
        ref.step(tau)
    err = [np.abs(q - ref.q).max() for q in errors]
    assert err[0] / err[1] == pytest.approx(2.0, rel=0.1) and err[1] / err[2] == pytest.approx(2.0, rel=0.1)


def test_the_loss_example_drops_every_kth_packet(example):
    module = example("every_kth_loss")
    loss = module.EveryKth(4)
    assert "EveryKth" in LOSS_MODELS and _json(loss) == loss
    net = Network.paper(loss=loss)
    assert _json(net) == net
    _check_env(network=net)
    # constant delay T: the age is T on 3 periods of 4 and T + 1 on the fourth
    edges = net.weights > 0
    ages = net.mean_ages(periods=4000)
    np.testing.assert_allclose(ages[edges], net.delay_steps[edges] + 1 / 4, atol=1 / 4000)
    with pytest.raises(ValueError, match="EveryKth k must be an integer >= 2"):
        module.EveryKth(1)


def test_the_controller_example_s_own_gain_is_held_in_scenario_gains(example):
    """A controller's gain that is not a Scenario field (the example's actuator lag): the scenario
    holds it in ``gains`` with its declared default, validated as declared; the servo reads it
    from the controller, and the lag's step response is the closed form of forward Euler,
    ``tau_k = -KP s (1 - (1 - dt/lag)^k)`` per joint; it reaches the env, the codec and --set."""
    import gymnasium as gym

    from consensus_env.control import SERVOS
    from consensus_env.envs import GYM_ID
    from consensus_env.options import parse_set

    with pytest.raises(ValueError, match=r"gains holds \['lag'\], which controller 'dynamic' does not declare"):
        ce.paper_scenario(gains={"lag": 0.05})
    example("lagged_servo")
    assert ce.paper_scenario().gains == {}  # another controller holds none of it
    with pytest.raises(ValueError, match=r"gains holds \['lag'\], which controller 'dynamic' does not declare"):
        ce.paper_scenario(gains={"lag": 0.05})
    lagged = ce.paper_scenario(controller="lagged")
    assert lagged.gains == {"lag": 0.02}  # the declared default
    assert lagged.replace(controller="dynamic") == ce.paper_scenario()  # a new controller keeps only its own
    with pytest.raises(TypeError, match="read-only"):
        lagged.gains["lag"] = -1.0
    assert lagged.gains == {"lag": 0.02} and copy.deepcopy(lagged).gains == {"lag": 0.02}
    sc = ce.paper_scenario(controller="lagged", plant="analytic", gains={"lag": (0.05, 0.1)})
    assert sc.gains == {"lag": (0.05, 0.1)} and sc.gain_values()["lag"] == (0.05, 0.1)
    assert sc != ce.paper_scenario(controller="lagged", plant="analytic")
    assert _json(sc) == sc and pickle.loads(pickle.dumps(sc)) == sc
    ctl = ce.ClosedLoop(sc).controller
    s = np.tile([0.3, -0.2], (sc.n, 1))
    for k in range(1, 41):
        tau = SERVOS["lagged"].torque(ctl, None, None, s, None, None)
        expected = -sc.KP * s * (1.0 - (1.0 - sc.dt / np.array([0.05, 0.1])) ** k)
        np.testing.assert_allclose(tau, expected, rtol=1e-12, atol=1e-15)
    assert not np.allclose(tau[:, 0] / s[:, 0], tau[:, 1] / s[:, 1])  # the two joints' lags differ
    env = gym.make(GYM_ID, controller="lagged", gains={"lag": 0.04}, engage_time=0.5, duration=1.0)
    assert env.unwrapped.config.scenario.gains == {"lag": 0.04}
    env.close()
    assert parse_set(["gains={'lag': 0.04}"]) == {"gains": {"lag": 0.04}}
    for gains, match in (
        ({"lag": -1.0}, r"gains\['lag'\] must be > 0, got -1.0"),
        ({"lag": (0.1, 0.2, 0.3)}, r"gains\['lag'\] must be a scalar or a length-2 diagonal"),
        ({"lag": 0.001}, r"gains\['lag'\] must be >= dt=0.005 s"),
        ({"KP": 5.0}, r"give a Scenario field as itself \(KP=...\)"),
        ({"lagg": 0.1}, r"gains holds \['lagg'\].*not Scenario fields: \['lag'\]"),
        ([("lag", 0.1)], "gains must be a dict"),
    ):
        with pytest.raises(ValueError, match=match):
            ce.paper_scenario(controller="lagged", gains=gains)


def test_a_gain_may_not_take_a_name_the_loop_already_uses(example):
    """A controller's own gain named like a Scenario field that is not a gain, a state array or a
    Controller attribute is refused (at registration, or when the Controller is built), as is an
    invalid default: otherwise it would silently replace what the loop reads under that name."""
    from consensus_env.control import Gain, Servo, register

    example("lagged_servo")  # (the fixture unregisters what the test registers too)
    for gain, match in (
        (Gain("alpha", 1, default=1.0), "'alpha' of 'bad_alpha' is a Scenario field that is not a gain"),
        (Gain("gains", 1, default=1.0), "'gains' of 'bad_gains' is a Scenario field that is not a gain"),
        (Gain("tau_lag", 2, default=1.0), "'tau_lag' of 'bad_tau_lag' is the name of a controller state array"),
        (Gain("_lag", 2, default=1.0), "must be a public Python identifier"),
        (Gain("lag2", 2, default=(1.0, 2.0, 3.0)), "default of gain 'lag2' must be a number or 2 numbers"),
        (Gain("lag3", 2, default=0.0), "default of gain 'lag3' must be > 0"),
        (Gain("lag", 2, default=0.5), "conflicts with its declaration"),
    ):
        servo = type("Bad", (Servo,), {"name": "bad_" + gain.name.strip("_"), "gains": (gain,)})()
        with pytest.raises(ValueError, match=match):
            register(servo)
    weights = type("Weights", (Servo,), {"name": "weights", "gains": (Gain("w", 1, default=0.5),)})()
    register(weights)  # "w" is free as a name, but the Controller's neighbour weights are "w"
    with pytest.raises(ValueError, match="gain 'w' of controller 'weights' is the name of a Controller attribute"):
        ce.ClosedLoop(ce.paper_scenario(controller="weights"))


def test_the_controller_example_rests_where_its_law_predicts(example):
    from consensus_env.control import SERVOS
    from consensus_env.equilibrium import forced_equilibrium

    _check_env()  # a warm-up saved before the servo registers lacks its state: restored, it takes its reset value
    example("lagged_servo")
    assert "lagged" in SERVOS
    _check_env()
    _check_env(controller="lagged")
    _check_parallel_env(controller="lagged")
    from consensus_env.cell import Cell

    cell = Cell("lagged", 10.0)  # a registered controller is a cell, named like the others (no KI: it has no PI servo)
    assert cell.name == "lagged_alpha10" and Cell.from_name(cell.stem) == cell and cell.KI is None
    with pytest.raises(ValueError, match="KI .* applies only"):
        Cell("lagged", 10.0, 1.0)
    episode = _cell(**cell.options())
    assert episode["status"] == "ok" and episode["return"] < 0
    # its state is the controller's: reset to 0, kept in snapshots, restored bit for bit
    sc = ce.paper_scenario(controller="lagged", plant="analytic", alpha=10.0)
    loop = ce.ClosedLoop(sc)
    assert np.array_equal(loop.controller.tau_lag, np.zeros((6, 2)))
    forces = {0: (8.0, -3.0), 3: (-4.0, 6.0)}
    F = np.zeros((6, 2))
    for arm, f in forces.items():
        F[arm] = f
    for _ in range(200):
        loop.advance(F)
    snap = loop.snapshot(0)
    assert np.abs(snap["controller"]["tau_lag"]).max() > 0  # it moved, and is in the snapshot
    moved = loop.controller.tau_lag.copy()
    loop.advance(F)
    loop.restore(0, snap, 0)
    np.testing.assert_array_equal(loop.controller.tau_lag, moved)
    for _ in range(int(round(50.0 / sc.dt))):
        loop.advance(F)
    assert loop.status[0] == "ok"
    # at rest tau = -KP s = -J^T F: the rest point forced_equilibrium predicts from 1/KP
    eq = forced_equilibrium(sc, forces, xo0=loop.xo0, theta_hat=loop.theta_hat)
    assert np.abs(loop.x - eq["positions"]).max() < 1e-5
    assert np.abs(loop.controller.tau_lag - eq["torque"]).max() < 1e-4
    assert np.abs(loop.x - eq["c0"]).max() > 1e-2  # the forces moved it (the check could fail) ...
    other = forced_equilibrium(sc.replace(KP=30.0), forces, xo0=loop.xo0, theta_hat=loop.theta_hat)
    assert np.abs(loop.x - other["positions"]).max() > 1e-3  # ... and the servo's own gain sets where


def test_the_operator_example_applies_its_formula(example):
    import gymnasium as gym

    from baselines.experiments.evaluate import evaluate
    from baselines.policies import registry
    from consensus_env.envs import GYM_ID

    module = example("saturated_operator")
    assert "saturated" in registry.operator_names("scripted")
    env = gym.make(GYM_ID, engage_time=0.5, duration=2.0)
    policy = registry.make_operator("saturated", env, force=10.0, distance=0.2)
    obs, info = env.reset(seed=0)
    pushed = 0
    for _ in range(40):
        a = policy(obs)
        e = np.asarray(info["consensus"]) - np.asarray(info["target"])  # the consensus error, from the info
        d = np.hypot(*e)
        expected = -10.0 * np.tanh(d / 0.2) * e / d / 40.0
        np.testing.assert_allclose(a, expected, rtol=1e-5, atol=1e-6)  # the observation is float32
        pushed += np.hypot(*a) > 0.05
        obs, _, _, _, info = env.step(a)
    assert pushed > 0
    np.testing.assert_array_equal(policy(np.zeros(9)), np.zeros(2))  # no error, no force
    with pytest.raises(ValueError, match="force must be in"):
        registry.make_operator("saturated", env, force=100.0)
    with pytest.raises(ValueError, match="takes no option"):
        registry.make_operator("saturated", env, gain=1.0)
    _check_env()
    episode = _cell(operator="saturated")
    assert episode["status"] == "ok"
    # the cell's episode is the policy's: the same return as evaluating the policy itself
    direct = evaluate(
        module.SaturatedPush(reach=env.unwrapped.config.reach, max_force=40.0),
        episodes=1,
        seed=0,
        alpha=10.0,
        controller="dynamic",
        duration=2.0,
        plant="analytic",
    )
    assert direct["per_episode"][0]["return"] == episode["return"]


def test_the_reward_term_example_is_its_closed_form(example):
    import gymnasium as gym

    from baselines.experiments.evaluate import evaluate
    from baselines.policies.scripted import PDPolicy
    from consensus_env.envs import GYM_ID
    from consensus_env.envs.core import worst_step_cost

    example("force_rate_reward")
    w, dt = 2e-3, 0.05
    _check_env(weights={"force_rate": w})
    _check_parallel_env(weights={"force_rate": w})
    env = gym.make(GYM_ID, weights={"force_rate": w}, duration=2.0, plant="analytic")  # a cell's episode
    pd = PDPolicy.for_env(env)
    obs, info = env.reset(seed=0)
    assert info["reward_force_rate"] == 0.0
    previous, rate = np.zeros(2), 0.0
    for _ in range(40):
        obs, r, _, _, info = env.step(pd(obs))
        F = np.asarray(info["force"])
        expected = -w * float(np.sum((F - previous) ** 2)) * dt
        assert info["reward_force_rate"] == pytest.approx(expected, rel=1e-12, abs=1e-300)
        assert r == info["reward_track"] + info["reward_effort"] + info["reward_force_rate"]
        rate += expected
        previous = F
    assert rate < -1e-3  # the PD operator's force does change
    cfg = env.unwrapped.config
    t = np.array([2.6, 0.9])
    base = cfg.weights["track"] * (cfg.reach + 2 * cfg.scenario.gap_limit + np.hypot(*t)) ** 2
    assert worst_step_cost(cfg, t) == pytest.approx((base + 1e-3 * 2 * 40.0**2 + w * 8 * 40.0**2) * dt, rel=1e-12)
    # what a cell runs: with the term, the return drops by exactly its sum (the run is the same)
    kw = dict(episodes=1, seed=0, alpha=10.0, controller="dynamic", duration=2.0, plant="analytic")
    without, with_term = evaluate("pd", **kw)["per_episode"][0], evaluate("pd", weights={"force_rate": w}, **kw)
    assert with_term["per_episode"][0]["effort_l2"] == without["effort_l2"]
    assert with_term["per_episode"][0]["return"] == pytest.approx(without["return"] + rate, rel=1e-9)
    assert _cell()["return"] == without["return"]  # registered at weight 0 the benchmark's numbers are unchanged


def test_the_reward_term_example_cannot_be_gamed_by_its_worst_policy(example):
    """The policy that maximises the force-rate term (full force reversed every agent step, every
    action clipped) never costs more per step than the term's declared bound, so the failure price
    still covers every surviving episode; and a failing episode with the term weighted returns
    exactly -T * worst_step_cost: ending the episode early does not pay."""
    import gymnasium as gym

    from baselines.policies.hostile import BangBangPolicy
    from consensus_env.envs import GYM_ID
    from consensus_env.envs.core import worst_step_cost

    mod = example("force_rate_reward")
    w = 1e-2
    for kw, fails in ((dict(alpha=1.0), False), (dict(alpha=0.05, engage_time=0.5, max_force=1e5), True)):
        env = gym.make(GYM_ID, weights={"force_rate": w}, duration=2.0, plant="analytic", **kw)
        cfg = env.unwrapped.config
        policy = BangBangPolicy(half_period=1, episode_steps=cfg.max_agent_steps)
        obs, info = env.reset(seed=0)
        bound = w * mod.force_rate_bound(cfg, np.asarray(info["target"])) * cfg.action_period
        total, done = 0.0, False
        while not done:
            obs, r, terminated, truncated, info = env.step(1.5 * policy(obs))  # beyond the box: clipped
            assert -info["reward_force_rate"] <= bound * (1 + 1e-12)
            total += r
            done = terminated or truncated
        assert info["failed"] == fails
        if fails:
            T = cfg.max_agent_steps
            assert total == pytest.approx(-T * float(worst_step_cost(cfg, np.asarray(info["target"]))), rel=1e-12)
        else:
            assert info["clipped"] == cfg.max_agent_steps and info["reward_force_rate"] < -0.5 * bound
