"""The bound linearised along the periodic orbit (docs/bounds.md#orbit-bound)."""

import types

import numpy as np
import pytest

from eic_drake.analysis.bound import LoopChannels, analysis_copy, certified_bound, l1_bound, loop_channels
from eic_drake.analysis.orbit_bound import (monodromy, orbit_metrics, periodic_l1_bound, periodic_lyapunov,
                                            periodic_orbit, phase_bracket_max, phase_interpolate, sample_matrices)
from eic_drake.errors import EicError
from eic_drake.experiment import get_experiment, make_scenario, run_experiment


def _periodic_toy(seed=0, M=9, k=5):
    rng = np.random.default_rng(seed)
    # Scaled orthogonal steps: ‖A_0‖ = 1.6 expands on its own, the other steps contract by
    # 0.7, so the product over the period (‖·‖ ≤ 1.6 · 0.7^8 < 0.1) is stable.
    A = np.array([np.linalg.qr(rng.normal(size=(k, k)))[0] for _ in range(M)])
    A[0] *= 1.6
    A[1:] *= 0.7
    return A


def test_periodic_lyapunov_solves_its_equation():
    A = _periodic_toy()
    M, k = A.shape[0], A.shape[1]
    assert np.max(np.abs(np.linalg.eigvals(A[0]))) > 1.0  # frozen-time unstable step
    rho = np.max(np.abs(np.linalg.eigvals(monodromy(A))))
    assert rho < 1.0
    Q = np.diag(np.arange(1.0, k + 1))
    P = periodic_lyapunov(A, Q)
    scale = np.max(np.abs(P))
    for m in range(M):
        assert np.max(np.abs(A[m].T @ P[m + 1] @ A[m] + Q - P[m])) <= 1e-9 * scale
        assert np.min(np.linalg.eigvalsh(P[m])) > 0
    assert np.array_equal(P[M], P[0]) or np.max(np.abs(P[M] - P[0])) <= 1e-12 * scale
    # Against the backward recursion iterated over many periods from zero (its limit).
    X = np.zeros((k, k))
    for _ in range(400):
        for m in range(M - 1, -1, -1):
            X = A[m].T @ X @ A[m] + Q
    assert np.max(np.abs(X - P[0])) <= 1e-9 * scale


def test_periodic_lyapunov_refuses_an_unstable_monodromy():
    A = np.stack([np.eye(3) * 1.01] * 4)
    with pytest.raises(EicError, match="not stable"):
        periodic_lyapunov(A)


def _lin_toy(seed=1, points=16, k=4, N=2, c=3):
    rng = np.random.default_rng(seed)
    th = np.arange(points) * 2 * np.pi / points
    A0 = rng.normal(size=(k, k))
    A0 *= 0.9 / np.max(np.abs(np.linalg.eigvals(A0)))
    A1 = 0.1 * rng.normal(size=(k, k))
    lin = {"theta": th,
           "A": np.array([A0 + np.sin(t) * A1 for t in th]),
           "B": np.array([rng.normal(size=(k, c)) for _ in th]),
           "E_x": np.array([rng.normal(size=(N, k)) for _ in th]),
           "E_w": np.array([rng.normal(size=(N, c)) for _ in th])}
    return lin, rng


def test_periodic_l1_bound_of_a_constant_system_is_the_l1_bound():
    rng = np.random.default_rng(2)
    k, N, c = 4, 2, 3
    A = rng.normal(size=(k, k))
    A *= 0.95 / np.max(np.abs(np.linalg.eigvals(A)))
    B, E_x, E_w = rng.normal(size=(k, c)), rng.normal(size=(N, k)), rng.normal(size=(N, c))
    W = np.array([0.5, 1.0, 2.0])
    ch = LoopChannels(A, B, E_x, E_w, ["a", "b", "c"], ["x", "y"], 0.01, 0.0)
    lin = {"theta": np.arange(6) * 2 * np.pi / 6, "A": np.stack([A] * 6), "B": np.stack([B] * 6),
           "E_x": np.stack([E_x] * 6), "E_w": np.stack([E_w] * 6)}
    step = 2 * np.pi / 200
    rho = np.max(np.abs(np.linalg.eigvals(np.linalg.matrix_power(A, 200))))
    out = periodic_l1_bound(lin, np.array([0.3, 2.0]), step, W, rho, tol=1e-9)
    ref = l1_bound(ch, W, tol=1e-9)["b"]
    assert np.allclose(out["b"], ref[None, :], rtol=1e-6)


def test_periodic_l1_bound_is_the_sum_of_the_time_varying_impulse_response():
    lin, rng = _lin_toy()
    W = np.array([0.2, 1.0, 0.5])
    step = 2 * np.pi / 37.3  # not a whole number of steps per period
    theta_out = np.array([0.1, 1.7, 4.0])
    seq = sample_matrices(lin, np.mod(-np.arange(1, 40 * 37) * step, 2 * np.pi))
    Phi = monodromy(sample_matrices(lin, np.mod(np.arange(38) * step, 2 * np.pi))["A"])
    out = periodic_l1_bound(lin, theta_out, step, W, np.max(np.abs(np.linalg.eigvals(Phi))), tol=1e-10)
    # Independently: the explicit products E_x(θ−s) A(θ−2s) ⋯ B(θ−(i+1)s), and the worst-case sequence.
    for r, th in enumerate(theta_out):
        mats = sample_matrices(lin, np.mod(th - np.arange(1, 1500) * step, 2 * np.pi))
        b = np.abs(mats["E_w"][0]) @ W
        L = mats["E_x"][0]
        worst_terms = [np.sign(mats["E_w"][0][0]) * W]
        for i in range(1, 1498):
            h = L @ mats["B"][i]
            b += np.abs(h) @ W
            worst_terms.append(np.sign(h[0]) * W)
            L = L @ mats["A"][i]
        assert np.allclose(out["b"][r], b, rtol=1e-6)
        # The sign sequence w = sign(h_0) W, run through the recursion, reaches the bound on component 0.
        w_seq = worst_terms[::-1]  # oldest first
        ths = np.mod(th - np.arange(len(w_seq), 0, -1) * step, 2 * np.pi)
        run = sample_matrices(lin, ths)
        x = np.zeros(lin["A"].shape[1])
        for i, w in enumerate(w_seq):
            e_next = run["E_x"][i] @ x + run["E_w"][i] @ w
            x = run["A"][i] @ x + run["B"][i] @ w
        assert e_next[0] == pytest.approx(out["b"][r][0], rel=1e-6)
    assert seq["A"].shape[0] > 0


def test_phase_interpolation_and_bracket_max():
    th = np.array([0.0, 1.0, 2.0, 4.0])
    v = np.array([[0.0], [1.0], [3.0], [2.0]])
    assert phase_interpolate(th, v, np.array([0.5]))[0, 0] == pytest.approx(0.5)
    # Across the wrap: between 4.0 and 2π (value 0 at 0 = 2π).
    mid = 4.0 + (2 * np.pi - 4.0) / 2
    assert phase_interpolate(th, v, np.array([mid]))[0, 0] == pytest.approx(1.0)
    assert phase_bracket_max(th, v, np.array([1.5, 5.0]))[:, 0].tolist() == [3.0, 2.0]


def test_orbit_of_the_leg_is_periodic():
    sc = make_scenario("leg3-peic", {}, 30.0, 1)
    ch = loop_channels(get_experiment("leg3-peic").build(analysis_copy(sc)))
    res = types.SimpleNamespace(name="leg3-peic", scenario=sc)
    from eic_drake.analysis.orbit_bound import _orbit_setup
    setup, s_true = _orbit_setup(res)
    orbit = periodic_orbit(setup, s_true, ch, 1.5, settle=10.0, closure_fraction=1.0)
    early = periodic_orbit(setup, s_true, ch, 1.5, settle=2.0, closure_fraction=1.0)
    # The P-period map returns the orbit to itself: the next period's errors at equal phase
    # (1e-4 of errors of 0.27 rad; the floor is the phase interpolation, about 1e-5), and the
    # closure shrinks with the settling time (the transient decays).
    assert np.max(orbit["closure"]) < 1e-4
    assert np.max(orbit["closure"]) < 0.1 * np.max(early["closure"])
    assert np.max(np.abs(orbit["e"])) > 0.1  # a real tracking error, 0.4 rad pitch reference
    assert orbit["samples_per_period"] == pytest.approx(2 * np.pi / 1.5 / 0.005)


def test_orbit_hook_falls_back_without_a_periodic_reference():
    sc = make_scenario("leg3-peic", {"reference": {"theta1": [[0.5, 1.5]], "theta2": [[0.4, float(np.sqrt(5.0))]]}},
                       30.0, 0)
    setup = get_experiment("leg3-peic").build(sc)
    res = types.SimpleNamespace(name="leg3-peic", scenario=sc, setup=setup,
                                metrics={"bound": {"available": True, "radius": 0.7, "ratio": 1.3, "assumptions": ["x"]}})
    b = orbit_metrics(res)["bound"]
    assert b["orbit"]["available"] is False
    assert b["orbit"]["method"] == "fallback: certified bound"
    assert b["radius_orbit"] == 0.7 and b["ratio_orbit"] == 1.3
    assert "not periodic" in b["orbit"]["reason"]
    assert any(a.startswith("orbit bound") and "falls back" in a for a in b["assumptions"])


def test_verify_prints_the_orbit_bound():
    from eic_drake.commands.verify import bound_rows
    b = {"norm": "n", "spectral_radius": 0.99, "b": [0.1], "error_names": ["x"], "deterministic_max": 0.2,
         "radius": 0.3, "observed_max": 0.25, "ratio": 1.2, "contained_fraction": 1.0, "inside_fraction": 1.0,
         "channel_bounds": {}, "orbit": {"available": True, "radius": 0.31, "ratio": 1.24, "orbit_period": 4.19,
                                         "orbit_max": 0.2, "monodromy_spectral_radius": 2e-3, "inside_fraction": 1.0}}
    rows = dict(bound_rows(b))
    assert rows["orbit bound: ratio radius / observed"] == 1.24
    assert rows["orbit bound: reference period (s)"] == 4.19


@pytest.fixture(scope="module")
def leg_run():
    return run_experiment("leg3-peic", {}, duration=12.0, seed=2, plots=False)


@pytest.mark.slow
def test_orbit_bound_contains_a_leg_run_within_2x(leg_run):
    b = leg_run.metrics["bound"]
    ob = b["orbit"]
    assert ob["available"], ob
    assert ob["inside_fraction"] == 1.0 and ob["contained_fraction"] == 1.0
    # The ratio is the radius over the largest error the log itself shows in the steady window
    # (actuated coordinates to the reference, unactuated to the BEM), recomputed here from the
    # arrays; the 5-seed measurement is 1.29 ± 0.03 (docs/bounds.md#orbit-bound), so a bound
    # twice the error or more would be a regression.
    a, w = leg_run.arrays, leg_run.metrics["steady_window"]
    n = a["q_ref"].shape[1]
    e = np.hstack([a["q_ctrl"][:, :n] - a["q_ref"], a["q_ctrl"][:, n:] - a["q_bem"]])
    observed = np.linalg.norm(e[a["t"] >= w - 1e-12], axis=1).max()
    assert ob["observed_max"] == pytest.approx(observed, rel=1e-12)
    assert ob["ratio"] == pytest.approx(ob["radius"] / observed, rel=1e-12)
    # ratio >= 1 already follows from inside_fraction == 1; the bound is a prediction, so it must
    # keep a margin over the error it did not see (seed 2: 1.290) and stay under twice it.
    assert 1.1 < ob["ratio"] < 2.0
    assert b["orbit_period"] == pytest.approx(2 * np.pi / 1.5)
    assert ob["monodromy_spectral_radius"] < 1e-2
    assert ob["lyapunov_min_eigenvalue"] > 0
    assert any(a.startswith("orbit bound") for a in b["assumptions"])


@pytest.mark.slow
def test_certified_bound_from_the_orbit_matches_the_resimulation(leg_run):
    ch = loop_channels(get_experiment("leg3-peic").build(analysis_copy(leg_run.scenario)))
    via_orbit = certified_bound(leg_run, channels=ch)
    resim = certified_bound(leg_run, channels=ch, resimulate=True)
    assert via_orbit["deterministic_source"].startswith("orbit")
    assert resim["deterministic_source"].startswith("simulated")
    for key in ("radius", "deterministic_max", "radius_worst_case"):
        assert via_orbit[key] == pytest.approx(resim[key], rel=2e-3)
    assert via_orbit["radius"] >= resim["radius"] * (1 - 1e-3)
    assert via_orbit["contained_fraction"] == resim["contained_fraction"] == 1.0


def test_fourier_fit_reproduces_a_band_limited_linearisation_between_the_points():
    from eic_drake.analysis.orbit_bound import fourier_fit
    rng = np.random.default_rng(4)
    C = rng.normal(size=(7, 3, 3))  # harmonics 0..3 (cos, sin)

    def A_of(th):
        out = C[0] + 0 * th[:, None, None]
        for h in range(1, 4):
            out = out + np.cos(h * th)[:, None, None] * C[2 * h - 1] + np.sin(h * th)[:, None, None] * C[2 * h]
        return out

    th = np.sort(np.mod(np.arange(11) * 2 * np.pi / 11 + 0.01 * rng.uniform(size=11), 2 * np.pi))  # not quite even
    lin = {"theta": th, "A": A_of(th), "B": A_of(th), "E_x": A_of(th), "E_w": A_of(th)}
    fit = fourier_fit(lin)
    probe = rng.uniform(0, 2 * np.pi, size=20)
    got = sample_matrices(fit, probe)
    assert np.max(np.abs(got["A"] - A_of(probe))) < 1e-10
    # Linear interpolation between the same points is far off: the fit is what makes 64 points enough.
    assert np.max(np.abs(sample_matrices(lin, probe)["A"] - A_of(probe))) > 1e-2


def test_montecarlo_summary_gives_the_orbit_ratio():
    from eic_drake.analysis.montecarlo_summary import summarize
    records = [{"status": "ok", "balanced": True, "errors": {"x": 0.1}, "error_norm": 0.1, "lyapunov": {},
                "diverged_at": None, "index": i, "seed": i, "error": None,
                "bound": {"available": True, "ratio": 1.1, "inside_fraction": 1.0, "ratio_orbit": r}}
               for i, r in enumerate([1.2, 1.4, None])]
    s = summarize(records)
    assert s["orbit_ratio"]["count"] == 2
    assert s["orbit_ratio"]["mean"] == pytest.approx(1.3)
    assert s["orbit_ratio"]["max"] == pytest.approx(1.4)


def test_uniform_table_reproduces_the_fourier_series():
    from eic_drake.analysis.orbit_bound import fourier_fit, uniform_table
    lin, rng = _lin_toy(points=16)
    fit = fourier_fit(lin)
    table = uniform_table(fit, 4096)
    probe = rng.uniform(0, 2 * np.pi, size=50)
    a, b = sample_matrices(fit, probe), sample_matrices(table, probe)
    for key in ("A", "B", "E_x", "E_w"):
        assert np.max(np.abs(a[key] - b[key])) < 1e-4 * np.max(np.abs(a[key]))
