"""The analytic arm model against its defining identities (paper Sec. II-B, Properties 1-4).

M and C are rebuilt here from the textbook two-link formulas in the raw Table I fields
(m1, m2, I1, I2, l1, lc1, lc2), never from ``vartheta``, so the regressor and the
parametrisation are checked together.
"""

import numpy as np
import pytest
from numpy.testing import assert_allclose

from consensus_env import model as m
from consensus_env.model import PAPER_ARMS, ArmParams

ARM_IDS = [f"arm{i + 1}" for i in range(len(PAPER_ARMS))]
SAMPLES = 200


def textbook_M(arm: ArmParams, q: np.ndarray) -> np.ndarray:
    """Inertia matrix of a planar two-link arm (Spong, Robot Modeling and Control, Sec. 7.4)."""
    c2 = np.cos(q[..., 1])
    m11 = arm.m1 * arm.lc1**2 + arm.m2 * (arm.l1**2 + arm.lc2**2 + 2 * arm.l1 * arm.lc2 * c2) + arm.I1 + arm.I2
    m12 = arm.m2 * (arm.lc2**2 + arm.l1 * arm.lc2 * c2) + arm.I2
    m22 = arm.m2 * arm.lc2**2 + arm.I2 + 0 * c2
    return np.stack([np.stack([m11, m12], -1), np.stack([m12, m22], -1)], -2)


def textbook_C(arm: ArmParams, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
    """Christoffel-symbol Coriolis matrix, h = -m2 l1 lc2 sin q2."""
    h = -arm.m2 * arm.l1 * arm.lc2 * np.sin(q[..., 1])
    dq1, dq2 = dq[..., 0], dq[..., 1]
    row0 = np.stack([h * dq2, h * (dq1 + dq2)], -1)
    row1 = np.stack([-h * dq1, 0 * h], -1)
    return np.stack([row0, row1], -2)


def textbook_fk(arm: ArmParams, q: np.ndarray) -> np.ndarray:
    q1, q2 = q[..., 0], q[..., 1]
    return np.stack(
        [arm.l1 * np.cos(q1) + arm.l2 * np.cos(q1 + q2), arm.l1 * np.sin(q1) + arm.l2 * np.sin(q1 + q2)], -1
    )


def mv(A, x):
    return np.einsum("...ij,...j->...i", A, x)


def samples(rng, k=SAMPLES, scale=3.0):
    return rng.uniform(-np.pi, np.pi, (k, 2)), rng.normal(0, scale, (k, 2))


@pytest.mark.parametrize("idx", range(len(PAPER_ARMS)), ids=ARM_IDS)
def test_property1_kinematic_regressor(idx, rng):
    arm = PAPER_ARMS[idx]
    q, xi = samples(rng)
    theta = np.broadcast_to(arm.theta, q.shape)
    lhs = mv(m.jacobian(q, theta), xi)
    rhs = mv(m.kinematic_regressor(q, xi), theta)
    assert_allclose(lhs, rhs, rtol=1e-12, atol=1e-12)
    # Z does not depend on theta: a different theta must give the same Z but a different J xi
    other = theta * 1.3
    assert_allclose(mv(m.jacobian(q, other), xi), mv(m.kinematic_regressor(q, xi), other), atol=1e-12)


@pytest.mark.parametrize("idx", range(len(PAPER_ARMS)), ids=ARM_IDS)
def test_property4_dynamic_regressor_against_textbook(idx, rng):
    arm = PAPER_ARMS[idx]
    q, dq = samples(rng)
    zeta, dzeta = rng.normal(0, 2, (SAMPLES, 2)), rng.normal(0, 2, (SAMPLES, 2))
    lhs = mv(textbook_M(arm, q), dzeta) + mv(textbook_C(arm, q, dq), zeta)
    Y = m.dynamic_regressor(q, dq, zeta, dzeta)
    assert Y.shape == (SAMPLES, 2, 3)
    assert_allclose(mv(Y, np.broadcast_to(arm.vartheta, (SAMPLES, 3))), lhs, rtol=1e-10, atol=1e-10)


@pytest.mark.parametrize("idx", range(len(PAPER_ARMS)), ids=ARM_IDS)
def test_inertia_and_coriolis_match_textbook(idx, rng):
    arm = PAPER_ARMS[idx]
    q, dq = samples(rng)
    vt = np.broadcast_to(arm.vartheta, (SAMPLES, 3))
    assert_allclose(m.inertia(q, vt), textbook_M(arm, q), rtol=1e-12, atol=1e-12)
    assert_allclose(m.coriolis(q, dq, vt), textbook_C(arm, q, dq), rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("idx", range(len(PAPER_ARMS)), ids=ARM_IDS)
def test_property2_inertia_symmetric_positive_definite(idx, rng):
    arm = PAPER_ARMS[idx]
    q, _ = samples(rng)
    M = m.inertia(q, np.broadcast_to(arm.vartheta, (SAMPLES, 3)))
    assert_allclose(M, np.swapaxes(M, -1, -2), atol=0)
    assert np.all(np.linalg.eigvalsh(M) > 0)


@pytest.mark.parametrize("idx", range(len(PAPER_ARMS)), ids=ARM_IDS)
def test_property3_skew_symmetry_finite_difference(idx, rng):
    """M' - 2C is skew-symmetric, with M' = dM/dq q' by a central difference along q'."""
    arm = PAPER_ARMS[idx]
    q, dq = samples(rng)
    vt = np.broadcast_to(arm.vartheta, (SAMPLES, 3))
    h = 1e-6
    Mdot = (m.inertia(q + h * dq, vt) - m.inertia(q - h * dq, vt)) / (2 * h)
    # Mdot itself checked against the analytic derivative of the textbook M
    s2 = np.sin(q[:, 1])
    d = -arm.m2 * arm.l1 * arm.lc2 * s2 * dq[:, 1]
    Mdot_exact = np.stack([np.stack([2 * d, d], -1), np.stack([d, 0 * d], -1)], -2)
    assert_allclose(Mdot, Mdot_exact, atol=1e-7)
    N = Mdot - 2 * m.coriolis(q, dq, vt)
    assert_allclose(N + np.swapaxes(N, -1, -2), 0.0, atol=1e-7)
    # and x^T (M' - 2C) x = 0 for arbitrary x
    x = rng.normal(size=(SAMPLES, 2))
    assert_allclose(np.einsum("ki,kij,kj->k", x, N, x), 0.0, atol=1e-6)


@pytest.mark.parametrize("idx", range(len(PAPER_ARMS)), ids=ARM_IDS)
def test_jacobian_is_derivative_of_forward_kinematics(idx, rng):
    arm = PAPER_ARMS[idx]
    q, _ = samples(rng)
    theta = np.broadcast_to(arm.theta, q.shape)
    assert_allclose(m.forward_kinematics(q, theta), textbook_fk(arm, q), atol=1e-12)
    h = 1e-6
    J = m.jacobian(q, theta)
    for k in range(2):
        e = np.zeros(2)
        e[k] = h
        col = (m.forward_kinematics(q + e, theta) - m.forward_kinematics(q - e, theta)) / (2 * h)
        assert_allclose(J[:, :, k], col, atol=1e-8)


def test_vartheta_formula_and_theta():
    for arm in PAPER_ARMS:
        a1 = arm.I1 + arm.m1 * arm.lc1**2 + arm.I2 + arm.m2 * (arm.l1**2 + arm.lc2**2)
        assert_allclose(arm.vartheta, [a1, arm.m2 * arm.l1 * arm.lc2, arm.I2 + arm.m2 * arm.lc2**2])
        assert_allclose(arm.theta, [arm.l1, arm.l2])
    assert_allclose(m.theta_of(PAPER_ARMS), [a.theta for a in PAPER_ARMS])
    assert_allclose(m.vartheta_of(PAPER_ARMS), [a.vartheta for a in PAPER_ARMS])


def test_paper_table_one():
    """Spot-check Table I transcription: centres of mass at mid-link for every arm."""
    assert len(PAPER_ARMS) == 6
    for arm in PAPER_ARMS:
        assert arm.lc1 == pytest.approx(arm.l1 / 2) and arm.lc2 == pytest.approx(arm.l2 / 2)
    assert (PAPER_ARMS[0].m1, PAPER_ARMS[0].I2, PAPER_ARMS[5].l2) == (1.2, 0.4813, 2.10)


def test_vectorised_over_arms_matches_per_arm(rng):
    """Evaluating all six arms in one call equals evaluating them one at a time."""
    q, dq = rng.uniform(-3, 3, (6, 2)), rng.normal(size=(6, 2))
    z, dz = rng.normal(size=(6, 2)), rng.normal(size=(6, 2))
    th, vt = m.theta_of(PAPER_ARMS), m.vartheta_of(PAPER_ARMS)
    J, M, C = m.jacobian(q, th), m.inertia(q, vt), m.coriolis(q, dq, vt)
    Y = m.dynamic_regressor(q, dq, z, dz)
    for i in range(6):
        assert_allclose(J[i], m.jacobian(q[i], th[i]))
        assert_allclose(M[i], m.inertia(q[i], vt[i]))
        assert_allclose(C[i], m.coriolis(q[i], dq[i], vt[i]))
        assert_allclose(Y[i], m.dynamic_regressor(q[i], dq[i], z[i], dz[i]))


def test_solve2_agrees_with_numpy(rng):
    A = rng.normal(size=(500, 2, 2))
    b = rng.normal(size=(500, 2))
    det = np.linalg.det(A)
    keep = np.abs(det) > 1e-3
    x = m.solve2(A[keep], b[keep])
    assert_allclose(x, np.linalg.solve(A[keep], b[keep][..., None])[..., 0], rtol=1e-9, atol=1e-9)
    assert_allclose(m.det2(A), det, rtol=1e-12, atol=1e-12)
    # an explicitly supplied determinant is used
    assert_allclose(m.solve2(A[keep], b[keep], det=2 * m.det2(A[keep])), x / 2, rtol=1e-12)


def test_solve2_row_independent_of_batch(rng):
    A = rng.normal(size=(7, 2, 2))
    b = rng.normal(size=(7, 2))
    full = m.solve2(A, b)
    for i in range(7):
        assert np.array_equal(full[i], m.solve2(A[i : i + 1], b[i : i + 1])[0])


def test_stack_arms():
    p = m.stack_arms(PAPER_ARMS)
    assert_allclose(p["lc2"], [a.lc2 for a in PAPER_ARMS])
    with pytest.raises(ValueError, match="arms"):
        m.stack_arms([])
    with pytest.raises(ValueError, match="arms"):
        m.stack_arms([1.0, 2.0])


GOOD = dict(m1=1.0, m2=1.0, I1=0.1, I2=0.1, l1=1.0, l2=1.0, lc1=0.5, lc2=0.5)


@pytest.mark.parametrize("field", sorted(GOOD))
@pytest.mark.parametrize("bad", [0.0, -1.0, float("nan"), float("inf"), "1.0", None])
def test_armparams_rejects_non_positive_or_non_finite(field, bad):
    with pytest.raises(ValueError, match=f"ArmParams.{field}"):
        ArmParams(**{**GOOD, field: bad})


@pytest.mark.parametrize("lc, l", [("lc1", "l1"), ("lc2", "l2")])
def test_armparams_rejects_centre_of_mass_beyond_link(lc, l):
    with pytest.raises(ValueError, match=f"{lc}.*exceeds {l}"):
        ArmParams(**{**GOOD, lc: 1.5})


def test_armparams_frozen():
    arm = ArmParams(**GOOD)
    with pytest.raises(AttributeError):
        arm.m1 = 2.0  # type: ignore[misc]
