"""Theorem 1 bound from a run's log (issue 6 part 1–2, docs/bounds.md)."""

import dataclasses
import json

import numpy as np
import pytest

from eic_drake.analysis.lyapunov import (error_matrix, fit_perturbation_bound, lyapunov_metrics,
                                         report_from_result, theorem1_bound)
from eic_drake.cli import main
from eic_drake.errors import ConfigurationError, ModelError
from eic_drake.experiment import run_experiment, save_result


@pytest.fixture(scope="module")
def furuta():
    # 8 s, no impact in the window; "after convergence" from 3 s.
    return run_experiment("furuta-eic", {"steady_window": 3.0}, duration=8.0)


@pytest.fixture(scope="module")
def leg3():
    return run_experiment("leg3-peic", {"steady_window": 3.0}, duration=8.0)


@pytest.mark.parametrize("which", ["furuta", "leg3"])
def test_bound_exists_and_trajectory_inside_ball(which, request):
    result = request.getfixturevalue(which)
    assert result.metrics["status"] == "ok"
    s = result.metrics["lyapunov"]
    assert s["available"] and s["denominator_positive"]
    assert s["gamma"] > 0 and np.isfinite(s["r"]) and s["r"] > 0
    # γ from the formula with the reported pieces (no clipping anywhere)
    assert s["gamma"] == pytest.approx(
        (s["Q_min_eigenvalue"] - s["Q_sigma_max_eigenvalue"] - 2 * s["d2"] * s["P_max_eigenvalue"])
        / s["P_max_eigenvalue"])
    assert s["inside_fraction"] >= 0.9
    assert s["envelope_holds"] is True
    assert s["fit_coverage"] == 1.0
    # the metrics section is valid JSON
    json.dumps(s)


def test_envelope_really_bounds_the_perturbation_on_the_data(furuta):
    """Recompute e and O = ė − A0 e independently from the log (Furuta: T = I, no GP)."""
    a = furuta.arrays
    g = furuta.scenario.gains
    ok = slice(1, None)  # log sample 0 precedes the controller's first update
    t = a["t"][ok]
    e = np.hstack([a["q"][ok, :1] - a["q_ref"][ok], a["q"][ok, 1:] - a["q_bem"][ok],
                   a["v"][ok, :1] - a["v_ref"][ok], a["v"][ok, 1:]])
    A0 = error_matrix([g.kp1, g.kp2], [g.kd1, g.kd2])
    O = np.gradient(e, t, axis=0) - e @ A0.T
    x, y = np.linalg.norm(e, axis=1), np.linalg.norm(O, axis=1)
    report = report_from_result(furuta)
    assert report.O_norm == pytest.approx(y, rel=1e-9, abs=1e-9)
    for fit in ("radius", "mean"):
        f = fit_perturbation_bound(x, y, fit=fit, c=report.lambda_min_Q, lam_p=report.lambda_max_P)
        assert f["d1"] >= 0 and f["d2"] >= 0
        assert np.all(y <= f["d1"] + f["d2"] * x)          # every sample bounded
        assert np.max(y - (f["d1"] + f["d2"] * x)) >= -1e-6 * y.max()  # and touches them (tight)
    # the radius envelope gives the smallest r among valid envelopes, e.g. (max‖O‖, 0)
    lam_p = report.lambda_max_P
    assert report.r <= 2 * lam_p * y.max() / report.lambda_min_Q * (1 + 1e-9)
    # the quantile fit leaves about 1 % above
    q = fit_perturbation_bound(x, y, fit="quantile", quantile=0.99)
    assert 0.985 <= q["coverage"] <= 0.995


def test_non_hurwitz_gains_raise(furuta):
    bad = {"kp1": 10.0, "kd1": 3.0, "kp2": 1000.0, "kd2": -5.0}
    with pytest.raises(ConfigurationError, match="not Hurwitz"):
        theorem1_bound(furuta.arrays, bad)
    with pytest.raises(ConfigurationError, match="not Hurwitz"):
        theorem1_bound(furuta.arrays, {"kp1": 0.0, "kd1": 3.0, "kp2": 1000.0, "kd2": 100.0})
    with pytest.raises(ConfigurationError, match="positive definite"):
        theorem1_bound(furuta.arrays, furuta.scenario.gains, Q=-np.eye(4))


def test_variance_adapted_gains_enter_q_sigma_and_can_void_the_bound(furuta):
    a = {k: np.array(v, copy=True) for k, v in furuta.arrays.items()}
    names = [str(x) for x in a["diagnostics_names"]]
    g = furuta.scenario.gains
    dkp, dkd = 500.0, 200.0  # paper gains k_n3 = 500, k_n4 = 200 at Σ_u = 1
    a["diagnostics"][1:, names.index("kp2_hat[theta2]")] += dkp
    a["diagnostics"][1:, names.index("kd2_hat[theta2]")] += dkd
    report = theorem1_bound(a, g, converged_after=3.0)
    delta = np.zeros((4, 4))
    delta[3, 1], delta[3, 3] = -dkp, -dkd
    P = report.P
    expected = np.linalg.eigvalsh(delta.T @ P + P @ delta).max()
    assert report.lambda_max_Q_sigma == pytest.approx(expected, rel=1e-9)
    assert expected > report.lambda_min_Q                  # a large variance term ...
    s = report.summary()
    assert s["denominator_positive"] is False              # ... leaves no bound, reported, not clipped
    assert s["gamma"] is None and s["r"] is None and "no bound" in s["reason"]
    assert s["denominator"] < 0


def test_run_without_eic_structure_or_diverged_early_still_reports(furuta):
    names = [str(x) for x in furuta.arrays["diagnostics_names"]]
    keep = [i for i, nm in enumerate(names) if "_hat[" not in nm]
    arrays = dict(furuta.arrays, diagnostics=furuta.arrays["diagnostics"][:, keep],
                  diagnostics_names=np.array([names[i] for i in keep]))
    other = dataclasses.replace(furuta, arrays=arrays, metrics=dict(furuta.metrics))
    s = lyapunov_metrics(other)["lyapunov"]
    assert s["available"] is False and "kp1_hat" in s["reason"]

    early = run_experiment("furuta-eic", {"initial_state": {"theta1": 0.0, "theta2": 0.3},
                                          "unactuated_bound": 0.2}, duration=2.0)
    assert early.metrics["status"] == "diverged"
    s = early.metrics["lyapunov"]
    assert s["available"] is False and "samples" in s["reason"]


def test_verify_command_prints_table_and_writes_plots(tmp_path, capsys):
    code = main(["verify", "leg3-peic", "--duration", "3", "--set", "steady_window=1", "--out", str(tmp_path)])
    out = capsys.readouterr().out
    assert code == 0
    assert "γ (1/s)" in out and "denominator positive" in out and "yes" in out
    assert (tmp_path / "lyapunov.png").stat().st_size > 0
    assert (tmp_path / "error_phase.png").stat().st_size > 0
    m = json.loads((tmp_path / "metrics.json").read_text())
    assert m["lyapunov"]["gamma"] > 0
    # both bounds and their ratios to the observed error
    assert "Theorem 1 as the paper states it" in out and "ratio r / observed" in out
    assert "certified radius" in out and "ratio radius / observed" in out
    assert m["bound"]["available"] and m["bound"]["radius"] >= m["bound"]["observed_max"]
    assert main(["verify", "leg3-peic", "--duration", "1", "--q", "1,2"]) == 2
    assert "--q needs 1 or 6 values" in capsys.readouterr().err


def test_saved_run_has_lyapunov_plots(furuta, tmp_path):
    paths = [p.name for p in save_result(furuta, tmp_path)]
    assert "lyapunov.png" in paths and "error_phase.png" in paths


def test_envelope_fits_bound_random_clouds_and_radius_fit_is_smallest():
    """The hull-reduced LPs bound every point; the radius fit beats any other valid envelope's r."""
    rng = np.random.default_rng(3)
    lam_p, c = 0.3, 1.0
    for _ in range(40):
        x = rng.random(400) ** 2
        y = rng.random(400) * (1 + 3 * x) + rng.random() * 5 * x
        rad = fit_perturbation_bound(x, y, fit="radius", c=c, lam_p=lam_p)
        mean = fit_perturbation_bound(x, y, fit="mean", c=c, lam_p=lam_p)
        for f in (rad, mean):
            assert np.all(y <= f["d1"] + f["d2"] * x) and f["coverage"] == 1.0

        def radius(f):
            den = c - 2 * lam_p * f["d2"]
            return 2 * lam_p * f["d1"] / den if den > 0 else np.inf

        for d2 in np.linspace(0, c / (2 * lam_p), 7)[:-1]:   # other valid envelopes
            other = {"d1": float(np.max(y - d2 * x)), "d2": d2}
            assert radius(rad) <= radius(other) * (1 + 1e-9)
        assert radius(rad) <= radius(mean) * (1 + 1e-9)
