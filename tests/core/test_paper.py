"""The default scenario reproduces the paper's Sec. V (values quoted from the paper's text).

Each Sec. V run is simulated once per session (module-scoped cache).  Tolerances are those of the
issue: 2e-3 m for Sec. V-A, 0.015 m for the final mean X of Sec. V-B/V-C.
"""

import numpy as np
import pytest
from numpy.testing import assert_allclose

import consensus_env as ce
from consensus_env.scenarios import PRESETS

# Numbers from the paper's text (Sec. V-A, V-B, V-C), not from any run of this package.
PAPER_VA = (2.0837, 0.5645)
PAPER_X = {
    "V-B alpha=10": 2.1111,
    "V-B alpha=0.05": 2.5347,
    "V-B alpha=0": 2.5979,
    "V-C KI=10": 2.3762,
    "V-C KI=0": 2.59,
}
X_H = (2.6, 0.9)  # the human's target, Sec. V-B


@pytest.fixture(scope="module")
def run():
    cache = {}

    def get(name):
        if name not in cache:
            p = PRESETS[name]
            op = ce.PDOperator() if p["operator"] else None
            cache[name] = ce.simulate(ce.preset(name), p["duration"], operator=op, record_every=10)
        return cache[name]

    return get


def test_presets_transcribe_the_paper():
    assert (PRESETS["V-A"]["paper_x"], PRESETS["V-A"]["paper_y"]) == PAPER_VA
    for name, x in PAPER_X.items():
        assert PRESETS[name]["paper_x"] == x
        assert PRESETS[name]["duration"] == 60.0 and PRESETS[name]["operator"]
    sc = ce.preset("V-B alpha=0.05")
    assert (sc.alpha, sc.controller) == (0.05, "dynamic")
    sc = ce.preset("V-C KI=10")
    assert (sc.alpha, sc.controller, sc.KI, sc.KP) == (0.0, "kinematic", 10.0, 60.0)
    assert ce.preset("V-C KI=0").KI == 0.0
    # the paper's human: tau_h = J^T [-15 x' - 30 (x - x_h)] on robot 1 from t = 10 s
    op = ce.PDOperator()
    assert (op.robot, op.target, op.kd, op.kp, op.start) == (0, X_H, 15.0, 30.0, 10.0)


def test_paper_scenario_is_section_VA():
    sc = ce.paper_scenario()
    assert sc.network == ce.Network.paper()
    assert (sc.alpha, sc.beta, sc.lam, sc.K, sc.Gamma, sc.Lambda) == (10.0, 10.0, 25.0, 30.0, 10.0, 10.0)
    assert (sc.KP, sc.KI, sc.dt, sc.obs_offset, sc.controller) == (60.0, 10.0, 0.005, 0.02, "dynamic")
    assert_allclose(sc.theta_hat0, [[1.5, 2.5], [3.2, 3.2], [2.6, 2.8], [3.2, 2.7], [3.5, 2.9], [1.3, 2.8]])
    assert np.all(sc.vartheta_hat0 == 0)
    assert sc.noise is None
    assert_allclose(ce.PRESETS["V-D noise"]["changes"]["noise"], (0.002, 0.005, 0.01))


def test_section_VA_consensus(run):
    traj = run("V-A")
    assert traj.status == "ok"
    assert traj.t[-1] == pytest.approx(40.0)
    assert np.all(traj.force == 0)
    assert np.abs(traj.x[-1] - np.array(PAPER_VA)).max() < 2e-3
    pred = ce.paper_scenario().network.predicted_consensus(traj.xo0)
    assert np.abs(traj.x[-1] - pred).max() < 2e-3
    # the reconstruction was built so that Theorem 1 predicts the paper's value
    assert np.abs(pred - np.array(PAPER_VA)).max() < 2e-3
    assert traj.max_gap < 1e-3


@pytest.mark.parametrize("name", list(PAPER_X))
def test_final_mean_x_matches_paper(run, name):
    traj = run(name)
    assert traj.status == "ok"
    assert traj.t[-1] == pytest.approx(60.0)
    assert abs(traj.final_mean[0] - PAPER_X[name]) < 0.015
    # the arms reach consensus: all within a few mm of each other
    assert np.ptp(traj.x[-1], axis=0).max() < 0.01
    # every pivot gap under 1 mm in all Sec. V scenarios
    assert traj.max_gap < 1e-3


@pytest.mark.parametrize("name", list(PAPER_X))
def test_operator_pushes_robot_one_from_ten_seconds(run, name):
    traj = run(name)
    before, after = traj.t < 10.0 - 1e-9, traj.t >= 10.0 + 0.1
    assert np.all(traj.force[before] == 0)
    assert np.all(traj.force[:, 1:] == 0)
    assert np.abs(traj.force[after, 0]).max() > 1.0


def test_manipulability_grows_as_alpha_falls(run):
    """Sec. V-B: the final shift toward x_h grows as alpha falls (10 < 0.05 < 0)."""
    base = run("V-A").final_mean[0]
    shift = {a: run(f"V-B alpha={a}").final_mean[0] - base for a in ("10", "0.05", "0")}
    assert 0 < shift["10"] < shift["0.05"] < shift["0"]
    dist = {a: np.abs(X_H[0] - run(f"V-B alpha={a}").final_mean[0]) for a in ("10", "0.05", "0")}
    assert dist["10"] > dist["0.05"] > dist["0"]


def test_alpha_zero_reaches_the_target(run):
    """Sec. V-B, alpha = 0 (infinite manipulability index): X ends within 0.02 m of x_h = 2.6."""
    traj = run("V-B alpha=0")
    assert abs(traj.final_mean[0] - X_H[0]) < 0.02
    assert np.abs(traj.x[-1, :, 0] - X_H[0]).max() < 0.02


def test_kinematic_integral_action_limits_manipulability(run):
    """Sec. V-C: the PI servo's integral action (KI = 10) leaves the arms short of where KI = 0
    takes them, and KI = 0 ends close to x_h."""
    ki10, ki0 = run("V-C KI=10").final_mean[0], run("V-C KI=0").final_mean[0]
    assert ki10 < ki0 - 0.1
    assert abs(ki0 - X_H[0]) < 0.02
    assert run("V-A").final_mean[0] < ki10
