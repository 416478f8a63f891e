"""Block-level tests of the controllers (docs/controllers.md): one context, fixed inputs, one
discrete update, an analytic expectation; and the lean laws against the reference
implementation of commit 43c1173 (kept verbatim in tests/reference/)."""

import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest

from eic_drake.bem import bem_residual
from eic_drake.controllers.base import ControllerBase, ControllerContract, DiagnosticsLayout
from eic_drake.controllers.ceic import CascadeGains, CeicController
from eic_drake.controllers.eic import (EicChoice, EicFamilyController, EicGains, make_eic_family_controller)
from eic_drake.controllers.example import StateFeedback
from eic_drake.dynamics import MultibodyDynamics, NominalDynamics
from eic_drake.eic_setup import physical_model
from eic_drake.errors import SignalError
from eic_drake.experiment import closed_loop_setup, make_scenario, run_setup
from eic_drake.robots import partition_of, make_plant

REFERENCE = Path(__file__).parent / "reference"


def _reference(name):
    if str(REFERENCE) not in sys.path:
        sys.path.insert(0, str(REFERENCE))
    spec = importlib.util.spec_from_file_location(name, REFERENCE / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module


def _eic(module, scenario):
    g = scenario.gains
    return module.make_eic_family_controller(
        scenario.controller, physical_model(scenario), module.EicGains(g.kp1, g.kd1, g.kp2, g.kd2), scenario.rate,
        alpha=getattr(scenario, "alpha", 1.0), q_au=getattr(scenario, "q_au", None),
        bem_velocity=scenario.bem_velocity, bem_feedforward=scenario.bem_feedforward)


def _ceic(module, scenario):
    from eic_drake.diagrams.cart3 import cart_model
    gains = scenario.cascade_gains()
    return module.CeicController(cart_model(scenario), module.CascadeGains(list(gains.a), list(gains.b)),
                                 scenario.rate, order=scenario.order, variant=scenario.variant,
                                 bem_reference=scenario.bem_reference, bem_acceleration=scenario.bem_acceleration,
                                 bem_velocity=scenario.bem_velocity)


def _fix(system, context, x, ref):
    system.GetInputPort("estimated_state").FixValue(context, x)
    system.GetInputPort("reference").FixValue(context, ref)
    system.GetInputPort("estimated_acceleration").FixValue(context, np.zeros(system.N))


def _update(system, context):
    context.SetDiscreteState(system.EvalUniquePeriodicDiscreteUpdate(context))


# ----------------------------------------------------------------------------- lean == reference

@pytest.mark.parametrize("name,overrides,kind", [
    ("furuta-eic", None, "eic"), ("furuta-eic", {"bem_feedforward": True}, "eic"),
    ("leg3-peic", None, "eic"), ("leg3-neic", {"alpha": 1.5}, "eic"), ("leg3-eic", None, "eic"),
    ("cart3-ceic", None, "ceic"), ("cart3-ceic-tuned", None, "ceic")])
def test_lean_laws_match_the_reference_implementation(name, overrides, kind):
    """u and every diagnostic to 1e-12 (relative) over 150 random steps of a random walk."""
    ref_module = _reference("eic_43c1173" if kind == "eic" else "ceic_43c1173")
    scenario = make_scenario(name, overrides)
    build = _eic if kind == "eic" else _ceic
    old, new = build(ref_module, scenario), build(sys.modules["eic_drake.controllers.eic"] if kind == "eic"
                                                     else sys.modules["eic_drake.controllers.ceic"], scenario)
    assert list(old.diagnostics_names) == list(new.diagnostics_names) + ["step_time_us"]
    c_old, c_new = old.CreateDefaultContext(), new.CreateDefaultContext()
    N, n = new.N, new.n
    rng = np.random.default_rng(7)
    x = np.zeros(2 * N)
    x[:N] = rng.normal(0.0, 0.03, N)
    ref = np.zeros(3 * n)
    size = len(new.diagnostics_names)
    worst = 0.0
    for _ in range(150):
        x[:N] += rng.normal(0.0, 0.004, N)
        x[N:] = 0.9 * x[N:] + rng.normal(0.0, 0.03, N)
        ref = ref + rng.normal(0.0, 0.004, 3 * n)
        for system, context in ((old, c_old), (new, c_new)):
            _fix(system, context, x, ref)
            _update(system, context)
        for group, stop in ((0, n), (1, size), (2, None)):
            a = c_old.get_discrete_state(group).value()[:stop]
            b = c_new.get_discrete_state(group).value()[:stop]
            worst = max(worst, float(np.max(np.abs(a - b) / (1.0 + np.abs(a)))))
    assert worst <= 1e-12


def _random_walk_steps(systems, steps=150, seed=7, start_q=0.03, x_step=0.004, ref_step=0.004):
    """Drive every (system, context) with the same random walk of inputs; yield after each update."""
    N, n = systems[0][0].N, systems[0][0].n
    rng = np.random.default_rng(seed)
    x = np.zeros(2 * N)
    x[:N] = rng.normal(0.0, start_q, N)
    ref = np.zeros(3 * n)
    for _ in range(steps):
        x[:N] += rng.normal(0.0, x_step, N)
        x[N:] = 0.9 * x[N:] + rng.normal(0.0, 0.03, N)
        ref = ref + rng.normal(0.0, ref_step, 3 * n)
        for system, context in systems:
            _fix(system, context, x, ref)
            _update(system, context)
        yield


@pytest.mark.parametrize("general", [False, True], ids=["unrolled", "general"])
@pytest.mark.parametrize("name,overrides", [
    ("furuta-eic", None), ("furuta-eic", {"bem_feedforward": True}), ("leg3-peic", None),
    ("leg3-neic", {"alpha": 1.5}), ("leg3-eic", None), ("leg3-peic", {"bem_velocity": "measured"}),
    ("leg3-neic", {"bem_feedforward": True})])
def test_float_path_is_bit_identical_to_the_f7be8a3_float_path(name, overrides, general):
    """The m = 1 float path gives the same u, diagnostics and memory, bit for bit, as its copy of f7be8a3
    (so every README run is unchanged); exact zeros and the first samples included. Both the
    unrolled steps of the Furuta and 3-link shapes and the general :func:`scalar_step`."""
    from eic_drake.controllers.eic_scalar import scalar_step, scalar_step_one, scalar_step_two
    old_cls = _reference("eic_scalar_f7be8a3").ScalarF7be8a3
    scenario = make_scenario(name, overrides)
    new = _eic(sys.modules["eic_drake.controllers.eic"], scenario)
    assert new._scalar_path
    assert new._plan.step is (scalar_step_one if name.startswith("furuta") else scalar_step_two)
    if general:
        new._plan.step = scalar_step  # the general path, which other shapes take
    old = old_cls(new.model, new.choice, EicGains(*(g.copy() for g in (new.kp1, new.kd1, new.kp2, new.kd2))),
                  1.0 / new.period, bem_velocity="reference" if new.bem_use_reference else "measured",
                  bem_feedforward=new.bem_feedforward)
    c_old, c_new = old.CreateDefaultContext(), new.CreateDefaultContext()
    checked = 0
    for _ in _random_walk_steps([(old, c_old), (new, c_new)], steps=200, x_step=0.01, ref_step=0.01):
        for group in range(3):
            a = c_old.get_discrete_state(group).value()
            b = c_new.get_discrete_state(group).value()
            assert np.array_equal(a, b), (group, a - b)
        checked += 1
    assert checked == 200 and np.any(c_new.get_discrete_state(0).value() != 0.0)


@pytest.mark.parametrize("name,overrides", [("cart3-ceic-tuned", None), ("cart3-ceic", None),
                                            ("cart3-ceic-tuned", {"bem_velocity": "reference"})])
def test_ceic_lean_path_is_bit_identical_to_the_f7be8a3_cascade(name, overrides):
    """The CEIC cascade (flat and published) gives the same u, diagnostics and memory, bit for bit, as its
    copy of f7be8a3 (tests/reference/ceic_f7be8a3)."""
    if str(REFERENCE) not in sys.path:
        sys.path.insert(0, str(REFERENCE))
    import ceic_f7be8a3
    scenario = make_scenario(name, overrides)
    old = _ceic(ceic_f7be8a3, scenario)
    new = _ceic(sys.modules["eic_drake.controllers.ceic"], scenario)
    c_old, c_new = old.CreateDefaultContext(), new.CreateDefaultContext()
    for _ in _random_walk_steps([(old, c_old), (new, c_new)], steps=150, start_q=0.01, x_step=0.002,
                                ref_step=0.002):
        for group in range(3):
            a = c_old.get_discrete_state(group).value()
            b = c_new.get_discrete_state(group).value()
            assert np.array_equal(a, b), (group, a - b)
    assert np.all(np.isfinite(c_new.get_discrete_state(0).value()))


# ----------------------------------------------------------------------------- EIC family, analytic

def _one_step(name, overrides=None, x=None, ref=None):
    scenario = make_scenario(name, overrides)
    ctrl = _eic(sys.modules["eic_drake.controllers.eic"], scenario)
    context = ctrl.CreateDefaultContext()
    N, n = ctrl.N, ctrl.n
    rng = np.random.default_rng(3)
    x = np.concatenate([rng.normal(0, 0.05, N), rng.normal(0, 0.2, N)]) if x is None else x
    ref = rng.normal(0, 0.1, 3 * n) if ref is None else ref
    _fix(ctrl, context, x, ref)
    _update(ctrl, context)
    u = context.get_discrete_state(0).value().copy()
    diag = context.get_discrete_state(1).value().copy()
    return ctrl, x, ref, u, diag


def _model_accelerations(ctrl, x, u):
    """q̈ the controller's model gives under u (controller coordinates): D q̈ = [τ; 0] − H."""
    model, N, n = ctrl.model, ctrl.N, ctrl.n
    c = model.coordinates
    q, v = c.to_model(x[:N]), c.to_model(x[N:])
    D, H = model.dynamics(q, v)
    tau = model.force_from_input(c.input_order.T @ u, v[:n])
    return np.linalg.solve(D, np.concatenate([tau, np.zeros(N - n)]) - H), q, v


def _v_ext(ctrl, q, v, ref):
    n = ctrl.n
    return ref[2 * n:] - ctrl.kp1 * (q[:n] - ref[:n]) - ctrl.kd1 * (v[:n] - ref[n:2 * n])


@pytest.mark.parametrize("name,overrides", [("furuta-eic", None), ("leg3-eic", None), ("leg3-neic", {"alpha": 1.5}),
                                            ("leg3-peic", None)])
def test_input_gives_the_balance_acceleration_and_the_bem_solves_gamma(name, overrides):
    """(U) holds at the output: under u the model's q̈_u equals v_u^int = −k_p2 e_u − k_d2 q̇_u, and Γ0(q_u^e) ≈ 0."""
    ctrl, x, ref, u, diag = _one_step(name, overrides)
    L = ctrl.diagnostics_layout
    qdd, q, v = _model_accelerations(ctrl, x, u)
    n = ctrl.n
    e_u = diag[L.slice("e_u")]
    np.testing.assert_allclose(e_u, q[n:] - diag[L.slice("q_bem")], atol=1e-12)
    np.testing.assert_allclose(qdd[n:], -ctrl.kp2 * e_u - ctrl.kd2 * v[n:], rtol=1e-9, atol=1e-9)
    v_bem = ref[n:2 * n] if ctrl.bem_use_reference else v[:n]
    gamma = bem_residual(ctrl.model, q[:n], diag[L.slice("q_bem")], v_bem, _v_ext(ctrl, q, v, ref))
    assert np.max(np.abs(gamma)) < 1e-6
    assert diag[L.index("bem_converged")] == 1.0 and diag[L.index("Dua_damped")] == 0.0


def test_eic_actuated_acceleration_is_the_minimum_norm_solution():
    """EIC: q̈_a = −D_ua⁺ (H_u + D_uu v_u^int), so V_nᵀ q̈_a = 0 (no null-space motion)."""
    ctrl, x, ref, u, diag = _one_step("leg3-eic")
    qdd, q, v = _model_accelerations(ctrl, x, u)
    D, _ = ctrl.model.dynamics(q, v)
    Dua = D[ctrl.n:, :ctrl.n]
    Vn = np.linalg.svd(Dua)[2][ctrl.m:].T
    assert np.abs(Vn.T @ qdd[:ctrl.n]).max() < 1e-9
    # the diagnostics' null-space error is V_nᵀ e_a (up to the basis' orientation)
    np.testing.assert_allclose(np.abs(diag[ctrl.diagnostics_layout.slice("null")]),
                               np.abs(Vn.T @ (q[:2] - ref[:2])), atol=1e-12)


def test_neic_adds_alpha_times_the_null_space_part_of_v_ext():
    """NEIC: V_nᵀ q̈_a = α V_nᵀ v_ext."""
    ctrl, x, ref, u, diag = _one_step("leg3-neic", {"alpha": 1.5})
    qdd, q, v = _model_accelerations(ctrl, x, u)
    D, _ = ctrl.model.dynamics(q, v)
    Vn = np.linalg.svd(D[ctrl.n:, :ctrl.n])[2][ctrl.m:].T
    np.testing.assert_allclose(Vn.T @ qdd[:ctrl.n], 1.5 * (Vn.T @ _v_ext(ctrl, q, v, ref)), atol=1e-9)


def test_peic_tracked_joint_follows_v_ext():
    """PEIC: the tracking joint q_aa gets q̈_aa = v_ext,aa exactly."""
    ctrl, x, ref, u, diag = _one_step("leg3-peic")
    qdd, q, v = _model_accelerations(ctrl, x, u)
    aa = ctrl.choice.aa
    np.testing.assert_allclose(qdd[aa], _v_ext(ctrl, q, v, ref)[aa], rtol=1e-9, atol=1e-9)


def _near_singular_model(eps):
    """A nominal Furuta-like model with D_ua = eps (the arm barely couples to the pendulum)."""
    part = partition_of(make_plant("furuta"))
    return NominalDynamics(part, lambda q: np.array([[1.0, eps], [eps, 0.5]]),
                           lambda q, v: np.array([0.0, -2.0 * np.sin(q[1])]), check_samples=3)


def test_damped_inverse_near_singular_dua_gives_finite_u_and_raises_the_flag():
    model = _near_singular_model(1e-9)
    ctrl = make_eic_family_controller("eic", model, EicGains(), 400.0)
    context = ctrl.CreateDefaultContext()
    _fix(ctrl, context, np.array([0.0, 0.05, 0.0, 0.0]), np.zeros(3))
    _update(ctrl, context)
    u = context.get_discrete_state(0).value()
    diag = context.get_discrete_state(1).value()
    L = ctrl.diagnostics_layout
    assert np.all(np.isfinite(u)) and diag[L.index("Dua_damped")] == 1.0
    assert diag[L.index("sigma_min_Dua")] < 1e-8
    # the damped inverse bounds the input: |q̈_a*| ≤ |H_u + D_uu v_u| / tol, tol = 0.02 ‖D_uu‖
    assert np.abs(u).max() < 1e4


def test_nan_estimated_state_raises_a_signal_error():
    scenario = make_scenario("furuta-eic")
    ctrl = _eic(sys.modules["eic_drake.controllers.eic"], scenario)
    context = ctrl.CreateDefaultContext()
    _fix(ctrl, context, np.array([0.0, np.nan, 0.0, 0.0]), np.zeros(3))
    with pytest.raises(SignalError, match="estimated_state is not finite"):
        ctrl.EvalUniquePeriodicDiscreteUpdate(context)


# ----------------------------------------------------------------------------- CEIC, analytic

def _ceic_one_step(name):
    scenario = make_scenario(name)
    ctrl = _ceic(sys.modules["eic_drake.controllers.ceic"], scenario)
    context = ctrl.CreateDefaultContext()
    rng = np.random.default_rng(5)
    x = np.concatenate([rng.normal(0, 0.01, 4), rng.normal(0, 0.05, 4)])
    _fix(ctrl, context, x, np.array([0.02, 0.0, 0.0]))
    _update(ctrl, context)
    return ctrl, x, context.get_discrete_state(0).value().copy(), context.get_discrete_state(1).value().copy()


def test_published_ceic_linearises_the_deepest_level_and_its_backward_pass_is_the_identity():
    """n = 1: under u the model's deepest-level acceleration is v_des of that level; backward residual ≈ 0."""
    ctrl, x, u, diag = _ceic_one_step("cart3-ceic")
    qdd, q, v = _model_accelerations(ctrl, x, u)
    law, L = ctrl.law, ctrl.diagnostics_layout
    deepest = law.perm[-1]
    assert qdd[deepest] == pytest.approx(diag[L.slice("v_des")][-1], rel=1e-8, abs=1e-8)
    np.testing.assert_allclose(diag[L.slice("v_int")], qdd, rtol=1e-8, atol=1e-8)
    assert diag[L.index("backward_residual")] < 1e-9 and diag[L.index("input_damped")] == 0.0


def test_flat_ceic_linearises_psi_m():
    """Flat cascade: ψ̈_m = c_m q̈ equals the deepest level's designed acceleration."""
    ctrl, x, u, diag = _ceic_one_step("cart3-ceic-tuned")
    qdd, q, v = _model_accelerations(ctrl, x, u)
    law = ctrl.law
    psi_ddot = law.flat_C[law.m] @ qdd[law.perm]
    assert psi_ddot == pytest.approx(diag[ctrl.diagnostics_layout.slice("v_des")][-1], rel=1e-8, abs=1e-8)


# ----------------------------------------------------------------------------- the contract

def test_contract_layout_and_analysis_exclusions():
    ctrl, *_ = _one_step("furuta-eic", {"bem_feedforward": True})
    assert isinstance(ctrl, ControllerContract)
    L = ctrl.diagnostics_layout
    assert L.names[L.slice("q_bem")] == ("q_bem[theta2]",) and "step_time_us" not in L.names
    view = L.View(np.arange(L.size, dtype=float))
    assert view.bem_converged == L.index("bem_converged")
    excluded = ctrl.analysis_excluded_states()
    assert excluded[1] == list(range(L.size))          # diagnostics
    kept = set(range(ctrl.memory_size)) - set(excluded[2])
    assert kept == set(ctrl.dynamic_memory()) and kept  # the feed-forward filter is dynamics
    plain, *_ = _one_step("furuta-eic")
    assert plain.analysis_excluded_states()[2] == list(range(plain.memory_size))


def test_same_seed_gives_identical_log_arrays():
    from eic_drake.experiment import run_experiment
    a = run_experiment("furuta-eic", duration=0.5)
    b = run_experiment("furuta-eic", duration=0.5)
    for key in ("q", "v", "u", "diagnostics", "q_bem"):
        assert np.array_equal(a.arrays[key], b.arrays[key]), key
    assert a.metrics["controller_step_us"]["median"] > 0


def test_example_controller_balances_the_furuta_pendulum():
    """docs/controllers.md#an-example-controller: one class, built into the loop, balances for 4 s."""
    scenario = make_scenario("furuta-eic", {"disturbance": None}, duration=4.0)
    from eic_drake.motor import DcMotorParameters
    motor = DcMotorParameters(voltage_limit=scenario.input_limit)
    model = physical_model(scenario, motor)
    setup = closed_loop_setup(scenario, lambda p: StateFeedback(model, scenario.rate, [1, 10, 0.1, 0.5], [1.0]),
                              model, motor=motor)
    result = run_setup("furuta-state-feedback", scenario, setup)
    assert result.metrics["status"] == "ok"
    q2 = result.arrays["q_ctrl"][:, 1]
    assert np.max(np.abs(q2[result.arrays["t"] > 2.0])) < 0.05
