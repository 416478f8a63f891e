"""Fast prediction of the structured GP: one vectorised kernel call, a low-rank exact variance.

See docs/gp-speed.md. Two parts, both exact to rounding (tested against
:class:`~eic_drake.gp.structured.StructuredGp`'s own code):

- :class:`StructuredBasis`: the three exponential kernels ``E_b, E_A, E_g`` of every channel
  against its centres (training or inducing inputs) in *one* matrix-vector product and one
  ``exp``: with ``Y = Z / ℓ²`` and ``n = ‖Z / ℓ‖²`` precomputed row by row,
  ``d² = n − 2 Y z + (1/ℓ²)·z²`` for all rows at once (docs/gp-speed.md#kernel-vector).
  The mean's terms ``b`` and ``A`` are then one more product with a stacked weight matrix.
- :class:`LowRankInverse`: the quadratic form ``k_*ᵀ K⁻¹ k_*`` of the variance without the
  ``N × N`` triangular solve. With ``K = Q + σ² I`` (``Q`` the noise-free kernel matrix,
  ``Q = U S Uᵀ``) and the eigenpairs ``s_i > τ`` kept,

      k_*ᵀ K⁻¹ k_* = Σ_i (u_iᵀ k_*)² / (s_i + σ²) + ‖P_⊥ k_*‖² / σ²,

  ``P_⊥ k_* = k_* − U_r U_rᵀ k_*`` (the part off the kept eigenvectors, formed as a vector so
  the sum has no cancellation), exact up to the dropped eigenvalues, whose error is bounded
  *per query* by ``τ_max ‖P_⊥ k_*‖² / σ⁴`` (``τ_max`` the largest dropped eigenvalue). When that bound exceeds ``rtol`` × the posterior variance the query
  falls back to the exact triangular solve (docs/gp-speed.md#low-rank-variance).

:class:`FastStructuredGp` wraps a fitted :class:`~eic_drake.gp.structured.StructuredGp`
(whose fitting code is not touched) and answers ``terms``, ``mean`` and
``mean_and_variance`` with the two parts above; every other attribute is the wrapped
model's.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import solve_triangular

from ..errors import ConfigurationError, ModelError
from .memo import MEMO_QUERIES, QueryMemo  # noqa: F401  (MEMO_QUERIES: the documented name)
from .structured import COVERAGE_LENGTH, COVERAGE_NOISE_RATIO

#: Eigenvalues of the noise-free kernel matrix kept: ``s_i > KEEP × σ²``.
KEEP = 1e-4
#: Relative error bound of the variance above which a query uses the exact solve.
RTOL = 1e-7


class StructuredBasis:
    """All exponential kernel terms of a structured GP at one query, in one product.

    Parameters
    ----------
    centres : list of (M_c, 3N) arrays
        Per channel the inputs ``[q; q̇; q̈]`` the kernel vector is taken against.
    hyper : dict
        The structured GP's hyperparameters (``lg``, ``lb``, ``la``; see
        :class:`~eic_drake.gp.structured.StructuredGp`).
    scaling : dict
        ``x_mean``, ``x_scale`` (2N,), ``a_scale`` (N,).
    """

    def __init__(self, centres, hyper, scaling):
        C = len(centres)
        N = int(np.asarray(scaling["a_scale"]).size)
        self.C, self.N = C, N
        xm, xs = np.asarray(scaling["x_mean"], float), np.asarray(scaling["x_scale"], float)
        sizes = {np.asarray(X).shape[0] for X in centres}
        if len(sizes) != 1:
            raise ModelError(f"every channel needs the same number of centres, got {sorted(sizes)}")
        M = sizes.pop()
        self.M = M
        rows, norms, At = [], [], []
        for c, X in enumerate(centres):
            X = np.asarray(X, float)
            if X.ndim != 2 or X.shape[1] != 3 * N:
                raise ModelError(f"centres of channel {c} must be (M, {3 * N}), got {X.shape}")
            Zb = (X[:, :2 * N] - xm) / xs
            At.append(X[:, 2 * N:] / scaling["a_scale"])
            for key in ("lb", "la", "lg"):
                inv2 = np.zeros(2 * N)
                ell = np.asarray(hyper[key], float)[c]
                inv2[:ell.size] = 1.0 / ell ** 2
                # −½‖z − Z‖²/ℓ² = (Z/ℓ²)·z − ½ (1/ℓ²)·z² − ½ ‖Z‖²/ℓ²
                rows.append(np.hstack([Zb * inv2, np.broadcast_to(-0.5 * inv2, (M, 2 * N))]))
                norms.append(np.sum(Zb * Zb * inv2, 1))
        self.R = 3 * C * M
        #: ``At[c]``: scaled accelerations ``q̈ / s_q̈`` of channel ``c``'s centres (C, M, N).
        self.At = np.ascontiguousarray(np.stack(At))
        #: ``−½ d² = [z; z²; 1] @ G`` for every row (channel-major; b, A, g blocks of M rows).
        self._G = np.ascontiguousarray(np.hstack([np.vstack(rows), -0.5 * np.concatenate(norms)[:, None]]).T)
        self._inv_xs = 1.0 / xs
        self._xm_s = xm / xs
        #: ``σ_A,cj² ã_mj`` (C, M, N): ``At_sa2 @ ã_*`` is the acceleration factor of ``k_*``.
        self.At_sa2 = np.ascontiguousarray(self.At * np.asarray(hyper["sa2"], float)[:, None, :])

    def block(self, c: int, k: int) -> slice:
        """Rows of channel ``c``'s kernel ``k`` (0: ``e_b``, 1: ``e_A``, 2: ``e_g``) in :meth:`exp_terms`.

        Parameters
        ----------
        c : int
            Channel.
        k : int
            Kernel term.
        """
        start = (3 * c + k) * self.M
        return slice(start, start + self.M)

    def exp_terms(self, q, v) -> np.ndarray:
        """``exp(−½ d²)`` of every row (R,), at the standardised ``z = [q; q̇]``.

        Parameters
        ----------
        q, v : (N,) array_like
            Plant positions and velocities.
        """
        zz = np.empty(4 * self.N + 1)
        z = zz[:2 * self.N]
        z[:self.N] = q
        z[self.N:] = v
        z *= self._inv_xs
        z -= self._xm_s
        np.multiply(z, z, out=zz[2 * self.N:4 * self.N])
        zz[-1] = 1.0
        arg = zz @ self._G
        np.minimum(arg, 0.0, out=arg)
        return np.exp(arg, out=arg)


def structured_kernel(Z1, A1, Z2, A2, hyper, c: int) -> np.ndarray:
    """The structured kernel of channel ``c`` (no noise) between two sets of standardised inputs.

    ``k = σ_g² e_g + σ_b² e_b + (Σ_j σ_A,j² ã_j ã'_j) e_A`` (docs/gp-speed.md#kernel-vector).

    Parameters
    ----------
    Z1, Z2 : (T1, 2N), (T2, 2N) arrays
        Standardised ``[q; q̇]``.
    A1, A2 : (T1, N), (T2, N) arrays
        Scaled accelerations ``q̈ / s_q̈``.
    hyper : dict
        Hyperparameters of the structured GP.
    c : int
        Channel.
    """
    N = A1.shape[1]

    def se(U, V, ell):
        U, V = U / ell, V / ell
        d = np.sum(U * U, 1)[:, None] + np.sum(V * V, 1)[None] - 2.0 * U @ V.T
        return np.exp(-0.5 * np.maximum(d, 0.0))

    Eb = se(Z1, Z2, hyper["lb"][c])
    Ea = se(Z1[:, :N], Z2[:, :N], hyper["la"][c])
    Eg = se(Z1[:, :N], Z2[:, :N], hyper["lg"][c])
    P = (A1 * hyper["sa2"][c]) @ A2.T
    return hyper["sb2"][c] * Eb + P * Ea + hyper["sg2"][c] * Eg


class LowRankInverse:
    """``kᵀ K⁻¹ k`` for ``K = Q + σ² I`` from the leading eigenpairs of ``Q``, with an error bound.

    Parameters
    ----------
    Q : (M, M) array
        The noise-free kernel matrix (symmetric positive semi-definite).
    sigma2 : float
        The diagonal ``σ² > 0`` added to ``Q`` (noise plus jitter).
    L : (M, M) array, optional
        Cholesky factor of ``K`` for the exact fallback (computed if not given).
    keep : float
        Eigenvalues ``s_i > keep × σ²`` are kept.
    rtol : float
        A query whose error bound exceeds ``rtol`` × its posterior variance is solved exactly.
    """

    def __init__(self, Q, sigma2: float, L=None, keep: float = KEEP, rtol: float = RTOL):
        Q = np.asarray(Q, float)
        if not sigma2 > 0:
            raise ModelError(f"the low-rank variance needs a positive noise σ², got {sigma2}")
        s, U = np.linalg.eigh(Q)
        mask = s > keep * sigma2
        self.sigma2 = float(sigma2)
        self.rank = int(mask.sum())
        self.dropped = float(np.max(np.abs(s[~mask]))) if np.any(~mask) else 0.0
        self._U = np.ascontiguousarray(U[:, mask])              # (M, r)
        self._Ut = np.ascontiguousarray(self._U.T)               # (r, M)
        self._w = 1.0 / (s[mask] + sigma2)
        self.rtol = float(rtol)
        self._L = L if L is not None else np.linalg.cholesky(Q + sigma2 * np.eye(Q.shape[0]))

    def quad(self, k, prior: float):
        """``(kᵀ K⁻¹ k, exact)``: the form and whether the exact solve was used.

        Parameters
        ----------
        k : (M,) array
            Kernel vector of the query.
        prior : float
            The query's prior variance ``k(x, x)`` (the posterior is ``prior − kᵀK⁻¹k``).
        """
        p = self._Ut @ k
        res = k - self._U @ p                  # k off the kept eigenvectors (no cancellation in the form)
        rr = float(res @ res)
        form = float(p @ (p * self._w)) + rr / self.sigma2
        bound = self.dropped * rr / self.sigma2 ** 2
        if bound <= self.rtol * max(prior - form, 1e-300):
            return form, False
        u = solve_triangular(self._L, k, lower=True, check_finite=False)
        return float(u @ u), True


class StackedLowRank:
    """:class:`LowRankInverse` of every channel in batched products (ranks padded with zeros).

    Parameters
    ----------
    inverses : list of LowRankInverse
        One per channel, all on ``M`` centres.
    """

    def __init__(self, inverses):
        self.inverses = list(inverses)
        C, M = len(inverses), inverses[0]._U.shape[0]
        r = max(1, max(inv.rank for inv in inverses))
        self._Ut = np.zeros((C, r, M))
        self._U = np.zeros((C, M, r))
        self._w = np.zeros((C, r))
        for c, inv in enumerate(inverses):
            self._Ut[c, :inv.rank] = inv._Ut
            self._U[c, :, :inv.rank] = inv._U
            self._w[c, :inv.rank] = inv._w
        self.sigma2 = np.array([inv.sigma2 for inv in inverses])
        self.dropped = np.array([inv.dropped for inv in inverses])
        self.rtol = inverses[0].rtol
        self._inv_sigma2 = 1.0 / self.sigma2
        self._drop_s4 = self.dropped / self.sigma2 ** 2

    def quad_all(self, K, prior) -> np.ndarray:
        """``k_cᵀ K_c⁻¹ k_c`` per channel (C,), exact fallback where the bound is not met.

        Parameters
        ----------
        K : (C, M) array
            Kernel vectors of the query.
        prior : (C,) array
            Prior variances ``k_c(x, x)``.
        """
        P = np.matmul(self._Ut, K[:, :, None])
        res = K - np.matmul(self._U, P)[:, :, 0]
        rr = np.einsum("cm,cm->c", res, res)
        form = np.einsum("crk,crk,cr->c", P, P, self._w) + rr * self._inv_sigma2
        # dropped eigenvalues: error ≤ τ_max ‖P_⊥k‖² / σ⁴ (rounding is far below it: no cancellation)
        bad = rr * self._drop_s4 > self.rtol * np.maximum(prior - form, 1e-300)
        if bad.any():
            for c in np.flatnonzero(bad):
                u = solve_triangular(self.inverses[c]._L, K[c], lower=True, check_finite=False)
                form[c] = u @ u
        return form


def fast_path_supports(gp) -> bool:
    """Whether :class:`FastStructuredGp` reproduces ``gp``'s prediction (docs/gp-speed.md).

    The fast path covers the ``structured`` GP (kernel terms, the posterior variance) and
    the ``structured-iv`` one (its parametric part added to the terms, the ``coverage``
    variance by the same low-rank form on its own kernel; docs/gp.md#variance).

    Parameters
    ----------
    gp : StructuredGp
        A fitted model.
    """
    return gp.variance_kind in ("posterior", "coverage")


class FastStructuredGp:
    """A :class:`~eic_drake.gp.structured.StructuredGp` with the fast exact prediction.

    ``terms``, ``mean`` and ``mean_and_variance`` equal the wrapped model's to rounding
    (mean to 1e-10, variance to 1e-6 relative, tested); any other attribute is the wrapped
    model's (``set_active`` included, so the flags stay in one place).

    Parameters
    ----------
    gp : StructuredGp
        A fitted model.
    keep, rtol : float
        See :class:`LowRankInverse`.
    """

    def __init__(self, gp, keep: float = KEEP, rtol: float = RTOL):
        if not fast_path_supports(gp):
            raise ConfigurationError(f"the fast GP prediction does not cover variance_kind '{gp.variance_kind}': "
                                     "use gp_approximation=reference")
        self.gp = gp
        h = gp.hyper
        self.basis = StructuredBasis([gp.X] * gp.C, h, gp.scaling)
        sigma2 = h["sn2"] + 1e-8  # structured.JITTER
        inverses = []
        for c in range(gp.C):
            K = gp.kernel_matrix(c)
            K[np.diag_indices_from(K)] -= sigma2[c]
            inverses.append(LowRankInverse(K, float(sigma2[c]), gp._L[c], keep, rtol))
        self.inverses = StackedLowRank(inverses)
        self._weights = _stacked_weights(self.basis, [gp._wb[c] for c in range(gp.C)],
                                         [gp._wg[c] for c in range(gp.C)], [gp._W[c] for c in range(gp.C)])
        self._hyper = h
        #: Whether any channel keeps a GP remainder in the mean (docs/gp-speed.md#pruned-remainder):
        #: without one the kernel terms are not formed for ``terms`` (their product is exactly 0).
        self._remainder = bool(np.any(self._weights != 0.0))
        self._no_remainder = np.zeros(self._weights.shape[0])
        self._coverage = None
        if gp.variance_kind == "coverage":  # 1 − k_cᵀ (Q_c + ε I)⁻¹ k_c with Q_c the unit RBF on the data
            Zc, nc = gp._Zc, gp._nc
            Qc = np.exp(-0.5 * np.maximum(nc[:, None] + nc[None] - 2.0 * Zc @ Zc.T, 0.0))
            self._coverage = LowRankInverse(Qc, COVERAGE_NOISE_RATIO, gp._Lc, keep, rtol)
        #: Whether ``mean_and_variance`` forms the kernel terms: for the remainder's mean, or for
        #: the posterior variance (the coverage variance has its own kernel vector).
        self._kernel_terms = self._remainder or self._coverage is None
        self.approximation = "exact"
        self._cov_buffers = None
        self._pruned_terms = None
        self._memo = QueryMemo()  # (A, b) of the last queries, under the wrapped model's parametric part

    def __getattr__(self, name):
        if name == "gp":
            raise AttributeError(name)
        return getattr(self.gp, name)

    def terms(self, q, v):
        """``(A(q), b(q, q̇))`` as :meth:`StructuredGp.terms`.

        Parameters
        ----------
        q, v : (N,) array_like
            Plant positions and velocities.
        """
        q, v = np.asarray(q, float), np.asarray(v, float)
        key = QueryMemo.key(q, v)
        hit = self._memo.get(key, self.gp.parametric)
        if hit is None:
            E = self.basis.exp_terms(q, v) if self._remainder else None
            hit = self._raw_terms(key, E, q, v)
        A, b = hit
        mask = self.gp._mask
        return A * mask[:, None], b * mask

    def _terms_from(self, E, q, v):
        A, b = self._raw_terms(QueryMemo.key(q, v), E, q, v)
        mask = self.gp._mask
        return A * mask[:, None], b * mask

    def _raw_terms(self, key, E, q, v):
        """``(A, b)`` before the active mask, remembered for the last :data:`MEMO_QUERIES` queries.

        A control period asks at the measured state twice (the estimator's
        ``mean_and_variance``, then the law's model after its BEM candidates): the second
        answer is the first, a pure function of ``(q, q̇)`` (no simulation state). The memo
        is dropped when the wrapped model's parametric part is replaced.
        """
        C, N = self.gp.C, self.gp.N
        if E is not None:
            out = self._weights @ E
            b = self.gp._y_mean + out[:C]  # y_mean of the channels that keep their GP remainder
            A = out[C:].reshape(C, N)
        else:  # the same sums with the zero product, formed once (docs/gp-speed.md#pruned-remainder)
            if self._pruned_terms is None or self._pruned_terms[0] is not self.gp._y_mean:
                z = self._no_remainder
                self._pruned_terms = (self.gp._y_mean, self.gp._y_mean + z[:C], z[C:].reshape(C, N))
            _, b, A = self._pruned_terms
        if self.gp.parametric is not None:  # structured-iv: A_iv and the URDF basis (docs/gp.md#formulations)
            A_p, h_p = self.gp.parametric.terms(q, v)
            A, b = A + A_p, b + h_p
        self._memo.put(key, (A, b), self.gp.parametric)  # a replaced part (e.g. analysis.linearize) forgets
        return A, b

    def mean(self, x) -> np.ndarray:
        """``μ(x) = b + A q̈`` (C,), raw units.

        Parameters
        ----------
        x : (3N,) array_like
            ``[q; q̇; q̈]`` (plant coordinates).
        """
        x = np.asarray(x, float)
        N = self.gp.N
        A, b = self.terms(x[:N], x[N:2 * N])
        return b + A @ x[2 * N:]

    def mean_and_variance(self, x, include_noise: bool = False):
        """``(μ(x), Σ̃(x))`` as :meth:`StructuredGp.mean_and_variance`.

        Parameters
        ----------
        x : (3N,) array_like
            ``[q; q̇; q̈]`` (plant coordinates).
        include_noise : bool
            Variance of a new measurement instead of the latent function's.
        """
        x = np.asarray(x, float)
        gp, N = self.gp, self.gp.N
        E = self.basis.exp_terms(x[:N], x[N:2 * N]) if self._kernel_terms else None
        A, b = self._terms_from(E, x[:N], x[N:2 * N])
        mu = b + A @ x[2 * N:]
        if self._coverage is not None:
            var = np.array([min(max(1.0 - self._coverage.quad(self._coverage_kernel(x), 1.0)[0], 0.0), 1.0)] * gp.C)
        else:
            var = _normalised_variance(self.basis, self.inverses, self._hyper, gp.scaling, E, x, N, include_noise)
        return mu, var * gp._mask

    def _coverage_kernel(self, x):
        """:meth:`StructuredGp.coverage_kernel` with its arrays kept: the same operations in place.

        ``2.0 * Z_c @ z`` is ``(2 Z_c) @ z`` (Python's left-to-right ``*``, ``@``); ``2 Z_c`` is
        formed once here instead of at every query.
        """
        gp = self.gp
        if self._cov_buffers is None or self._cov_buffers[0] is not gp._Zc:
            self._cov_buffers = (gp._Zc, 2.0 * gp._Zc, np.empty(gp.M))
        _, Zc2, t = self._cov_buffers
        N = gp.N
        z = (np.asarray(x, float)[:2 * N] - gp.scaling["x_mean"]) / gp.scaling["x_scale"]
        z = z[gp._cov_dims] / COVERAGE_LENGTH
        np.matmul(Zc2, z, out=t)
        np.subtract(gp._nc, t, out=t)
        t += z @ z
        np.maximum(t, 0.0, out=t)
        np.multiply(-0.5, t, out=t)
        return np.exp(t, out=t)

    def predict_batch(self, X, return_variance: bool = False, all_channels: bool = True):
        """Means (and normalised variances) at the rows of ``X`` by the fast path.

        Parameters
        ----------
        X : (T, 3N) array_like
            Queries.
        return_variance : bool
            Also return ``Σ̃`` (T, C).
        all_channels : bool
            Ignore the active flags.
        """
        return _batch(self, self.gp, X, return_variance, all_channels)


def _batch(model, holder, X, return_variance, all_channels):
    """Rows of ``model.mean_and_variance`` with ``holder._mask`` set to ones for ``all_channels``."""
    mask = holder._mask
    if all_channels:
        holder._mask = np.ones(holder.C)
    try:
        out = [model.mean_and_variance(x) for x in np.asarray(X, float)]
    finally:
        holder._mask = mask
    mu = np.array([o[0] for o in out])
    return (mu, np.array([o[1] for o in out])) if return_variance else mu


def _stacked_weights(basis, wb, wg, W):
    """``(C + C N, R)``: rows give ``b − ȳ`` and ``A`` (row-major) from the stacked kernel terms."""
    C, N = basis.C, basis.N
    out = np.zeros((C + C * N, basis.R))
    for c in range(C):
        out[c, basis.block(c, 0)] = wb[c]
        out[c, basis.block(c, 2)] = wg[c]
        out[C + c * N:C + (c + 1) * N, basis.block(c, 1)] = W[c]
    return out


def _normalised_variance(basis, quads, h, scaling, E, x, N, include_noise):
    """``Σ̃_c = (k(x,x) − k_*ᵀK⁻¹k_*) / k(x,x)`` of every channel at once (docs/gp.md#variance)."""
    at = x[2 * N:] / scaling["a_scale"]
    E3 = E.reshape(basis.C, 3, basis.M)
    # k_* = σ_b² e_b + (Σ_j σ_A,j² ã_j ã_*j) e_A + σ_g² e_g, with At_s = σ_A² ⊙ ã precomputed
    K = E3[:, 0] * h["sb2"][:, None]
    K += np.matmul(basis.At_sa2, at) * E3[:, 1]
    K += E3[:, 2] * h["sg2"][:, None]
    kxx = h["sb2"] + h["sg2"] + h["sa2"] @ (at * at)
    post = np.maximum(kxx - quads.quad_all(K, kxx), 0.0)
    if include_noise:
        post, kxx = post + h["sn2"], kxx + h["sn2"]
    return post / kxx
