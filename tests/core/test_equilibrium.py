"""The closed loop's rest point under constant task-space forces (:mod:`consensus_env.equilibrium`):

    c = c0 + (rho / alpha) sum_k gamma_k J_hat_k K_k^{-1} J_k^T F_k,   every x_i = x_o,i = c,

checked against long :class:`~consensus_env.simulation.ClosedLoop` runs with the forces held
constant (analytic plant, one substep per period: the formula is about the controller and the
rigid-body rest balance, not the plant's integrator).

Tolerance.  At rest the formula is exact, including in discrete time (forward Euler keeps the
invariant of Theorem 1's proof step by step); what is left is the distance from rest after
``DURATION`` seconds.  The slowest mode of these runs decays like exp(-t / 4 s) or faster
(measured residuals 1e-7 m after 60 s at alpha = 10, 1e-11 m at alpha = 1 after 150 s), so
``TOL`` = 1e-5 m leaves a margin of ~100 while staying far below everything a wrong formula
would leave: the forces shift the consensus by 1-30 cm, and assuming exact kinematics
(``J_hat = J`` instead of the estimates the run ended with) is off by mm to cm.
"""

import numpy as np
import pytest

import consensus_env as ce
from consensus_env.equilibrium import compliance, forced_equilibrium, rest_pose
from consensus_env.model import forward_kinematics, theta_of
from consensus_env.network import Jitter
from consensus_env.simulation import ClosedLoop

TOL = 1e-5
DURATION = 60.0


def run(sc, forces: dict, duration=DURATION):
    """The loop of ``sc`` with the forces held constant from t = 0 for ``duration`` s."""
    loop = ClosedLoop(sc)
    F = np.zeros((sc.n, 2))
    for arm, f in forces.items():
        F[arm] = f
    for _ in range(int(round(duration / sc.dt))):
        loop.advance(F)
    assert loop.status[0] == "ok"
    return loop


def fast(**changes):
    return ce.paper_scenario(plant="analytic", substeps=1, **changes)


def assert_at_rest_point(loop, eq, tol=TOL):
    assert np.abs(loop.x - eq["positions"]).max() < tol
    assert np.abs(loop.xo - eq["observers"]).max() < tol
    assert np.abs(loop.q - eq["q"]).max() < 10 * tol
    assert np.abs(loop.dq).max() < tol
    assert np.abs(loop.controller.int_s - eq["int_s_star"]).max() < tol
    assert np.abs(loop.controller.int_dxo - eq["int_dxo"]).max() < tol
    assert np.abs(loop.tau - eq["torque"]).max() < 100 * tol


FORCES = {0: (8.0, -3.0), 3: (-4.0, 6.0)}


def test_two_forces_on_the_paper_network():
    sc = fast(alpha=10.0)
    loop = run(sc, FORCES)
    eq = forced_equilibrium(sc, FORCES, xo0=loop.xo0, theta_hat=loop.theta_hat)
    assert_at_rest_point(loop, eq)
    # the forces matter (the test could fail) ...
    assert np.linalg.norm(eq["shift"]) > 3e-2
    assert np.abs(loop.x - eq["c0"]).max() > 1e3 * TOL
    # ... and so does the kinematic estimate: exact kinematics is an approximation, mm off here
    exact_kinematics = forced_equilibrium(sc, FORCES)
    assert 1e-3 < np.abs(loop.x - exact_kinematics["positions"]).max() < 2e-2
    # the closed form, written out at the rest pose
    net = sc.network
    J_hat_K_Jt = compliance(sc, eq["q"], loop.theta_hat)
    F = np.zeros((6, 2))
    for arm, f in FORCES.items():
        F[arm] = f
    c = net.delay_scale * (net.gamma @ loop.xo0) + net.delay_scale / sc.alpha * sum(
        net.gamma[k] * J_hat_K_Jt[k] @ F[k] for k in range(6)
    )
    np.testing.assert_allclose(eq["consensus"], c, atol=1e-12)
    # the tug of war ends with the two pushed arms together
    assert np.linalg.norm(loop.x[0] - loop.x[3]) < TOL


def test_the_shift_scales_with_the_manipulability_index():
    """Half the alpha, twice the shift (to first order: the Jacobians move with the pose)."""
    small = {0: (2.0, 0.0), 3: (0.0, -2.0)}
    a = forced_equilibrium(fast(alpha=10.0), small, linear=True)
    b = forced_equilibrium(fast(alpha=5.0), small, linear=True)
    np.testing.assert_allclose(b["shift"], 2 * a["shift"], rtol=1e-12)
    exact = forced_equilibrium(fast(alpha=5.0), small)
    assert np.abs(exact["shift"] - b["shift"]).max() < 0.05 * np.abs(b["shift"]).max()


@pytest.mark.parametrize("graph_seed", [3, 6, 13])
def test_random_forces_on_random_digraphs(graph_seed):
    rng = np.random.default_rng(graph_seed)
    n = 5
    net = ce.Network.random(n, graph_seed, delay_steps_range=(2, 40))
    sc = ce.Scenario(
        network=net,
        arms=ce.PAPER_ARMS[:n],
        q0=ce.PAPER_Q0[:n],
        theta_hat0=ce.PAPER_THETA_HAT0[:n],
        alpha=float(rng.uniform(3.0, 10.0)),
        plant="analytic",
        substeps=1,
    )
    arms = rng.choice(n, size=2, replace=False)
    forces = {int(a): rng.uniform(-6.0, 6.0, 2) for a in arms}
    loop = run(sc, forces)
    eq = forced_equilibrium(sc, forces, xo0=loop.xo0, theta_hat=loop.theta_hat)
    assert_at_rest_point(loop, eq)
    roots_pushed = any(net.gamma[a] > 0 for a in forces)
    assert (np.linalg.norm(eq["shift"]) > 1e-3) == roots_pushed


def test_a_non_root_arm_does_not_move_the_consensus():
    """gamma_k = 0: the arm is held at c by its integrator however hard it is pushed."""
    W = np.zeros((4, 4))
    W[1, 0] = W[2, 1] = W[3, 2] = 0.5  # a chain with root 0
    net = ce.Network(W, 0.05)
    sc = ce.Scenario(
        network=net,
        arms=ce.PAPER_ARMS[:4],
        q0=ce.PAPER_Q0[:4],
        theta_hat0=ce.PAPER_THETA_HAT0[:4],
        plant="analytic",
        substeps=1,
    )
    assert net.gamma[2] == 0 and net.gamma[0] == pytest.approx(1.0)
    forces = {2: (6.0, 4.0)}
    loop = run(sc, forces, 40.0)
    eq = forced_equilibrium(sc, forces, xo0=loop.xo0, theta_hat=loop.theta_hat)
    assert_at_rest_point(loop, eq)
    np.testing.assert_allclose(eq["shift"], 0.0, atol=1e-15)
    assert np.abs(eq["int_s_star"][2]).max() > 1e3 * TOL  # the integrator carries the push


@pytest.mark.parametrize("KI", [0.0, 10.0])
def test_kinematic_controller(KI):
    """Sec. IV's PI servo: with KI = 0 the formula with K -> KP; with KI > 0 no shift at all."""
    sc = fast(controller="kinematic", alpha=2.0, KI=KI)
    loop = run(sc, FORCES, 80.0)
    eq = forced_equilibrium(sc, FORCES, xo0=loop.xo0, theta_hat=loop.theta_hat)
    assert_at_rest_point(loop, eq)
    assert (np.linalg.norm(eq["shift"]) > 3e-2) == (KI == 0.0)


def test_defaults_and_rest_pose():
    sc = fast()
    loop = ClosedLoop(sc)
    eq = forced_equilibrium(sc, {})
    np.testing.assert_allclose(eq["consensus"], sc.network.predicted_consensus(loop.xo0), atol=1e-15)
    q = rest_pose(sc, eq["consensus"])
    assert q is not None
    np.testing.assert_allclose(forward_kinematics(q, theta_of(sc.arms)), eq["positions"], atol=1e-12)
    assert rest_pose(sc, (10.0, 0.0)) is None
    # sigma-modification pulls the estimates back to theta_hat(0) at rest: that is the default
    robust = fast(sigma=0.5)
    np.testing.assert_allclose(
        forced_equilibrium(robust, FORCES)["consensus"],
        forced_equilibrium(robust, FORCES, theta_hat=robust.theta_hat0)["consensus"],
        atol=1e-14,
    )


@pytest.mark.parametrize(
    "changes, kwargs, word",
    [
        (dict(alpha=0.0), {}, "alpha"),
        (dict(lam=0.0), {}, "lam"),
        (dict(noise=(0.0, 0.0, 0.01)), {}, "noise"),
        (dict(network=ce.Network.paper(delay=Jitter(0.3, 0.7))), {}, "network"),
        ({}, dict(forces={6: (1.0, 0.0)}), "forces"),
        ({}, dict(forces={"a": (1.0, 0.0)}), "forces"),
        ({}, dict(forces={0: (1.0, 0.0, 0.0)}), "forces[0]"),
        ({}, dict(forces={0: (np.nan, 0.0)}), "forces[0]"),
        ({}, dict(forces=np.zeros((5, 2))), "forces"),
        ({}, dict(xo0=np.zeros((6, 3))), "xo0"),
        ({}, dict(theta_hat=np.zeros((6, 2))), "theta_hat"),
        ({}, dict(tol=0.0), "tol"),
        ({}, dict(max_iter=0), "max_iter"),
        (dict(alpha=0.1), dict(forces={2: (400.0, 133.0)}), "workspace"),  # c would pass arm 0's reach
    ],
)
def test_bad_input_raises_value_error(changes, kwargs, word):
    sc = fast(**changes)
    kwargs = {"forces": FORCES, **kwargs}
    forces = kwargs.pop("forces")
    with pytest.raises(ValueError, match=word.replace("[", r"\[").replace("]", r"\]")):
        forced_equilibrium(sc, forces, **kwargs)


def test_not_a_scenario():
    with pytest.raises(ValueError, match="scenario"):
        forced_equilibrium("paper", FORCES)  # type: ignore[arg-type]
