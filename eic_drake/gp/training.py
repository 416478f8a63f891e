"""Train a GP residual model from a data run, report its held-out error, cache it.

:func:`train` = :func:`~eic_drake.gp.data.collect` (the robot with the reality gap under an
exciting LQR) → targets ``H^e`` for the nominal model → a seeded draw of ``points`` samples
→ :func:`~eic_drake.gp.regression.fit_gp` (``literal``) or
:func:`~eic_drake.gp.structured.fit_structured` (``structured``), with the held-out error per channel of the GP
(``H^e − μ``) beside that of the nominal model alone (``H^e``).

:func:`cached_model` keys a trained model by everything it depends on (the data
settings, the number of points, the seed, the GP input set and this module's
``TRAINING_VERSION``) and keeps it under ``$EIC_DRAKE_CACHE`` (default
``~/.cache/eic-drake``; :mod:`eic_drake.gp.cache`, shared with the triple cart) as ``gp/<robot>-<nominal>-<formulation>-s<seed>-N<points>-<key>.npz``; a corrupted or
foreign file there is retrained and replaced.
"""

from __future__ import annotations

import dataclasses
import sys
import time

import numpy as np

from .cache import cache_dir, cached_or_trained, settings_hash  # noqa: F401  (cache_dir re-exported)
from .data import DataSettings, collect, draw, input_dims, input_names, nominal_for, residual_targets
from .fit import fit_gp
from .regression import FORMAT_VERSION, GpResidual
from .structured import StructuredGp, fit_structured

#: Formulations whose model is a :class:`~eic_drake.gp.structured.StructuredGp`.
STRUCTURED_FORMULATIONS = ("structured", "structured-iv", "inertial-iv")

#: Formulations whose basis is fitted by instrumental variables (a parametric part, a GP remainder).
IV_FORMULATIONS = ("structured-iv", "inertial-iv")

#: Shortest length scale (standardised) of ``structured-iv``'s GP on the remainder: the 2SLS
#: basis carries the physics, the GP a smooth rest; shorter scales fit the acceleration noise
#: (Furuta seed 1: 0.05 on the arm velocity, a spiky b(q̇) that the noisy estimate excites).
IV_MIN_LENGTH = 0.5

#: Bump when the training pipeline changes what a model is (invalidates cached models).
TRAINING_VERSION = 11


@dataclasses.dataclass
class TrainResult:
    """A trained model and its report.

    Attributes
    ----------
    model : GpResidual
        The fitted residual model.
    report : dict
        Held-out errors per channel, timings, hyperparameters, settings (:func:`train`).
    """

    model: GpResidual
    report: dict

    def table_rows(self):
        """``(channel, GP RMSE, nominal RMSE, ratio)`` rows of the held-out error."""
        rows = []
        for ch in self.report["held_out"]:
            rows.append((ch["channel"], ch["gp_rmse"], ch["nominal_rmse"], ch["gp_rmse"] / max(ch["nominal_rmse"], 1e-300)))
        return rows


def model_key(settings: DataSettings, points: int) -> str:
    """Hash of everything a trained model depends on.

    Parameters
    ----------
    settings : DataSettings
        The data run.
    points : int
        Training points.
    """
    return settings_hash({"settings": dataclasses.asdict(settings), "points": int(points),
                          "training_version": TRAINING_VERSION, "format_version": FORMAT_VERSION})


#: A channel's GP mean is used only when its held-out RMSE is below (1 − margin) × the
#: nominal model's (validation-based model selection; ``select_channels``).
SELECTION_MARGIN = 0.1


def train(settings: DataSettings, points: int = 500, held_out: int = 2000, progress: bool = False) -> TrainResult:
    """Collect data, fit the GP and measure its held-out error.

    Parameters
    ----------
    settings : DataSettings
        Data run (robot, nominal model, gap, seed, excitation, GP input set).
    points : int
        Training points drawn from the log (the paper: 500).
    held_out : int
        Disjoint points of the same log for the held-out error.
    progress : bool
        Progress lines on stderr.

    Returns
    -------
    TrainResult
        ``report``: ``held_out`` (per channel ``gp_rmse``, ``nominal_rmse``), timings,
        hyperparameters, settings.
    """
    settings.validate()
    start = time.perf_counter()
    if progress:
        print(f"  collecting {settings.duration:g} s of data on {settings.robot} (gap {settings.gap}, "
              f"seed {settings.seed}) ...", file=sys.stderr, flush=True)
    data = collect(settings)
    nominal = nominal_for(settings)
    Y = residual_targets(data, nominal)
    X = data.x
    train_idx, test_idx = draw(data, points, settings.seed, held_out)
    names = input_names(data.partition)
    outputs = [f"H^e[{nm}]" for nm in data.partition.joint_names]
    meta = {"platform": settings.robot, "nominal": settings.nominal, "input_names": names,
            "output_names": outputs, "seed": int(settings.seed), "N": int(points),
            "inputs": settings.inputs, "settings": dataclasses.asdict(settings),
            "key": model_key(settings, points), "unit": nominal.actuator.unit,
            "coordinates": "plant joint coordinates (relative angles)"}
    if progress:
        print(f"  fitting {len(outputs)} GPs on {points} points ...", file=sys.stderr, flush=True)
    meta["formulation"] = settings.formulation
    if settings.formulation in IV_FORMULATIONS:
        from .instrumental import fit_parametric, parametric_prediction

        if settings.formulation == "inertial-iv":
            from .inertial import fit_inertial

            part = fit_inertial(data, Y, settings.robot, settings)
        else:
            part = fit_parametric(data, Y, settings.robot, settings)
        meta["parametric"] = part.to_json()
        meta["variance_kind"] = "coverage"
        # The coverage leaves out the positions the dynamics do not depend on (docs/gp.md#variance).
        from .instrumental import cyclic_coordinates

        cyclic = set(cyclic_coordinates(settings.robot))
        meta["coverage_inputs"] = [i for i in range(2 * data.partition.n) if i not in cyclic]
        remainder = Y[train_idx] - parametric_prediction(part, data.q[train_idx], data.v[train_idx], data.a[train_idx])
        model = fit_structured(X[train_idx], remainder, data.partition.actuated, metadata=meta,
                               seed=settings.seed, restarts=0, acceleration_terms=False,
                               min_length=IV_MIN_LENGTH, center=False)
    elif settings.formulation == "structured":
        model = fit_structured(X[train_idx], Y[train_idx], data.partition.actuated, metadata=meta,
                               seed=settings.seed, restarts=0)
    else:
        model = fit_gp(X[train_idx], Y[train_idx], metadata=meta, seed=settings.seed,
                       input_dims=input_dims(data.partition, settings.inputs))
    if settings.formulation in IV_FORMULATIONS:
        model = _select_remainder(model, part, data, Y, test_idx, settings)
    mu = model.predict_batch(X[test_idx], all_channels=True)
    err = Y[test_idx] - mu
    held = [{"channel": outputs[c], "gp_rmse": float(np.sqrt(np.mean(err[:, c] ** 2))),
             "nominal_rmse": float(np.sqrt(np.mean(Y[test_idx, c] ** 2))),
             "gp_mae": float(np.mean(np.abs(err[:, c]))), "nominal_mae": float(np.mean(np.abs(Y[test_idx, c])))}
            for c in range(len(outputs))]
    report = {"platform": settings.robot, "nominal": settings.nominal, "points": int(points),
              "held_out_points": int(len(test_idx)), "seed": int(settings.seed), "inputs": settings.inputs,
              "held_out": held, "fit_seconds": float(model.metadata["fit_seconds"]),
              "data_wall_s": float(data.wall_s), "total_s": float(time.perf_counter() - start),
              "data_status": data.status, "unit": nominal.actuator.unit,
              "hyperparameters": model.hyperparameters(), "settings": dataclasses.asdict(settings)}
    criterion = "rmse"
    if settings.formulation in IV_FORMULATIONS:
        # The held-out targets carry the acceleration noise the 2SLS fit is immune to (a
        # consistent model has the larger raw RMSE); compare the errors' projections on the
        # instruments instead (docs/gp.md#instrumental-variables).
        from .instrumental import instruments

        Z = instruments(data.t, settings)[test_idx]
        Z = Z[:, np.any(Z != 0, axis=0)]
        project = lambda e: Z @ np.linalg.lstsq(Z, e, rcond=None)[0]  # noqa: E731
        err_iv, nom_iv = project(err), project(Y[test_idx])
        for c, ch in enumerate(held):
            ch["gp_iv_rmse"] = float(np.sqrt(np.mean(err_iv[:, c] ** 2)))
            ch["nominal_iv_rmse"] = float(np.sqrt(np.mean(nom_iv[:, c] ** 2)))
            # A channel is corrected when its fitted model (basis + GP remainder) beats the
            # nominal, the remainder then pruned (_select_remainder): the basis alone passing
            # where the fit does not turns on S^n1's pendulum row, whose single H_URDF
            # coefficient cancels the centrifugal term outside the data (seed 4 falls 0.7 s
            # after the push; docs/gp.md#instrumental-variables).
            ch["fit_iv_rmse"] = float(model.metadata["remainder_iv_rmse"][c])
        criterion = "fit_iv_rmse"
    select_channels = settings.select_channels
    score = (lambda ch: ch["fit_iv_rmse"]) if criterion == "fit_iv_rmse" else (lambda ch: ch[f"gp_{criterion}"])
    nominal_score = "nominal_iv_rmse" if criterion == "fit_iv_rmse" else f"nominal_{criterion}"
    active = [not select_channels or score(ch) < (1.0 - SELECTION_MARGIN) * ch[nominal_score] for ch in held]
    report["selection_criterion"] = criterion
    if "gp_remainder" in model.metadata:
        report["gp_remainder"] = list(model.metadata["gp_remainder"])
    model.set_active(active)
    report["active_channels"] = active
    report["selection_margin"] = SELECTION_MARGIN if select_channels else None
    model.metadata["held_out"] = held
    return TrainResult(model, report)


def _iv_rmse(data, test_idx, settings, E):
    """RMSE of the projections of held-out errors ``E`` (T × C) on the instruments, per channel."""
    from .instrumental import instruments

    Z = instruments(data.t, settings)[test_idx]
    Z = Z[:, np.any(Z != 0, axis=0)]
    P = Z @ np.linalg.lstsq(Z, E, rcond=None)[0]
    return np.sqrt(np.mean(P ** 2, 0))


def _select_remainder(model, part, data, Y, test_idx, settings):
    """``structured-iv``: keep a channel's GP remainder only where it beats the 2SLS basis alone.

    Both are compared on held-out points by the instrument-projected RMSE (the criterion of
    the channel selection); the remainder must improve it by :data:`SELECTION_MARGIN`. The
    remainder of a noise-dominated channel is otherwise a fit of the training subset's noise:
    Furuta ``S^n2`` seed 4, a constant 0.017 V in the pendulum row (a 2.5 σ sample mean of the
    500 points; the basis' residual has mean 0 on the full log), i.e. a lean offset of
    0.85 1/s² (docs/gp.md#instrumental-variables).
    """
    from .instrumental import parametric_prediction

    from .structured import StructuredGp

    Xt, Yt = data.x[test_idx], Y[test_idx]
    base = Yt - parametric_prediction(part, data.q[test_idx], data.v[test_idx], data.a[test_idx])
    full = Yt - model.predict_batch(Xt, all_channels=True)
    r_base, r_full = _iv_rmse(data, test_idx, settings, base), _iv_rmse(data, test_idx, settings, full)
    keep = [bool(f < (1.0 - SELECTION_MARGIN) * b) for f, b in zip(r_full, r_base)]
    meta = dict(model.metadata, gp_remainder=keep, parametric_iv_rmse=r_base.tolist(),
                remainder_iv_rmse=r_full.tolist())
    return StructuredGp(model.X, model.Y, model.hyper, model.scaling, meta)


def cached_model(settings: DataSettings, points: int = 500, progress: bool = False,
                 refresh: bool = False) -> GpResidual:
    """The trained model for ``settings`` from the cache, training (and caching) it if needed.

    Parameters
    ----------
    settings : DataSettings
        The data run (:func:`~eic_drake.gp.data.default_settings`).
    points : int
        Training points.
    progress : bool
        Progress lines on stderr.
    refresh : bool
        Retrain even if a cached model exists.

    Returns
    -------
    GpResidual or StructuredGp
        By ``settings.formulation``.
    """
    settings.validate()
    key = model_key(settings, points)
    path = f"{settings.robot}-{settings.nominal}-{settings.formulation}-s{settings.seed}-N{points}-{key}.npz"
    kind = StructuredGp if settings.formulation in STRUCTURED_FORMULATIONS else GpResidual
    return cached_or_trained(path, key, kind, lambda: train(settings, points, progress=progress).model,
                             platform=settings.robot, nominal=settings.nominal, progress=progress, refresh=refresh)
