"""The triple cart's identified model: inertial parameters from data runs that fall (docs/gp.md#triple-cart-reproduce-ceic-gp).

Under the ``hardware`` gap the flat CEIC on the URDF is linearly unstable on most seeds
(±20 % masses), so a data run falls in 2–3 s. Those seconds are enough to identify the
robot's inertial parameters (:mod:`eic_drake.gp.planar_id`: the rigid-body dynamics are
linear in them, so the mass-matrix and gravity features of the URDF carry over from the
falling data to the upright): round 1 runs the data controller (flat CEIC + dither) on the
URDF and fits; round ``r + 1`` runs it on the model of round ``r`` (which usually balances,
so its runs last the full ``data_duration``) and refits on all the data so far (iterative
identification and control, Gevers 1993). The identified robot is written as a URDF in the
GP cache and loaded as a plain :class:`~eic_drake.dynamics.MultibodyDynamics` (the lean CEIC
path and ``analyze``'s autodiff apply), with the identified viscous friction as damping.
"""

from __future__ import annotations

import os
import sys
import tempfile
from pathlib import Path

import numpy as np

from eic_drake.dynamics import MultibodyDynamics
from eic_drake.eic_setup import coordinate_change
from eic_drake.gp.cache import cache_path, cached_arrays, settings_hash
from eic_drake.gp.planar_id import InertialFit, Segment, bodies_of, fit_inertial, identified_urdf, nominal_parameters
from eic_drake.robots import make_plant, partition_of, urdf_directory

#: Version of the identification (part of the cache key).
ID_VERSION = 6
#: Start (s) of the window of a validation run's mean tracking error.
VALIDATION_WINDOW = 5.0


def _urdf_source(scenario):
    return urdf_directory() / f"{scenario.robot}.urdf"


def identified_model(scenario, fit: InertialFit, path) -> MultibodyDynamics:
    """The controller's model on the identified robot (its URDF written at ``path``).

    Parameters
    ----------
    scenario : CeicGpScenario
        Its coordinates.
    fit : InertialFit
        The identification.
    path : path
        URDF file written (atomically).
    """
    path = Path(path)
    tmp = path.with_name(path.name + f".{os.getpid()}.tmp")
    identified_urdf(_urdf_source(scenario), fit, tmp)
    os.replace(tmp, path)
    plant = make_plant(str(path))
    J, names = coordinate_change(scenario, partition_of(plant))
    N = len(partition_of(plant).joint_names)
    viscous = np.maximum(np.asarray(fit.friction[:N], float), 0.0)
    return MultibodyDynamics(plant, J, names, extra_damping=viscous, name="identified")


def _run_score(log, keep) -> tuple:
    """``(balanced, mean |e_x| over t ≥ 5 s or the fall time)`` of a data run."""
    if log.status != "ok":
        return False, float(log.diverged_at)
    e = np.abs(log.reference[:, 0] - log.state[:, 0])
    window = log.t >= min(VALIDATION_WINDOW, log.t[-1] / 2)
    return True, float(np.mean(e[window]))


def select_round(scores) -> int:
    """Index of the candidate model kept: among those whose validation runs all balanced, the
    smallest mean tracking error; if none balanced them all, the most balanced runs, then the
    latest mean fall time of the others.

    Parameters
    ----------
    scores : list of list of (bool, float)
        Per candidate, :func:`_run_score` of each of its validation runs.
    """
    balanced = [r for r, runs in enumerate(scores) if all(b for b, _ in runs)]
    if balanced:
        return min(balanced, key=lambda r: np.mean([v for _, v in scores[r]]))
    return max(range(len(scores)), key=lambda r: (sum(b for b, _ in scores[r]),
                                                   np.mean([v for b, v in scores[r] if not b])))


def identify_cart(scenario, gains, initial_state: dict, progress: bool = False):
    """Rounds of data runs, fits and validation (module docstring); returns ``(fit, falls, chosen)``.

    Round ``r`` runs the data controller on the model of round ``r − 1`` (round 1: the URDF),
    adds its runs to the data and fits candidate ``r`` on all of it. Candidate ``r``'s
    validation runs are round ``r + 1``'s data runs (after the last round, one more set of
    runs that is not fitted). The rounds stop early at the first identified candidate whose
    validation runs all balance. The model kept is :func:`select_round`'s among the URDF (candidate
    0, validated by round 1's runs) and the identified candidates: when the URDF's own runs all
    balance and no identified model balances its runs with a smaller tracking error, the URDF
    stays (then the "identified" row is the physical one). ``falls`` is (rounds + 1, runs): the fall time of each data run (NaN when it
    balanced); ``errors`` the same shape, the mean ``|e_x|`` of the balanced runs.

    Parameters
    ----------
    scenario : CeicGpScenario
        The scenario (``data_runs``, ``dither``, ``data_duration``, ``id_rounds``, ``id_prior``).
    gains : (sequence, sequence)
        The data controller's flat-cascade gains ``(a0..a3, b0..b3)``.
    initial_state : dict
        Initial joint offsets of the data runs.
    progress : bool
        Progress lines on stderr.
    """
    from eic_drake.eic_setup import physical_model

    from .cart3_data import data_runs

    plant = make_plant(scenario.robot)
    N = len(partition_of(plant).joint_names)
    T = 1.0 / scenario.rate
    model = physical_model(scenario)
    segments, falls, errors, fits, scores = [], [], [], [], []
    rounds = int(scenario.id_rounds)
    with tempfile.TemporaryDirectory(prefix="cart3-id-") as work:
        for r in range(rounds + 1):
            if progress:
                print(f"  cart identification: data runs {r + 1}/{rounds + 1} on the "
                      f"{'URDF' if r == 0 else 'candidate-' + str(r) + ' model'}", file=sys.stderr, flush=True)
            runs = data_runs(scenario, model, gains, initial_state, progress)
            score = [_run_score(log, keep) for log, keep, _ in runs]
            falls.append([np.nan if b else v for b, v in score])
            errors.append([v if b else np.nan for b, v in score])
            scores.append(score)
            if r == rounds or (r > 0 and all(b for b, _ in score)):
                break  # the last round, or an identified model that balanced all its runs
            segments += [Segment(log.t[:keep], log.estimate[:keep, :N], log.u[:keep]) for log, keep, _ in runs]
            fits.append(fit_inertial(plant, segments, T, prior=scenario.id_prior))
            model = identified_model(scenario, fits[-1], Path(work) / f"candidate{r + 1}.urdf")
    chosen = select_round(scores)  # 0: the URDF (its runs are round 1's), r: candidate r
    fit = fits[chosen - 1] if chosen else InertialFit(
        nominal_parameters(plant), nominal_parameters(plant), np.zeros(2 * N), [b.name() for b in bodies_of(plant)],
        fits[0].shift, fits[0].rmse_urdf, fits[0].rmse_urdf, fits[0].samples)
    return fit, np.array(falls, float), np.array(errors, float), chosen


def cart_identification(scenario, data_key: dict, gains, initial_state: dict, progress: bool = False):
    """``(model, info)``: the identified model of the scenario's seed and gap, cached.

    ``info``: ``parameters`` (body → mass, CoM x, CoM z, I_yy), ``urdf_parameters``, ``friction``,
    ``shift``, ``rmse`` and ``rmse_urdf`` (per joint), ``falls`` (per round and run), ``key``.

    Parameters
    ----------
    scenario : CeicGpScenario
        The scenario.
    data_key : dict
        The data runs' settings (part of the cache key).
    gains : (sequence, sequence)
        The data controller's gains.
    initial_state : dict
        Initial joint offsets of the data runs.
    progress : bool
        Progress lines on stderr.
    """
    key = settings_hash({"data": data_key, "rounds": int(scenario.id_rounds),
                         "prior": float(scenario.id_prior), "id_version": ID_VERSION})
    plant = make_plant(scenario.robot)
    names = [b.name() for b in bodies_of(plant)]

    def collect():
        fit, falls, errors, chosen = identify_cart(scenario, gains, initial_state, progress)
        return {"pi": fit.pi, "friction": fit.friction, "shift": np.array(fit.shift), "rmse": fit.rmse,
                "rmse_urdf": fit.rmse_urdf, "samples": np.array(fit.samples), "falls": falls,
                "errors": errors, "chosen": np.array(chosen)}

    data = cached_arrays(f"{scenario.robot}-identification-{key}.npz", collect,
                         ("pi", "friction", "shift", "rmse", "rmse_urdf", "samples", "falls", "errors", "chosen"),
                         progress)
    fit = InertialFit(np.asarray(data["pi"]), nominal_parameters(plant), np.asarray(data["friction"]), names,
                      int(data["shift"]), np.asarray(data["rmse"]), np.asarray(data["rmse_urdf"]),
                      int(data["samples"]))
    chosen = int(data["chosen"])
    if chosen == 0:
        from eic_drake.eic_setup import physical_model

        model = physical_model(scenario)
    else:
        model = identified_model(scenario, fit, cache_path(f"{scenario.robot}-identified-{key}.urdf"))
    urdf = InertialFit(fit.pi0, fit.pi0, fit.friction, names, 0, fit.rmse, fit.rmse, 0).body_parameters()
    info = {"key": key, "parameters": fit.body_parameters(), "urdf_parameters": urdf,
            "friction": fit.friction.tolist(), "shift": fit.shift, "rmse": fit.rmse.tolist(),
            "rmse_urdf": fit.rmse_urdf.tolist(), "samples": fit.samples,
            "falls": [[None if not np.isfinite(x) else float(x) for x in row] for row in np.asarray(data["falls"])],
            "validation_errors": [[None if not np.isfinite(x) else float(x) for x in row]
                                  for row in np.asarray(data["errors"])],
            "chosen_candidate": chosen}
    return model, info


