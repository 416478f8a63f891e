"""Drake's ``Linearize`` on the whole sampled loop (docs/bounds.md#drake-linearize)."""

import numpy as np
import pytest
from pydrake.autodiffutils import AutoDiffXd, InitializeAutoDiff
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import LinearSystem

from eic_drake.analysis.drake_linearize import (OnePeriodLoop, compare_experiment, compare_runs, drake_linearize,
                                                match_eigenvalues)
from eic_drake.analysis.linearize import StateLayout, analysis_scenario
from eic_drake.controllers.autodiff import values
from eic_drake.errors import ConfigurationError
from eic_drake.experiment import get_experiment


@pytest.mark.parametrize("name", ["furuta-eic", "leg3-peic", "cart3-lqr"])
def test_drake_linearize_agrees_with_analyze(name):
    r = compare_experiment(name, seed=0)
    # Eigenvalues (cluster means) within 1e-6 relative, matrices entry by entry.
    assert r["eigenvalue_error"] < 1e-6
    assert r["matrix_error"] < 1e-6
    rho_d, rho_a = r["drake"]["spectral_radius"], r["analyze"]["spectral_radius"]
    assert abs(rho_d - rho_a) < 1e-6 * rho_a
    # The diagnostics and solver memory do not feed back: their columns are exactly zero.
    assert r["excluded_column_max"] == 0.0
    assert r["drake"]["stable"]


def test_a_diagram_of_two_discrete_blocks_is_not_a_difference_equation_system():
    # Why the wrapper exists: Linearize needs one discrete group in the whole system.
    b = DiagramBuilder()
    s1 = b.AddSystem(LinearSystem([[0.5]], [[1.0]], [[1.0]], [[0.0]], 0.01))
    s2 = b.AddSystem(LinearSystem([[0.2]], [[1.0]], [[1.0]], [[0.0]], 0.01))
    b.Connect(s1.get_output_port(), s2.get_input_port())
    b.Connect(s2.get_output_port(), s1.get_input_port())
    diagram = b.Build()
    assert diagram.IsDifferenceEquationSystem() == (False, 0.0)
    ctx = diagram.CreateDefaultContext()
    wrapped = OnePeriodLoop(diagram, 0.01, StateLayout(diagram, ctx).get(ctx), 1, ctx)
    ok, period = wrapped.IsDifferenceEquationSystem()
    assert ok and period == pytest.approx(0.01)
    # The one-period map of x1⁺ = 0.5 x1 + x2, x2⁺ = 0.2 x2 + x1: Linearize gives it exactly.
    A = drake_linearize_plain(wrapped)
    assert np.allclose(A, [[0.5, 1.0], [1.0, 0.2]], atol=1e-14)


def drake_linearize_plain(system):
    from pydrake.systems.framework import InputPortSelection, OutputPortSelection
    from pydrake.systems.primitives import Linearize
    lin = Linearize(system, system.CreateDefaultContext(), InputPortSelection.kNoInput,
                    OutputPortSelection.kNoOutput, 1e300)
    return np.asarray(lin.A())


@pytest.mark.parametrize("name", ["furuta-eic", "leg3-peic"])
def test_autodiff_law_equals_the_float_law_away_from_the_upright(name):
    setup = get_experiment(name).build(analysis_scenario(name, None, 0))
    ctrl = setup.loop.controller
    ctrl.use_exact_bem()
    twin = ctrl.ToAutoDiffXd()
    N = ctrl.N
    rng = np.random.default_rng(3)
    x = np.concatenate([rng.uniform(-0.05, 0.05, N), rng.uniform(-0.2, 0.2, N)])
    ref = rng.uniform(-0.1, 0.1, 3 * ctrl.n)
    c_f = ctrl.CreateDefaultContext()
    c_a = twin.CreateDefaultContext()
    for system, context in ((ctrl, c_f), (twin, c_a)):
        for i in range(system.num_input_ports()):
            port = system.get_input_port(i)
            value = {"estimated_state": x, "reference": ref}.get(port.get_name(), np.zeros(port.size()))
            port.FixValue(context, InitializeAutoDiff(value).ravel() if system is twin else value)
    u_f = ctrl.EvalUniquePeriodicDiscreteUpdate(c_f).get_vector(ctrl.state_groups()[0]).CopyToVector()
    u_a = twin.EvalUniquePeriodicDiscreteUpdate(c_a).get_vector(ctrl.state_groups()[0]).CopyToVector()
    assert np.allclose(values(u_a), u_f, rtol=1e-9, atol=1e-9)
    assert isinstance(u_a[0], AutoDiffXd)


def test_autodiff_gradient_matches_finite_differences_of_the_float_law():
    name = "leg3-peic"
    setup = get_experiment(name).build(analysis_scenario(name, None, 0))
    ctrl = setup.loop.controller
    ctrl.use_exact_bem()
    twin = ctrl.ToAutoDiffXd()
    N = ctrl.N
    x0 = np.concatenate([np.array([0.02, -0.01, 0.015]), np.array([0.1, -0.05, 0.02])])[:2 * N]
    ref = np.zeros(3 * ctrl.n)
    g = ctrl.state_groups()[0]

    def u_float(x):
        c = ctrl.CreateDefaultContext()
        ctrl.GetInputPort("estimated_state").FixValue(c, x)
        ctrl.GetInputPort("reference").FixValue(c, ref)
        ctrl.GetInputPort("estimated_acceleration").FixValue(c, np.zeros(N))
        return ctrl.EvalUniquePeriodicDiscreteUpdate(c).get_vector(g).CopyToVector()

    c = twin.CreateDefaultContext()
    twin.GetInputPort("estimated_state").FixValue(c, InitializeAutoDiff(x0).ravel())
    twin.GetInputPort("reference").FixValue(c, np.array([AutoDiffXd(0.0)] * (3 * ctrl.n)))
    twin.GetInputPort("estimated_acceleration").FixValue(c, np.array([AutoDiffXd(0.0)] * N))
    u = twin.EvalUniquePeriodicDiscreteUpdate(c).get_vector(g).CopyToVector()
    J = np.array([ui.derivatives() for ui in u])
    h = 1e-6
    J_fd = np.column_stack([(u_float(x0 + h * e) - u_float(x0 - h * e)) / (2 * h) for e in np.eye(2 * N)])
    assert np.allclose(J, J_fd, rtol=1e-5, atol=1e-5 * np.abs(J_fd).max())


@pytest.mark.parametrize("name", ["furuta-eic", "cart3-lqr"])
def test_discrete_assembly_runs_like_the_continuous_plant(name):
    r = compare_runs(name, seed=0, duration=2.0)
    assert r["relative_difference"] < 0.05, r


def test_match_eigenvalues_compares_a_jordan_cluster_by_its_mean():
    J = np.array([[0.5, 1.0, 0.0], [0.0, 0.5, 1.0], [0.0, 0.0, 0.5]])
    E = np.zeros((3, 3))
    E[2, 0] = 1e-9  # moves each eigenvalue by ~1e-3, the mean by ~0
    z1, z2 = np.linalg.eigvals(J), np.linalg.eigvals(J + E)
    assert np.max(np.abs(np.sort_complex(z1) - np.sort_complex(z2))) > 1e-4
    assert match_eigenvalues(z1, z2) < 1e-8
    assert match_eigenvalues(z1, z2 + 0.01) > 1e-3


def test_unsupported_loops_are_refused():
    name = "cart3-ceic-tuned"  # CEIC has no AutoDiffXd law
    with pytest.raises(ConfigurationError, match="no AutoDiffXd law"):
        compare_experiment(name, seed=0)
    scenario = analysis_scenario("leg3-peic", None, 0)
    scenario.gap_options = dict(scenario.gap_options, noise_std=0.01)
    loop = get_experiment("leg3-peic").build(scenario).loop
    ctx = loop.create_context(np.zeros(3), np.zeros(3))
    with pytest.raises(ConfigurationError, match="noise"):
        drake_linearize(loop, ctx, StateLayout(loop.diagram, ctx).get(ctx))


def test_analyze_drake_prints_the_cross_check(capsys):
    import json

    from eic_drake import cli
    assert cli.main(["analyze", "leg3-peic", "--drake", "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    d = report["drake_linearize"]
    # Against analyze at the same refined fixed point; analyze's own report linearises after
    # 6 settling periods (the leg's residual there moves the radius by ~1e-5).
    assert abs(d["spectral_radius"] - d["spectral_radius_analyze"]) < 1e-6
    assert abs(d["spectral_radius"] - report["spectral_radius"]) < 1e-4
    assert d["eigenvalue_error"] < 1e-6
