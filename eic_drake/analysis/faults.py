"""Fault catalogue: named scenario overrides on top of an experiment, and their runner.

A fault is a small change of an experiment's scenario expressed through the public
scenario keys (``disturbance``, ``gap_options``, ``input_limit``), computed from the
experiment's own scenario so that "×3" means three times *its* value:

==================  ===============================================================
``baseline``        the experiment with its disturbance removed (reference row)
``impact-X``        a tip push of X N s (1 N for 50 ms = 0.05 N s, the papers')
``noise-x3``        three times the position-noise standard deviation (of the
                    ``mild`` preset's 0.5 mrad when the scenario has none)
``encoder-div4``    a quarter of the encoder counts, four times the quantisation
                    (1024 counts when the scenario's encoders are exact)
``params-20pct``    ±20 % mass and inertia errors (signs drawn per body from the seed)
``delay+1``         one more control period of measurement delay
``saturation-half`` half the input limit (±5 V for the Furuta's amplifier), with the
                    0.05 N s impact (in quiet balance the input stays far below it)
``coulomb-x2``      twice the Coulomb friction of every joint
==================  ===============================================================

Every row except the impacts and ``saturation-half`` runs *without* the experiment's own
disturbance, so each row shows one fault alone. Impacts hit at the experiment's
disturbance time (17 s when it has none, as in the papers), or at half the duration
when less than 5 s would remain after it (short test runs).

:func:`run_faults` runs a catalogue and returns one :class:`FaultOutcome` per fault:
status (``ok`` = balanced to the end, ``diverged`` with its time and reason), mean
errors, peak unactuated excursion, and whether the log is complete (its last sample is
at the duration for ``ok``, at ``diverged_at`` for ``diverged``, without gaps).
:func:`impact_threshold` bisects the impulse at which a controller stops recovering;
:mod:`eic_drake.analysis.fault_report` writes the table (``faults.md``, ``faults.json``).
"""

from __future__ import annotations

import dataclasses
from typing import Callable, Optional, Sequence

import numpy as np

from ..errors import ConfigurationError
from ..experiment import check_output_dir, make_scenario, run_experiment
from ..scenario import Scenario, apply_overrides
from .fault_report import SETTLE_THRESHOLD, _num, write_report

#: The paper's impact: 1 N for 50 ms at the pendulum tip (docs/simulation.md#push).
BASE_IMPULSE = 0.05
#: Impact time of the papers' runs (s).
IMPACT_TIME = 17.0
#: Seconds an impact needs after it to show recovery (else it hits at half the duration).
RECOVERY_TIME = 5.0
#: Impact sizes of the catalogue (N s).
CATALOGUE_IMPULSES = (0.05, 0.10, 0.15, 0.20)


@dataclasses.dataclass(frozen=True)
class Fault:
    """A named fault: ``overrides(scenario)`` returns ``--set``-style nested overrides.

    Attributes
    ----------
    name : str
        Key of the fault (``eic-drake faults --only``).
    description : str
        One line describing the fault (``faults.json``).
    make : callable
        ``make(scenario) -> dict`` of overrides relative to ``scenario``.
    """

    name: str
    description: str
    make: Callable[[Scenario], dict]

    def overrides(self, scenario: Scenario) -> dict:
        """The overrides of this fault on top of ``scenario``.

        Parameters
        ----------
        scenario : Scenario
            The scenario the fault is applied to (its values set the fault's size).
        """
        return self.make(scenario)

    def apply(self, scenario: Scenario) -> Scenario:
        """A new, validated scenario with this fault applied.

        Parameters
        ----------
        scenario : Scenario
            The scenario the fault is applied to (its values set the fault's size).
        """
        return apply_overrides(scenario, self.overrides(scenario))


def impact_time(scenario: Scenario) -> float:
    """When impacts hit: the scenario's disturbance time (or 17 s) when at least
    :data:`RECOVERY_TIME` seconds remain after it, else half the duration.

    Parameters
    ----------
    scenario : Scenario
        Its ``disturbance`` and ``duration``.
    """
    t = scenario.disturbance.time if scenario.disturbance is not None else IMPACT_TIME
    return float(t if t + RECOVERY_TIME <= scenario.duration else 0.5 * scenario.duration)


def _gap_option(scenario: Scenario, key: str, value) -> dict:
    options = dict(scenario.gap_options)
    options[key] = value
    return {"gap_options": options, "disturbance": None}


def _impact(impulse: float) -> Fault:
    def make(s: Scenario) -> dict:
        duration = s.disturbance.duration if s.disturbance is not None else 0.05
        return {"disturbance": {"time": impact_time(s), "impulse": float(impulse), "duration": duration}}

    return Fault(f"impact-{impulse:.2f}", f"impact {impulse:.2f} N s at the tip", make)


def _noise(s: Scenario) -> dict:
    base = s.reality_gap().noise_std or 5e-4
    return _gap_option(s, "noise_std", 3.0 * base)


def _encoder(s: Scenario) -> dict:
    counts = s.reality_gap().encoder_counts or 4096
    return _gap_option(s, "encoder_counts", max(1, counts // 4))


def _params(s: Scenario) -> dict:
    return _gap_option(s, "parameter_error", 0.20)


def _delay(s: Scenario) -> dict:
    return _gap_option(s, "delay_steps", int(s.reality_gap().delay_steps) + 1)


def _saturation(s: Scenario) -> dict:
    # With the paper's impact: in quiet balance the input stays far below the limit.
    over = _impact(BASE_IMPULSE).overrides(s)
    over["input_limit"] = 0.5 * float(s.input_limit)
    return over


def _coulomb(s: Scenario) -> dict:
    gap = s.reality_gap()
    options = dict(s.gap_options)
    options["coulomb_actuated"] = 2.0 * gap.coulomb_actuated
    options["coulomb_unactuated"] = 2.0 * gap.coulomb_unactuated
    return {"gap_options": options, "disturbance": None}


def catalogue(impulses: Sequence[float] = CATALOGUE_IMPULSES) -> list:
    """The fault catalogue (``baseline`` first), with impacts of the given sizes (N s).

    Parameters
    ----------
    impulses : sequence of float
        Impulses (N s) of the ``impact-X`` faults.

    Returns
    -------
    list of Fault
    """
    faults = [Fault("baseline", "no fault (experiment without its disturbance)",
                    lambda s: {"disturbance": None})]
    faults += [_impact(float(x)) for x in impulses]
    faults += [
        Fault("noise-x3", "sensor noise x3", _noise),
        Fault("encoder-div4", "encoder resolution /4", _encoder),
        Fault("params-20pct", "mass/inertia errors +-20 %", _params),
        Fault("delay+1", "one extra sample of delay", _delay),
        Fault("saturation-half", "input saturation at half the limit, with the 0.05 N s impact", _saturation),
        Fault("coulomb-x2", "Coulomb friction x2", _coulomb),
    ]
    return faults


def select_faults(names: Optional[Sequence[str]] = None, impulses: Sequence[float] = CATALOGUE_IMPULSES) -> list:
    """Faults by name (all when ``names`` is empty); unknown names raise :class:`ConfigurationError`.

    Parameters
    ----------
    names : sequence of str, optional
        Fault names (``eic-drake faults --only``).
    impulses : sequence of float
        Impulses (N s) of the catalogue's impact faults.
    """
    faults = catalogue(impulses)
    if not names:
        return faults
    table = {f.name: f for f in faults}
    unknown = [nm for nm in names if nm not in table]
    if unknown:
        raise ConfigurationError(f"unknown fault '{unknown[0]}': use one of {', '.join(table)}")
    return [table[nm] for nm in names]


@dataclasses.dataclass
class FaultOutcome:
    """One row of the fault table.

    Attributes
    ----------
    fault, description : str
        Name and description of the fault.
    setting : str
        What the fault changed, as text (e.g. ``noise_std 0.0005→0.0015``).
    status : str
        ``ok`` or ``diverged``.
    diverged_at : float or None
        When the run stopped (s).
    reason : str
        Why it stopped.
    duration : float
        Requested duration (s).
    final_time : float
        Last logged time (s).
    log_complete : bool
        :func:`log_is_complete`.
    errors : dict
        Coordinate -> mean ``|e|`` over the steady window.
    error_norm : float or None
        Mean ``‖e‖``.
    peak_unactuated : float
        Largest ``|q_u|`` of the run (rad).
    settle_s : float or None
        :func:`settle_time` after the impact (impacts only).
    max_abs_u : float
        Largest ``|u|``.
    saturated_fraction : float
        Fraction of samples at the input limit.
    bem_failures, dua_damped_samples : int or None
        Samples where the BEM did not converge / ``D_ua`` needed the damped inverse.
    input_unit : str
        Unit of ``u``.
    overrides : dict
        The fault's scenario overrides.
    """

    fault: str
    description: str
    setting: str
    status: str
    diverged_at: Optional[float]
    reason: str
    duration: float
    final_time: float
    log_complete: bool
    errors: dict
    error_norm: Optional[float]
    peak_unactuated: float
    settle_s: Optional[float]
    max_abs_u: float
    saturated_fraction: float
    bem_failures: Optional[int]
    dua_damped_samples: Optional[int]
    input_unit: str
    overrides: dict

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)


def log_is_complete(arrays: dict, metrics: dict, duration: float, period: float) -> bool:
    """Whether a run's log reaches the end its status claims, without gaps.

    The last sample must be at ``duration`` for ``ok`` and at ``diverged_at`` for
    ``diverged``; samples must be no further apart than one control period, and every
    logged array must have one row per sample.

    Parameters
    ----------
    arrays : dict
        The run's ``log.npz`` content.
    metrics : dict
        Its metrics (``status``, ``diverged_at``).
    duration : float
        Requested duration (s).
    period : float
        Control period (s).
    """
    t = np.asarray(arrays["t"])
    if t.size == 0:
        return False
    end = duration if metrics["status"] == "ok" else metrics["diverged_at"]
    if end is None or abs(float(t[-1]) - float(end)) > 1e-9 + 1e-6 * period:
        return False
    if abs(float(t[0])) > 1e-12 or np.any(np.diff(t) > period * (1 + 1e-6)) or np.any(np.diff(t) < 0):
        return False
    for key in ("q", "v", "u", "q_ref", "q_bem", "diagnostics"):
        if key in arrays and np.asarray(arrays[key]).shape[0] != t.size:
            return False
    return True


def _setting(fault: Fault, base: Scenario, scenario: Scenario, unit: str) -> str:
    if fault.name.startswith("impact"):
        d = scenario.disturbance
        return f"{d.impulse:g} N s at {d.time:g} s"
    if fault.name == "saturation-half":
        d = scenario.disturbance
        return f"±{scenario.input_limit:g} {unit}, {d.impulse:g} N s at {d.time:g} s"
    if fault.name == "baseline":
        return f"gap {scenario.gap}"
    gap, gap0 = scenario.reality_gap(), base.reality_gap()
    changed = [f.name for f in dataclasses.fields(gap) if getattr(gap, f.name) != getattr(gap0, f.name)]
    if not changed:  # e.g. params-20pct on the hardware preset, which already has ±20 %
        over = fault.overrides(base).get("gap_options", {})
        keys = [k for k in over if k not in base.gap_options] or list(over)
        return "unchanged: " + ", ".join(f"{k} {getattr(gap, k):g}" for k in keys)
    return ", ".join(f"{k} {getattr(gap0, k):g}→{getattr(gap, k):g}" for k in changed)


def settle_time(arrays: dict, n: int, t_impact: float, threshold: float = SETTLE_THRESHOLD) -> Optional[float]:
    """Seconds after ``t_impact`` until ``|q_u − q_u^e|`` stays below ``threshold`` (None if never).

    Parameters
    ----------
    arrays : dict
        A run's ``log.npz`` content (``t``, ``q_ctrl``, ``q_bem``).
    n : int
        Actuated coordinates (the columns of ``q_ctrl`` after them are unactuated).
    t_impact : float
        End of the impact (s).
    threshold : float
        Balance error (rad) that counts as recovered.
    """
    t = np.asarray(arrays["t"])
    e_u = np.abs(np.asarray(arrays["q_ctrl"])[:, n:] - np.asarray(arrays["q_bem"]))
    e_u = np.where(np.isfinite(e_u), e_u, np.inf).max(axis=1) if e_u.size else np.zeros(t.size)
    after = t >= t_impact
    if not after.any():
        return None
    above = np.nonzero(after & (e_u >= threshold))[0]
    if above.size == 0:
        return 0.0
    last = above[-1]
    if last == t.size - 1:
        return None
    return float(t[last + 1] - t_impact)


def outcome_of(fault: Fault, base: Scenario, result) -> FaultOutcome:
    """A :class:`FaultOutcome` from a :class:`~eic_drake.experiment.RunResult`.

    Parameters
    ----------
    fault : Fault
        The fault that was run.
    base : Scenario
        The scenario before the fault.
    result : RunResult
        The run with the fault.
    """
    arrays, metrics, scenario = result.arrays, result.metrics, result.scenario
    n = int(np.sum(arrays["actuated"]))
    q_u = np.asarray(arrays["q_ctrl"])[:, n:]
    finite = q_u[np.isfinite(q_u)]
    settle = None
    if scenario.disturbance is not None and metrics["status"] == "ok":
        settle = settle_time(arrays, n, scenario.disturbance.time + scenario.disturbance.duration)
    return FaultOutcome(
        fault=fault.name, description=fault.description,
        setting=_setting(fault, base, scenario, result.input_unit),
        status=metrics["status"], diverged_at=metrics["diverged_at"], reason=metrics["reason"],
        duration=float(scenario.duration), final_time=float(metrics["final_time"]),
        log_complete=log_is_complete(arrays, metrics, scenario.duration, result.setup.loop.period),
        errors={k: v["mean"] for k, v in metrics["errors"].items()},
        error_norm=metrics["error_norm"]["mean"],
        peak_unactuated=float(np.abs(finite).max()) if finite.size else float("nan"),
        settle_s=settle, max_abs_u=float(metrics["max_abs_u"]),
        saturated_fraction=float(metrics["saturated_fraction"]),
        bem_failures=metrics.get("bem_failures"), dua_damped_samples=metrics.get("dua_damped_samples"),
        input_unit=result.input_unit, overrides=fault.overrides(base))


def base_scenario(name: str, overrides: Optional[dict] = None, duration: Optional[float] = None,
                  seed: Optional[int] = None) -> Scenario:
    """The experiment's scenario (with the user's overrides) that every fault starts from.

    Parameters
    ----------
    name : str
        Experiment name.
    overrides : dict, optional
        Scenario overrides (``--set``).
    duration : float, optional
        Simulated seconds.
    seed : int, optional
        Scenario seed.
    """
    return make_scenario(name, overrides, duration, seed)


def run_fault(name: str, fault: Fault, base: Scenario, out_dir=None):
    """Run one fault on top of ``base``; returns ``(FaultOutcome, RunResult)``.

    Parameters
    ----------
    name : str
        Experiment name.
    fault : Fault
        The fault to apply.
    base : Scenario
        The experiment's scenario (:func:`base_scenario`).
    out_dir : path, optional
        Folder for this run's ``log.npz`` and ``metrics.json`` (no plots).

    Returns
    -------
    tuple
        ``(FaultOutcome, RunResult)``.
    """
    scenario = fault.apply(base)
    result = run_experiment(name, scenario=scenario, out_dir=out_dir, plots=False)
    return outcome_of(fault, base, result), result


def run_faults(name: str, faults: Optional[Sequence[Fault]] = None, *, overrides: Optional[dict] = None,
               duration: Optional[float] = None, seed: Optional[int] = None, out_dir=None,
               progress: Optional[Callable[[FaultOutcome], None]] = None) -> list:
    """Run a fault catalogue for one experiment.

    Parameters
    ----------
    name : str
        Experiment name (``eic-drake list``).
    faults : sequence of Fault, optional
        Faults to run (default :func:`catalogue`).
    overrides : dict, optional
        Scenario overrides applied before every fault (as from ``--set``).
    duration, seed : optional
        Shortcuts for the ``duration`` and ``seed`` keys.
    out_dir : path, optional
        Folder for ``faults.md``, ``faults.json`` and one sub-folder of logs per fault;
        checked before the first simulation.
    progress : callable, optional
        Called with each :class:`FaultOutcome` as it completes.

    Returns
    -------
    list of FaultOutcome
    """
    faults = list(catalogue() if faults is None else faults)
    base = base_scenario(name, overrides, duration, seed)
    for fault in faults:  # every override must be valid before anything runs
        fault.apply(base)
    path = check_output_dir(out_dir) if out_dir is not None else None
    outcomes = []
    for fault in faults:
        outcome, _ = run_fault(name, fault, base, None if path is None else path / fault.name)
        outcomes.append(outcome)
        if progress is not None:
            progress(outcome)
    if path is not None:
        write_report(name, base, outcomes, path)
    return outcomes


# ----------------------------------------------------------------------------- impact threshold

@dataclasses.dataclass
class ImpactThreshold:
    """Where a controller stops recovering from a tip impact.

    ``recovered`` is the largest impulse tried that stayed balanced, ``failed`` the smallest
    that diverged (``None`` if none did up to ``upper``); ``runs`` lists ``(impulse,
    status, diverged_at, impact time)`` in the order tried. Both are ``None``, with a
    ``note``, when the robot falls without any push.

    Attributes
    ----------
    experiment : str
        Experiment name.
    recovered : float or None
        Largest impulse (N s) recovered.
    failed : float or None
        Smallest impulse (N s) that made the robot fall.
    runs : list of tuple
        ``(impulse, status, diverged_at, impact time)`` per run.
    """

    experiment: str
    recovered: Optional[float]
    failed: Optional[float]
    runs: list
    #: Why there is no threshold (the robot falls without any push), else empty.
    note: str = ""

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)

    def summary(self) -> str:
        """One line: the bracket, or why there is none."""
        if self.note:
            return f"none ({self.note})"
        at = f"at {self.runs[0][3]:g} s, " if self.runs and len(self.runs[0]) > 3 else ""
        return (f"{at}recovers up to {_num(self.recovered)} N s, falls from {_num(self.failed)} N s "
                f"({len(self.runs)} runs)")


def impact_threshold(name: str, *, overrides: Optional[dict] = None, duration: Optional[float] = None,
                     seed: Optional[int] = None, start: float = BASE_IMPULSE, upper: float = 2.0,
                     resolution: float = 0.005) -> ImpactThreshold:
    """Bisect the tip impulse (N s) at which an experiment stops recovering.

    A run without a push comes first (no threshold if it falls). The impulse is then
    doubled from ``start`` until a run diverges (or ``upper`` is passed),
    or halved until one recovers (down to ``resolution``), then bisected to ``resolution``. Runs use the catalogue's impact time (see
    :func:`impact_time`) and no other disturbance.

    Parameters
    ----------
    name : str
        Experiment name.
    overrides, duration, seed : optional
        As for :func:`run_faults`.
    start : float
        First impulse tried (N s).
    upper : float
        Largest impulse tried (N s).
    resolution : float
        Bisection stops when the bracket is narrower than this (N s).

    Returns
    -------
    ImpactThreshold
    """
    if not (start > 0 and upper >= start and resolution > 0):
        raise ConfigurationError("impact_threshold needs 0 < start <= upper and resolution > 0")
    base = base_scenario(name, overrides, duration, seed)
    runs = []
    quiet, _ = run_fault(name, catalogue(())[0], base)
    if quiet.status != "ok":
        return ImpactThreshold(name, None, None, runs,
                               note=f"falls without a push at {quiet.diverged_at:.3f} s ({quiet.reason})")

    def ok(impulse: float) -> bool:
        fault = _impact(impulse)
        outcome, _ = run_fault(name, fault, base)
        runs.append((float(impulse), outcome.status, outcome.diverged_at, impact_time(base)))
        return outcome.status == "ok"

    lo, hi = None, None
    x = start
    while x <= upper * (1 + 1e-12):
        if ok(x):
            lo = x
            x *= 2.0
        else:
            hi = x
            break
    if hi is None:
        return ImpactThreshold(name, lo, None, runs)
    while lo is None:  # even the first push drops it: halve until one is recovered
        x = 0.5 * hi
        if x < resolution:
            return ImpactThreshold(name, None, hi, runs)
        if ok(x):
            lo = x
        else:
            hi = x
    while hi - lo > resolution:
        mid = 0.5 * (lo + hi)
        if ok(mid):
            lo = mid
        else:
            hi = mid
    return ImpactThreshold(name, lo, hi, runs)
