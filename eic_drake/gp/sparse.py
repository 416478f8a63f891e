"""Sparse structured GP (FITC or DTC on M inducing inputs chosen from the data), docs/gp-speed.md#sparse-gp.

The kernel and its hyperparameters are those of an exact
:class:`~eic_drake.gp.structured.StructuredGp` fit (on at most a few hundred points); the
sparse model then conditions on many more points (2000–5000) at a per-step cost that
depends on the number of inducing inputs ``M`` only. Per channel, with the noise-free
kernel ``Q`` and the inducing inputs ``u`` (a subset of the data):

    Λ = diag(Q_ff − Q_fu Q_uu⁻¹ Q_uf) + σ² I   (FITC;  DTC: Λ = σ² I),
    Σ = Q_uu + Q_uf Λ⁻¹ Q_fu,
    μ(x) = ȳ + s_y k_uᵀ β,  β = Σ⁻¹ Q_uf Λ⁻¹ y,
    var(x) = k(x, x) − k_uᵀ (Q_uu⁻¹ − Σ⁻¹) k_u,

(Quiñonero-Candela & Rasmussen 2005, eqs. 16, 24), computed stably as
``Q_uu = L Lᵀ``, ``V = L⁻¹ Q_uf``, ``I + V Λ⁻¹ Vᵀ = L_A L_Aᵀ``, so that
``var = k(x, x) − ‖L⁻¹k_u‖² + ‖L_A⁻¹ L⁻¹ k_u‖²``. The variance is normalised by ``k(x, x)``
as the exact model's (docs/gp.md#variance). With every data point as an inducing input
(and no jitter) FITC is the exact GP.

Inducing inputs: a greedy pivoted Cholesky of ``Q_ff`` per channel (each step takes the point
whose conditional variance given those already chosen is largest; the Nyström error that
FITC corrects on the diagonal is what it minimises greedily). Stops at ``M`` points or when
the largest conditional variance is below ``1e-10`` × the prior.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import solve_triangular

from ..errors import ConfigurationError, ModelError
from .fast_predict import StructuredBasis, _batch, _normalised_variance, _stacked_weights, structured_kernel

#: Approximations of ``gp_approximation`` that this module builds.
METHODS = ("fitc", "dtc")
#: Diagonal jitter of ``Q_uu`` (relative to its largest diagonal entry).
JITTER_U = 1e-10


def greedy_inducing(Z, At, hyper, c: int, count: int, tol: float = 1e-10):
    """Indices of ``count`` inducing inputs by greedy pivoted Cholesky, and ``Q_uf``, the residual diagonal.

    Parameters
    ----------
    Z : (T, 2N) array
        Standardised ``[q; q̇]`` of the data.
    At : (T, N) array
        Scaled accelerations of the data.
    hyper : dict
        Structured-GP hyperparameters.
    c : int
        Channel.
    count : int
        Inducing inputs wanted (at most ``T``).
    tol : float
        Stop when the largest conditional variance is below ``tol`` × the largest prior one.

    Returns
    -------
    idx : (M,) ndarray of int
    Kuf : (M, T) ndarray
        Noise-free kernel between the chosen inputs and the data.
    residual : (T,) ndarray
        ``Q_ff − Q_fu Q_uu⁻¹ Q_uf`` on the diagonal (the FITC correction).
    """
    T = Z.shape[0]
    count = int(min(count, T))
    diag = hyper["sb2"][c] + hyper["sg2"][c] + np.sum(hyper["sa2"][c] * At * At, 1)
    res = diag.copy()
    F = np.zeros((count, T))          # rows of the partial Cholesky factor
    Kuf = np.zeros((count, T))
    idx = []
    top = float(diag.max())
    for m in range(count):
        j = int(np.argmax(res))
        if res[j] <= tol * top:
            break
        col = structured_kernel(Z, At, Z[j:j + 1], At[j:j + 1], hyper, c)[:, 0]
        Kuf[m] = col
        f = (col - F[:m].T @ F[:m, j]) / np.sqrt(res[j])
        F[m] = f
        res = np.maximum(res - f * f, 0.0)
        res[j] = 0.0
        idx.append(j)
    M = len(idx)
    return np.asarray(idx, int), Kuf[:M], res


class _SparseQuads:
    """``k_uᵀ (Q_uu⁻¹ − Σ⁻¹) k_u = ‖L⁻¹k‖² − ‖L_A⁻¹L⁻¹k‖²`` of every channel (explicit triangular inverses, (C, M, M))."""

    def __init__(self, Li, LAi):
        self.Li, self.LAi = Li, LAi

    def quad_all(self, K, prior):
        a = np.matmul(self.Li, K[:, :, None])
        b = np.matmul(self.LAi, a)
        return np.einsum("cmk,cmk->c", a, a) - np.einsum("cmk,cmk->c", b, b)


class SparseStructuredGp:
    """FITC / DTC structured GP with the interface of :class:`~eic_drake.gp.structured.StructuredGp`.

    ``terms``, ``mean``, ``mean_and_variance``, ``variance_bound``, ``predict_batch``,
    ``set_active`` as the exact model; cost per query ``O(C M)``.

    Parameters
    ----------
    base : StructuredGp
        The exact model whose hyperparameters, scaling, active flags and metadata are used.
    X : (T, 3N) array_like
        Data the sparse model conditions on (``[q; q̇; q̈]``, plant coordinates).
    Y : (T, C) array_like
        Targets ``H^e``.
    inducing : int
        Inducing inputs per channel (``M``, at most ``T``).
    method : str
        ``fitc`` or ``dtc``.

    Raises
    ------
    ConfigurationError
        Unknown method or ``inducing < 1``.
    ModelError
        Data of the wrong shape.
    """

    def __init__(self, base, X, Y, inducing: int = 100, method: str = "fitc"):
        if method not in METHODS:
            raise ConfigurationError(f"unknown sparse GP method '{method}': use one of {', '.join(METHODS)}")
        if not (isinstance(inducing, (int, np.integer)) and inducing >= 1):
            raise ConfigurationError(f"gp_inducing must be an integer >= 1, got {inducing!r}")
        X = np.asarray(X, float)
        Y = np.asarray(Y, float)
        C, N = base.C, base.N
        if X.ndim != 2 or X.shape[1] != 3 * N or Y.shape != (X.shape[0], C):
            raise ModelError(f"sparse GP data must be X (T, {3 * N}) and Y (T, {C}), got {X.shape} and {Y.shape}")
        self.base, self.method = base, method
        self.C, self.N, self.input_size = C, N, 3 * N
        self.hyper, self.scaling = base.hyper, base.scaling
        self.metadata = dict(base.metadata, approximation=method, inducing=int(inducing), T=int(X.shape[0]))
        self.X, self.Y = X, Y
        self.approximation = method
        h, s = self.hyper, self.scaling
        Z = (X[:, :2 * N] - s["x_mean"]) / s["x_scale"]
        At = X[:, 2 * N:] / s["a_scale"]
        parts = []
        self.inducing_indices = []
        for c in range(C):
            y = (Y[:, c] - s["y_mean"][c]) / s["y_scale"][c]
            idx, Kuf, res = greedy_inducing(Z, At, h, c, inducing)
            self.inducing_indices.append(idx)
            Kuu = Kuf[:, idx].copy()
            Kuu[np.diag_indices_from(Kuu)] += JITTER_U * float(np.max(np.diag(Kuu)))
            sigma2 = h["sn2"][c] + 1e-8          # the exact model's noise plus its jitter
            lam = sigma2 + (res if method == "fitc" else 0.0)
            try:
                L = np.linalg.cholesky(Kuu)
                V = solve_triangular(L, Kuf, lower=True)
                Vl = V / lam
                LA = np.linalg.cholesky(np.eye(len(idx)) + Vl @ V.T)
            except np.linalg.LinAlgError:
                raise ModelError(f"sparse GP channel {c}: inducing kernel matrix is not positive definite") from None
            beta = solve_triangular(L.T, solve_triangular(LA.T, solve_triangular(LA, Vl @ y, lower=True),
                                                          lower=False), lower=False)
            Li = solve_triangular(L, np.eye(len(idx)), lower=True)
            LAi = solve_triangular(LA, np.eye(len(idx)), lower=True)
            W = (beta[None, :] * At[idx].T) * (s["y_scale"][c] * h["sa2"][c] / s["a_scale"])[:, None]
            parts.append((idx, Li, LAi, beta * s["y_scale"][c] * h["sb2"][c], beta * s["y_scale"][c] * h["sg2"][c], W))
        # Channels may stop with fewer inducing inputs: pad to the largest M with copies of a
        # chosen input whose weights and inverse-factor rows and columns are zero.
        M = max(len(p[0]) for p in parts)
        Li_all, LAi_all = np.zeros((C, M, M)), np.zeros((C, M, M))
        centres, wb, wg, Ws = [], [], [], []
        for c, (idx, Li, LAi, b_w, g_w, W) in enumerate(parts):
            m = len(idx)
            Li_all[c, :m, :m], LAi_all[c, :m, :m] = Li, LAi
            centres.append(X[np.r_[idx, np.full(M - m, idx[0])]])
            wb.append(np.r_[b_w, np.zeros(M - m)])
            wg.append(np.r_[g_w, np.zeros(M - m)])
            Ws.append(np.hstack([W, np.zeros((N, M - m))]))
        self.basis = StructuredBasis(centres, h, s)
        self.inverses = _SparseQuads(Li_all, LAi_all)
        self._weights = _stacked_weights(self.basis, wb, wg, Ws)
        self.inducing = [len(i) for i in self.inducing_indices]
        self.set_active(base.active)

    def set_active(self, active):
        """Channels whose correction is used (an inactive one predicts ``A = 0, b = 0``).

        Parameters
        ----------
        active : sequence of bool
            One flag per channel.
        """
        a = np.asarray(active, bool).reshape(self.C)
        self.active = a
        self.metadata["active_channels"] = a.tolist()
        self._mask = a.astype(float)

    @property
    def output_names(self) -> list:
        """Names of the channels (``H^e[joint]``)."""
        return self.base.output_names

    def hyperparameters(self) -> list:
        """The exact model's hyperparameters per channel (standardised units)."""
        return self.base.hyperparameters()

    def terms(self, q, v):
        """``(A(q), b(q, q̇))`` of the sparse posterior mean (raw units).

        Parameters
        ----------
        q, v : (N,) array_like
            Plant positions and velocities.
        """
        E = self.basis.exp_terms(np.asarray(q, float), np.asarray(v, float))
        return self._terms_from(E)

    def _terms_from(self, E):
        C, N = self.C, self.N
        out = self._weights @ E
        b = (self.scaling["y_mean"] + out[:C]) * self._mask
        A = out[C:].reshape(C, N) * self._mask[:, None]
        return A, b

    def mean(self, x) -> np.ndarray:
        """``μ(x) = b + A q̈`` (C,), raw units.

        Parameters
        ----------
        x : (3N,) array_like
            ``[q; q̇; q̈]`` (plant coordinates).
        """
        x = np.asarray(x, float)
        A, b = self.terms(x[:self.N], x[self.N:2 * self.N])
        return b + A @ x[2 * self.N:]

    def mean_and_variance(self, x, include_noise: bool = False):
        """``(μ(x), Σ̃(x))``: the sparse mean and normalised variance (docs/gp.md#variance).

        Parameters
        ----------
        x : (3N,) array_like
            ``[q; q̇; q̈]`` (plant coordinates).
        include_noise : bool
            Variance of a new measurement instead of the latent function's.
        """
        x = np.asarray(x, float)
        N = self.N
        E = self.basis.exp_terms(x[:N], x[N:2 * N])
        A, b = self._terms_from(E)
        var = _normalised_variance(self.basis, self.inverses, self.hyper, self.scaling, E, x, N, include_noise)
        return b + A @ x[2 * N:], var * self._mask

    def variance_bound(self, include_noise: bool = False) -> np.ndarray:
        """The largest normalised variance: 1 per channel.

        Parameters
        ----------
        include_noise : bool
            Unused (the normalised variance is bounded by 1 either way).
        """
        return np.ones(self.C)

    def predict_batch(self, X, return_variance: bool = False, all_channels: bool = True):
        """Means (and normalised variances) at the rows of ``X``.

        Parameters
        ----------
        X : (T, 3N) array_like
            Queries.
        return_variance : bool
            Also return ``Σ̃`` (T, C).
        all_channels : bool
            Ignore the active flags.
        """
        return _batch(self, self, X, return_variance, all_channels)


def accuracy(sparse, exact, X, Y) -> list:
    """Per channel: held-out RMSE of both means against ``Y`` and the variance error against ``exact``.

    Parameters
    ----------
    sparse, exact : model
        Two models with ``predict_batch`` (e.g. :class:`SparseStructuredGp` and the exact
        GP on the same data).
    X, Y : arrays
        Held-out queries and targets.

    Returns
    -------
    list of dict
        ``channel``, ``rmse_sparse``, ``rmse_exact``, ``mean_rms_difference``,
        ``variance_rel_error_median`` / ``_max`` (``|Σ̃_s − Σ̃_e| / Σ̃_e``).
    """
    ms, vs = sparse.predict_batch(X, return_variance=True)
    me, ve = exact.predict_batch(X, return_variance=True)
    out = []
    for c in range(Y.shape[1]):
        rel = np.abs(vs[:, c] - ve[:, c]) / np.maximum(ve[:, c], 1e-12)
        out.append({"channel": sparse.output_names[c],
                    "rmse_sparse": float(np.sqrt(np.mean((Y[:, c] - ms[:, c]) ** 2))),
                    "rmse_exact": float(np.sqrt(np.mean((Y[:, c] - me[:, c]) ** 2))),
                    "mean_rms_difference": float(np.sqrt(np.mean((ms[:, c] - me[:, c]) ** 2))),
                    "variance_rel_error_median": float(np.median(rel)),
                    "variance_rel_error_max": float(np.max(rel))})
    return out


#: Training points of the exact fit whose hyperparameters a sparse model uses.
HYPER_POINTS = 500


def sparse_data(settings, points: int, progress: bool = False) -> dict:
    """``X, Y`` (the seeded draw of ``points`` samples) and held-out ``Xt, Yt`` of a data run, cached.

    The draw is :func:`~eic_drake.gp.data.draw`'s, so the exact fit on ``HYPER_POINTS``
    points is on a subset of these ``points``.

    Parameters
    ----------
    settings : DataSettings
        The data run.
    points : int
        Training points.
    progress : bool
        Progress lines on stderr.
    """
    from .cache import cached_arrays, settings_hash
    from .data import collect, draw, nominal_for, residual_targets
    from .training import model_key

    def collect_draw():
        data = collect(settings, progress=progress)
        Y = residual_targets(data, nominal_for(settings))
        idx, test = draw(data, points, settings.seed)
        return {"X": data.x[idx], "Y": Y[idx], "Xt": data.x[test], "Yt": Y[test]}

    key = settings_hash({"model": model_key(settings, points), "sparse_data": 1})
    name = f"{settings.robot}-{settings.nominal}-data-s{settings.seed}-N{points}-{key}.npz"
    return cached_arrays(name, collect_draw, ("X", "Y", "Xt", "Yt"), progress=progress)


def sparse_model(settings, points: int, inducing: int = 100, method: str = "fitc", progress: bool = False):
    """A :class:`SparseStructuredGp` on ``points`` samples, hyperparameters from the exact fit on ``HYPER_POINTS``.

    Parameters
    ----------
    settings : DataSettings
        The data run (``formulation`` must be ``structured``).
    points : int
        Samples the sparse model conditions on.
    inducing : int
        Inducing inputs per channel.
    method : str
        ``fitc`` or ``dtc``.
    progress : bool
        Progress lines on stderr.

    Raises
    ------
    ConfigurationError
        For the literal formulation (the sparse GP is of the structured one).
    """
    from .training import cached_model

    if settings.formulation != "structured":
        raise ConfigurationError(f"gp_approximation {method} needs gp_formulation structured, "
                                 f"not '{settings.formulation}'")
    base = cached_model(settings, min(int(points), HYPER_POINTS), progress=progress)
    data = sparse_data(settings, int(points), progress=progress)
    return SparseStructuredGp(base, data["X"], data["Y"], inducing, method)
