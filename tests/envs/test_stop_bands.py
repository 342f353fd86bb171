"""The bands near the elbow's stops.

The stop-aware operator port (``Scenario.port_stop_band``): near an elbow stop the port removes
the part of the force that pushes the elbow into the stop, so that on the stop the force's elbow
torque into it is 0 whatever the link lengths; far from the stops it changes nothing, bit for
bit; and the reward still prices the force the operator asked for.

Stop-aware adaptation (``Scenario.adaptation_stop_band``): an arm whose elbow is within the band
of a stop keeps its estimates over the period, bit for bit, and every other arm adapts as it
would without the band."""

import numpy as np
import pytest

import consensus_env as ce
from consensus_env.model import jacobian
from consensus_env.port import port_stop
from consensus_env.scenarios import TABLE_I_TORQUE_LIMIT

LIMITS = (0.3, float(np.pi) - 0.3)
BAND = 0.1


def _elbow_torque(F, q, theta):
    """(J(q)^T F)_2 for each row, from the model's own Jacobian."""
    return np.einsum("nji,nj->ni", jacobian(q, theta), F)[:, 1]


def test_on_the_stop_the_push_into_it_is_removed_whatever_the_lengths():
    rng = np.random.default_rng(0)
    n = 200
    q = np.column_stack([rng.uniform(-np.pi, np.pi, n), np.where(rng.random(n) < 0.5, LIMITS[0], LIMITS[1])])
    q[:10, 1] += np.where(q[:10, 1] > 1.0, 0.02, -0.02)  # a little past a stop (the plant's contact)
    F = rng.uniform(-40.0, 40.0, (n, 2))
    out = port_stop(F, q, LIMITS, BAND)
    for theta in (np.full((n, 2), 1.0), rng.uniform(0.5, 3.0, (n, 2))):
        before, after = _elbow_torque(F, q, theta), _elbow_torque(out, q, theta)
        high = q[:, 1] >= LIMITS[1]
        into = np.where(high, before > 0, before < 0)
        assert into.sum() > 40 and (~into).sum() > 40
        np.testing.assert_allclose(after[into], 0.0, atol=1e-9)
        assert np.array_equal(out[~into], F[~into])  # a pull away from the stop is untouched
        # the removed part is the elbow's own direction: the force along the second link is kept
        link = np.column_stack([np.cos(q[:, 0] + q[:, 1]), np.sin(q[:, 0] + q[:, 1])])
        np.testing.assert_allclose(np.einsum("ij,ij->i", out, link), np.einsum("ij,ij->i", F, link), atol=1e-9)


def test_the_weight_ramps_over_the_band_and_far_forces_are_the_same_array():
    """At a depth d into the band the removed fraction of the push is d / band; outside the band
    the input array itself comes back."""
    F = np.array([[30.0, -12.0]])
    for depth in (0.0, 0.25, 0.5, 0.9, 1.0):
        for stop, sign in ((LIMITS[1], 1.0), (LIMITS[0], -1.0)):
            q2 = stop - sign * BAND * (1.0 - depth)
            q = np.array([[0.4, q2]])
            u = np.array([-np.sin(0.4 + q2), np.cos(0.4 + q2)])
            f = F if sign * (u @ F[0]) > 0 else -F  # a force into this stop
            out = port_stop(f, q, LIMITS, BAND)
            assert u @ out[0] == pytest.approx((1.0 - depth) * (u @ f[0]), abs=1e-12)
    far = np.array([[0.1, LIMITS[1] - BAND - 1e-6], [2.0, LIMITS[0] + BAND + 1e-6], [-1.0, 1.5]])
    G = np.full((3, 2), 25.0)
    assert port_stop(G, far, LIMITS, BAND) is G


def _push_into_elbow(loop, arm):
    """A 40 N force along the elbow's direction of increasing q2: it folds the elbow to its stop."""
    phi = loop.q[arm, 0] + loop.q[arm, 1]
    F = np.zeros((loop.N, 2))
    F[arm] = 40.0 * np.array([-np.sin(phi), np.cos(phi)])
    return F


@pytest.mark.parametrize("plant", ["analytic", "pymunk"])
def test_a_force_folding_the_elbow_is_faded_out_over_the_band(plant):
    """An operator folding arm 3's elbow toward its high stop.  Without the band the stop holds the
    push: the elbow sits on it with the force's elbow torque pressing into it.  With the band, the
    applied force's elbow torque (true lengths) is the requested one times the closed-form weight
    ``1 - clip((q2 - (high - band)) / band, 0, 1)`` at every period, so it is 0 on the stop; and
    before the elbow enters the band the two runs are the same, bit for bit."""
    sc = ce.robust_scenario(alpha=1.0, plant=plant, torque_limit=TABLE_I_TORQUE_LIMIT)
    arm, periods = 2, 1500
    theta = np.tile([sc.arms[arm].l1, sc.arms[arm].l2], (periods, 1))
    runs = {}
    for band in (None, BAND):
        loop = ce.ClosedLoop(sc.replace(port_stop_band=band))
        q, req, applied = [], [], []
        for _ in range(periods):
            F = _push_into_elbow(loop, arm)
            q.append(loop.q[arm].copy())
            loop.step(F)
            req.append(F[arm])
            applied.append(loop.force[arm].copy())
        runs[band] = np.array(q), np.array(req), np.array(applied)
    q, req, applied = runs[None]
    on = q[:, 1] >= LIMITS[1] - 1e-3
    assert on.sum() > 100 and np.array_equal(req, applied)
    assert np.min(_elbow_torque(applied[on], q[on], theta[on])) > 10.0  # the stop holds the push
    q, req, applied = runs[BAND]
    weight = 1.0 - np.clip((q[:, 1] - (LIMITS[1] - BAND)) / BAND, 0.0, 1.0)
    assert weight.min() < 0.9  # the elbow went well into the band
    np.testing.assert_allclose(
        _elbow_torque(applied, q, theta), weight * _elbow_torque(req, q, theta), rtol=1e-9, atol=1e-9
    )
    first = int(np.argmax(weight < 1.0))
    assert first > 0
    assert np.array_equal(runs[None][0][: first + 1], q[: first + 1])
    assert np.array_equal(runs[None][2][:first], applied[:first])


def test_far_from_the_stops_an_episode_is_the_one_without_the_band():
    """The PD operator on random targets never nears a stop: the episode with the band is the one
    without it, bit for bit."""
    kw = dict(alpha=0.05, plant="analytic", target="random", duration=4.0, engage_time=1.0, **ce.ROBUST)
    out = []
    for band in (None, 0.05):
        env = ce.OperatorEnv(torque_limit=TABLE_I_TORQUE_LIMIT, port_stop_band=band, **kw)
        obs, _ = env.reset(seed=2)
        loop = env.unwrapped.task.loop
        rng = np.random.default_rng(1)
        seq, done, q2 = [obs], False, []
        while not done:
            obs, r, term, trunc, _ = env.step(rng.uniform(-1, 1, 2).astype(np.float32))
            q2.append(loop.q[:, 1].copy())
            seq.append((obs, r))
            done = term or trunc
        out.append((seq, np.array(q2)))
        env.close()
    q2 = out[1][1]
    assert np.all((q2 > LIMITS[0] + 0.05) & (q2 < LIMITS[1] - 0.05))
    assert len(out[0][0]) == len(out[1][0])
    assert np.array_equal(out[0][0][0], out[1][0][0])
    for (oa, ra), (ob, rb) in zip(out[0][0][1:], out[1][0][1:]):
        assert np.array_equal(oa, ob) and ra == rb


def test_the_reward_prices_the_requested_force_under_the_port():
    """Under an empty tank and the stop band the effort term is the requested force's, the same at
    every step as the same actions' effort without either (the applied force is smaller)."""
    kw = dict(alpha=1.0, plant="analytic", duration=3.0, engage_time=1.0, **ce.ROBUST)
    efforts, applied_less = [], False
    for extra in ({}, {"port_energy": 0.0, "port_stop_band": BAND}):
        env = ce.OperatorEnv(**kw, **extra)
        env.reset(seed=0)
        task = env.unwrapped.task
        row, done = [], False
        while not done:
            a = np.array([1.0, 0.6], dtype=np.float32)
            _, _, term, trunc, info = env.step(a)
            row.append(info["reward_effort"])
            if extra and np.linalg.norm(task.loop.force[0]) < 0.99 * 40.0 * np.hypot(1.0, 0.6):
                applied_less = True
            done = term or trunc
        efforts.append(np.array(row, dtype=float))
        env.close()
    assert applied_less
    assert efforts[0].shape == efforts[1].shape and np.all(efforts[0] < 0)
    assert np.array_equal(efforts[0], efforts[1])


@pytest.mark.parametrize("field", ["port_stop_band", "adaptation_stop_band"])
@pytest.mark.parametrize(
    "value, limits, text",
    [
        (0.1, None, "needs elbow_limits"),
        (0.0, LIMITS, "{field}"),
        (-0.1, LIMITS, "{field}"),
        (float("nan"), LIMITS, "{field}"),
        (2.0, LIMITS, "half the elbow range"),
        ("0.1", LIMITS, "{field}"),
        (True, LIMITS, "{field}"),
    ],
)
def test_bad_band_names_the_field_and_the_value(field, value, limits, text):
    with pytest.raises(ValueError, match=text.format(field=field)):
        ce.paper_scenario(elbow_limits=limits, **{field: value})


def _controllers(band, q, copies=1):
    from consensus_env.control import Controller

    sc = ce.robust_scenario(alpha=1.0, plant="analytic", adaptation_stop_band=band)
    ctl = Controller(sc, copies=copies)
    ctl.reset_copy(0, ce.model.forward_kinematics(q, np.array([[a.l1, a.l2] for a in sc.arms])))
    return ctl


def test_an_arm_near_a_stop_keeps_its_estimates_and_the_others_adapt_as_without_the_band():
    """One controller period from the same state, with and without the band: the torques are the
    same; the arms within the band of a stop (high or low, measured angle) end the period with
    the estimates they began it with; every other arm's estimates are the ones without the band."""
    rng = np.random.default_rng(5)
    q = np.column_stack([rng.uniform(-1, 1, 6), rng.uniform(1.0, 2.0, 6)])
    q[1, 1] = LIMITS[1] - 0.5 * BAND  # near the high stop
    q[4, 1] = LIMITS[0] + 0.9 * BAND  # near the low stop
    q[5, 1] = LIMITS[1] - 1.5 * BAND  # outside the band
    dq = rng.uniform(-0.5, 0.5, (6, 2))
    a, b = _controllers(None, q), _controllers(BAND, q)
    x = a.xo - 0.3  # an observer error (eq. 14 adapts) and joint speeds off the reference (eq. 13)
    before = b.theta_hat.copy(), b.vartheta_hat.copy()
    near = np.array([False, True, False, False, True, False])
    for k in range(3):  # the torque of a period reads the estimates it starts with
        ta, _ = a.step(q, dq, x)
        tb, _ = b.step(q, dq, x)
        assert np.array_equal(ta[~near], tb[~near])
        assert np.array_equal(ta[near], tb[near]) == (k == 0)
    assert np.array_equal(b.theta_hat[near], before[0][near])
    assert np.array_equal(b.vartheta_hat[near], before[1][near])
    assert not np.array_equal(a.theta_hat[near], before[0][near])  # without the band they moved
    assert not np.array_equal(a.vartheta_hat[near], before[1][near])
    assert np.array_equal(a.theta_hat[~near], b.theta_hat[~near])
    assert np.array_equal(a.vartheta_hat[~near], b.vartheta_hat[~near])


@pytest.mark.parametrize("plant", ["analytic", "pymunk"])
def test_on_the_loop_the_estimates_stay_while_the_elbow_is_in_the_band(plant):
    """An operator folding arm 3's elbow onto its stop (no noise: the controller measures the true
    angle): with the band, arm 3's estimates do not change over any period that starts with its
    elbow in the band, and change over periods outside it; until the elbow first enters the band
    the run is the one without the band, bit for bit (the analytic plant runs the fused compiled
    period, pymunk the controller's own step)."""
    sc = ce.robust_scenario(alpha=1.0, plant=plant, torque_limit=TABLE_I_TORQUE_LIMIT)
    arm, periods = 2, 1200
    runs = {}
    for band in (None, BAND):
        loop = ce.ClosedLoop(sc.replace(adaptation_stop_band=band))
        q2, est = [], [np.concatenate([loop.theta_hat[arm], loop.vartheta_hat[arm]])]
        for _ in range(periods):
            q2.append(loop.q[arm, 1])
            assert loop.step(_push_into_elbow(loop, arm)) == "ok"
            est.append(np.concatenate([loop.theta_hat[arm], loop.vartheta_hat[arm]]))
        runs[band] = np.array(q2), np.array(est)
    q2, est = runs[BAND]
    inside = q2 >= LIMITS[1] - BAND
    assert inside.sum() > 100 and (~inside).sum() > 100
    moved = np.any(est[1:] != est[:-1], axis=1)
    assert not moved[inside].any()
    assert moved[~inside].mean() > 0.9
    first = int(np.argmax(inside))
    assert np.array_equal(runs[None][0][: first + 1], q2[: first + 1])
    assert np.array_equal(runs[None][1][: first + 1], est[: first + 1])
