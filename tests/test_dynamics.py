"""The shared dynamics model against independent derivations (docs/conventions.md, docs/paper-notes.md, docs/drake-notes.md, docs/findings.md)."""

import numpy as np
import pytest

from eic_drake.dynamics import MultibodyDynamics, absolute_angle_change
from eic_drake.errors import ModelError
from eic_drake.nominal import nominal_model
from eic_drake.robots import make_plant, partition_of

G = 9.81


def furuta_analytic(q, v):
    """Rotary pendulum by Lagrange (Appendix B1 with the D_aa typo fixed: m_p L_r², docs/paper-notes.md),
    with the pendulum's transverse (J_p) and axial (J_a) inertias and joint damping."""
    Jr, Lr, m, l, Jp, Ja, b = 9.98e-4, 0.216, 0.127, 0.156, 1.2e-3, 1.4e-6, 0.0024
    s2, c2 = np.sin(q[1]), np.cos(q[1])
    alpha = m * l * l + Jp - Ja
    D = np.array([[Jr + m * Lr ** 2 + (m * l * l + Jp) * s2 ** 2 + Ja * c2 ** 2, -m * Lr * l * c2],
                  [-m * Lr * l * c2, Jp + m * l * l]])
    h1 = 2 * alpha * s2 * c2 * v[0] * v[1] + m * Lr * l * s2 * v[1] ** 2 + b * v[0]
    h2 = -alpha * s2 * c2 * v[0] ** 2 - m * G * l * s2 + b * v[1]
    return D, np.array([h1, h2])


def test_furuta_matches_analytic_model():
    model = MultibodyDynamics("furuta")
    rng = np.random.default_rng(1)
    for _ in range(60):
        q = rng.uniform(-np.pi, np.pi, 2)
        v = rng.uniform(-5, 5, 2)
        D, H = model.dynamics(q, v)
        Da, Ha = furuta_analytic(q, v)
        assert np.allclose(D, Da, rtol=1e-9, atol=1e-12 * np.abs(Da).max())
        assert np.allclose(H, Ha, rtol=1e-9, atol=1e-9 * np.abs(Ha).max())


def cart_paper_D(phi):
    """Paper 001 section V mass matrix, absolute link angles, uniform rods."""
    mc, m, L = 2.4, (1.323, 1.389, 0.8655), (0.402, 0.332, 0.720)
    a = [li / 2 for li in L]
    J = [mi * li ** 2 / 12 for mi, li in zip(m, L)]
    Mt = mc + sum(m)
    M1 = m[0] * a[0] + (m[1] + m[2]) * L[0]
    M2 = m[1] * a[1] + m[2] * L[1]
    M3 = m[2] * a[2]
    I1 = J[0] + m[0] * a[0] ** 2 + (m[1] + m[2]) * L[0] ** 2
    I2 = J[1] + m[1] * a[1] ** 2 + m[2] * L[1] ** 2
    I3 = J[2] + m[2] * a[2] ** 2
    c = np.cos
    t1, t2, t3 = phi
    return np.array([
        [Mt, -M1 * c(t1), -M2 * c(t2), -M3 * c(t3)],
        [-M1 * c(t1), I1, M2 * L[0] * c(t2 - t1), M3 * L[0] * c(t3 - t1)],
        [-M2 * c(t2), M2 * L[0] * c(t2 - t1), I2, M3 * L[1] * c(t3 - t2)],
        [-M3 * c(t3), M3 * L[0] * c(t3 - t1), M3 * L[1] * c(t3 - t2), I3]])


def test_triple_cart_matches_paper_D_in_absolute_angles():
    part = partition_of(make_plant("triple_cart"))
    J = absolute_angle_change(part, {"theta2": "theta1", "theta3": "theta2"})
    model = MultibodyDynamics("triple_cart", J)
    rng = np.random.default_rng(2)
    for _ in range(30):
        q = np.concatenate([[rng.uniform(-2, 2)], rng.uniform(-1.0, 1.0, 3)])  # [x, φ1, φ2, φ3]
        D = model.mass_matrix(q)
        assert np.allclose(D, cart_paper_D(q[1:]), rtol=1e-12, atol=1e-12)
    # The relative-angle plant is not the paper's D (the change of coordinates matters).
    D_rel = MultibodyDynamics("triple_cart").mass_matrix(np.array([0.0, 0.3, 0.2, 0.1]))
    assert not np.allclose(D_rel, cart_paper_D([0.3, 0.2, 0.1]))


def test_leg_coupling_has_two_varying_entries():
    model = MultibodyDynamics("leg3")
    rng = np.random.default_rng(3)
    Duas = np.array([model.blocks(rng.uniform(-1, 1, 3), np.zeros(3)).Dua.ravel() for _ in range(20)])
    assert np.all(np.abs(Duas).min(axis=0) > 1e-5)       # both entries non-zero
    assert np.all(Duas.std(axis=0) > 1e-4)                # and they vary with q


def test_leg3_b2_cannot_tilt_link3_through_theta2():
    """Literal B2 geometry: at θ3 = 0, D32 = D33, so θ2 does not couple to the absolute angle."""
    for robot, vanishes in (("leg3_b2", True), ("leg3", False)):
        part = partition_of(make_plant(robot))
        rel = MultibodyDynamics(robot)
        ab = MultibodyDynamics(robot, absolute_angle_change(part, {"theta3": "theta2"}))
        for th in (0.0, 0.4, -0.7):
            D = rel.mass_matrix(np.array([0.2, th, 0.0]))
            coupling = ab.blocks(np.array([0.2, th, th]), np.zeros(3)).Dua[0, 1]  # φ3 = θ2 + 0
            if vanishes:
                assert abs(D[2, 1] - D[2, 2]) < 1e-12 and abs(coupling) < 1e-12
            else:
                assert abs(coupling) > 1e-3


def test_coordinate_change_transforms_D_and_H():
    part = partition_of(make_plant("leg3"))
    J = absolute_angle_change(part, {"theta3": "theta2"})
    rel = MultibodyDynamics("leg3")
    ab = MultibodyDynamics("leg3", J)
    qp, vp = np.array([0.1, 0.3, -0.2]), np.array([0.5, -0.4, 0.3])
    Dp, Hp = rel.dynamics(qp, vp)
    D, H = ab.dynamics(np.linalg.solve(J, qp), np.linalg.solve(J, vp))
    assert np.allclose(D, J.T @ Dp @ J) and np.allclose(H, J.T @ Hp)


def test_coordinate_change_must_keep_B():
    part = partition_of(make_plant("leg3"))
    J = np.eye(3)
    J[0, 2] = 1.0  # mixes an unactuated angle into an actuated joint
    with pytest.raises(ModelError, match="B = \\[I; 0\\]"):
        MultibodyDynamics("leg3", J)


@pytest.mark.parametrize("name", ["n1", "n2"])
def test_furuta_nominal_models_satisfy_C1_C2(name):
    model = nominal_model(name, partition_of(make_plant("furuta")))
    rng = np.random.default_rng(4)
    for _ in range(100):
        D = model.mass_matrix(rng.uniform(-np.pi, np.pi, 2))
        assert np.allclose(D, D.T) and np.linalg.eigvalsh(D)[0] > 0          # C1
        assert abs(D[0, 0]) > 0 and abs(D[1, 1]) > 0                          # C2 (n = m = 1)
    assert model.actuator.unit == "V"


def test_nominal_model_that_is_not_positive_definite_is_rejected():
    from eic_drake.dynamics import NominalDynamics

    part = partition_of(make_plant("furuta"))
    with pytest.raises(ModelError, match="positive definite"):
        NominalDynamics(part, lambda q: np.array([[1.0, 2.0], [2.0, 1.0]]), lambda q, v: np.zeros(2))
    with pytest.raises(ModelError, match="must be 2x2"):
        NominalDynamics(part, lambda q: np.eye(3), lambda q, v: np.zeros(2))
