"""Theorem 1 (and Theorem 2 for the kinematic controller): with alpha > 0, lambda > 0, no external
input and a digraph with a directed spanning tree and constant delays, every x_i converges to

    [1 / (1 + sum_k sum_l gamma_k w_kl T_kl)] sum_k gamma_k x_ok(0)

— checked on seeded random digraphs with mixed delays (2 to 60 control periods, i.e. 10 ms to
0.3 s) and random starts within +-0.1 rad of PAPER_Q0.  The cases are chosen so that most have
several roots (delay factor well below 1); one has a single root (factor 1, consensus on the
root's observer).  30 s is several times the slowest convergence time seen for these gains.
"""

import numpy as np
import pytest
from numpy.testing import assert_allclose

import consensus_env as ce

TOL = 5e-3
DURATION = 30.0

# (graph seed, n, alpha, controller)
CASES = [
    (3, 6, 10.0, "dynamic"),
    (4, 3, 2.0, "dynamic"),
    (6, 5, 10.0, "dynamic"),
    (13, 4, 10.0, "dynamic"),
    (1, 4, 2.0, "dynamic"),  # single root: gamma = e_root, no delay factor
    (7, 6, 10.0, "kinematic"),  # Theorem 2
    (12, 3, 2.0, "kinematic"),
]


def build(seed, n, alpha, controller):
    net = ce.Network.random(n, seed, delay_steps_range=(2, 60))
    rng = np.random.default_rng(100 + seed)
    q0 = np.asarray(ce.PAPER_Q0[:n]) + rng.uniform(-0.1, 0.1, (n, 2))
    return ce.Scenario(
        network=net,
        arms=ce.PAPER_ARMS[:n],
        q0=q0,
        theta_hat0=ce.PAPER_THETA_HAT0[:n],
        alpha=alpha,
        controller=controller,
    )


def test_cases_exercise_the_delay_factor():
    """Guard on the test's power: the delays are mixed and most cases have a delay factor that
    moves the prediction by much more than the tolerance."""
    scales = []
    for seed, n, alpha, mode in CASES:
        net = build(seed, n, alpha, mode).network
        assert len(set(net.delay_steps[net.weights > 0].tolist())) > 1
        assert net.delays.max() <= 0.3 + 1e-12
        scales.append(net.delay_scale)
    assert sum(s < 0.95 for s in scales) >= 5
    assert any(s == 1.0 for s in scales)


@pytest.mark.parametrize(
    "seed, n, alpha, controller", CASES, ids=[f"seed{s}-n{n}-alpha{a:g}-{c}" for s, n, a, c in CASES]
)
def test_theorem1_scaled_weighted_average(seed, n, alpha, controller):
    sc = build(seed, n, alpha, controller)
    net = sc.network
    traj = ce.simulate(sc, DURATION, record_every=20)
    assert traj.status == "ok"
    assert traj.t[-1] == pytest.approx(DURATION)
    assert_allclose(traj.xo0, traj.x[0] + sc.obs_offset, atol=0)
    pred = net.predicted_consensus(traj.xo0)
    # closed form, written out here
    s = sum(net.gamma[k] * net.weights[k, l] * net.delays[k, l] for k in range(n) for l in range(n))
    assert_allclose(pred, (net.gamma @ traj.xo0) / (1.0 + s), rtol=1e-12)
    # the arms start far apart and far from the prediction
    assert np.abs(traj.x[0] - pred).max() > 20 * TOL
    # ... and all end there, at rest, with their observers
    assert np.abs(traj.x[-1] - pred).max() < TOL
    assert np.abs(traj.xo[-1] - pred).max() < TOL
    assert np.abs(traj.dq[-1]).max() < 1e-2
    # the undelayed weighted average is not what they converge to when delays matter
    if net.delay_scale < 0.95:
        assert np.abs(traj.x[-1] - net.gamma @ traj.xo0).max() > 10 * TOL
    assert traj.max_gap < 1e-3
