"""Nominal conventions, the ρ(I − D⁻¹D̄) report, the structured GP and the seeded tables (issue 12).

Cheap tests (no simulation) except the slow ones on a module fixture that trains the
default (``structured-iv``) GP on the Furuta with ``S^n2`` (60 s of data, 500 points: with 12 s and
150, or 20 s and 300 points, seed 0 falls) and runs 7 s with a 0.02 N s push at 3.5 s (the 0.05 N s push of the tables loses the
pendulum of this model at 3.5 s: docs/gp.md#results).
"""

import numpy as np
import pytest

from eic_drake.experiment import run_experiment
from eic_drake.gp.data import nominal_for
from eic_drake.gp.structured import StructuredGp, fit_structured
from eic_drake.gp.tables import markdown, paired, summarize_row
from eic_drake.nominal import NOMINAL_MODELS, nominal_report

ROBOTS = {"furuta": ("joint", True), "leg3": ("absolute", False)}


def _report(name):
    robot = NOMINAL_MODELS[name][0]
    coords, motor = ROBOTS[robot]
    physical = nominal_for(robot, "physical", coords, motor, 10.0)
    return nominal_report(nominal_for(robot, name, coords, motor, 10.0), physical, samples=60, seed=3)


@pytest.mark.parametrize("name", ["n1", "n2", "leg3", "leg3_riser"])
def test_converted_nominal_has_the_robots_coupling_signs(name):
    r = _report(name)
    assert r["coupling_signs_match"], r
    assert r["C1"] and r["C2"]


def test_printed_models_disagree_with_the_urdf_signs():
    assert not _report("n2-literal")["coupling_signs_match"]
    assert not _report("leg3-literal")["coupling_signs_match"]


def test_rho_report_matches_the_time_delay_condition():
    # Furuta at the upright, rows in volts: S^n1 0.45, printed S^n2 2.36, converted S^n2 0.64.
    assert _report("n1")["rho_upright"] == pytest.approx(0.45, abs=0.01)
    assert _report("n2-literal")["rho_upright"] == pytest.approx(2.36, abs=0.02)
    n2 = _report("n2")
    assert n2["rho_upright"] == pytest.approx(0.64, abs=0.01)
    assert n2["rho_max"] >= n2["rho_upright"] and n2["rho_max"] < 1.0
    # The paper's 3-link model is far from the leg: ρ > 1 whatever the signs.
    assert _report("leg3")["rho_max"] > 1.0
    assert _report("leg3")["C3"] is True and _report("n1")["C3"] is None


def test_structured_gp_recovers_A_and_b_and_normalises_its_variance():
    rng = np.random.default_rng(0)
    M = 200
    q = np.column_stack([rng.uniform(-1, 1, M), rng.uniform(-0.4, 0.4, M)])
    v = rng.normal(0, 1.0, (M, 2))
    a = rng.normal(0, 5.0, (M, 2))

    def truth(q, v, a):
        A = np.array([[0.05 + 0.01 * np.cos(q[1]), -0.03 * np.cos(q[1])], [-0.03 * np.cos(q[1]), 0.0]])
        b = np.array([0.5 * v[0], -1.5 * np.sin(q[1])])
        return A, b, A @ a + b

    Y = np.array([truth(q[i], v[i], a[i])[2] for i in range(M)]) + rng.normal(0, 0.005, (M, 2))
    gp = fit_structured(np.hstack([q, v, a]), Y, [True, False], restarts=0, max_iterations=80)
    assert gp.hyper["sa2"][1, 1] == 0.0  # unactuated channel: no unactuated acceleration column
    qt, vt = np.array([0.2, 0.1]), np.array([0.3, -0.2])
    A_hat, b_hat = gp.terms(qt, vt)
    A, b, _ = truth(qt, vt, np.zeros(2))
    assert np.allclose(A_hat[:, 0], A[:, 0], atol=0.004) and abs(A_hat[0, 1] - A[0, 1]) < 0.004
    assert np.allclose(b_hat, b, atol=0.05)
    x_on = np.r_[q[5], v[5], a[5]]
    _, var_on = gp.mean_and_variance(x_on)
    _, var_far = gp.mean_and_variance(np.r_[10.0, 10.0, 30.0, -30.0, 40.0, 40.0])
    assert np.all(var_on < 0.05) and np.all(var_far > 0.5) and np.all(var_far <= 1.0)


def test_structured_gp_file_round_trip(tmp_path):
    rng = np.random.default_rng(1)
    X = rng.normal(size=(30, 6))
    Y = np.column_stack([X[:, 4] * 0.1 + X[:, 0], np.sin(X[:, 1])])
    gp = fit_structured(X, Y, [True, False], restarts=0, max_iterations=20, metadata={"platform": "furuta"})
    path = gp.save(tmp_path / "m.npz")
    back = StructuredGp.load(path, platform="furuta")
    assert np.allclose(back.mean(X[3]), gp.mean(X[3]))
    from eic_drake.errors import ModelFileError

    with pytest.raises(ModelFileError, match="platform"):
        StructuredGp.load(path, platform="leg3")


def _records(values):
    out = []
    for seed, (bal, e1, norm) in enumerate(values):
        out.append({"seed": seed, "balanced": bal, "status": "ok" if bal else "diverged",
                    "diverged_at": None if bal else 1.5, "errors": {"theta1": e1, "theta2": 0.01},
                    "error_norm": norm, "wall_s": 1.0})
    return out


def test_two_seed_table_paired_comparison():
    gp = summarize_row("S^n1 (GP)", "furuta-eic-gp", {}, _records([(True, 0.05, 0.06), (True, 0.09, 0.10)]),
                       ["theta1", "theta2"])
    phys = summarize_row("physical-model EIC", "furuta-eic", {},
                         _records([(True, 0.10, 0.11), (True, 0.08, 0.09)]), ["theta1", "theta2"])
    assert gp["errors"]["theta1"]["mean"] == pytest.approx(0.07)
    assert gp["errors"]["theta1"]["std"] == pytest.approx(np.std([0.05, 0.09], ddof=1))
    p = paired(gp, phys, "theta1")
    assert (p["better"], p["of"], p["per_seed"]) == (1, 2, {0: True, 1: False})
    assert p["mean_change"] == pytest.approx(np.mean([0.05 / 0.10 - 1, 0.09 / 0.08 - 1]))
    # A GP run that falls loses its seed; a physical run that falls gives it to the GP.
    fell = summarize_row("S^n2 (GP)", "furuta-eic-gp", {}, _records([(False, 0.5, 0.6), (True, 0.07, 0.08)]),
                         ["theta1", "theta2"])
    phys_fell = summarize_row("physical-model EIC", "furuta-eic", {},
                              _records([(True, 0.10, 0.11), (False, 0.02, 0.02)]), ["theta1", "theta2"])
    q = paired(fell, phys_fell, "norm")
    assert q["per_seed"] == {0: False, 1: True} and fell["balanced"] == 1
    gp["paired_e1"], gp["paired_norm"] = p, paired(gp, phys, "norm")
    text = markdown("table1", [gp, phys], 20.0, [0, 1], 12.0)
    assert "1/2" in text and "0.0700 ± 0.0283" in text
    assert "--duration 20`" in text  # all rows: no --rows in the regenerate command
    assert "--duration 20 --rows 2,1`" in markdown("table1", [gp, phys], 20.0, [0, 1], 12.0, [2, 1])


def test_push_windows_are_paired_separately():
    recs = lambda before, after: [dict(r, errors_before_impact={"theta1": b}, errors_after_impact={"theta1": a})
                                  for r, b, a in zip(_records([(True, 0.05, 0.06), (True, 0.09, 0.10)]), before, after)]
    gp = summarize_row("S^n1 (GP)", "furuta-eic-gp", {}, recs([0.01, 0.02], [0.20, 0.30]), ["theta1", "theta2"])
    phys = summarize_row("physical-model EIC", "furuta-eic", {}, recs([0.04, 0.05], [0.10, 0.40]),
                         ["theta1", "theta2"])
    before = paired(gp, phys, "theta1", window="errors_before_impact")
    after = paired(gp, phys, "theta1", window="errors_after_impact")
    assert (before["better"], before["of"]) == (2, 2)
    assert before["mean_change"] == pytest.approx(np.mean([0.01 / 0.04 - 1, 0.02 / 0.05 - 1]))
    assert after["per_seed"] == {0: False, 1: True}
    gp["paired_errors_before_impact"], gp["paired_errors_after_impact"] = before, after
    text = markdown("table1", [gp, phys], 20.0, [0, 1], 12.0)
    assert "Before and after the push" in text and "0.0150 ± 0.0071" in text and "2/2 (-68 %)" in text


def test_run_metrics_split_the_steady_window_at_the_push():
    r = run_experiment("furuta-eic", {"disturbance": {"time": 3.0, "impulse": 0.02, "duration": 0.05},
                                      "steady_window": 1.0}, duration=5.0, seed=0, plots=False)
    m, a = r.metrics, r.arrays
    t = a["t"]
    e = np.abs(a["q_ctrl"][:, 0] - a["q_ref"][:, 0])
    w = m["steady_window"]
    assert m["errors_before_impact"]["theta1"]["mean"] == pytest.approx(e[(t >= w - 1e-12) & (t < 3.0)].mean())
    assert m["errors_after_impact"]["theta1"]["mean"] == pytest.approx(e[t >= 3.0].mean())
    # the push moves the arm: the window after it has the larger error
    assert m["errors_after_impact"]["theta1"]["mean"] > m["errors_before_impact"]["theta1"]["mean"]


@pytest.fixture(scope="module")
def n2_run(tmp_path_factory):
    mp = pytest.MonkeyPatch()
    mp.setenv("EIC_DRAKE_CACHE", str(tmp_path_factory.mktemp("gp_cache_structured")))
    try:
        return run_experiment("furuta-eic-gp", {"gap": "hardware", "nominal": "n2", "kn": [0.0, 0.0, 500.0, 200.0],
                                                "gp_formulation": "structured-iv",
                                                "disturbance": {"time": 3.5, "impulse": 0.02, "duration": 0.05}},
                              duration=7.0, seed=0)
    finally:
        mp.undo()


@pytest.mark.slow
def test_structured_gp_with_n2_balances(n2_run):
    m = n2_run.metrics
    assert m["status"] == "ok", m.get("reason")
    assert m["gp_formulation"] == "structured-iv" and m["nominal_report"]["coupling_signs_match"]
    t = n2_run.arrays["t"]
    e = np.abs(n2_run.arrays["q_ctrl"][:, 1] - n2_run.arrays["q_bem"][:, 0])
    assert np.mean(e[(t > 1.0) & (t < 3.5)]) < 0.05


@pytest.mark.slow
def test_normalised_variance_rises_after_a_push_and_comes_back(n2_run):
    a = n2_run.arrays
    t = a["t"]
    names = [str(x) for x in a["diagnostics_names"]]
    kp2 = a["diagnostics"][:, names.index("kp2_hat[theta2]")]
    var = a["gp_variance"]
    before, after, late = (t > 1.0) & (t < 3.5), (t >= 3.5) & (t < 5.0), t > 6.5
    assert np.all(var >= 0) and np.all(var <= 1.0)
    assert kp2[after].max() > np.median(kp2[before]) + 5.0           # k̂_p2 = 1000 + 500 Σ̃_u rises


@pytest.mark.slow
def test_normalised_variance_comes_back_after_a_push(n2_run):
    # With Σ̃_u bounded at 0.5 (docs/gp.md#gain-bound) the balance gains rise after the push
    # and return once the state is back in the data; at the old bound 1 (k̂_d2 = 300) the loop
    # chattered at the input limit and Σ̃_u stayed at 1 for > 3 s. (The table's 0.05 N s push
    # at 17 s takes them to the bound, 1250 / 200, and back within 1.6 s: docs/gp.md#variance.)
    a = n2_run.arrays
    t = a["t"]
    names = [str(x) for x in a["diagnostics_names"]]
    kp2 = a["diagnostics"][:, names.index("kp2_hat[theta2]")]
    kd2 = a["diagnostics"][:, names.index("kd2_hat[theta2]")]
    before, after, late = (t > 1.0) & (t < 3.5), (t >= 3.5) & (t < 5.0), t > 6.5
    assert kp2[after].max() > np.median(kp2[before]) + 5.0 and kd2[after].max() > np.median(kd2[before]) + 2.0
    assert np.median(kp2[late]) < np.median(kp2[before]) + 20.0
    assert np.median(kd2[late]) < np.median(kd2[before]) + 8.0
    assert np.mean(a["gp_variance"][late, 1]) < 0.05


def _fast_mode(kp2, kd2):
    """Least-damped continuous eigenvalue above 20 rad/s of the linearised furuta-eic loop (hardware gap)."""
    from eic_drake.analysis.linearize import analyze_experiment

    r = analyze_experiment("furuta-eic", {"gap": "hardware", "gains": {"kp2": kp2, "kd2": kd2}}, seed=0)
    ev = np.array([complex(*e) for e in r["continuous_eigenvalues"]])
    ev = ev[np.abs(ev) > 20.0]
    return ev[np.argmax(ev.real)]


def test_balance_variance_bound_keeps_the_sampled_loop_damped():
    # docs/gp.md#gain-bound: k̂ = k + k_n Σ̃_u with the paper's k_n3, k_n4 = 500, 200; the
    # default bound of Σ̃_u keeps the ≈ 150 rad/s mode of the sampled loop damped (ζ ≥ 0.1),
    # the old bound 1 makes it unstable.
    from eic_drake.diagrams.gp import furuta_eic_gp_scenario

    sc = furuta_eic_gp_scenario()
    bound = sc.variance_limit[1]
    assert sc.kn[2:] == [500.0, 200.0]
    at_bound = _fast_mode(sc.gains.kp2 + sc.kn[2] * bound, sc.gains.kd2 + sc.kn[3] * bound)
    assert -at_bound.real / abs(at_bound) >= 0.1
    assert _fast_mode(sc.gains.kp2 + sc.kn[2], sc.gains.kd2 + sc.kn[3]).real > 0.0
