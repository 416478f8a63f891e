"""CEIC on the triple inverted pendulum cart (issue 5; docs/controllers.md#ceic, docs/findings.md; paper 001).

Paper Table I (triple cart, the published law): |e_r| 0.31 ± 0.15, |e1| 0.06, |e2| 0.04,
|e3| 0.02 rad. The published law does not balance this plant (docs/findings.md); our flat
cascade (variant ``flat``) does.
"""

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator

from eic_drake.diagrams.cart3 import PAPER_A, PAPER_B, PUBLISHED_TUNED, SMALL_INITIAL_STATE, CeicScenario, cart_model
from eic_drake.analysis.linearize import analyze_experiment
from eic_drake.analysis.tune import SpectralRadius
from eic_drake.controllers.ceic import CascadeGains, CascadeLaw, CeicController, cascade_sizes
from eic_drake.controllers.eic import EicChoice
from eic_drake.dynamics import MultibodyDynamics
from eic_drake.errors import ConfigurationError, PartitionError
from eic_drake.experiment import make_scenario, run_experiment
from eic_drake.robots import make_plant

SMALL = {"initial_state": dict(SMALL_INITIAL_STATE)}
PAPER_GAINS = CascadeGains(list(PAPER_A), list(PAPER_B))


def _model():
    return cart_model(CeicScenario())


def _one_step(controller, model, q_model, v_model, ref):
    """Run the controller's first periodic update at fixed inputs; return (u, diagnostics)."""
    ctx = controller.CreateDefaultContext()
    c = model.coordinates
    x = np.concatenate([c.to_plant(q_model), c.to_plant(v_model)])
    controller.GetInputPort("estimated_state").FixValue(ctx, x)
    controller.GetInputPort("reference").FixValue(ctx, ref)
    controller.GetInputPort("estimated_acceleration").FixValue(ctx, np.zeros(4))
    sim = Simulator(controller, ctx)
    sim.AdvanceTo(1e-6)  # processes the update at t = 0
    u = controller.GetOutputPort("u").Eval(ctx)
    diag = controller.GetOutputPort("diagnostics").Eval(ctx)
    return u, diag, x


def _plant_accelerations(model, x, u):
    """Accelerations of the exact URDF plant under input u, in controller coordinates."""
    plant = make_plant("triple_cart")
    pctx = plant.CreateDefaultContext()
    plant.SetPositionsAndVelocities(pctx, x)
    plant.get_actuation_input_port().FixValue(pctx, u)
    vdot = plant.EvalTimeDerivatives(pctx).CopyToVector()[4:]
    return model.coordinates.to_model(vdot)


@pytest.mark.parametrize("variant", ["published", "flat"])
def test_one_step_gives_the_deepest_level_its_designed_acceleration(variant):
    model = _model()
    ctrl = CeicController(model, PAPER_GAINS, 500.0, variant=variant)
    rng = np.random.default_rng(3)
    q = np.array([0.3, 0.08, -0.05, 0.06]) + 0.01 * rng.standard_normal(4)
    v = np.array([0.4, -0.2, 0.3, 0.1])
    u, diag, x = _one_step(ctrl, model, q, v, np.array([0.5, 0.2, -0.3]))
    qdd = _plant_accelerations(model, x, u)
    names = ctrl.diagnostics_names
    v_int = np.array([diag[names.index(f"v_int[{nm}]")] for nm in model.coordinate_names])
    assert np.max(np.abs(qdd - v_int)) < 1e-9 * max(1.0, np.abs(qdd).max())  # backward pass = plant
    if variant == "published":
        designed = diag[names.index("v_des[theta3_abs]")]
        assert abs(qdd[3] - designed) < 1e-9 * max(1.0, abs(designed))      # deepest level: q̈3 = v3
        assert abs(qdd[1] - diag[names.index("v_des[theta1]")]) > 1e-3        # upper levels are not
    else:
        C = ctrl.law.flat_C
        designed = diag[names.index("v_des[psi3]")]
        assert abs(C[3] @ qdd - designed) < 1e-9 * max(1.0, abs(designed))   # ψ̈3 = v3
    assert diag[names.index("rank_Ba[3]")] == 1.0 and diag[names.index("rank_Daa[2]")] == 1.0


def test_backward_pass_is_the_identity_for_one_input_and_general_path_agrees():
    """docs/findings.md: for n = 1 every u_i^int equals the deepest level's input."""
    model = _model()
    law = CascadeLaw(model)
    gains = PAPER_GAINS.vector(law.sizes)
    q = np.array([0.2, 0.05, -0.03, 0.04])
    v = np.array([0.1, 0.2, -0.1, 0.05])
    ref = np.array([0.1, 0.3, -0.2])
    out = law.step(q, v, ref, gains, np.zeros(law.memory_size))
    assert out["backward_residual"] < 1e-10 * max(1.0, abs(float(out["tau"][0])))
    law.force_general = True  # the block (any-n) computation
    general = law.step(q, v, ref, gains, np.zeros(law.memory_size))
    assert abs(general["tau"][0] - out["tau"][0]) < 1e-7 * max(1.0, abs(out["tau"][0]))
    assert np.allclose(general["bem"], out["bem"], atol=1e-6)


def _continuous_closed_loop(law, gains):
    """Eigenvalues of plant + law linearised at the upright (exact state, continuous time)."""
    model = law.model
    N, eps = 4, 1e-6
    z = np.zeros(N)
    D0, H0 = model.dynamics(z, z)
    Kq = np.array([(model.dynamics(eps * e, z)[1] - model.dynamics(-eps * e, z)[1]) / (2 * eps) for e in np.eye(N)]).T
    law.bem_step_tolerance = 1e-12

    def u(x):
        mem = np.zeros(law.memory_size)
        law.step(x[:N], x[N:], np.zeros(3), gains, mem)
        return law.step(x[:N], x[N:], np.zeros(3), gains, mem)["tau"][0]

    F = np.array([(u(eps * e) - u(-eps * e)) / (2 * eps) for e in np.eye(2 * N)])
    b = np.linalg.solve(D0, np.eye(N)[0])
    A = np.zeros((2 * N, 2 * N))
    A[:N, N:] = np.eye(N)
    A[N:, :N] = np.linalg.solve(D0, -Kq) + np.outer(b, F[:N])
    A[N:, N:] = np.outer(b, F[N:])
    return np.linalg.eigvals(A)


def test_flat_cascade_places_the_poles_of_its_level_polynomials():
    """Ours: the linearised closed loop has the roots of Π (s² + b_j s + a_j), for any gains."""
    law = CascadeLaw(_model(), variant="flat")
    for a, b in ((PAPER_A, PAPER_B), ((2.0, 20.0, 60.0, 90.0), (3.0, 6.0, 12.0, 19.0))):
        ev = np.sort_complex(_continuous_closed_loop(law, CascadeGains(list(a), list(b)).vector(law.sizes)))
        designed = np.sort_complex(np.concatenate([np.roots([1.0, bj, aj]) for aj, bj in zip(a, b)]))
        assert np.max(np.abs(ev - designed)) < 1e-3 * np.max(np.abs(designed))


def test_published_law_is_unstable_at_the_upright_with_the_paper_gains():
    """docs/findings.md: an unstable oscillatory pair near 20 rad/s and a slow unstable lean mode."""
    ev = _continuous_closed_loop(CascadeLaw(_model()), PAPER_GAINS.vector(cascade_sizes(1, 3)))
    fast = [s for s in ev if s.real > 1.0]
    slow = [s for s in ev if 0 < s.real < 1.0]
    assert fast and all(15 < abs(s.imag) < 25 for s in fast)
    assert slow


def test_published_law_is_stable_only_in_a_stiff_corner_of_the_gains():
    """The tuner's gains (a1 ≈ 700, b2 ≈ 0.2) stabilise the published law, with a lightly damped fast pair."""
    ev = _continuous_closed_loop(CascadeLaw(_model()), CascadeGains(*map(list, PUBLISHED_TUNED)).vector([1] * 4))
    assert np.max(ev.real) < -0.1
    fast = [s for s in ev if abs(s.imag) > 40]
    assert fast and all(-0.15 * abs(s.imag) < s.real for s in fast)  # damping ratio below 0.15


def test_published_ceic_falls_and_its_sampled_loop_is_unstable():
    r = run_experiment("cart3-ceic", SMALL, duration=4.0)
    assert r.metrics["status"] == "diverged" and r.metrics["diverged_at"] < 2.5
    q_u = np.abs(r.arrays["q_ctrl"][:, 1:])
    t = r.arrays["t"]
    assert q_u[t < 0.05].max() < 0.05 and q_u[-1].max() > 1.0     # falls from a small lean
    report = analyze_experiment("cart3-ceic")
    assert report["spectral_radius"] > 1.005


def test_plain_eic_diverges_on_the_cart():
    """Paper 001 Fig. 3e–f: EIC (least-squares inverse of the 3×1 D_ua) is unstable."""
    r = run_experiment("cart3-eic", SMALL, duration=3.0)
    assert r.metrics["status"] == "diverged"
    assert np.abs(r.arrays["q_ctrl"][-1, 1:]).max() > 1.2  # detected from the log: a link fell


def test_flat_cascade_balances_and_tracks():
    r = run_experiment("cart3-ceic-tuned", SMALL, duration=8.0)
    assert r.metrics["status"] == "ok"
    e = r.metrics["errors"]
    assert e["x"]["mean"] < 0.31                     # paper Table I |e_r| 0.31
    for name in ("theta1", "theta2_abs", "theta3_abs"):
        assert e[name]["mean"] < 0.06
    assert r.metrics["bem_failures"] == 0


def test_wrong_family_errors_point_to_the_right_controller():
    leg = MultibodyDynamics(make_plant("leg3"))  # n = 2, m = 1
    with pytest.raises(PartitionError, match="EIC family"):
        CeicController(leg, CascadeGains([1, 1], [1, 1]), 200.0)
    with pytest.raises(PartitionError, match="CEIC"):
        EicChoice(1, 3)
    with pytest.raises(PartitionError, match="unknown coordinate"):
        CascadeLaw(_model(), order=["x", "theta1", "theta9", "theta3"])
    with pytest.raises(ConfigurationError, match="variant"):
        CascadeLaw(_model(), variant="ours")


def test_gains_and_cascade_keys_are_one_value():
    s = make_scenario("cart3-ceic", {"gains": {"kp2": 20.0}})
    assert s.a3 == 20.0
    s = make_scenario("cart3-ceic", {"b0": 4.0})
    assert s.gains.kd1 == 4.0
    with pytest.raises(ConfigurationError, match="same gains"):
        make_scenario("cart3-ceic", {"a0": 1.0, "gains": {"kp1": 2.0}})


def test_tuner_parameter_path_matches_a_rebuilt_loop():
    f = SpectralRadius("cart3-ceic", ["a1", "b3"])
    values = [30.0, 12.0]
    fast = f.report(values)["spectral_radius"]
    rebuilt = analyze_experiment("cart3-ceic", {"a1": 30.0, "b3": 12.0})["spectral_radius"]
    assert abs(fast - rebuilt) < 1e-6
