"""The cart's TVLQR: discrete-time finite-horizon LQR (docs/baselines.md#tvlqr)."""

import numpy as np
import pytest

from eic_drake.controllers.lqr import actuated_plant, design_lqr
from eic_drake.controllers.riccati import discrete_tvlqr
from eic_drake.diagrams.cart3 import cart3_lqr_scenario, cart_model
from eic_drake.errors import ConfigurationError
from eic_drake.experiment import run_experiment
from eic_drake.robots import make_plant


def test_discrete_tvlqr_on_the_upright_converges_to_the_stationary_lqr():
    scenario = cart3_lqr_scenario()
    model = cart_model(scenario)
    T = 1.0 / scenario.rate
    Qd, Rd = scenario.lqr_q, scenario.lqr_r
    K_inf, u_star, Ad, Bd = design_lqr(model, T, Qd, Rd)
    c = model.coordinates
    Tb = np.kron(np.eye(2), c.T)
    order = c.input_order
    N = model.n + model.m
    k = 400
    t = np.arange(k) * T
    x0 = np.zeros((k, 2 * N))
    u0 = np.tile(order @ u_star, (k, 1))
    from pydrake.systems.controllers import DiscreteTimeLinearQuadraticRegulator
    _, S = DiscreteTimeLinearQuadraticRegulator(Ad, Bd, np.diag(Qd), np.diag(Rd))
    Q, Qf, R = Tb.T @ np.diag(Qd) @ Tb, Tb.T @ S @ Tb, order @ np.diag(Rd) @ order.T
    K = discrete_tvlqr(actuated_plant(make_plant("triple_cart"), model), t, x0, u0, Q, R, Qf, T)
    # Starting from the stationary cost-to-go, the recursion stays at the stationary gain
    # (plant coordinates: K_p = order K_c Tb).
    K_p = order @ K_inf @ Tb
    assert np.allclose(K[0], K_p, rtol=1e-6, atol=1e-6 * np.abs(K_p).max())
    # From a zero final cost the last gain is zero and the gains grow backwards towards it.
    K0 = discrete_tvlqr(actuated_plant(make_plant("triple_cart"), model), t, x0, u0, Q, R, 0 * Qf, T)
    assert np.abs(K0[-1]).max() == 0.0
    gap = [np.abs(K0[i] - K_p).max() for i in (k - 2, k // 2, 0)]
    assert gap[0] > gap[1] > gap[2]


def test_discrete_tvlqr_refuses_knots_off_the_period():
    model = cart_model(cart3_lqr_scenario())
    with pytest.raises(ConfigurationError, match="one control period apart"):
        discrete_tvlqr(actuated_plant(make_plant("triple_cart"), model), np.array([0.0, 0.003]), np.zeros((2, 8)),
                       np.zeros((2, 1)), np.eye(8), np.eye(1), np.eye(8), 0.002)


def test_cart3_tvlqr_tracks_the_sinusoid():
    res = run_experiment("cart3-tvlqr", duration=4.0, seed=0, plots=False)
    assert res.metrics["status"] == "ok"
    e_x = np.abs(res.arrays["q_ctrl"][:, 0] - res.arrays["q_ref"][:, 0])
    t = res.arrays["t"]
    assert np.max(e_x[t > 2.0]) <= 0.2
    assert np.mean(e_x[t > 2.0]) < 0.05
