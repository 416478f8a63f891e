"""Gaussian-process regression of the model residual (docs/gp.md; paper 000 section 3.1).

One GP per output channel ``i`` (one per generalized coordinate), all on the same input
``x = [q; q̇; q̈]`` (plant coordinates), with the kernel

    k_i(x, x') = σ_f,i² exp(−½ (z − z')ᵀ W_i (z − z')) + ϑ_i² δ,   z = (x − x̄) / s,

an ARD squared exponential on standardised inputs ``z`` (``x̄``, ``s``: the training mean and
standard deviation per input, the "input scaling inside the model") plus white noise.
Targets are standardised per channel the same way (``ȳ_i``, ``s_y,i``). The hyperparameters
``Θ_i = {W_i = diag(ℓ_i)⁻², σ_f,i, ϑ_i}`` maximise the marginal likelihood (paper eq. 9):
scikit-learn's ``GaussianProcessRegressor`` with ``ConstantKernel * RBF(ℓ) + WhiteKernel``
does the fit (:mod:`eic_drake.gp.fit`).

Prediction (paper eq. 11) never calls scikit-learn: with ``α_i = K_i⁻¹ y_i`` and the Cholesky
factor ``K_i = L_i L_iᵀ`` precomputed,

    μ_i(x) = ȳ_i + s_y,i k_iᵀ α_i,      Σ_i(x) = s_y,i² (σ_f,i² + ϑ_i² − ‖L_i⁻¹ k_i‖²),

``k_i = σ_f,i² exp(−½ d_i²)``, ``d_i² = Σ_j ((z_j − Z_nj) / ℓ_ij)²`` over the training inputs
``Z``. ``Σ`` is the predictive variance of a new *measurement* (it includes the noise
``ϑ²``), as scikit-learn's ``predict(return_std=True)`` and the paper's bound (eq. 19)
``Σ ≤ σ_f² + ϑ²``. ``L_i`` and ``α_i`` are those of scikit-learn's fit (which adds 1e-10
to the diagonal), so both predictions agree to rounding.

Speed. The BEM evaluates the mean at two or three candidate ``q_u`` per control step with
all other inputs fixed. :meth:`GpResidual.mean` keeps the per-input squared distances of
its last query (``(C, d, N)``) and recomputes only the input columns that changed, so a
candidate costs one column instead of ``d`` (a full recompute is forced every 8
incremental updates to bound rounding drift); it also remembers the kernel vector of the
last fully computed query (the measured state, which the GpEstimator and the controller's
final model evaluation both ask for). :meth:`GpResidual.partial` exposes the same
split explicitly. The cache only memoises: every result equals the full computation to
rounding, whatever the order of calls.

Files. :meth:`GpResidual.save` writes an ``.npz`` of plain arrays (training inputs and
targets, scalings, hyperparameters, ``α``) and a JSON metadata string (platform, nominal
model, input and output names, seed, N, ...); no pickles. :meth:`GpResidual.load`
recomputes ``K`` and ``L`` from the hyperparameters, checks the stored ``α`` against them
(the backward error of ``K α = y``) and the metadata, and raises :class:`~eic_drake.errors.ModelFileError` naming the
problem for a missing, corrupted or foreign file.
"""

from __future__ import annotations

import json
import zipfile
from pathlib import Path
from typing import Optional, Sequence

import numpy as np
from scipy.linalg import cho_solve
from scipy.linalg.blas import dtrsv

from ..errors import ConfigurationError, ModelError, ModelFileError

#: Version of the ``.npz`` layout written by :meth:`GpResidual.save`.
FORMAT_VERSION = 1
#: The diagonal jitter scikit-learn adds (``GaussianProcessRegressor(alpha=...)``).
JITTER = 1e-10
_FULL_EVERY = 8


class GpResidual:
    """Independent per-channel GPs on a shared input, fast numpy prediction.

    Implements the :class:`~eic_drake.dynamics.ResidualModel` protocol (:meth:`mean`), so
    ``CorrectedDynamics(nominal, gp)`` is the GP-enhanced model ``H^gp = H̄ + μ``.

    Parameters
    ----------
    X : (N, d) array_like
        Training inputs (raw units), the used entries ``x[input_dims]`` of each query.
    Y : (N, C) array_like
        Training targets (raw units).
    length_scales : (C, d) array_like
        ARD length scales ``ℓ`` on the standardised inputs.
    signal_variance, noise_variance : (C,) array_like
        ``σ_f²`` and ``ϑ²`` on the standardised targets.
    x_mean, x_scale : (d,) array_like
        Input standardisation.
    y_mean, y_scale : (C,) array_like
        Target standardisation.
    metadata : dict, optional
        Free-form description (platform, nominal model, names, seed, ...), saved as JSON.
    factor : tuple, optional
        ``(L, alpha)`` (``(C, N, N)``, ``(C, N)``) to use instead of recomputing them
        (the fitter passes scikit-learn's); ``(None, alpha)`` recomputes only ``L``.
    input_dims : (d,) array_like of int, optional
        Which entries of a query ``x`` (size ``input_size``) the GP uses (default all).
    input_size : int, optional
        Size of a query ``x`` (default ``d``).

    Raises
    ------
    ModelError
        If shapes disagree, values are not finite or positive, or a kernel matrix is not
        positive definite.
    """

    def __init__(self, X, Y, length_scales, signal_variance, noise_variance, x_mean, x_scale,
                 y_mean, y_scale, metadata: Optional[dict] = None, factor=None, input_dims=None,
                 input_size: Optional[int] = None):
        X = np.ascontiguousarray(X, float)
        Y = np.asarray(Y, float)
        if X.ndim != 2 or Y.ndim != 2 or X.shape[0] != Y.shape[0] or X.shape[0] < 2:
            raise ModelError(f"GP training data must be X (N, d) and Y (N, C) with N >= 2, "
                             f"got {X.shape} and {Y.shape}")
        N, d = X.shape
        C = Y.shape[1]
        ls = np.asarray(length_scales, float).reshape(C, d)
        sf2 = np.asarray(signal_variance, float).reshape(C)
        sn2 = np.asarray(noise_variance, float).reshape(C)
        xm = np.asarray(x_mean, float).reshape(d)
        xs = np.asarray(x_scale, float).reshape(d)
        ym = np.asarray(y_mean, float).reshape(C)
        ys = np.asarray(y_scale, float).reshape(C)
        for name, a in (("X", X), ("Y", Y), ("length_scales", ls), ("signal_variance", sf2),
                        ("noise_variance", sn2), ("x_mean", xm), ("x_scale", xs), ("y_mean", ym),
                        ("y_scale", ys)):
            if not np.all(np.isfinite(a)):
                raise ModelError(f"GP {name} is not finite")
        for name, a in (("length_scales", ls), ("signal_variance", sf2), ("x_scale", xs), ("y_scale", ys)):
            if np.any(a <= 0):
                raise ModelError(f"GP {name} must be positive")
        if np.any(sn2 < 0):
            raise ModelError("GP noise_variance must be >= 0")
        D = d if input_size is None else int(input_size)
        dims = np.arange(d) if input_dims is None else np.asarray(input_dims, int).reshape(-1)
        if dims.shape != (d,) or np.any(dims < 0) or np.any(dims >= D) or len(set(dims.tolist())) != d:
            raise ModelError(f"GP input_dims must be {d} distinct indices into a query of size {D}, "
                             f"got {np.asarray(input_dims).tolist()}")
        self.input_dims = dims
        self.input_size = D
        self._select = not (D == d and np.array_equal(dims, np.arange(d)))
        self.X, self.Y = X, Y
        self.N, self.d, self.C = N, d, C
        self.length_scales, self.signal_variance, self.noise_variance = ls, sf2, sn2
        self.x_mean, self.x_scale, self.y_mean, self.y_scale = xm, xs, ym, ys
        self.metadata = dict(metadata or {})
        Z = (X - xm) / xs
        self._Z = Z
        #: Training inputs scaled per channel, ``Z / ℓ_i`` (C, N, d), and transposed (C, d, N)
        #: for the per-query distances (a reduction over the middle axis is 2x faster).
        self._Zl = np.ascontiguousarray(Z[None, :, :] / ls[:, None, :])
        self._ZlT = np.ascontiguousarray(self._Zl.transpose(0, 2, 1))
        self._inv_scale = 1.0 / (xs[None, :] * ls)          # x -> z / ℓ, per channel (C, d)
        self._offset = xm[None, :] * self._inv_scale        # (C, d)
        if factor is None:
            L, alpha = self._factor()
        elif factor[0] is None:
            L, _ = self._factor(solve=False)
            alpha = np.asarray(factor[1], float).reshape(C, N)
        else:
            L = np.asarray(factor[0], float).reshape(C, N, N)
            alpha = np.asarray(factor[1], float).reshape(C, N)
        self._L = [np.asfortranarray(L[c]) for c in range(C)]
        self.alpha = np.ascontiguousarray(alpha)
        self._alpha_raw = self.alpha * (sf2 * ys)[:, None]  # so that μ = ȳ + exp(−½d²)·α̃
        self.set_active(self.metadata.get("active_channels", [True] * C))
        self._prior_var = sf2 + sn2
        self._sf4 = sf2 * sf2
        self._cache_z = None
        self._cache_P = None
        self._cache_S = None
        self._cache_E = None
        self._cache_updates = 0
        self._full_z = None
        self._full_E = None

    # ----------------------------------------------------------------- construction
    def kernel_matrix(self, c: int) -> np.ndarray:
        """``K_c`` on the training inputs (with noise and jitter), standardised units.

        Parameters
        ----------
        c : int
            Output channel.
        """
        D = self._Zl[c][:, None, :] - self._Zl[c][None, :, :]
        K = self.signal_variance[c] * np.exp(-0.5 * np.einsum("ijk,ijk->ij", D, D))
        K[np.diag_indices_from(K)] += self.noise_variance[c] + JITTER
        return K

    def _factor(self, solve: bool = True):
        Ys = (self.Y - self.y_mean) / self.y_scale
        L = np.empty((self.C, self.N, self.N))
        alpha = np.empty((self.C, self.N))
        for c in range(self.C):
            try:
                L[c] = np.linalg.cholesky(self.kernel_matrix(c))
            except np.linalg.LinAlgError:
                raise ModelError(f"GP channel {c}: kernel matrix is not positive definite") from None
            if solve:
                alpha[c] = cho_solve((L[c], True), Ys[:, c])
        return L, alpha

    def weight_residual(self) -> float:
        """Largest relative backward error ``‖K α − y‖ / (‖K‖ ‖α‖ + ‖y‖)`` over channels.

        About 1e-16–1e-12 for a consistent model even when ``K`` is ill-conditioned; a
        corrupted array (``X``, ``Y``, a hyperparameter or ``α``) makes it large.
        """
        Ys = (self.Y - self.y_mean) / self.y_scale
        worst = 0.0
        for c in range(self.C):
            K = self.kernel_matrix(c)
            r = K @ self.alpha[c] - Ys[:, c]
            scale = np.linalg.norm(K, 2) * np.linalg.norm(self.alpha[c]) + np.linalg.norm(Ys[:, c])
            worst = max(worst, float(np.linalg.norm(r) / scale))
        return worst

    def set_active(self, active):
        """Use the mean of the channels where ``active`` is true; the others predict 0.

        An inactive channel keeps its variance (the uncertainty of that residual is still
        what the GP says). Stored in ``metadata["active_channels"]``.

        Parameters
        ----------
        active : (C,) array_like of bool
            One flag per output channel.
        """
        mask = np.asarray(active, bool).reshape(-1)
        if mask.shape != (self.C,):
            raise ModelError(f"active needs {self.C} flags, got {mask.tolist()}")
        self.active = mask
        self.metadata["active_channels"] = [bool(a) for a in mask]
        self._alpha_scaled = self._alpha_raw * mask[:, None]
        self._y_mean_active = self.y_mean * mask

    # ----------------------------------------------------------------- names
    @property
    def input_names(self) -> list:
        """Names of the entries of a query ``x`` (size ``input_size``)."""
        return list(self.metadata.get("input_names", [f"x{j}" for j in range(self.input_size)]))

    @property
    def used_input_names(self) -> list:
        """Names of the entries the GP uses, ``x[input_dims]``."""
        names = self.input_names
        return [names[j] for j in self.input_dims]

    @property
    def output_names(self) -> list:
        return list(self.metadata.get("output_names", [f"y{c}" for c in range(self.C)]))

    # ----------------------------------------------------------------- prediction
    def _used(self, x):
        x = np.asarray(x, float)
        if x.shape != (self.input_size,):
            raise ModelError(f"GP input must have {self.input_size} entries "
                             f"({', '.join(self.input_names)}), got shape {x.shape}")
        return x[self.input_dims] if self._select else x

    def _exp_terms(self, z):
        """``exp(−½ d²)`` (C, N) at used inputs ``z``, reusing the unchanged columns of the last query."""
        zl = z[None, :] * self._inv_scale - self._offset            # (C, d)
        z0 = self._cache_z
        if z0 is not None:
            changed = np.flatnonzero(zl[0] != z0[0])
            if changed.size == 0:
                return self._cache_E
            # The controller's model and the GpEstimator query the same measured x once
            # per step, with the BEM's candidates in between: remember the last full query.
            if self._full_z is not None and np.array_equal(zl[0], self._full_z):
                return self._full_E
            if changed.size <= 2 and self._cache_updates < _FULL_EVERY:
                P, S = self._cache_P, self._cache_S
                for j in changed:
                    col = self._ZlT[:, j, :] - zl[:, j:j + 1]
                    col *= col
                    S += col - P[:, j, :]
                    P[:, j, :] = col
                self._cache_updates += 1
                self._cache_z = zl
                E = np.exp(-0.5 * S)
                self._cache_E = E
                return E
        diff = self._ZlT - zl[:, :, None]
        diff *= diff
        S = diff.sum(axis=1)
        self._cache_P, self._cache_S = diff, S.copy()
        self._cache_updates = 0
        self._cache_z = zl
        E = np.exp(-0.5 * S)
        self._cache_E = E
        self._full_z, self._full_E = zl[0].copy(), E
        return E

    def mean(self, x) -> np.ndarray:
        """Predicted residual ``μ(x)`` (C,), raw units; ``x = [q; q̇; q̈]`` plant coordinates.

        Parameters
        ----------
        x : (input_size,) array_like
            Query ``[q; q̇; q̈]`` (plant coordinates, raw units).
        """
        E = self._exp_terms(self._used(x))
        return self._y_mean_active + np.einsum("cn,cn->c", E, self._alpha_scaled)

    def mean_and_variance(self, x, include_noise: bool = False):
        """``(μ(x), Σ(x))`` (each (C,)), raw units.

        ``Σ`` is the variance of the latent function (``σ_f² − kᵀK⁻¹k``) by default, or of
        a new measurement (``+ ϑ²``, scikit-learn's ``predict`` with a ``WhiteKernel``)
        with ``include_noise``.

        Parameters
        ----------
        x : (input_size,) array_like
            Query ``[q; q̇; q̈]`` (plant coordinates, raw units).
        include_noise : bool
            Variance of a new measurement (``+ ϑ²``) instead of the latent function's.
        """
        E = self._exp_terms(self._used(x))
        mu = self._y_mean_active + np.einsum("cn,cn->c", E, self._alpha_scaled)
        var = self._prior_var - self._sf4 * np.array([_sumsq(dtrsv(L, e, lower=1)) for L, e in zip(self._L, E)])
        if not include_noise:
            var -= self.noise_variance
        return mu, np.maximum(var, 0.0) * self.y_scale ** 2

    def variance(self, x, include_noise: bool = False) -> np.ndarray:
        """``Σ(x)`` (C,), raw units (see :meth:`mean_and_variance`).

        Parameters
        ----------
        x : (input_size,) array_like
            Query ``[q; q̇; q̈]`` (plant coordinates, raw units).
        include_noise : bool
            Variance of a new measurement (``+ ϑ²``) instead of the latent function's.
        """
        return self.mean_and_variance(x, include_noise)[1]

    def partial(self, x, free_dims: Sequence[int]):
        """A fast evaluator of ``μ`` along the query entries ``free_dims``, the others fixed at ``x``.

        Returns a function ``f(values) -> μ`` where ``values`` replaces ``x[free_dims]``;
        the squared distances over the fixed inputs are summed once here. Entries the GP
        does not use are accepted and ignored.

        Parameters
        ----------
        x : (input_size,) array_like
            Query ``[q; q̇; q̈]`` (plant coordinates, raw units).
        free_dims : sequence of int
            Entries of ``x`` that ``f`` varies.
        """
        x = np.asarray(x, float).copy()
        self._used(x)
        free = np.asarray(free_dims, int).reshape(-1)
        if free.size and (free.min() < 0 or free.max() >= self.input_size):
            raise ModelError(f"free_dims must be query indices in [0, {self.input_size}), got {free.tolist()}")
        pos = {int(j): k for k, j in enumerate(self.input_dims)}
        keep = [k for k, j in enumerate(free.tolist()) if j in pos]
        free_used = np.array([pos[int(free[k])] for k in keep], int)
        fixed = np.setdiff1d(np.arange(self.d), free_used)
        z = x[self.input_dims]
        zl = z[None, :] * self._inv_scale - self._offset
        diff = self._Zl[:, :, fixed] - zl[:, None, fixed]
        base = np.einsum("cnk,cnk->cn", diff, diff)
        Zf = np.ascontiguousarray(self._Zl[:, :, free_used])
        inv, off = self._inv_scale[:, free_used], self._offset[:, free_used]
        a, ym = self._alpha_scaled, self._y_mean_active
        keep = np.asarray(keep, int)

        def evaluate(values):
            zf = np.asarray(values, float).reshape(-1)[keep].reshape(1, -1) * inv - off
            D = Zf - zf[:, None, :]
            S = base + np.einsum("cnk,cnk->cn", D, D)
            return ym + np.einsum("cn,cn->c", np.exp(-0.5 * S), a)

        return evaluate

    def predict_batch(self, X, return_variance: bool = False, include_noise: bool = False, all_channels: bool = False):
        """Means (and variances) at many queries ``X`` (M, input_size), vectorised, raw units.

        Inactive channels predict 0 unless ``all_channels``.

        Parameters
        ----------
        X : (M, input_size) array_like
            Queries.
        return_variance : bool
            Also return the variances.
        include_noise : bool
            Variance of a new measurement (``+ ϑ²``) instead of the latent function's.
        all_channels : bool
            Predict the inactive channels' means too.

        Returns
        -------
        mu : (M, C) ndarray
        var : (M, C) ndarray
            Only with ``return_variance``.
        """
        X = np.asarray(X, float)
        if X.ndim != 2 or X.shape[1] != self.input_size:
            raise ModelError(f"GP inputs must be (M, {self.input_size}), got {X.shape}")
        X = X[:, self.input_dims]
        M = X.shape[0]
        mu = np.empty((M, self.C))
        var = np.empty((M, self.C)) if return_variance else None
        for c in range(self.C):
            zl = (X - self.x_mean) / self.x_scale / self.length_scales[c]
            sq = (np.sum(zl ** 2, 1)[:, None] + np.sum(self._Zl[c] ** 2, 1)[None, :]
                  - 2.0 * zl @ self._Zl[c].T)
            Ks = self.signal_variance[c] * np.exp(-0.5 * np.maximum(sq, 0.0))
            mu[:, c] = self.y_mean[c] + self.y_scale[c] * (Ks @ self.alpha[c])
            if not (all_channels or self.active[c]):
                mu[:, c] = 0.0
            if return_variance:
                from scipy.linalg import solve_triangular

                V = solve_triangular(np.asarray(self._L[c]), Ks.T, lower=True)
                prior = self._prior_var[c] if include_noise else self.signal_variance[c]
                var[:, c] = np.maximum(prior - np.sum(V * V, 0), 0.0) * self.y_scale[c] ** 2
        return (mu, var) if return_variance else mu

    def variance_bound(self, include_noise: bool = False) -> np.ndarray:
        """``σ_f²`` (``+ ϑ²`` with ``include_noise``) per channel, raw units: the largest
        variance the GP can predict (paper eq. 19).

        Parameters
        ----------
        include_noise : bool
            Variance of a new measurement (``+ ϑ²``) instead of the latent function's.
        """
        return (self._prior_var if include_noise else self.signal_variance) * self.y_scale ** 2

    # ----------------------------------------------------------------- files
    def save(self, path) -> Path:
        """Write the model as ``.npz`` (arrays and JSON metadata; no pickles).

        Parameters
        ----------
        path : str or pathlib.Path
            Output file (its folder is created).
        """
        path = Path(path)
        if path.suffix != ".npz":
            path = path.with_suffix(path.suffix + ".npz") if path.suffix else path.with_suffix(".npz")
        meta = dict(self.metadata)
        meta["format_version"] = FORMAT_VERSION
        meta["kind"] = "eic_drake.gp.GpResidual"
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            # reliab: atomic write (temporary name in the folder, renamed; removed on failure)
            from ..io import write_npz

            write_npz(path, dict(X=self.X, Y=self.Y, length_scales=self.length_scales,
                                 signal_variance=self.signal_variance, noise_variance=self.noise_variance,
                                 x_mean=self.x_mean, x_scale=self.x_scale, y_mean=self.y_mean,
                                 y_scale=self.y_scale, alpha=self.alpha, input_dims=self.input_dims,
                                 input_size=np.array(self.input_size),
                                 metadata=np.array(json.dumps(meta, sort_keys=True, default=str))))
        except OSError as exc:
            raise ConfigurationError(f"cannot write GP model '{path}': {exc.strerror or exc}") from None
        return path

    @classmethod
    def load(cls, path, platform: Optional[str] = None, nominal: Optional[str] = None) -> "GpResidual":
        """Read a model written by :meth:`save`.

        Parameters
        ----------
        path : path
        platform, nominal : str, optional
            When given, the file's ``platform`` (robot) and ``nominal`` must match.

        Raises
        ------
        ModelFileError
            Missing or unreadable file, missing arrays, wrong shapes, values that do not
            reproduce the stored ``α`` (corruption), or another platform / nominal model.
        """
        path = Path(path)
        if not path.is_file():
            raise ModelFileError(f"GP model file '{path}' does not exist")
        keys = ("X", "Y", "length_scales", "signal_variance", "noise_variance", "x_mean", "x_scale",
                "y_mean", "y_scale", "alpha", "input_dims", "input_size", "metadata")
        try:
            with np.load(path, allow_pickle=False) as data:
                missing = [k for k in keys if k not in data.files]
                if missing:
                    raise ModelFileError(f"GP model file '{path}' is not an eic-drake GP model "
                                         f"(missing {', '.join(missing)})")
                arrays = {k: np.array(data[k]) for k in keys}
        except ModelFileError:
            raise
        except (OSError, ValueError, zipfile.BadZipFile, EOFError, KeyError) as exc:
            raise ModelFileError(f"GP model file '{path}' is corrupted or not an .npz file ({exc})") from None
        try:
            meta = json.loads(str(arrays.pop("metadata")))
        except (ValueError, TypeError):
            raise ModelFileError(f"GP model file '{path}': metadata is not valid JSON") from None
        if meta.get("kind") != "eic_drake.gp.GpResidual":
            raise ModelFileError(f"GP model file '{path}' is not an eic-drake GP model")
        if int(meta.get("format_version", -1)) != FORMAT_VERSION:
            raise ModelFileError(f"GP model file '{path}' has format version {meta.get('format_version')}, "
                                 f"this eic-drake reads {FORMAT_VERSION}")
        if platform is not None and meta.get("platform") != platform:
            raise ModelFileError(f"GP model file '{path}' was trained on platform '{meta.get('platform')}', "
                                 f"not '{platform}'")
        if nominal is not None and meta.get("nominal") != nominal:
            raise ModelFileError(f"GP model file '{path}' was trained for nominal model '{meta.get('nominal')}', "
                                 f"not '{nominal}'")
        alpha = arrays.pop("alpha")
        try:
            arrays["input_size"] = int(arrays["input_size"])
            model = cls(**arrays, metadata=meta, factor=(None, alpha))
        except (ModelError, ValueError, TypeError) as exc:
            raise ModelFileError(f"GP model file '{path}' is corrupted: {exc}") from None
        residual = model.weight_residual()
        if not residual < 1e-8:
            raise ModelFileError(f"GP model file '{path}' is corrupted: its weights alpha do not solve "
                                 f"K alpha = y (relative residual {residual:.1e})")
        return model

    # ----------------------------------------------------------------- description
    def hyperparameters(self) -> list:
        """Per channel: ``{output, length_scales {input: ℓ}, signal_variance, noise_variance}``."""
        out = []
        for c in range(self.C):
            out.append({"output": self.output_names[c],
                        "length_scales": dict(zip(self.input_names, self.length_scales[c].tolist())),
                        "signal_variance": float(self.signal_variance[c]),
                        "noise_variance": float(self.noise_variance[c])})
        return out


def _sumsq(v) -> float:
    return float(v @ v)


