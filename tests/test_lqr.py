"""LQR baseline: Drake's design functions, output-regulation feed-forward (docs/baselines.md)."""

import numpy as np
import pytest
import scipy.linalg

from eic_drake.controllers.lqr import (design_lqr, linearize_model, reference_exosystem, regulator_feedforward)
from eic_drake.dynamics import MultibodyDynamics
from eic_drake.errors import ConfigurationError
from eic_drake.experiment import run_experiment
from eic_drake.motor import DcMotorParameters


@pytest.fixture(scope="module")
def furuta_model():
    return MultibodyDynamics("furuta", actuator=DcMotorParameters().actuator_map())


def _qdd(model, x, u):
    N = model.n + model.m
    q, v = x[:N], x[N:]
    D, H = model.dynamics(q, v)
    tau = np.zeros(N)
    tau[:model.n] = model.force_from_input(u, v[:model.n])
    return np.linalg.solve(D, tau - H)


@pytest.mark.parametrize("robot", ["furuta", "leg3"])
def test_drake_linearisation_matches_the_model_equations(robot, furuta_model):
    if robot == "furuta":
        model = furuta_model
    else:  # absolute link-3 angle: a non-trivial coordinate change
        J = np.array([[1.0, 0, 0], [0, 1.0, 0], [0, -1.0, 1.0]])
        model = MultibodyDynamics("leg3", J, ["theta1", "theta2", "theta3_abs"])
    A, B, u0 = linearize_model(model)
    N, n = model.n + model.m, model.n
    h = 1e-6
    for j in range(2 * N):
        dx = np.zeros(2 * N)
        dx[j] = h
        col = (_qdd(model, dx, u0) - _qdd(model, -dx, u0)) / (2 * h)
        np.testing.assert_allclose(A[N:, j], col, rtol=1e-5, atol=1e-6)
    for k in range(n):
        du = np.zeros(n)
        du[k] = h
        col = (_qdd(model, np.zeros(2 * N), u0 + du) - _qdd(model, np.zeros(2 * N), u0 - du)) / (2 * h)
        np.testing.assert_allclose(B[N:, k], col, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(A[:N, N:], np.eye(N), atol=1e-12)


def test_lqr_gain_equals_scipy_dare(furuta_model):
    Q = np.diag([100.0, 50.0, 2.0, 1.0])
    R = np.diag([1.0])
    K, _, Ad, Bd = design_lqr(furuta_model, 1 / 400, np.diag(Q), np.diag(R))
    P = scipy.linalg.solve_discrete_are(Ad, Bd, Q, R)
    K_ref = np.linalg.solve(R + Bd.T @ P @ Bd, Bd.T @ P @ Ad)
    np.testing.assert_allclose(K, K_ref, rtol=1e-8, atol=1e-10)
    assert np.max(np.abs(np.linalg.eigvals(Ad - Bd @ K))) < 1.0


def test_regulator_feedforward_tracks_exactly_on_the_linear_plant(furuta_model):
    T = 1 / 400
    K, _, Ad, Bd = design_lqr(furuta_model, T, [100.0, 50.0, 2.0, 1.0], [1.0])
    terms = [[[0.5, 1.0], [0.3, 1.5, 0.4]]]
    S, Q_r, omegas = reference_exosystem(terms, T)
    C = np.zeros((1, 4))
    C[0, 0] = 1.0
    Pi, Gamma = regulator_feedforward(Ad, Bd, C, S, Q_r, omegas, T)
    np.testing.assert_allclose(Pi @ S, Ad @ Pi + Bd @ Gamma, atol=1e-10)
    np.testing.assert_allclose(C @ Pi, Q_r, atol=1e-12)
    x = np.array([0.4, 0.05, 0.0, 0.0])
    errs = []
    for k in range(8000):
        t = k * T
        w = np.column_stack([np.sin(omegas * t), np.cos(omegas * t)]).ravel()
        qd = 0.5 * np.sin(t) + 0.3 * np.sin(1.5 * t + 0.4)
        errs.append(abs(x[0] - qd))
        x = Ad @ x + Bd @ (Gamma @ w - K @ (x - Pi @ w))
    assert errs[0] > 0.05
    assert max(errs[-2000:]) < 1e-8


def test_transmission_zero_at_a_reference_frequency_is_refused():
    T, w = 0.01, 2.0
    c = np.cos(w * T)
    den = np.poly([0.5, 0.6, 0.7])  # z^3 + a2 z^2 + a1 z + a0
    A = np.array([[0, 1.0, 0], [0, 0, 1.0], [-den[3], -den[2], -den[1]]])
    B = np.array([[0.0], [0.0], [1.0]])
    C = np.array([[1.0, -2 * c, 1.0]])  # numerator z^2 − 2 cos(wT) z + 1: zeros at e^{±jwT}
    S, Q_r, omegas = reference_exosystem([[[1.0, w]]], T)
    with pytest.raises(ConfigurationError, match="transmission zero"):
        regulator_feedforward(A, B, C, S, Q_r, omegas, T)
    S, Q_r, omegas = reference_exosystem([[[1.0, 3.0]]], T)
    Pi, Gamma = regulator_feedforward(A, B, C, S, Q_r, omegas, T)
    np.testing.assert_allclose(C @ Pi, Q_r, atol=1e-9)


def test_cart_lqr_tracks_the_sinusoid_from_the_small_offset():
    r = run_experiment("cart3-lqr", {"steady_window": 5.0}, duration=10.0, seed=1)
    assert r.metrics["status"] == "ok"
    assert r.setup.loop.controller.feedforward == "regulator"
    t = r.arrays["t"]
    e_r = np.abs(r.arrays["q_ctrl"][:, 0] - r.arrays["q_ref"][:, 0])
    assert np.max(e_r[t >= 5.0]) <= 0.2


def test_tvlqr_reproduces_its_feasible_trajectory_on_the_exact_model():
    # On the model itself (gap none, no push) TVLQR applies u0(t) and stays on x0(t):
    # checks the trajectory's timing (u0 held over [t_k, t_k+1)) and the gains' signs.
    r = run_experiment("furuta-tvlqr", {"gap": "none", "disturbance": None}, duration=3.0, seed=1)
    assert r.metrics["status"] == "ok"
    ctrl = r.setup.loop.controller
    assert ctrl.feedforward == "trajectory" and ctrl.K_nom.shape == (len(ctrl.t_nom), 1, 4)
    k = min(len(r.arrays["t"]), len(ctrl.t_nom))
    dev = np.abs(r.arrays["q"][:k] - ctrl.x_nom[:k, :2])
    # the estimator's start-up transient (its first estimate is not the initial state) kicks
    # the state off by a few mrad; the time-varying feedback brings it back onto x0(t)
    assert dev.max() < 0.02
    assert dev[-400:].max() < 5e-4
    # the nominal moves: tracking it is not trivial
    assert np.abs(ctrl.x_nom[:, 0]).max() > 0.2
    assert r.metrics["bound"]["available"] is False
