"""Region-of-attraction certificate of the continuous-time Furuta EIC loop (issue 6, part 4).

The certificate is searched with few alternation steps to stay fast; every property is
checked against the real thing: the library's controller + Drake's forward dynamics for
the approximation, the simulated sampled loop (Drake ``Simulator``) for convergence.
"""

import json

import numpy as np
import pytest

from eic_drake.analysis import roa
from eic_drake.cli import main
from eic_drake.errors import ConfigurationError, ModelError, PartitionError


@pytest.fixture(scope="module")
def spec():
    return roa.loop_specification("furuta-eic")


@pytest.fixture(scope="module")
def loop(spec):
    return roa.polynomial_closed_loop(spec, 3)


@pytest.fixture(scope="module")
def exact(spec):
    return roa.ExactLoop(spec, saturate=False)


@pytest.fixture(scope="module")
def certified(spec, loop):
    box = roa.validity_box(loop, spec, 0.02)
    cert = roa.certify(loop, iterations=2, input_limit=spec.input_limit, bounds=box)
    return box, cert


def test_polynomial_is_the_taylor_expansion_of_the_true_loop(loop, exact):
    # Linear part = Jacobian of the true continuous loop (library controller + Drake plant).
    h = 1e-6
    J = np.empty((4, 4))
    for j in range(4):
        e = np.zeros(4)
        e[j] = h
        J[:, j] = (exact.vector_field(e)[0] - exact.vector_field(-e)[0]) / (2 * h)
    assert np.allclose(loop.A, J, rtol=1e-5, atol=1e-4)
    eig = np.sort_complex(np.linalg.eigvals(loop.A))
    # docs/findings.md: the sampled loop has -1.99 ± 3.52j and -13.65 ± 20.62j; continuous time is close.
    assert np.allclose(eig.real, [-14.93, -14.93, -1.96, -1.96], atol=0.02)
    assert loop.evaluate(np.zeros((1, 4))).max() == 0.0  # exact equilibrium (docs/drake-notes.md)
    # Degree-3 Taylor polynomial: the error shrinks at least like |x|^4 towards the origin.
    rng = np.random.default_rng(3)
    d = rng.normal(size=4) * np.array([0.3, 0.2, 1.5, 1.5])

    def err(s):
        return np.linalg.norm(loop.evaluate(s * d)[0] - exact.vector_field(s * d)[0])

    assert err(0.1) / err(0.2) < 1 / 10 and err(0.05) / err(0.1) < 1 / 10
    # The BEM polynomial matches the library's Newton solution near the upright.
    x = np.array([0.1, 0.0, 0.5, 0.0])
    bem_true = exact.input(x)[1]["q_bem[theta2]"]
    assert abs(loop.evaluate_bem(x)[0] - bem_true) < 1e-4


def test_certificate_is_positive_valid_and_where_the_approximation_is_good(spec, loop, exact, certified):
    box, cert = certified
    # The validity box binds the arm speed (the BEM series' radius of convergence ≈ 6.7 rad/s).
    assert np.isfinite(box[2]) and 1.0 < box[2] < 4.0
    assert cert.rho > 0 and np.all(np.linalg.eigvalsh(cert.P) > 0)
    assert np.all(cert.extents <= box * (1 + 1e-6))
    check = roa.a_posteriori_check(loop, cert, count=4000)
    assert check["ok"] and check["max_vdot_ratio"] < 0 and check["max_abs_u"] <= spec.input_limit
    assert cert.rho <= check["sampled_level_bound"]
    # Bigger than the first candidate (AᵀP + PA = −I): the alternation did something.
    assert cert.volume_proxy > 10 * cert.history[0]["volume"]
    report = roa.approximation_report(loop, exact, cert, count=60)
    assert report["relative_error"]["median"] < 0.01
    assert report["margin_ratio"] < 0.5 and report["true_vdot_negative"]
    assert report["bem_failures"] == 0 and report["damped"] == 0


def test_without_the_box_the_set_leaves_the_region_of_small_error(spec, loop, exact, certified):
    _, cert = certified
    wide = roa.certify(loop, iterations=2, input_limit=spec.input_limit)
    assert wide.extents[2] > 1.5 * cert.extents[2]
    small = roa.approximation_report(loop, exact, cert, count=40)
    large = roa.approximation_report(loop, exact, wide, count=40)
    assert large["relative_error"]["median"] > 3 * small["relative_error"]["median"]


def test_boundary_states_converge_in_the_sampled_loop(spec, certified):
    _, cert = certified
    sim = roa.LoopSimulator(spec, rate=400.0, duration=4.0)
    result = roa.boundary_check(sim, cert, count=4, seed=1)
    assert result["converged"] == result["count"] == 4 and not result["failures"]
    assert result["max_abs_u"] < spec.input_limit
    # The same check does fail from a state well outside: a 0.9 rad tilt falls.
    ok, run = sim.converges(np.array([0.0, 0.9, 0.0, 0.0]), cert)
    assert not ok and run["status"] == "diverged"


def test_bad_inputs_are_named():
    with pytest.raises(ConfigurationError, match="gap"):
        roa.loop_specification("furuta-eic", {"gap": "mild"})
    with pytest.raises(ConfigurationError, match="feed-forward"):
        roa.loop_specification("furuta-eic", {"bem_feedforward": True})
    with pytest.raises(PartitionError, match="one actuated"):
        roa.loop_specification("leg3-eic")
    spec = roa.loop_specification("furuta-eic")
    with pytest.raises(ConfigurationError, match="degree"):
        roa.polynomial_closed_loop(spec, 0)
    loop = roa.polynomial_closed_loop(spec, 1)
    with pytest.raises(ConfigurationError, match="solver"):
        roa.certify(loop, solver="mosek")
    # k_d2 < τ k_p2 k_d1 (docs/findings.md): the loop is unstable, there is nothing to certify.
    unstable = roa.polynomial_closed_loop(roa.loop_specification("furuta-eic", {"gains": {"kd2": 50.0}}), 1)
    with pytest.raises(ModelError, match="not Hurwitz"):
        roa.certify(unstable)


@pytest.mark.slow
def test_cli_prints_certificate_and_check(capsys):
    code = main(["roa", "--iterations", "0", "--samples", "2", "--rates", "400", "--rays", "0",
                 "--duration", "3", "--json"])
    out = capsys.readouterr().out
    assert code == 0
    data = json.loads(out)
    assert data["certificate"]["rho"] > 0 and data["a_posteriori"]["ok"]
    assert data["boundary"][0]["converged"] == data["boundary"][0]["count"] == 2
    code = main(["roa", "--set", "gap=mild"])
    err = capsys.readouterr().err
    assert code == 2 and "gap" in err and len(err.strip().splitlines()) == 1


def test_sampled_loop_roa_axis_radii_converge_in_simulation():
    from eic_drake.analysis.roa.sampled import sampled_roa

    r = sampled_roa("furuta-eic", samples=20, bisections=3, check_duration=3.0)
    assert r["spectral_radius"] < 1 and r["rho"] > 0 and r["failing_level"] > r["rho"]
    radii = r["axis_radius"]
    # The pendulum tilt is the tightest direction, and every ±r_i e_i start converges.
    assert 0 < radii["theta2"] < radii["theta1"]
    assert r["all_axis_checks_converged"]
    assert len(r["axis_check"]) == 8
