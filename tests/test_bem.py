"""BEM solver against the rotary pendulum's implicit equation (docs/controllers.md, docs/findings.md)."""

import numpy as np
from scipy.optimize import brentq

from eic_drake.bem import bem_residual, solve_bem
from eic_drake.dynamics import MultibodyDynamics

G, Lr, m, l, Jp, Ja = 9.81, 0.216, 0.127, 0.156, 1.2e-3, 1.4e-6


def oracle(v, w1):
    """Γ0 = 0 for the rotary pendulum (independent of Drake): with θ̇2 = 0,
    −m L_r l cos θ v − α sin θ cos θ θ̇1² − m g l sin θ = 0, α = m l² + J_p − J_a."""
    alpha = m * l * l + Jp - Ja
    f = lambda th: -m * Lr * l * np.cos(th) * v - alpha * np.sin(th) * np.cos(th) * w1 ** 2 - m * G * l * np.sin(th)
    return brentq(f, -1.2, 1.2, xtol=1e-14)


def closed_form(v, w1):
    """docs/findings.md: tan θ2^e = −a v / (c + b θ̇1²) (the centrifugal term with cos θ ≈ 1)."""
    alpha = m * l * l + Jp - Ja
    return np.arctan(-m * Lr * l * v / (m * G * l + alpha * w1 ** 2))


def test_newton_bem_matches_the_oracle_and_the_closed_form():
    model = MultibodyDynamics("furuta")
    rng = np.random.default_rng(0)
    for _ in range(25):
        v, w1, qa = rng.uniform(-8, 8), rng.uniform(-3, 3), rng.uniform(-3, 3)
        res = solve_bem(model, [qa], [w1], [v], [0.0])
        assert res.converged
        assert abs(res.q_u[0] - oracle(v, w1)) < 1e-6
        assert abs(res.q_u[0] - closed_form(v, w1)) < 5e-3
        assert abs(bem_residual(model, [qa], res.q_u, [w1], [v])[0]) < 1e-8


def test_warm_start_converges_in_one_or_two_steps():
    model = MultibodyDynamics("furuta")
    first = solve_bem(model, [0.0], [0.5], [2.0], [0.0])
    warm = solve_bem(model, [0.0], [0.5], [2.01], first.q_u, first.jacobian)
    assert warm.converged and warm.iterations <= 2


def test_failure_keeps_the_warm_start_and_says_so():
    model = MultibodyDynamics("furuta")
    # No equilibrium: the required lean exceeds what gravity can hold within the step budget.
    res = solve_bem(model, [0.0], [0.0], [1e9], [0.05], max_iterations=3)
    assert not res.converged
    assert res.q_u[0] == 0.05 and np.isfinite(res.q_u[0])
