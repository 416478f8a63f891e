"""The bound that covers the model error (docs/bounds.md#model-error-bound)."""

import numpy as np
import pytest

from eic_drake.analysis.bound import LoopChannels, l1_bound
from eic_drake.analysis.model_error import linear_reference_response, structured_remainder_bound


def _toy(seed=0, k=4, N=2):
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(k, k))
    A *= 0.9 / np.max(np.abs(np.linalg.eigvals(A)))
    ch = LoopChannels(A, np.zeros((k, 0)), rng.normal(size=(N, k)), np.zeros((N, 0)), [], ["a", "u"], 0.01, 0.0)
    return ch, rng


def test_linear_reference_response_is_the_steady_state_of_the_recursion():
    ch, rng = _toy()
    n, N = 1, 2
    B_r, E_r = rng.normal(size=(4, 3 * n)), rng.normal(size=(N, 3 * n))
    terms = [np.array([[0.3, 2.0, 0.4], [0.1, 5.0, 0.0]])]
    T = ch.period
    K = 3000
    x = np.zeros(4)
    e_rec = np.zeros((K + 1, N))

    def rho(t):
        out = np.zeros(3)
        for A, w, p in terms[0]:
            out += A * np.array([np.sin(w * t + p), w * np.cos(w * t + p), -w * w * np.sin(w * t + p)])
        return out

    for k in range(K):
        r = rho(k * T)
        qd_next = np.array([rho((k + 1) * T)[0], 0.0])
        e_rec[k + 1] = ch.E_x @ x + E_r @ r - qd_next
        x = ch.A @ x + B_r @ r
    t = np.arange(K + 1) * T
    e_lin, _ = linear_reference_response(ch, B_r, E_r, terms, t)
    late = slice(K - 200, K + 1)  # transients of rho(A) = 0.9 have died out (0.9^2800)
    assert np.max(np.abs(e_lin[late] - e_rec[late])) < 1e-10
    assert np.max(np.abs(e_rec[late])) > 0.05  # a non-trivial response


def test_structured_remainder_bound_holds_for_sequences_in_the_sampled_set():
    ch, rng = _toy(1)
    k = 4
    V = np.linalg.qr(rng.normal(size=(k, 2)))[0]
    samples = (rng.uniform(-1, 1, size=(60, 2)) * np.array([1.0, 0.5])) @ V.T + 1e-3 * rng.uniform(-1, 1, size=(60, k))
    b, info = structured_remainder_bound(ch, samples, directions=2)
    # Every sequence of remainders drawn from the samples (any order, any sign of repetition)
    # has its response within the bound; the per-component box bound is looser.
    worst = np.zeros(2)
    for trial in range(20):
        seq = samples[rng.integers(0, 60, size=600)]
        x = np.zeros(k)
        for r in seq:
            worst = np.maximum(worst, np.abs(ch.E_x @ x))
            x = ch.A @ x + r
    assert np.all(worst <= b * (1 + 1e-9))
    box = LoopChannels(ch.A, np.eye(k), ch.E_x, np.zeros((2, k)), [], ch.error_names, ch.period, 0.0)
    assert np.all(b <= l1_bound(box, np.max(np.abs(samples), axis=0))["b"] * (1 + 1e-9))
    assert info["directions"] == 2


@pytest.mark.slow
def test_model_error_bound_contains_a_furuta_run():
    from eic_drake.experiment import run_experiment
    res = run_experiment("furuta-eic", {"disturbance": None}, duration=8.0, seed=1, plots=False)
    me = res.metrics["bound"]["model_error"]
    assert me["available"], me
    assert me["inside_fraction"] == 1.0 and me["contained_fraction"] == 1.0
    # the ratio recomputed from the log itself: the bound's radius against the largest steady error
    from eic_drake.analysis.bound import error_of_arrays
    a = res.arrays
    observed = np.max(np.linalg.norm(error_of_arrays(a), axis=1)[a["t"] >= res.scenario.steady_window])
    assert me["ratio"] == pytest.approx(me["radius"] / observed, rel=1e-9)
    assert observed < me["radius"] <= 5.0 * observed  # the goal of the issue, on the Furuta
    assert any(a.startswith("model-error bound") for a in res.metrics["bound"]["assumptions"])


def test_fundamental_frequency_of_the_shipped_references():
    from eic_drake.analysis.model_error import fundamental_frequency
    assert fundamental_frequency([[[0.5, 1.0, 0.0], [0.3, 1.5, 0.0]]]) == pytest.approx(0.5)
    assert fundamental_frequency([[[0.5, 1.5, 0.0]], [[0.4, 3.0, 0.0]]]) == pytest.approx(1.5)
    assert fundamental_frequency([[[0.5, 1.0, 0.0], [0.3, np.sqrt(2.0), 0.0]]]) == 0.0


def test_periodic_remainder_response_is_the_steady_state_of_the_recursion():
    from eic_drake.analysis.model_error import periodic_remainder_response
    ch, rng = _toy(2)
    w0, T = 0.5, ch.period
    c0, c1, c2 = rng.normal(size=(3, 4))
    ce = rng.normal(size=(3, 2))

    def r(theta):  # a DC part and two harmonics
        return c0 + c1 * np.cos(theta) + c2 * np.sin(3 * theta)

    def re(theta):
        return ce[0] + ce[1] * np.sin(theta) + ce[2] * np.cos(2 * theta)

    theta = np.linspace(0, 2 * np.pi, 96, endpoint=False)
    R_x = np.array([r(th) for th in theta])
    R_e = np.array([re(th) for th in theta])
    K = 3000
    x = np.zeros(4)
    e_rec = np.zeros((K + 1, 2))
    for k in range(K):
        th = w0 * k * T
        e_rec[k + 1] = ch.E_x @ x + re(th)
        x = ch.A @ x + r(th)
    t = np.arange(K + 1) * T
    e2, _, fit = periodic_remainder_response(ch, R_x, R_e, theta, w0, t)
    assert fit < 1e-12
    assert np.max(np.abs(e2[-200:] - e_rec[-200:])) < 1e-9
