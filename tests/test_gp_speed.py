"""Fast exact GP prediction, the sparse GP and the one-callback estimator (issue 14 item 5).

Cheap tests on a synthetic structured GP (no fit, no simulation): the fast path against the
model's own code, the low-rank variance's fallback, FITC/DTC with every point inducing
against the exact GP, the sparse error on held-out points of a smooth function, the
FastGpEstimator against the GpEstimator (values and one prediction per new input), the
scenario keys. Slow: a furuta-eic-gp run with the sparse GP balances, and the fast exact
path runs the same closed loop as the reference code.
"""

import copy

import numpy as np
import pytest
from pydrake.systems.framework import DiagramBuilder

from eic_drake.errors import ConfigurationError
from eic_drake.experiment import make_scenario, run_experiment
from eic_drake.gp.estimator import GpEstimator
from eic_drake.gp.estimator_fast import FastGpEstimator
from eic_drake.gp.fast_predict import FastStructuredGp, LowRankInverse
from eic_drake.gp.sparse import SparseStructuredGp
from eic_drake.gp.structured import StructuredGp


def _truth(X):
    q, v, a = X[:, :2], X[:, 2:4], X[:, 4:]
    b0 = 0.4 * np.sin(1.5 * q[:, 0]) + 0.2 * v[:, 0] * np.cos(q[:, 1])
    b1 = 0.3 * np.cos(q[:, 1]) - 0.1 * v[:, 1]
    A00 = 0.05 + 0.02 * np.cos(q[:, 1])
    return np.column_stack([b0 + A00 * a[:, 0] - 0.03 * a[:, 1], b1 - 0.03 * np.cos(q[:, 1]) * a[:, 0]])


def _data(T, seed):
    rng = np.random.default_rng(seed)
    X = np.column_stack([rng.uniform(-1, 1, T), rng.uniform(-0.5, 0.5, T), rng.normal(0, 1, (T, 2)),
                         rng.normal(0, 3, (T, 2))])
    return X, _truth(X) + rng.normal(0, 0.01, (T, 2))


def _model(X, Y, sn2=(0.002, 0.004)):
    hyper = {"lg": np.full((2, 2), 1.5), "sg2": np.array([0.5, 0.5]), "lb": np.full((2, 4), 1.5),
             "sb2": np.array([0.8, 0.8]), "la": np.full((2, 2), 2.0),
             "sa2": np.array([[0.3, 0.3], [0.3, 0.0]]), "sn2": np.array(sn2)}
    a_scale = np.sqrt(np.mean(X[:, 4:] ** 2, 0))
    scaling = {"x_mean": X[:, :4].mean(0), "x_scale": X[:, :4].std(0), "a_scale": a_scale,
               "y_mean": Y.mean(0), "y_scale": Y.std(0)}
    return StructuredGp(X, Y, hyper, scaling, {"output_names": ["H^e[a]", "H^e[u]"]})


@pytest.fixture(scope="module")
def exact():
    X, Y = _data(300, 0)
    return _model(X, Y)


def _queries(gp, n, seed):
    rng = np.random.default_rng(seed)
    near = gp.X[rng.integers(0, gp.M, n)]
    spread = rng.choice([0.0, 0.02, 0.3, 3.0], (n, 1))
    return near + spread * rng.normal(0, 1, near.shape) * np.r_[gp.scaling["x_scale"], gp.scaling["a_scale"]]


def test_fast_prediction_equals_the_models_own_code(exact):
    fast = FastStructuredGp(exact)
    assert 0 < min(inv.rank for inv in fast.inverses.inverses) < exact.M  # a real low-rank path
    for x in _queries(exact, 120, 1):
        m0, v0 = exact.mean_and_variance(x)
        m1, v1 = fast.mean_and_variance(x)
        assert np.max(np.abs(m1 - m0) / (1 + np.abs(m0))) < 1e-10
        assert np.max(np.abs(v1 - v0) / v0) < 1e-6
        A0, b0 = exact.terms(x[:2], x[2:4])
        A1, b1 = fast.terms(x[:2], x[2:4])
        assert np.max(np.abs(A1 - A0)) < 1e-10 and np.max(np.abs(b1 - b0)) < 1e-10
    # the active flags are the wrapped model's
    exact.set_active([True, False])
    try:
        x = exact.X[3]
        assert fast.mean(x)[1] == 0.0 and fast.mean_and_variance(x)[1][1] == 0.0
        assert fast.mean(x)[0] == pytest.approx(exact.mean(x)[0], abs=1e-12)
    finally:
        exact.set_active([True, True])



def test_fast_prediction_equals_the_models_own_code_for_structured_iv(exact):
    """The structured-iv model: a parametric part (A_iv, URDF basis) and the coverage variance."""
    from eic_drake.gp.instrumental import PhysicalBasis, ParametricPart, acceleration_columns

    cols = acceleration_columns([True, False])
    nf = len(PhysicalBasis.FEATURES)
    rng = np.random.default_rng(4)
    part = ParametricPart(PhysicalBasis("furuta", cols), [rng.normal(0, 0.1, len(c) + nf) for c in cols])
    iv = StructuredGp(exact.X, exact.Y, exact.hyper, exact.scaling,
                      dict(exact.metadata, variance_kind="coverage", parametric=part.to_json()))
    fast = FastStructuredGp(iv)
    assert fast._coverage is not None
    far = 0
    for x in _queries(iv, 120, 2):
        m0, v0 = iv.mean_and_variance(x)
        m1, v1 = fast.mean_and_variance(x)
        assert np.max(np.abs(m1 - m0) / (1 + np.abs(m0))) < 1e-10
        assert np.max(np.abs(v1 - v0)) <= 1e-6 * max(v0.max(), 1e-12) + 1e-14
        A0, b0 = iv.terms(x[:2], x[2:4])
        A1, b1 = fast.terms(x[:2], x[2:4])
        assert np.max(np.abs(A1 - A0)) < 1e-10 and np.max(np.abs(b1 - b0)) < 1e-10
        far += v0[0] > 0.5
    assert far > 0  # the queries reach beyond the data, where the coverage variance is large

def test_a_pruned_remainder_skips_the_kernel_terms_and_keeps_every_output_bit_for_bit(exact):
    """No channel keeps its GP remainder: ``terms`` forms no kernel vector, ``mean_and_variance``
    only the coverage one, and the answers are the full path's bit for bit (docs/gp-speed.md#pruned-remainder)."""
    from eic_drake.gp.instrumental import PhysicalBasis, ParametricPart, acceleration_columns

    cols = acceleration_columns([True, False])
    nf = len(PhysicalBasis.FEATURES)
    rng = np.random.default_rng(7)
    part = ParametricPart(PhysicalBasis("furuta", cols), [rng.normal(0, 0.1, len(c) + nf) for c in cols])
    meta = dict(exact.metadata, variance_kind="coverage", parametric=part.to_json(), gp_remainder=[False, False])
    iv = StructuredGp(exact.X, exact.Y, exact.hyper, exact.scaling, meta)
    lean, full = FastStructuredGp(iv), FastStructuredGp(iv)
    assert not lean._remainder
    full._remainder = full._kernel_terms = True  # the path that forms every kernel term (their product is 0)

    def forbidden(q, v):
        raise AssertionError("kernel terms formed for a pruned remainder")

    lean.basis = copy.copy(lean.basis)
    lean.basis.exp_terms = forbidden
    for x in _queries(iv, 60, 3):
        m1, v1 = lean.mean_and_variance(x)
        m0, v0 = full.mean_and_variance(x)
        assert np.array_equal(m1, m0) and np.array_equal(v1, v0)
        (A1, b1), (A0, b0) = lean.terms(x[:2], x[2:4] + 0.1), full.terms(x[:2], x[2:4] + 0.1)
        assert np.array_equal(A1, A0) and np.array_equal(b1, b0)
        mi, _ = iv.mean_and_variance(x)
        assert np.max(np.abs(m1 - mi) / (1 + np.abs(mi))) < 1e-10
    # a model that keeps one channel's remainder forms them
    one = FastStructuredGp(StructuredGp(exact.X, exact.Y, exact.hyper, exact.scaling,
                                        dict(meta, gp_remainder=[True, False])))
    assert one._remainder


def test_parametric_part_terms_equal_the_basis_formula_bit_for_bit_and_repeat_queries_hit():
    """ParametricPart.terms (three plant calls, the last query remembered) equals einsum(basis.rest, w) exactly."""
    from eic_drake.gp.instrumental import PhysicalBasis, ParametricPart, acceleration_columns

    for robot, actuated in (("furuta", [True, False]), ("leg3", [True, True, False])):
        cols = acceleration_columns(actuated)
        rng = np.random.default_rng(5)
        part = ParametricPart(PhysicalBasis(robot, cols),
                              [rng.normal(0, 0.1, len(c) + len(PhysicalBasis.FEATURES)) for c in cols])
        N = len(actuated)
        calls = []
        for k in range(60):
            q, v = rng.normal(0, 1, N), rng.normal(0, 0.1 if k % 3 else 3.0, N)
            expected = np.einsum("cf,cf->c", part.basis.rest(q, v), part.w)
            for repeat in range(2):  # the second query at the same state is the remembered one
                A, h = part.terms(q, v)
                assert A is part.A and np.array_equal(h, expected), (robot, k, repeat)
                h[:] = np.nan  # a caller changing its copy changes nothing
            x = np.concatenate([q, v])
            assert np.array_equal(part.terms(x[:N], x[N:])[1], expected)  # views of one vector hit too
            calls.append(q.copy())
        q2 = calls[-1].copy()
        q2[-1] += 1e-3  # a different state is evaluated, not remembered
        h2 = part.terms(q2, v)[1]
        assert np.array_equal(h2, np.einsum("cf,cf->c", part.basis.rest(q2, v), part.w))
        assert not np.array_equal(h2, part.terms(calls[-1], v)[1])


def test_fast_terms_remembered_at_a_repeated_state_equal_a_fresh_evaluation_and_follow_the_active_flags(exact):
    """The period's second query at the measured state (after BEM candidates) returns what a fresh model computes."""
    fast, fresh = FastStructuredGp(exact), FastStructuredGp(exact)
    queries = _queries(exact, 40, 3)
    for i, x in enumerate(queries):
        q, v = x[:2], x[2:4]
        fast.mean_and_variance(x)                      # the estimator, at the measured state
        for cand in queries[(i + 1) % 40:(i + 1) % 40 + 2]:
            fast.terms(cand[:2], cand[2:4])            # BEM candidates: other states
        A, b = fast.terms(q, v)                        # the law's model, at the measured state again
        fresh._memo.clear()
        A0, b0 = fresh.terms(q, v)                     # computed anew
        assert np.array_equal(A, A0) and np.array_equal(b, b0)
    exact.set_active([False, True])
    try:
        A, b = fast.terms(queries[-1][:2], queries[-1][2:4])  # remembered, but the flags apply
        assert b[0] == 0.0 and np.all(A[0] == 0.0) and b[1] != 0.0
    finally:
        exact.set_active([True, True])


def test_remembered_terms_follow_a_replaced_or_changed_parametric_part(exact):
    """A structured-iv model whose parametric part is replaced (analysis.linearize) or changed in place answers
    with the new part at a state asked before."""
    from eic_drake.gp.instrumental import PhysicalBasis, ParametricPart, acceleration_columns

    cols = acceleration_columns([True, False])
    rng = np.random.default_rng(6)
    beta = [rng.normal(0, 0.1, len(c) + len(PhysicalBasis.FEATURES)) for c in cols]
    part = ParametricPart(PhysicalBasis("furuta", cols), beta)
    iv = StructuredGp(exact.X, exact.Y, exact.hyper, exact.scaling,
                      dict(exact.metadata, variance_kind="coverage", parametric=part.to_json()))
    fast = FastStructuredGp(iv)
    q, v = np.array([0.0, 0.1]), np.array([0.3, -0.2])
    before = fast.terms(q, v)[1]
    zeroed = [b.copy() for b in beta]
    for b in zeroed:
        b[-2] = 0.0  # the Coulomb feature off, as analysis.linearize.without_learned_coulomb does
    iv.parametric = ParametricPart(iv.parametric.basis, zeroed)
    after = fast.terms(q, v)[1]
    assert not np.array_equal(after, before)
    fast._memo.clear()
    assert np.array_equal(after, fast.terms(q, v)[1])  # what the new part gives, computed anew
    h0 = iv.parametric.terms(q, v)[1]
    iv.parametric.w[:, 1] *= 2.0  # coefficients changed in place
    assert np.array_equal(iv.parametric.terms(q, v)[1], np.einsum("cf,cf->c", iv.parametric.basis.rest(q, v),
                                                                   iv.parametric.w))
    assert not np.array_equal(iv.parametric.terms(q, v)[1], h0)


def test_low_rank_variance_falls_back_to_the_exact_solve_when_its_bound_fails(exact):
    K = exact.kernel_matrix(0)
    s2 = exact.hyper["sn2"][0] + 1e-8
    Q = K - s2 * np.eye(exact.M)
    L = np.linalg.cholesky(K)
    coarse = LowRankInverse(Q, s2, L, keep=1e3)  # keeps only eigenvalues above 1000 σ²: a poor form
    fine = LowRankInverse(Q, s2, L)
    k = Q[:, 7]  # the kernel vector of a training input
    want = float(np.sum(np.linalg.solve(L, k) ** 2))
    prior = float(Q[7, 7])
    form, exact_used = fine.quad(k, prior)
    assert not exact_used and form == pytest.approx(want, rel=1e-9)
    form_c, exact_used_c = coarse.quad(k, prior)
    assert exact_used_c and form_c == pytest.approx(want, rel=1e-12)
    # the coarse form without the fallback would be wrong by far more than the tolerance
    coarse.rtol = np.inf
    assert abs(coarse.quad(k, prior)[0] - want) > 1e-4 * (prior - want)


@pytest.mark.parametrize("method", ["fitc", "dtc"])
def test_sparse_gp_with_every_point_inducing_is_the_exact_gp(exact, method):
    X, Y = exact.X[:120], exact.Y[:120]
    small = _model(X, Y)
    sparse = SparseStructuredGp(small, X, Y, inducing=len(X), method=method)
    Xq = _queries(small, 60, 2)
    me, ve = small.predict_batch(Xq, return_variance=True)
    ms, vs = sparse.predict_batch(Xq, return_variance=True)
    assert np.max(np.abs(ms - me)) < 1e-6 * np.max(np.abs(me))
    assert np.max(np.abs(vs - ve) / ve) < 1e-4


def _trajectory(T, seed, noise=0.03):
    """Samples of a smooth quasi-periodic motion (data on a trajectory, as from a robot)."""
    rng = np.random.default_rng(seed)
    t = rng.uniform(0, 60, T)
    w = np.array([0.7, 2.3, 1.1, 1.9])
    amp = np.array([[0.8, 0.2], [0.3, 0.1]])
    ph = np.array([[0.0, 0.0], [1.0, 0.0]])
    cols = [[], [], []]
    for j in range(2):
        arg = [w[2 * j + k] * t + ph[j, k] for k in range(2)]
        cols[0].append(sum(amp[j, k] * np.sin(arg[k]) for k in range(2)))
        cols[1].append(sum(amp[j, k] * w[2 * j + k] * np.cos(arg[k]) for k in range(2)))
        cols[2].append(sum(-amp[j, k] * w[2 * j + k] ** 2 * np.sin(arg[k]) for k in range(2)))
    X = np.column_stack(cols[0] + cols[1] + cols[2])
    return X, _truth(X) + rng.normal(0, noise, (T, 2))


def test_sparse_gp_error_on_held_out_points_of_a_smooth_function():
    noise = 0.03
    X, Y = _trajectory(3000, 3, noise)
    base = _model(X[:300], Y[:300], sn2=(0.01, 0.05))    # hyperparameters and scaling of a small model
    sparse = SparseStructuredGp(base, X, Y, inducing=100, method="fitc")
    assert max(sparse.inducing) <= 100
    Xt, _ = _trajectory(300, 4)
    truth = _truth(Xt)
    ms, vs = sparse.predict_batch(Xt, return_variance=True)
    rmse = np.sqrt(np.mean((ms - truth) ** 2, 0))
    assert np.all(rmse < 0.3 * noise), rmse               # well below the noise of the targets
    assert np.all((vs >= 0) & (vs <= 1))
    # five inducing inputs are not enough: the bound above can fail
    crude = SparseStructuredGp(base, X, Y, inducing=5, method="fitc")
    assert np.sqrt(np.mean((crude.predict_batch(Xt)[:, 0] - truth[:, 0]) ** 2)) > 3 * rmse[0]


class _Counting:
    """A model that counts its predictions (the FastGpEstimator must predict once per input)."""

    def __init__(self, gp):
        self.gp, self.calls = gp, 0

    def __getattr__(self, name):
        return getattr(self.gp, name)

    def mean_and_variance(self, x, include_noise=False):
        self.calls += 1
        return self.gp.mean_and_variance(x, include_noise)


def test_fast_estimator_ports_equal_the_gp_estimator_with_one_prediction_per_input(exact):
    limit = np.array([0.05, 0.5])
    counted = _Counting(FastStructuredGp(exact))
    blocks = {}
    for name, gp in (("slow", exact), ("fast", counted)):
        block = GpEstimator(gp, variance_limit=limit, normalise=True)
        builder = DiagramBuilder()
        blocks[name] = builder.AddSystem(block if name == "slow" else FastGpEstimator(block))
        builder.ExportInput(blocks[name].GetInputPort("x"), "x")
        diagram = builder.Build()
        blocks[name] = (diagram, blocks[name], diagram.CreateDefaultContext())
    for x in _queries(exact, 6, 5):
        before = counted.calls
        values = {}
        for name, (diagram, block, context) in blocks.items():
            diagram.get_input_port(0).FixValue(context, x)
            sub = block.GetMyContextFromRoot(context)
            values[name] = [block.GetOutputPort(p).Eval(sub) for p in ("mean", "variance", "variance_raw", "far_from_data")]
            values[name] += [block.GetOutputPort(p).Eval(sub) for p in ("variance", "mean")]  # cached
        assert counted.calls == before + 1
        for a, b in zip(values["slow"], values["fast"]):
            np.testing.assert_allclose(b, a, rtol=1e-6, atol=1e-10)
    far = FastGpEstimator(GpEstimator(exact, normalise=True))
    ctx = far.CreateDefaultContext()
    far.GetInputPort("x").FixValue(ctx, np.full(6, np.nan))
    assert np.all(np.isnan(far.GetOutputPort("mean").Eval(ctx)))
    assert np.all(far.GetOutputPort("variance_raw").Eval(ctx) == 1.0)


def test_gp_approximation_keys_are_checked():
    with pytest.raises(ConfigurationError, match="gp_approximation"):
        make_scenario("furuta-eic-gp", {"gp_approximation": "nystrom"})
    with pytest.raises(ConfigurationError, match="needs gp_formulation structured"):
        make_scenario("furuta-eic-gp", {"gp_approximation": "fitc", "gp_formulation": "literal"})
    with pytest.raises(ConfigurationError, match="needs gp_formulation structured"):
        make_scenario("furuta-eic-gp", {"gp_approximation": "fitc"})  # the default structured-iv
    with pytest.raises(ConfigurationError, match="gp_inducing"):
        make_scenario("furuta-eic-gp", {"gp_approximation": "fitc", "gp_formulation": "structured",
                                        "gp_inducing": 0})
    assert make_scenario("furuta-eic-gp", {}).gp_approximation == "exact"


@pytest.mark.slow
def test_furuta_gp_runs_with_the_sparse_gp_and_the_fast_path_runs_the_reference_loop():
    # one exact fit (500 points, shared by the three runs through the session's cache)
    # the fast path and the sparse GP cover the ``structured`` formulation (docs/gp-speed.md)
    sparse = run_experiment("furuta-eic-gp", {"gp_approximation": "fitc", "gp_inducing": 60,
                                              "gp_formulation": "structured"},
                            duration=6.0, plots=False)
    assert sparse.metrics["status"] == "ok"
    runs = {a: run_experiment("furuta-eic-gp", {"gp_approximation": a, "gp_formulation": "structured"},
                              duration=2.0, plots=False)
            for a in ("reference", "exact")}
    q = {a: r.log.state for a, r in runs.items()}
    assert q["exact"].shape == q["reference"].shape
    assert np.max(np.abs(q["exact"] - q["reference"])) < 1e-7
