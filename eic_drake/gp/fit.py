"""Maximum-marginal-likelihood fit of the literal GP residual (see docs/gp.md#formulations).

:func:`fit_gp` fits one ARD GP per channel (scikit-learn's ``GaussianProcessRegressor``
with ``ConstantKernel * RBF(ℓ) + WhiteKernel``, optimised by :class:`_FastOptimizer` on
:func:`log_marginal_likelihood`) and returns a :class:`~eic_drake.gp.regression.GpResidual`.
"""

from __future__ import annotations

import time
import warnings
from typing import Optional

import numpy as np


from ..errors import ModelError
from .regression import JITTER, GpResidual


def _kernel(length_scale_dims: int, noise: float = 1e-2):
    from sklearn.gaussian_process.kernels import RBF, ConstantKernel, WhiteKernel

    return (ConstantKernel(1.0, (1e-3, 1e3)) * RBF(np.ones(length_scale_dims), (1e-2, 1e3))
            + WhiteKernel(noise, (1e-8, 1e1)))




def log_marginal_likelihood(theta, Z, y, jitter: float = JITTER):
    """Log marginal likelihood and its gradient for ``ConstantKernel * RBF(ARD) + WhiteKernel``.

    The same function as scikit-learn's ``GaussianProcessRegressor.log_marginal_likelihood``
    for that kernel (``theta = log [σ_f², ℓ_1..ℓ_d, ϑ²]``, jitter on the diagonal),

        log p(y) = −½ yᵀα − Σ log L_ii − ½ N log 2π,
        ∂/∂θ_j = ½ tr((ααᵀ − K⁻¹) ∂K/∂θ_j),

    but with the ARD gradient in O(N² d) by matrix products,
    ``Σ_ij M_ij (z_ik − z_jk)² = 2 (z_k²)ᵀ M 1 − 2 z_kᵀ M z_k`` with ``M = (ααᵀ − K⁻¹) ⊙ K_f``
    (scikit-learn forms an (N, N, d) gradient tensor: ~20× slower at N = 500).

    Parameters
    ----------
    theta : (d + 2,) array_like
        ``log [σ_f², ℓ_1..ℓ_d, ϑ²]``.
    Z : (N, d) ndarray
        Standardised training inputs.
    y : (N,) ndarray
        Standardised targets of one channel.
    jitter : float
        Added to the diagonal of ``K``.

    Returns
    -------
    (float, ndarray)
        ``log p(y | θ)`` and its gradient; ``(-inf, zeros)`` when ``K`` is not positive definite.
    """
    from scipy.linalg import lapack

    theta = np.asarray(theta, float)
    N, d = Z.shape
    sf2 = np.exp(theta[0])
    ls = np.exp(theta[1:1 + d])
    sn2 = np.exp(theta[1 + d])
    Zl = Z / ls
    sq = np.sum(Zl * Zl, 1)
    D2 = sq[:, None] + sq[None, :] - 2.0 * (Zl @ Zl.T)
    np.maximum(D2, 0.0, out=D2)
    np.fill_diagonal(D2, 0.0)
    Kf = np.exp(-0.5 * D2)
    Kf *= sf2
    K = Kf.copy()
    K[np.diag_indices(N)] += sn2 + jitter
    L, info = lapack.dpotrf(K, lower=1, clean=1)
    if info != 0:
        return -np.inf, np.zeros_like(theta)
    alpha, _ = lapack.dpotrs(L, y, lower=1)
    lml = -0.5 * float(y @ alpha) - float(np.log(np.diag(L)).sum()) - 0.5 * N * np.log(2 * np.pi)
    Kinv, _ = lapack.dpotri(L, lower=1)
    Kinv = np.tril(Kinv) + np.tril(Kinv, -1).T
    W = np.outer(alpha, alpha)
    W -= Kinv
    M = W * Kf
    grad = np.empty_like(theta)
    grad[0] = 0.5 * float(M.sum())
    r = M.sum(1)
    MZ = M @ Z
    quad = np.einsum("nk,nk->k", Z, MZ)
    grad[1:1 + d] = (Z * Z).T @ r - quad
    grad[1:1 + d] /= ls * ls
    grad[1 + d] = 0.5 * sn2 * float(np.trace(W))
    return lml, grad


class _FastOptimizer:
    """scikit-learn ``optimizer`` callable: L-BFGS-B on :func:`log_marginal_likelihood`.

    scikit-learn passes its own objective; this optimiser minimises the same function
    (checked equal in the tests) computed faster, over the same bounds. It starts from
    scikit-learn's initial ``θ`` (``σ_f² = 1, ℓ = 1, ϑ² = 0.01``) and from a second,
    deterministic point (``ℓ = 10, ϑ² = 0.1``) and returns the better optimum: on the
    Furuta's unactuated residual the first start alone ends in the all-noise local optimum
    (every ``ℓ`` at its lower bound, log-likelihood −709) and the second finds −580.
    """

    #: (log ℓ, log ϑ²) of the second start.
    SECOND_START = (np.log(10.0), np.log(0.1))

    def __init__(self, Z, y, max_iterations=None):
        self.Z = np.ascontiguousarray(Z)
        self.y = np.ascontiguousarray(y)
        self.max_iterations = max_iterations
        self.evaluations = 0

    def __call__(self, obj_func, initial_theta, bounds):
        from scipy.optimize import minimize

        def objective(theta):
            self.evaluations += 1
            lml, grad = log_marginal_likelihood(theta, self.Z, self.y)
            if not np.isfinite(lml):
                return 1e25, np.zeros_like(theta)
            return -lml, -grad

        options = {} if self.max_iterations is None else {"maxiter": int(self.max_iterations)}
        second = np.array(initial_theta, float)
        second[1:-1] = self.SECOND_START[0]
        second[-1] = self.SECOND_START[1]
        bounds = np.asarray(bounds, float)
        second = np.clip(second, bounds[:, 0], bounds[:, 1])
        best = None
        for start in (np.asarray(initial_theta, float), second):
            res = minimize(objective, start, method="L-BFGS-B", jac=True, bounds=bounds, options=options)
            if best is None or res.fun < best.fun:
                best = res
        return best.x, best.fun


def _fit_channels(Z, Ys, restarts, seed, max_iterations):
    from sklearn.exceptions import ConvergenceWarning
    from sklearn.gaussian_process import GaussianProcessRegressor

    N, d = Z.shape
    C = Ys.shape[1]
    regressors = []
    ls = np.empty((C, d))
    sf2 = np.empty(C)
    sn2 = np.empty(C)
    L = np.empty((C, N, N))
    alpha = np.empty((C, N))
    notes = []
    for c in range(C):
        optimizer = _FastOptimizer(Z, Ys[:, c], max_iterations)
        gpr = GaussianProcessRegressor(kernel=_kernel(d), alpha=JITTER, optimizer=optimizer,
                                       n_restarts_optimizer=int(restarts), normalize_y=False,
                                       copy_X_train=True, random_state=seed + c)
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", ConvergenceWarning)
            gpr.fit(Z, Ys[:, c])
        notes += [f"channel {c}: {w.message}" for w in caught if issubclass(w.category, ConvergenceWarning)]
        kern = gpr.kernel_
        sf2[c] = kern.k1.k1.constant_value
        ls[c] = np.broadcast_to(kern.k1.k2.length_scale, (d,))
        sn2[c] = kern.k2.noise_level
        L[c] = gpr.L_
        alpha[c] = gpr.alpha_
        regressors.append(gpr)
    return regressors, ls, sf2, sn2, L, alpha, notes


def fit_gp(X, Y, metadata: Optional[dict] = None, restarts: int = 0, seed: int = 0,
           max_iterations: Optional[int] = None, return_regressors: bool = False, input_dims=None):
    """Fit one GP per column of ``Y`` by maximum marginal likelihood (scikit-learn).

    Parameters
    ----------
    X : (N, D) array_like
        Queries ``[q; q̇; q̈]`` (raw units).
    Y : (N, C) array_like
        Targets ``H^e`` (raw units).
    input_dims : sequence of int, optional
        Entries of a query the GP uses (default all ``D``).
    metadata : dict, optional
        Stored with the model (add ``input_names``, ``output_names``, ``platform``, ...).
    restarts : int
        Extra random restarts of the optimiser (scikit-learn ``n_restarts_optimizer``).
    seed : int
        Seed of the restarts.
    max_iterations : int, optional
        L-BFGS iteration limit (default scikit-learn's).
    return_regressors : bool
        Also return the fitted ``GaussianProcessRegressor`` per channel (for checks).

    Returns
    -------
    GpResidual
        (and the list of regressors when ``return_regressors``). ``metadata["fit_seconds"]``
        holds the wall time of the fit.
    """
    X = np.asarray(X, float)
    Y = np.asarray(Y, float)
    if Y.ndim == 1:
        Y = Y[:, None]
    if X.ndim != 2 or Y.ndim != 2 or X.shape[0] != Y.shape[0]:
        raise ModelError(f"GP training data must be X (N, d) and Y (N, C), got {X.shape} and {Y.shape}")
    if X.shape[0] < 5:
        raise ModelError(f"GP training needs at least 5 points, got {X.shape[0]}")
    if not (np.all(np.isfinite(X)) and np.all(np.isfinite(Y))):
        raise ModelError("GP training data contain non-finite values")
    input_size = X.shape[1]
    if input_dims is not None:
        input_dims = np.asarray(input_dims, int).reshape(-1)
        if np.any(input_dims < 0) or np.any(input_dims >= input_size):
            raise ModelError(f"input_dims must index the {input_size} query entries, got {input_dims.tolist()}")
        X = X[:, input_dims]
    N, d = X.shape
    x_mean = X.mean(0)
    x_scale = X.std(0)
    x_scale = np.where(x_scale > 1e-12 * np.maximum(1.0, np.abs(x_mean)), x_scale, 1.0)
    y_mean = Y.mean(0)
    y_scale = Y.std(0)
    y_scale = np.where(y_scale > 1e-12, y_scale, 1.0)
    Z = (X - x_mean) / x_scale
    Ys = (Y - y_mean) / y_scale

    from threadpoolctl import threadpool_limits

    start = time.perf_counter()
    # One BLAS thread: on a shared 2-core machine threaded Cholesky factorisations of this
    # size are 10x slower than a single thread.
    with threadpool_limits(limits=1):
        regressors, ls, sf2, sn2, L, alpha, notes = _fit_channels(Z, Ys, restarts, seed, max_iterations)
    meta = dict(metadata or {})
    meta.setdefault("N", int(N))
    meta["fit_seconds"] = time.perf_counter() - start
    meta["log_marginal_likelihood"] = [float(r.log_marginal_likelihood_value_) for r in regressors]
    if notes:
        meta["fit_warnings"] = [str(n)[:300] for n in notes]
    import sklearn

    meta["sklearn_version"] = sklearn.__version__
    model = GpResidual(X, Y, ls, sf2, sn2, x_mean, x_scale, y_mean, y_scale, meta, factor=(L, alpha),
                       input_dims=input_dims, input_size=input_size)
    return (model, regressors) if return_regressors else model
