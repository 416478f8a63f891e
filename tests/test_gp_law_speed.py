"""The GP law's float path (issue 14 item 5, docs/gp-speed.md#float-gp-law).

``EicFamilyController.step`` on a structured-GP model with the variance input runs
:func:`~eic_drake.controllers.eic_scalar_gp.gp_scalar_step` for n = m = 1; these tests drive
it and the array form (``array_step``) with the same random inputs and memory and compare
``u``, the diagnostics (variance-adapted gains included) and the memory bit for bit: on a
pruned ``structured-iv`` model (the Furuta's Table 1 models keep no remainder), on one that
keeps its GP remainder, on the physical nominal, with the BEM feed-forward and from the
first samples. A 3-link model (n = 2) and the model's own GP code keep the array step.
Synthetic GPs (no fit, no simulation).
"""

import numpy as np
import pytest

import eic_drake.controllers.eic as eic
from eic_drake.controllers.eic import EicGains, VarianceGains, make_eic_family_controller
from eic_drake.gp.data import nominal_for
from eic_drake.gp.fast_predict import FastStructuredGp
from eic_drake.gp.instrumental import ParametricPart, PhysicalBasis, acceleration_columns
from eic_drake.gp.sparse import SparseStructuredGp
from eic_drake.gp.structured import StructuredDynamics, StructuredGp


def _synthetic_gp(N, actuated, seed, remainder, parametric_robot=None, active=None):
    """A structured GP on random data of N coordinates (the coverage variance, optionally a parametric part)."""
    rng = np.random.default_rng(seed)
    M = 150
    X = np.column_stack([rng.uniform(-1.0, 1.0, (M, N)) * 0.5, rng.normal(0, 1, (M, N)), rng.normal(0, 3, (M, N))])
    Y = np.column_stack([0.3 * np.sin(X[:, c]) + 0.1 * X[:, N + c] + 0.02 * X[:, 2 * N + c] for c in range(N)])
    hyper = {"lg": np.full((N, N), 1.5), "sg2": np.full(N, 0.5), "lb": np.full((N, 2 * N), 1.5),
             "sb2": np.full(N, 0.8), "la": np.full((N, N), 2.0),
             "sa2": np.where(np.asarray(actuated)[None, :], 0.3, 0.0) * np.ones((N, 1)), "sn2": np.full(N, 0.003)}
    scaling = {"x_mean": X[:, :2 * N].mean(0), "x_scale": X[:, :2 * N].std(0),
               "a_scale": np.sqrt(np.mean(X[:, 2 * N:] ** 2, 0)), "y_mean": Y.mean(0), "y_scale": Y.std(0)}
    meta = {"variance_kind": "coverage", "gp_remainder": [remainder] * N,
            "coverage_inputs": list(range(1, 2 * N))}
    if parametric_robot is not None:
        cols = acceleration_columns(actuated)
        nf = len(PhysicalBasis.FEATURES)
        part = ParametricPart(PhysicalBasis(parametric_robot, cols), [rng.normal(0, 0.1, len(c) + nf) for c in cols])
        meta["parametric"] = part.to_json()
    if active is not None:
        meta["active_channels"] = active
    return StructuredGp(X, Y, hyper, scaling, meta)


def _furuta_law(nominal="n1", remainder=False, active=None, residual="fast", **kwargs):
    gp = _synthetic_gp(2, [True, False], 3, remainder, None if residual == "sparse" else "furuta", active)
    if residual == "fast":
        gp = FastStructuredGp(gp)
    elif residual == "sparse":  # FITC on the same data (the sparse GP covers the structured formulation)
        gp.metadata["variance_kind"] = "posterior"
        gp = SparseStructuredGp(StructuredGp(gp.X, gp.Y, gp.hyper, gp.scaling, gp.metadata), gp.X, gp.Y, 40, "fitc")
    model = StructuredDynamics(nominal_for("furuta", nominal, motor=nominal == "physical"), gp)
    return make_eic_family_controller("eic", model, EicGains(10.0, 3.0, 1000.0, 100.0), 400.0,
                                      variance_gains=VarianceGains(50.0, 10.0, 500.0, 200.0), **kwargs)


def _compare_steps(ctrl, steps=300, seed=11, guess=None):
    """Drive ``step`` and ``array_step`` with the same random inputs; compare every output after each step."""
    N, n = ctrl.N, ctrl.n
    rng = np.random.default_rng(seed)
    context = ctrl.CreateDefaultContext()
    size = ctrl.diagnostics_layout.size
    u = [np.zeros(n), np.zeros(n)]
    diag = [np.zeros(size), np.zeros(size)]
    mem = [np.zeros(ctrl.memory_size), np.zeros(ctrl.memory_size)]
    if guess is not None:  # a BEM warm start set, no sample taken yet (memory[0] = −1)
        for m in mem:
            m[:3] = (-1.0, guess, guess)
    x = np.zeros(2 * N)
    x[:N] = rng.normal(0.0, 0.05, N)
    ref = np.zeros(3 * n)
    variances = converged = 0
    for k in range(steps):
        x[:N] += rng.normal(0.0, 0.01, N)
        x[N:] = 0.9 * x[N:] + rng.normal(0.0, 0.1, N)
        if k % 37 == 5:
            x[:N] = np.round(x[:N], 2)  # exact grid values (quantised encoders), exact zeros included
            x[N:] = 0.0
        ref = ref + rng.normal(0.0, 0.01, 3 * n)
        var = rng.uniform(-0.2, 1.2, N)
        if k % 17 == 3:
            var[rng.integers(N)] = np.nan  # a non-finite variance adapts nothing
        variances += np.count_nonzero(var[np.isfinite(var)] > 0)
        ctrl.step(context, x.copy(), ref.copy(), None, var.copy(), u[0], diag[0], mem[0])
        ctrl.array_step(context, x.copy(), ref.copy(), None, var.copy(), u[1], diag[1], mem[1])
        for a, b, what in ((u[0], u[1], "u"), (diag[0], diag[1], "diagnostics"), (mem[0], mem[1], "memory")):
            assert np.array_equal(a, b), (k, what, a - b)
        converged += diag[0][ctrl.diagnostic("bem_converged")] == 1.0
    # the inputs moved the variance-adapted gains and the BEM (the comparison is not of constants)
    gains = diag[0][ctrl.diagnostics_layout.slice("kp2_hat")]
    assert variances > steps and gains[0] != ctrl.kp2[0]
    return converged / steps


@pytest.mark.parametrize("case", ["pruned", "remainder", "feedforward", "physical", "inactive_unactuated",
                                  "first_samples", "own_code", "sparse", "replaced_part"])
def test_gp_float_path_equals_the_array_step_bit_for_bit(case):
    """u, diagnostics (gains k̂ = k + k_n Σ̃ included) and memory of the float GP law equal the array step's
    after every one of 300 random steps."""
    kwargs = {"remainder": case == "remainder", "nominal": "physical" if case == "physical" else "n1"}
    if case == "feedforward":
        kwargs["bem_feedforward"] = True
    if case == "inactive_unactuated":
        kwargs["active"] = [True, False]
    if case in ("own_code", "sparse"):  # gp_approximation: reference, fitc: the GP's own terms at each candidate
        kwargs["residual"] = "reference" if case == "own_code" else "sparse"
    ctrl = _furuta_law(**kwargs)
    if case == "replaced_part":  # as analysis.linearize does, after the controller is built
        iv = ctrl.model.residual.gp
        iv.parametric = ParametricPart(iv.parametric.basis, [1.5 * b for b in iv.parametric.beta])
    assert ctrl.gp_float_path is None
    assert ctrl._gp_plan.lean == (case not in ("own_code", "sparse"))
    if ctrl._gp_plan.lean:
        assert ctrl.model.residual._remainder == (case == "remainder")
    converged = _compare_steps(ctrl, guess=0.01 if case == "first_samples" else None)
    assert converged > 0.2  # the comparison covers solved BEMs


def test_the_float_path_is_taken_where_it_applies_and_the_array_step_elsewhere(monkeypatch):
    """The Furuta GP law calls the float step; a 3-link GP law (n = 2), the literal GP model (not
    StructuredDynamics) and a law without the variance input keep the array step (and say why)."""
    from eic_drake.dynamics import CorrectedDynamics

    def forbidden(*args):
        raise AssertionError("float GP step taken")

    furuta = _furuta_law()
    leg_gp = FastStructuredGp(_synthetic_gp(3, [True, True, False], 5, True))
    gains = VarianceGains(20.0, 10.0, 20.0, 10.0)
    leg = make_eic_family_controller("peic", StructuredDynamics(nominal_for("leg3", "leg3"), leg_gp),
                                     EicGains(10.0, 3.0, 100.0, 20.0), 400.0, q_au=["theta2"], variance_gains=gains)
    literal = make_eic_family_controller("eic", CorrectedDynamics(nominal_for("furuta", "n1"), furuta.model.residual),
                                         EicGains(10.0, 3.0, 1000.0, 100.0), 400.0, variance_gains=gains)
    no_variance = make_eic_family_controller("eic", furuta.model, EicGains(10.0, 3.0, 1000.0, 100.0), 400.0)
    assert "n = 2" in leg.gp_float_path
    assert "CorrectedDynamics" in literal.gp_float_path
    assert "variance" in no_variance.gp_float_path
    monkeypatch.setattr(eic, "gp_scalar_step", forbidden)
    for ctrl in (leg, literal):
        _compare_steps(ctrl, steps=40)  # the array step, both times
    with pytest.raises(AssertionError, match="float GP step taken"):
        _compare_steps(furuta, steps=2)
