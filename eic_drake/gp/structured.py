"""The structured GP residual, linear in the acceleration (see docs/gp.md#formulations).

Per channel ``i`` (one per generalized coordinate, plant coordinates) the residual is

    H^e_i(q, q̇, q̈) = b_i(q, q̇) + Σ_j A_ij(q) q̈_j,

a GP with the kernel

    k_i(x, x') = σ_g,i² exp(−½ ‖(z_q − z'_q) / γ_i‖²) + σ_b,i² exp(−½ ‖(z − z') / ℓ_i‖²)
                 + (Σ_j σ_A,ij² ã_j ã'_j) exp(−½ ‖(z_q − z'_q) / λ_i‖²) + ϑ_i² δ,

``z = [q; q̇]`` standardised, ``z_q`` its position part; the first term (positions only,
the gravity-like part of ``b``) keeps ``b`` from decaying to the prior when only the
velocities leave the data (after a push), ``ã = q̈ / s_q̈`` (scaled, not ``ã = q̈ / s_q̈`` (scaled, not
centred, so ``A`` multiplies the raw acceleration). The unactuated channels have
``σ_A,ij = 0`` for unactuated ``j``: with ``q̈_u`` in their input the target
``−D̄_ua q̈_a − D̄_uu q̈_u − H̄_u`` is an exact function of the input and the corrected row
would vanish (docs/gp.md#formulations). Hyperparameters maximise the marginal likelihood
(:func:`fit_structured`, analytic gradients, L-BFGS-B).

The posterior mean splits exactly into ``b(q, q̇) = ȳ + s_y (k_g(z_q) + k_b(z))ᵀ α`` and
``A_ij(q) = s_y σ_A,ij² / s_q̈,j · k_A(z_q)ᵀ (α ⊙ ã_j)``; :class:`StructuredDynamics` uses them
as ``D̂ = D̄ + A``, ``Ĥ = H̄ + b`` in the unchanged EIC-family law, so the correction acts on
the *commanded* acceleration and no measured acceleration is fed back.

Variance (:meth:`StructuredGp.mean_and_variance`): the latent posterior variance divided by
the prior variance at the query, ``Σ̃ = (k(x, x) − k_*ᵀ K⁻¹ k_*) / k(x, x) ∈ [0, 1]``: 0 on
the data, 1 far from it, the scale the paper's ``k_n`` assume (docs/gp.md#variance); the
``coverage`` kind (``structured-iv``) on the non-cyclic ``[q; q̇]`` instead.

``structured-iv`` models carry ``metadata["gp_remainder"]``: per channel, whether the GP
part is used on top of the 2SLS basis (docs/gp.md#instrumental-variables).
"""

from __future__ import annotations

import json
import time
import zipfile
from pathlib import Path
from typing import Optional

import numpy as np
from scipy.linalg import cho_solve, solve_triangular
from scipy.optimize import minimize

from ..dynamics import DynamicsModel
from ..errors import ConfigurationError, ModelError, ModelFileError

#: ``.npz`` layout version of :meth:`StructuredGp.save`.
STRUCTURED_FORMAT = 2
JITTER = 1e-8
#: Noise-to-signal ratio and length scale (standardised units) of the ``coverage`` variance.
COVERAGE_NOISE_RATIO = 1e-2
COVERAGE_LENGTH = 1.0
#: Hyperparameter arrays of a :class:`StructuredGp`.
HYPER_KEYS = ("lg", "sg2", "lb", "sb2", "la", "sa2", "sn2")


class StructuredGp:
    """Per-channel structured GPs ``b_i(q, q̇) + A_i(q) q̈`` with normalised variance.

    Parameters
    ----------
    X : (M, 3N) array_like
        Training queries ``[q; q̇; q̈]`` (plant coordinates, raw units).
    Y : (M, C) array_like
        Targets ``H^e`` (raw units), ``C = N``.
    hyper : dict
        ``lg`` (C, N), ``sg2`` (C,), ``lb`` (C, 2N), ``sb2`` (C,), ``la`` (C, N), ``sa2`` (C, N; 0 where a column is
        excluded), ``sn2`` (C,), on standardised units.
    scaling : dict
        ``x_mean``, ``x_scale`` (2N,), ``a_scale`` (N,), ``y_mean``, ``y_scale`` (C,).
    metadata : dict, optional
        Description saved with the model (platform, nominal, seed, ...).

    Raises
    ------
    ModelError
        Bad shapes, non-finite values, or a kernel matrix that is not positive definite.
    """

    kind = "eic_drake.gp.StructuredGp"

    def __init__(self, X, Y, hyper: dict, scaling: dict, metadata: Optional[dict] = None):
        X = np.asarray(X, float)
        Y = np.asarray(Y, float)
        if X.ndim != 2 or Y.ndim != 2 or X.shape[0] != Y.shape[0] or X.shape[1] != 3 * Y.shape[1]:
            raise ModelError(f"structured GP data must be X (M, 3N) and Y (M, N), got {X.shape} and {Y.shape}")
        M, C = Y.shape
        N = C
        self.M, self.C, self.N = M, C, N
        self.input_size = 3 * N
        self.X, self.Y = X, Y
        h = {k: np.asarray(hyper[k], float) for k in HYPER_KEYS}
        h["lb"] = h["lb"].reshape(C, 2 * N)
        h["lg"] = h["lg"].reshape(C, N)
        h["la"] = h["la"].reshape(C, N)
        h["sa2"] = h["sa2"].reshape(C, N)
        s = {k: np.asarray(scaling[k], float) for k in ("x_mean", "x_scale", "a_scale", "y_mean", "y_scale")}
        for name, a in list(h.items()) + list(s.items()):
            if not np.all(np.isfinite(a)):
                raise ModelError(f"structured GP {name} is not finite")
        if np.any(h["lb"] <= 0) or np.any(h["la"] <= 0) or np.any(h["lg"] <= 0) or np.any(h["sb2"] <= 0) \
                or np.any(h["sg2"] < 0) or np.any(h["sa2"] < 0) \
                or np.any(s["x_scale"] <= 0) or np.any(s["a_scale"] <= 0) or np.any(s["y_scale"] <= 0):
            raise ModelError("structured GP scales and variances must be positive")
        self.hyper, self.scaling = h, s
        self.metadata = dict(metadata or {})
        self._Zb = (X[:, :2 * N] - s["x_mean"]) / s["x_scale"]          # (M, 2N)
        self._At = X[:, 2 * N:] / s["a_scale"]                          # (M, N)
        self._Zbl = np.ascontiguousarray(self._Zb[None] / h["lb"][:, None, :])   # (C, M, 2N)
        self._Zql = np.ascontiguousarray(self._Zb[None, :, :N] / h["la"][:, None, :])
        self._Zgl = np.ascontiguousarray(self._Zb[None, :, :N] / h["lg"][:, None, :])
        self._nb = np.einsum("cmd,cmd->cm", self._Zbl, self._Zbl)
        self._ng = np.einsum("cmd,cmd->cm", self._Zgl, self._Zgl)
        self._nq = np.einsum("cmd,cmd->cm", self._Zql, self._Zql)
        ys = (Y - s["y_mean"]) / s["y_scale"]
        self._L, self.alpha = [], np.empty((C, M))
        for c in range(C):
            K = self.kernel_matrix(c)
            try:
                L = np.linalg.cholesky(K)
            except np.linalg.LinAlgError:
                raise ModelError(f"structured GP channel {c}: kernel matrix is not positive definite") from None
            self._L.append(L)
            self.alpha[c] = cho_solve((L, True), ys[:, c])
        # ``coverage`` variance: a unit RBF on the standardised [q; q̇] with a small fixed noise,
        # 1 − k_cᵀ (K_c + ε I)⁻¹ k_c: the distance to the data in units of the data's spread,
        # whatever the GP part learned (docs/gp.md#variance).
        self.variance_kind = str(self.metadata.get("variance_kind", "posterior"))
        if self.variance_kind not in ("posterior", "coverage"):
            raise ModelError(f"structured GP variance_kind must be 'posterior' or 'coverage', got '{self.variance_kind}'")
        self._Lc = None
        if self.variance_kind == "coverage":
            # Inputs of the coverage (indices into [q; q̇]): by default all; ``structured-iv``
            # leaves out the cyclic positions (instrumental.cyclic_coordinates: the Furuta's θ1).
            self._cov_dims = np.asarray(self.metadata.get("coverage_inputs", list(range(2 * N))), int)
            if self._cov_dims.size == 0 or np.any(self._cov_dims < 0) or np.any(self._cov_dims >= 2 * N):
                raise ModelError(f"structured GP coverage_inputs must index [q; q̇] (0..{2 * N - 1}), "
                                 f"got {self._cov_dims.tolist()}")
            Zc = self._Zb[:, self._cov_dims] / COVERAGE_LENGTH
            n2 = np.sum(Zc * Zc, 1)
            Kc = np.exp(-0.5 * np.maximum(n2[:, None] + n2[None] - 2 * Zc @ Zc.T, 0.0))
            Kc[np.diag_indices_from(Kc)] += COVERAGE_NOISE_RATIO
            self._Zc, self._nc, self._Lc = Zc, n2, np.linalg.cholesky(Kc)
        # A_cj(q) = k_A,c(q) · W[c, j];  b_c = ȳ_c + s_y,c σ_b² exp(...) · α_c
        self._W = (self.alpha[:, None, :] * self._At.T[None, :, :]) \
            * (s["y_scale"][:, None, None] * h["sa2"][:, :, None] / s["a_scale"][None, :, None])  # (C, N, M)
        self._wb = self.alpha * (s["y_scale"] * h["sb2"])[:, None]
        self._wg = self.alpha * (s["y_scale"] * h["sg2"])[:, None]
        # ``structured-iv``: a channel whose GP remainder does not beat the 2SLS basis alone on
        # held-out data keeps the basis only (training.train; docs/gp.md#instrumental-variables).
        self.gp_remainder = np.asarray(self.metadata.get("gp_remainder", [True] * C), bool).reshape(C)
        keep = self.gp_remainder.astype(float)
        self._W = self._W * keep[:, None, None]
        self._wb, self._wg = self._wb * keep[:, None], self._wg * keep[:, None]
        self._y_mean = s["y_mean"] * keep
        self.parametric = None
        if self.metadata.get("parametric"):
            from .instrumental import ParametricPart

            part = self.metadata["parametric"]
            if part.get("kind") == "inertial":  # inertial-iv (docs/gp.md#inertial-basis)
                from .inertial import InertialPart

                self.parametric = InertialPart.from_json(part)
            else:
                self.parametric = ParametricPart.from_json(part)
        self.set_active(self.metadata.get("active_channels", [True] * C))

    # ----------------------------------------------------------------- kernels
    def kernel_matrix(self, c: int) -> np.ndarray:
        """``K_c`` on the training queries (noise and jitter on the diagonal), standardised.

        Parameters
        ----------
        c : int
            Channel.
        """
        Eb, Ea, Eg = self._train_exp(c)
        P = (self._At * self.hyper["sa2"][c]) @ self._At.T
        K = self.hyper["sb2"][c] * Eb + P * Ea + self.hyper["sg2"][c] * Eg
        K[np.diag_indices_from(K)] += self.hyper["sn2"][c] + JITTER
        return K

    def _train_exp(self, c):
        out = []
        for Z in (self._Zbl[c], self._Zql[c], self._Zgl[c]):
            d = np.sum(Z * Z, 1)[:, None] + np.sum(Z * Z, 1)[None] - 2 * Z @ Z.T
            out.append(np.exp(-0.5 * np.maximum(d, 0)))
        return tuple(out)

    def _query_exp(self, q, v):
        s, h, N = self.scaling, self.hyper, self.N
        z = (np.concatenate([q, v]) - s["x_mean"]) / s["x_scale"]
        zb = z[None, :] / h["lb"]                     # (C, 2N)
        zq = z[None, :N] / h["la"]
        zg = z[None, :N] / h["lg"]
        db = self._nb - 2.0 * np.einsum("cmd,cd->cm", self._Zbl, zb) + np.sum(zb * zb, 1)[:, None]
        dq = self._nq - 2.0 * np.einsum("cmd,cd->cm", self._Zql, zq) + np.sum(zq * zq, 1)[:, None]
        dg = self._ng - 2.0 * np.einsum("cmd,cd->cm", self._Zgl, zg) + np.sum(zg * zg, 1)[:, None]
        return (np.exp(-0.5 * np.maximum(db, 0.0)), np.exp(-0.5 * np.maximum(dq, 0.0)),
                np.exp(-0.5 * np.maximum(dg, 0.0)))

    # ----------------------------------------------------------------- prediction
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

    def terms(self, q, v):
        """``(A(q), b(q, q̇))``: ``A`` (N × N, row = channel), ``b`` (N,), raw units.

        Parameters
        ----------
        q, v : (N,) array_like
            Plant positions and velocities.
        """
        Eb, Ea, Eg = self._query_exp(np.asarray(q, float), np.asarray(v, float))
        b = self._y_mean + np.einsum("cm,cm->c", Eb, self._wb) + np.einsum("cm,cm->c", Eg, self._wg)
        A = np.einsum("cm,cjm->cj", Ea, self._W)
        if self.parametric is not None:
            A_p, h_p = self.parametric.terms(q, v)
            A, b = A + A_p, b + h_p
        return A * self._mask[:, None], b * self._mask

    def mean(self, x) -> np.ndarray:
        """``μ(x) = b(q, q̇) + A(q) q̈`` (C,), raw units.

        Parameters
        ----------
        x : (3N,) array_like
            ``[q; q̇; q̈]`` (plant coordinates).
        """
        x = np.asarray(x, float)
        N = self.N
        A, b = self.terms(x[:N], x[N:2 * N])
        return b + A @ x[2 * N:]

    def mean_and_variance(self, x, include_noise: bool = False):
        """``(μ(x), Σ̃(x))``: the mean (raw units) and the normalised variance in ``[0, 1]``.

        ``Σ̃ = (k(x, x) − k_*ᵀ K⁻¹ k_*) / k(x, x)``, the latent posterior variance over the
        prior variance at ``x`` (with ``include_noise`` both get ``+ ϑ²``). With
        ``metadata["variance_kind"] == "coverage"`` (``structured-iv``) every channel reports
        ``Σ̃ = 1 − k_cᵀ (K_c + ε I)⁻¹ k_c`` with ``k_c`` a unit-length RBF on the standardised
        ``[q; q̇]`` less the cyclic positions (``metadata["coverage_inputs"]``) and
        ``ε =`` :data:`COVERAGE_NOISE_RATIO`: the distance to the training
        data in units of the data's spread (0 on the data, 1 far from it), also when the GP
        part is weak beside the noise and its own posterior stays near 1 (docs/gp.md#variance). An inactive
        channel (its correction not used, :meth:`set_active`) reports 0: the model there is
        the nominal one, which carries no GP uncertainty.

        Parameters
        ----------
        x : (3N,) array_like
            ``[q; q̇; q̈]`` (plant coordinates).
        include_noise : bool
            Variance of a new measurement instead of the latent function's.
        """
        x = np.asarray(x, float)
        N, h = self.N, self.hyper
        Eb, Ea, Eg = self._query_exp(x[:N], x[N:2 * N])
        at = x[2 * N:] / self.scaling["a_scale"]
        b = self._y_mean + np.einsum("cm,cm->c", Eb, self._wb) + np.einsum("cm,cm->c", Eg, self._wg)
        A = np.einsum("cm,cjm->cj", Ea, self._W)
        if self.parametric is not None:
            A_p, h_p = self.parametric.terms(x[:N], x[N:2 * N])
            A, b = A + A_p, b + h_p
        mu = (b + A @ x[2 * N:]) * self._mask
        var = np.empty(self.C)
        for c in range(self.C):
            w = h["sa2"][c] * at
            kstar = h["sb2"][c] * Eb[c] + (self._At @ w) * Ea[c] + h["sg2"][c] * Eg[c]
            kxx = h["sb2"][c] + h["sg2"][c] + float(w @ at)
            u = solve_triangular(self._L[c], kstar, lower=True, check_finite=False)
            post = max(kxx - float(u @ u), 0.0)
            if include_noise:
                post, kxx = post + h["sn2"][c], kxx + h["sn2"][c]
            var[c] = post / kxx
        if self._Lc is not None:
            u = solve_triangular(self._Lc, self.coverage_kernel(x), lower=True, check_finite=False)
            var[:] = min(max(1.0 - float(u @ u), 0.0), 1.0)
        return mu, var * self._mask

    def coverage_kernel(self, x) -> np.ndarray:
        """``k_c(x)`` (M,): the unit RBF of the ``coverage`` variance between the standardised
        ``[q; q̇]`` of ``x`` and of the data, on the ``coverage_inputs`` (docs/gp.md#variance).

        Parameters
        ----------
        x : (3N,) array_like
            ``[q; q̇; q̈]`` (plant coordinates; ``q̈`` unused).
        """
        N = self.N
        z = (np.asarray(x, float)[:2 * N] - self.scaling["x_mean"]) / self.scaling["x_scale"]
        z = z[self._cov_dims] / COVERAGE_LENGTH
        return np.exp(-0.5 * np.maximum(self._nc - 2.0 * self._Zc @ z + z @ z, 0.0))

    def variance_bound(self, include_noise: bool = False) -> np.ndarray:
        """The largest normalised variance: 1 per channel.

        Parameters
        ----------
        include_noise : bool
            Unused (the normalised variance is bounded by 1 either way).
        """
        return np.ones(self.C)

    def predict_batch(self, X, return_variance: bool = False, all_channels: bool = True):
        """Means (and normalised variances) at many queries (rows of ``X``).

        Parameters
        ----------
        X : (T, 3N) array_like
            Queries.
        return_variance : bool
            Also return ``Σ̃`` (T, C).
        all_channels : bool
            Ignore the active flags (held-out errors of every channel).
        """
        mask = self._mask
        if all_channels:
            self._mask = np.ones(self.C)
        try:
            X = np.asarray(X, float)
            if not return_variance:
                return np.array([self.mean(x) for x in X])
            out = [self.mean_and_variance(x) for x in X]
            return np.array([o[0] for o in out]), np.array([o[1] for o in out])
        finally:
            self._mask = mask

    @property
    def output_names(self) -> list:
        """Names of the channels (``H^e[joint]``)."""
        return list(self.metadata.get("output_names", [f"H^e[{c}]" for c in range(self.C)]))

    # ----------------------------------------------------------------- files
    def save(self, path) -> Path:
        """Write the model as ``.npz`` (arrays, JSON metadata; no pickles).

        Parameters
        ----------
        path : str or pathlib.Path
            Output file.
        """
        path = Path(path)
        meta = dict(self.metadata, kind=self.kind, format_version=STRUCTURED_FORMAT)
        try:
            from ..io import write_npz  # atomic: a temporary name in the folder, renamed

            path.parent.mkdir(parents=True, exist_ok=True)
            write_npz(path, dict(X=self.X, Y=self.Y, **{f"h_{k}": v for k, v in self.hyper.items()},
                                 **{f"s_{k}": v for k, v in self.scaling.items()}, alpha=self.alpha,
                                 metadata=np.array(json.dumps(meta, sort_keys=True, default=str))))
        except OSError as exc:
            raise ConfigurationError(f"cannot write GP model '{path}': {exc.strerror or exc}") from None
        return path

    @classmethod
    def load(cls, path, platform: Optional[str] = None, nominal: Optional[str] = None) -> "StructuredGp":
        """Read a model written by :meth:`save` and check it (``α`` reproduced, metadata).

        Parameters
        ----------
        path : str or pathlib.Path
            The file.
        platform, nominal : str, optional
            Required ``platform`` and ``nominal`` of the file.

        Raises
        ------
        ModelFileError
            Missing, corrupted or foreign file.
        """
        path = Path(path)
        if not path.is_file():
            raise ModelFileError(f"GP model file '{path}' does not exist")
        try:
            with np.load(path, allow_pickle=False) as d:
                arrays = {k: np.array(d[k]) for k in d.files}
            meta = json.loads(str(arrays["metadata"]))
            hyper = {k: arrays[f"h_{k}"] for k in HYPER_KEYS}
            scaling = {k: arrays[f"s_{k}"] for k in ("x_mean", "x_scale", "a_scale", "y_mean", "y_scale")}
            X, Y, alpha = arrays["X"], arrays["Y"], arrays["alpha"]
        except (OSError, ValueError, KeyError, zipfile.BadZipFile, EOFError) as exc:
            raise ModelFileError(f"GP model file '{path}' is corrupted or not a structured GP ({exc})") from None
        if meta.get("kind") != cls.kind or int(meta.get("format_version", -1)) != STRUCTURED_FORMAT:
            raise ModelFileError(f"GP model file '{path}' is not a structured GP of format {STRUCTURED_FORMAT}")
        for key, want in (("platform", platform), ("nominal", nominal)):
            if want is not None and meta.get(key) != want:
                raise ModelFileError(f"GP model file '{path}' has {key} '{meta.get(key)}', not '{want}'")
        try:
            model = cls(X, Y, hyper, scaling, meta)
        except ModelError as exc:
            raise ModelFileError(f"GP model file '{path}' is corrupted: {exc}") from None
        if not np.allclose(model.alpha, alpha, rtol=1e-6, atol=1e-9 * max(1.0, np.abs(alpha).max())):
            raise ModelFileError(f"GP model file '{path}' is corrupted: its weights do not solve K α = y")
        return model

    def hyperparameters(self) -> list:
        """Per channel: the kernel's hyperparameters (standardised units)."""
        return [{k: v[c].tolist() for k, v in self.hyper.items()} for c in range(self.C)]


# ----------------------------------------------------------------------------- fit

def _unpack(theta, N, cols):
    nb, k = 2 * N, len(cols)
    i = 0
    lg = np.exp(theta[i:i + N]); i += N
    sg2 = np.exp(theta[i]); i += 1
    lb = np.exp(theta[i:i + nb]); i += nb
    sb2 = np.exp(theta[i]); i += 1
    la = np.exp(theta[i:i + N]); i += N
    sa = np.zeros(N)
    sa[cols] = np.exp(theta[i:i + k]); i += k
    sn2 = np.exp(theta[i])
    return lg, sg2, lb, sb2, la, sa, sn2


def _nll_and_grad(theta, Db2, At, y, cols, N):
    """Negative log marginal likelihood and its gradient in the log hyperparameters."""
    nb = 2 * N
    Dq2 = Db2[:N]
    lg, sg2, lb, sb2, la, sa, sn2 = _unpack(theta, N, cols)
    Eg = np.exp(-0.5 * np.tensordot(1.0 / lg ** 2, Dq2, axes=(0, 0)))
    Eb = np.exp(-0.5 * np.tensordot(1.0 / lb ** 2, Db2, axes=(0, 0)))
    Ea = np.exp(-0.5 * np.tensordot(1.0 / la ** 2, Dq2, axes=(0, 0)))
    P = (At * sa) @ At.T
    Kg, Kb, KA = sg2 * Eg, sb2 * Eb, P * Ea
    K = Kg + Kb + KA
    K[np.diag_indices_from(K)] += sn2 + JITTER
    try:
        L = np.linalg.cholesky(K)
    except np.linalg.LinAlgError:
        return 1e25, np.zeros_like(theta)
    alpha = cho_solve((L, True), y)
    nll = 0.5 * y @ alpha + np.sum(np.log(np.diag(L))) + 0.5 * len(y) * np.log(2 * np.pi)
    W = np.outer(alpha, alpha) - cho_solve((L, True), np.eye(len(y)))
    g = np.empty_like(theta)
    i = 0
    for d in range(N):
        g[i] = -0.5 * np.sum(W * Kg * Dq2[d]) / lg[d] ** 2; i += 1
    g[i] = -0.5 * np.sum(W * Kg); i += 1
    for d in range(nb):
        g[i] = -0.5 * np.sum(W * Kb * Db2[d]) / lb[d] ** 2; i += 1
    g[i] = -0.5 * np.sum(W * Kb); i += 1
    for d in range(N):
        g[i] = -0.5 * np.sum(W * KA * Dq2[d]) / la[d] ** 2; i += 1
    for j in cols:
        g[i] = -0.5 * sa[j] * np.sum(W * np.outer(At[:, j], At[:, j]) * Ea); i += 1
    g[i] = -0.5 * sn2 * np.trace(W)
    return nll, g


def fit_structured(X, Y, actuated, metadata: Optional[dict] = None, restarts: int = 0, seed: int = 0,
                   max_iterations: int = 150, acceleration_terms: bool = True,
                   min_length: float = 0.05, center: bool = True) -> StructuredGp:
    """Fit the structured GP of every channel by maximum marginal likelihood.

    Parameters
    ----------
    X : (M, 3N) array_like
        Training queries ``[q; q̇; q̈]`` (plant coordinates).
    Y : (M, N) array_like
        Targets ``H^e``.
    actuated : sequence of bool
        Actuated flags (plant order): unactuated channels get no ``A`` on unactuated columns.
    metadata : dict, optional
        Saved with the model.
    restarts : int
        Extra random starts of the optimiser per channel.
    seed : int
        Seed of the restarts.
    max_iterations : int
        L-BFGS-B iterations per start.
    acceleration_terms : bool
        Learn ``A(q)``; without, every ``σ_A = 0`` and the GP is ``b(q, q̇)`` alone (the
        ``structured-iv`` formulation, whose ``A`` comes from 2SLS,
        :mod:`eic_drake.gp.instrumental`). A ``parametric`` entry of ``metadata`` is that
        part (added to the model's terms).
    min_length : float
        Lower bound of every length scale (standardised units).
    center : bool
        Subtract the targets' sample mean (the GP's constant mean ``ȳ``). ``structured-iv``
        fits its remainder with ``center=False``: the 2SLS basis carries the constant term, so
        the remainder's prior mean is 0 (Rasmussen & Williams §2.7); its sample mean on the
        training points put a lean offset of 0.2–0.9 1/s² into ``S^n2``'s pendulum row
        (docs/gp.md#instrumental-variables).

    Returns
    -------
    StructuredGp
    """
    X = np.asarray(X, float)
    Y = np.asarray(Y, float)
    M, C = Y.shape
    N = C
    act = np.asarray(actuated, bool)
    if act.shape != (N,) or X.shape != (M, 3 * N):
        raise ConfigurationError(f"structured GP needs X (M, 3N), Y (M, N) and N actuated flags, got "
                                 f"{X.shape}, {Y.shape}, {act.shape}")
    start = time.perf_counter()
    xm, xs = X[:, :2 * N].mean(0), X[:, :2 * N].std(0)
    xs = np.where(xs > 1e-9, xs, 1.0)
    a_scale = np.sqrt(np.mean(X[:, 2 * N:] ** 2, 0))
    a_scale = np.where(a_scale > 1e-9, a_scale, 1.0)
    ym = Y.mean(0) if center else np.zeros(C)
    ysd = np.sqrt(np.mean((Y - ym) ** 2, 0))
    ysd = np.where(ysd > 1e-12, ysd, 1.0)
    Zb = (X[:, :2 * N] - xm) / xs
    At = X[:, 2 * N:] / a_scale
    Db2 = (Zb.T[:, :, None] - Zb.T[:, None, :]) ** 2          # (2N, M, M)
    rng = np.random.default_rng([int(seed), 977])
    nb = 2 * N
    hyper = {"lg": np.empty((C, N)), "sg2": np.empty(C), "lb": np.empty((C, nb)), "sb2": np.empty(C),
             "la": np.empty((C, N)), "sa2": np.zeros((C, N)), "sn2": np.empty(C)}
    nll_out = []
    for c in range(C):
        cols = (list(range(N)) if act[c] else [j for j in range(N) if act[j]]) if acceleration_terms else []
        y = (Y[:, c] - ym[c]) / ysd[c]
        k = len(cols)
        ll = np.log(float(min_length))
        lo = np.r_[np.full(N, ll), np.log(1e-6), np.full(nb, ll), np.log(1e-4),
                   np.full(N, ll), np.full(k, np.log(1e-6)), np.log(1e-6)]
        hi = np.r_[np.full(N, np.log(200.0)), np.log(50.0), np.full(nb, np.log(200.0)), np.log(50.0),
                   np.full(N, np.log(200.0)), np.full(k, np.log(50.0)), np.log(2.0)]
        best = None
        for r in range(1 + int(restarts)):
            if r == 0:
                x0 = np.r_[np.full(N, np.log(3.0)), np.log(0.3), np.full(nb, np.log(2.0)), np.log(0.2),
                           np.full(N, np.log(3.0)), np.full(k, np.log(0.3)), np.log(0.05)]
            else:
                x0 = rng.uniform(lo + 0.3 * (hi - lo), lo + 0.7 * (hi - lo))
            res = minimize(_nll_and_grad, x0, args=(Db2, At, y, cols, N), jac=True, method="L-BFGS-B",
                           bounds=list(zip(lo, hi)), options={"maxiter": int(max_iterations)})
            if best is None or res.fun < best.fun:
                best = res
        lg, sg2, lb, sb2, la, sa, sn2 = _unpack(best.x, N, cols)
        hyper["lg"][c], hyper["sg2"][c], hyper["lb"][c], hyper["sb2"][c] = lg, sg2, lb, sb2
        hyper["la"][c], hyper["sa2"][c], hyper["sn2"][c] = la, sa, sn2
        nll_out.append(float(best.fun))
    meta = dict(metadata or {}, fit_seconds=time.perf_counter() - start, neg_log_marginal_likelihood=nll_out)
    meta.setdefault("formulation", "structured")
    scaling = {"x_mean": xm, "x_scale": xs, "a_scale": a_scale, "y_mean": ym, "y_scale": ysd}
    return StructuredGp(X, Y, hyper, scaling, meta)


# ----------------------------------------------------------------------------- model

class StructuredDynamics(DynamicsModel):
    """``D̂ = D̄ + A(q)``, ``Ĥ = H̄ + b(q, q̇)``: a base model corrected by a :class:`StructuredGp`.

    The correction does not depend on the measured acceleration (``uses_acceleration`` is
    false): the EIC-family law applies ``D̂`` to its commanded acceleration ``q̈*``. ``D̂``
    need not be symmetric (its rows are learned separately).

    Parameters
    ----------
    base : DynamicsModel
        The nominal model (coordinates and input map are kept).
    gp : StructuredGp
        The learned residual (plant coordinates).
    name : str
        Label of the model.
    """

    uses_acceleration = False

    def __init__(self, base: DynamicsModel, gp: StructuredGp, name: str = "gp (structured)"):
        super().__init__(base.coordinates, base.actuator, name)
        self.base = base
        self.residual = gp

    def plant_dynamics(self, q_p, v_p, vdot_p=None):
        D_p, H_p = self.base.plant_dynamics(q_p, v_p)
        A, b = self.residual.terms(q_p, v_p)
        return D_p + A, H_p + b
