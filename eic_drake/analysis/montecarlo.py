"""Monte Carlo over seeded variations of an experiment, on any ``concurrent.futures.Executor``.

Run ``i`` of a study with base seed ``s0`` uses the scenario seed ``s = s0 + i`` — which
draws the reality gap's parameter errors and the encoders' noise sequence — and a
variation drawn from ``numpy.random.default_rng([s, 4242])``. The default variation
(:func:`default_variation`):

- ``seed = s``;
- every joint's initial position uniform in a box around the scenario's
  ``initial_state``: ``± box["actuated"]`` (default 0.05 rad or m) for actuated joints,
  ``± box["unactuated"]`` (default 0.05 rad) for unactuated ones, or per-joint half-widths
  given by joint name; initial velocities are the scenario's (actuated joints at the
  reference velocity);
- where the experiment learns (its scenario has ``nominal`` and ``points``, the GP
  experiments): the training subset. A scenario field named in
  :data:`TRAINING_SEED_FIELDS` gets its own draw; without one the subset follows the
  scenario ``seed``, which changes every run: the GP experiments of ``diagrams/gp.py``
  draw their ``points`` training samples with that seed (``eic_drake.gp.data.draw``), so
  each run trains (or loads from the cache) its own model.

Experiments with other needs register their own variation with :func:`register_variation`.
The variations are drawn in the calling process, so each task sent to a worker is plain
data (experiment name and overrides): the worker builds the diagram itself (diagrams,
simulators and contexts cannot be pickled, docs/drake-notes.md) and returns a plain record. Same
seeds give identical records whatever the executor and the number of workers (only the
wall times differ).

Summary: the balanced fraction, the distribution of mean ``|e|`` per coordinate over the
balanced runs, and the empirical η — the fraction of completed runs in which ``‖e‖ ≤ r``
held at every sample after convergence, with each run's own Theorem 1 radius ``r``
(:mod:`eic_drake.analysis.lyapunov`; a run that diverged, or whose bound does not exist,
counts as not held) — with 95 % Wilson intervals.

Nothing is lost: each record is appended to ``records.jsonl`` as it completes; an
interrupted study returns (and the command writes) the records so far, and ``done``
(``--resume``) continues it; the default pool's workers never outlive the parent
(:mod:`eic_drake.analysis.workers`, docs/errors.md#interrupts). A run that raises is recorded as
``failed`` with its seed and error and left out of those fractions (it is a software
failure, not an outcome); it is never lost.
"""

from __future__ import annotations

import copy
import dataclasses
import math
import multiprocessing
import os
import sys
import time
import traceback
from concurrent.futures import FIRST_COMPLETED, Executor, ProcessPoolExecutor, wait
from pathlib import Path
from typing import Callable, Optional

import numpy as np

from ..errors import ConfigurationError
from ..experiment import check_output_dir, make_scenario, run_experiment
from ..robots import make_plant, partition_of
from .montecarlo_summary import held, summarize, wilson_interval  # noqa: F401  (public)
from .workers import stop_pool, worker_init

#: Default half-widths of the initial-state box (rad or m).
DEFAULT_BOX = {"actuated": 0.05, "unactuated": 0.05}

#: Scenario fields that seed a GP training-subset draw (varied per run when present).
TRAINING_SEED_FIELDS = ("training_seed", "subset_seed", "data_seed", "gp_seed")

#: Experiment name -> variation function (see :func:`register_variation`).
_VARIATIONS: dict = {}


def register_variation(name: str, fn: Callable):
    """Use ``fn(scenario, index, seed, rng, box, joints) -> overrides`` for experiment ``name``.

    ``fn`` must be a module-level function (the study draws variations in the calling
    process; only its overrides go to the workers).

    Parameters
    ----------
    name : str
        Experiment name.
    fn : callable
        The variation (as :func:`default_variation`).
    """
    _VARIATIONS[name] = fn


def box_half_widths(box, joints: list, actuated: list) -> dict:
    """Joint -> half-width of the initial-state box from ``box`` (see module docstring).

    Parameters
    ----------
    box : dict or None
        ``actuated`` / ``unactuated`` half-widths and per-joint ones (default :data:`DEFAULT_BOX`).
    joints : list of str
        The robot's joints (plant order).
    actuated : list of bool
        Whether each joint is actuated.
    """
    box = dict(DEFAULT_BOX if box is None else box)
    unknown = [k for k in box if k not in ("actuated", "unactuated") and k not in joints]
    if unknown:
        raise ConfigurationError(f"initial-state box: unknown joint(s) {', '.join(unknown)} "
                                 f"(joints: {', '.join(joints)}; or 'actuated', 'unactuated')")
    out = {}
    for joint, act in zip(joints, actuated):
        w = box.get(joint, box.get("actuated" if act else "unactuated",
                                   DEFAULT_BOX["actuated" if act else "unactuated"]))
        w = float(w)
        if not (math.isfinite(w) and w >= 0):
            raise ConfigurationError(f"initial-state box half-width of '{joint}' must be >= 0, got {w}")
        out[joint] = w
    return out


def default_variation(scenario, index: int, seed: int, rng, box: dict, joints: list) -> dict:
    """Overrides of run ``index``: seed, initial state in the box, GP subset seed.

    Parameters
    ----------
    scenario : Scenario
        The study's base scenario (overrides applied).
    index, seed : int
        Run index and its scenario seed.
    rng : numpy.random.Generator
        Seeded from ``[seed, 4242]``.
    box : dict
        Joint -> half-width (:func:`box_half_widths`).
    joints : list of str
        Plant joint names.

    Returns
    -------
    dict of scenario overrides (replace semantics at each key).
    """
    over = {"seed": int(seed)}
    nominal = dict(getattr(scenario, "initial_state", {}) or {})
    state = {}
    for joint in joints:
        w = box.get(joint, 0.0)
        state[joint] = float(nominal.get(joint, 0.0)) + (float(rng.uniform(-w, w)) if w > 0 else 0.0)
    over["initial_state"] = state
    for field in TRAINING_SEED_FIELDS:
        if hasattr(scenario, field):
            over[field] = int(rng.integers(0, 2 ** 31 - 1))
    return over


def _merge(base: dict, extra: dict) -> dict:
    out = copy.deepcopy(base)
    for key, value in extra.items():
        out[key] = copy.deepcopy(value)
    return out


def plan_runs(name: str, runs: int, *, overrides: Optional[dict] = None, duration: Optional[float] = None,
              base_seed: int = 0, box=None, variation: Optional[Callable] = None) -> list:
    """The study's tasks (plain data): ``[{name, index, seed, overrides, variation}, …]``.

    Parameters
    ----------
    name : str
        Experiment name.
    runs : int
        Number of runs.
    overrides : dict, optional
        Scenario overrides common to all runs.
    duration : float, optional
        Simulated seconds per run.
    base_seed : int
        Run ``i`` uses seed ``base_seed + i``.
    box : dict, optional
        Initial-state box (:func:`box_half_widths`).
    variation : callable, optional
        Replaces the experiment's variation.
    """

    if not (isinstance(runs, (int, np.integer)) and runs >= 1):
        raise ConfigurationError(f"runs must be a positive integer, got {runs!r}")
    base = copy.deepcopy(overrides) if overrides else {}
    if duration is not None:
        base["duration"] = float(duration)
    scenario = make_scenario(name, base)
    part = partition_of(make_plant(scenario.robot))
    joints = list(part.joint_names)
    widths = box_half_widths(box, joints, list(part.actuated))
    vary = variation or _VARIATIONS.get(name, default_variation)
    tasks = []
    for i in range(int(runs)):
        seed = int(base_seed) + i
        rng = np.random.default_rng([seed, 4242])
        var = vary(scenario, i, seed, rng, widths, joints)
        tasks.append({"name": name, "index": i, "seed": seed, "overrides": _merge(base, var),
                      "variation": var})
    return tasks


def _plain(obj):
    """JSON-able copy (numpy scalars and arrays to Python)."""
    if isinstance(obj, dict):
        return {str(k): _plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_plain(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, (np.floating, np.integer, np.bool_)):
        return obj.item()
    return obj


_LYAPUNOV_KEYS = ("available", "reason", "gamma", "r", "d1", "d2", "denominator_positive", "inside_fraction",
                  "convergence_window",
                  "held_after_convergence", "max_error_after_convergence", "envelope_holds", "converged_after")


_BOUND_KEYS = ("available", "reason", "radius", "ratio", "observed_max", "inside_fraction", "contained_fraction",
               "radius_orbit", "ratio_orbit")


def run_one(task: dict) -> dict:
    """Run one task of a study and return its record (plain data; never raises).

    The function an executor runs: it takes and returns only plain data, builds the
    diagram in the worker, and catches every exception into a ``failed`` record.

    Parameters
    ----------
    task : dict
        One task of :func:`plan_runs`.
    """
    start = time.perf_counter()
    record = {"index": int(task["index"]), "seed": int(task["seed"]), "variation": _plain(task["variation"])}
    try:

        result = run_experiment(task["name"], task["overrides"], plots=False)
        m = result.metrics
        lyap = m.get("lyapunov", {"available": False, "reason": "no lyapunov section"})
        record.update({
            "status": m["status"],
            "balanced": m["status"] == "ok",
            "diverged_at": m["diverged_at"],
            "reason": m.get("reason", ""),
            "final_time": m.get("final_time"),
            "errors": {k: v["mean"] for k, v in m["errors"].items()},
            "error_norm": m["error_norm"]["mean"],
            "lyapunov": {k: lyap.get(k) for k in _LYAPUNOV_KEYS if k in lyap},
            "bound": {k: m.get("bound", {}).get(k) for k in _BOUND_KEYS if k in m.get("bound", {})},
            "error": None,
        })
        for key in ("errors_before_impact", "errors_after_impact"):  # a push inside the window
            if key in m:
                record[key] = {k: v["mean"] for k, v in m[key].items()}
    except Exception as exc:  # recorded, never lost
        record.update({"status": "failed", "balanced": False, "diverged_at": None,
                       "reason": "raised", "errors": {}, "error_norm": None, "lyapunov": {},
                       "error": f"{type(exc).__name__}: {exc}",
                       "traceback": traceback.format_exc(limit=6)[-2000:]})
    record["wall_s"] = time.perf_counter() - start
    record["worker_pid"] = os.getpid()
    return _plain(record)


def _lost_with_executor(exc: BaseException) -> bool:
    """A future that ended because its executor went away (Dask scheduler lost, cancelled)."""
    from concurrent.futures import CancelledError

    return isinstance(exc, CancelledError) or type(exc).__name__ in (
        "CancelledError", "FutureCancelledError", "CommClosedError")


def _failed_record(task: dict, exc: BaseException) -> dict:
    """Record of a task whose future itself failed (worker died, pickling, cancelled)."""
    return {"index": int(task["index"]), "seed": int(task["seed"]), "variation": _plain(task["variation"]),
            "status": "failed", "balanced": False, "diverged_at": None, "reason": "raised", "errors": {},
            "error_norm": None, "lyapunov": {}, "error": f"{type(exc).__name__}: {exc}",
            "wall_s": None, "worker_pid": None}


@dataclasses.dataclass
class MonteCarloResult:
    """Records (one per run, by index) and their summary.

    Parameters
    ----------
    name : str
        Experiment name.
    records : list of dict
        One plain record per run (:func:`run_one`), sorted by index.
    summary : dict
        :func:`summarize` of the records.
    options : dict
        The study's settings (runs, base seed, box, executor, wall time).
    """

    name: str
    records: list
    summary: dict
    options: dict

    def comparable(self) -> list:
        """Records without timing and process fields (identical for identical seeds)."""
        drop = ("wall_s", "worker_pid", "traceback")
        return [{k: v for k, v in r.items() if k not in drop} for r in self.records]

    def to_dict(self) -> dict:
        return {"experiment": self.name, "options": self.options, "summary": self.summary,
                "records": self.records}


def _progress_line(name, done, total, failed, balanced, start, out):
    elapsed = time.perf_counter() - start
    eta = elapsed / done * (total - done) if done else float("nan")
    line = (f"montecarlo {name}: {done}/{total} runs done, {balanced} balanced, {failed} failed, "
            f"{elapsed:.0f} s elapsed" + (f", ~{eta:.0f} s left" if done < total else ""))
    end = "\r" if getattr(out, "isatty", lambda: False)() and done < total else "\n"
    print(line, file=out, end=end, flush=True)


def run_monte_carlo(name: str, runs: int, executor: Optional[Executor] = None, workers: Optional[int] = None,
                    overrides: Optional[dict] = None, *, duration: Optional[float] = None, base_seed: int = 0,
                    box=None, variation: Optional[Callable] = None, progress: bool = True,
                    progress_stream=None, start_method: str = "spawn", records_path=None,
                    done: Optional[list] = None, health: Optional[Callable] = None) -> MonteCarloResult:
    """Run ``runs`` seeded variations of experiment ``name`` and summarise them.

    Each record is appended to ``records_path`` (one JSON line) as it completes, so an
    interrupted study keeps every finished run and can be resumed (``done``). Ctrl-C
    (or SIGTERM through the command line) stops the workers and returns the records so
    far with ``options["status"] == "interrupted"`` (docs/errors.md#interrupts).

    Parameters
    ----------
    name : str
        Experiment name.
    runs : int
        Number of runs N.
    executor : concurrent.futures.Executor, optional
        Where the runs go (e.g. a Dask ``Client.get_executor()``). Default: a
        ``ProcessPoolExecutor(workers)`` created and shut down here (its workers ignore
        Ctrl-C and exit when the parent goes away).
    workers : int, optional
        Worker processes of the default executor (default: CPU count).
    overrides : dict, optional
        Scenario overrides common to all runs (``--set``).
    duration : float, optional
        Simulated seconds per run (default: the scenario's).
    base_seed : int
        Run ``i`` uses scenario seed ``base_seed + i``.
    box : dict, optional
        Initial-state box half-widths (module docstring).
    variation : callable, optional
        Replaces the experiment's variation (:func:`register_variation`).
    progress : bool
        Print a progress line to ``progress_stream`` (stderr) as runs finish.
    progress_stream : file, optional
        Where progress lines go (default ``sys.stderr``).
    start_method : str
        ``multiprocessing`` start method of the default executor (``spawn``: workers
        import Drake afresh).
    records_path : path, optional
        Append each record to this JSON-lines file as it completes.
    done : list of dict, optional
        Records of an earlier, interrupted study of the same settings (``--resume``):
        their runs are not run again.
    health : callable, optional
        Called about every second while waiting; raises (e.g. the Dask scheduler went
        away) to end the study, the records so far kept in ``records_path``.

    Returns
    -------
    MonteCarloResult
    """
    from ..io import append_line, json_line

    tasks = plan_runs(name, runs, overrides=overrides, duration=duration, base_seed=base_seed, box=box,
                      variation=variation)
    records = [r for r in (done or []) if 0 <= int(r.get("index", -1)) < len(tasks)]
    finished = {int(r["index"]) for r in records}
    pending = [t for t in tasks if t["index"] not in finished]
    out = progress_stream if progress_stream is not None else sys.stderr
    own = executor is None and bool(pending)
    if own:
        workers = int(workers or os.cpu_count() or 1)
        if workers < 1:
            raise ConfigurationError(f"workers must be >= 1, got {workers}")
        executor = ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context(start_method),
                                       initializer=worker_init, initargs=(os.getpid(),))
    kind = type(executor).__name__ if executor is not None else "none (resumed, all runs done)"
    start = time.perf_counter()
    status = "complete"
    futures: dict = {}
    try:
        futures = {executor.submit(run_one, task): task for task in pending}
        n_failed = sum(r["status"] == "failed" for r in records)
        n_bal = sum(bool(r["balanced"]) for r in records)
        last = 0.0
        lost = 0
        waiting = set(futures)
        while waiting:
            ready, waiting = wait(waiting, timeout=1.0, return_when=FIRST_COMPLETED)
            if health is not None:
                health()
            for fut in ready:
                task = futures[fut]
                try:
                    rec = fut.result()
                except BaseException as exc:  # the worker died or the task could not be sent
                    if isinstance(exc, KeyboardInterrupt):
                        raise
                    if _lost_with_executor(exc):
                        lost += 1  # not a result of the run: not recorded, --resume runs it again
                        continue
                    rec = _failed_record(task, exc)
                records.append(rec)
                if records_path is not None:
                    append_line(records_path, json_line(rec))
                n_failed += rec["status"] == "failed"
                n_bal += bool(rec["balanced"])
                now = time.perf_counter()
                if progress and (now - last > 0.5 or len(records) == len(tasks)):
                    _progress_line(name, len(records), len(tasks), n_failed, n_bal, start, out)
                    last = now
        if lost:
            if health is not None:
                health()
            raise ConfigurationError(f"{lost} runs were lost with the executor (cancelled or its connection "
                                     "closed); the records so far are in records.jsonl (--resume continues)")
    except KeyboardInterrupt:
        status = "interrupted"
        for fut in futures:
            fut.cancel()
        if progress:
            print(f"montecarlo {name}: interrupted after {len(records)}/{len(tasks)} runs", file=out, flush=True)
    finally:
        if own:
            if status == "complete" and len(records) == len(tasks):
                executor.shutdown(wait=True)
            else:
                stop_pool(executor)
    records.sort(key=lambda r: r["index"])
    wall = time.perf_counter() - start
    options = {"runs": int(runs), "base_seed": int(base_seed), "duration": duration,
               "overrides": _plain(overrides or {}), "box": _plain(box if box is not None else DEFAULT_BOX),
               "executor": kind, "workers": workers if own else None, "wall_s": wall,
               "variation": getattr(variation or _VARIATIONS.get(name, default_variation), "__name__", "custom"),
               "status": status, "resumed": len(finished)}
    summary = summarize(records)
    return MonteCarloResult(name, records, summary, options)


#: Files of a study (removed with an earlier study in the same folder, unless resumed).
STUDY_FILES = ("montecarlo.json", "montecarlo.png", "records.jsonl", "study.json")


def write_outputs(result: MonteCarloResult, out_dir) -> list:
    """Write ``montecarlo.json`` (options, summary, records; written last) and ``montecarlo.png``.

    Both are staged and renamed into place; ``montecarlo.json`` names the study's files
    (``records.jsonl`` if present, ``montecarlo.png``) with their sha256 (docs/errors.md).

    Parameters
    ----------
    result : MonteCarloResult
        The study.
    out_dir : str or pathlib.Path
        Output folder (created).
    """
    from ..io import StagedRun

    path = check_output_dir(out_dir)
    with StagedRun(path) as stage:
        plot = plot_monte_carlo(result, stage.staging)
        stage.adopt([plot])
        existing = [n for n in ("records.jsonl", "study.json") if (path / n).is_file()]
        written = stage.commit("montecarlo.json", result.to_dict(), existing=existing)
    return [written[-1]] + [p for p in written[:-1] if p.name == "montecarlo.png"]


def plot_monte_carlo(result: MonteCarloResult, out_dir) -> Path:
    """Histograms of mean ``|e|`` per coordinate and per-run ``max ‖e‖`` vs ``r``.

    Parameters
    ----------
    result : MonteCarloResult
        The study.
    out_dir : str or pathlib.Path
        Existing output folder (``montecarlo.png`` is written there).
    """
    from ..plotting import _finish, plt  # here: importing plotting selects the Agg backend

    s = result.summary
    balanced = [r for r in result.records if r["balanced"]]
    coords = list(s["mean_abs_error"])
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8))
    ax = axes[0]
    for c in coords:
        vals = [r["errors"].get(c) for r in balanced if r["errors"].get(c) is not None]
        if vals:
            ax.hist(vals, bins=max(5, min(30, len(vals) // 3 or 5)), alpha=0.6, label=c)
    ax.set_xlabel("mean |e| per run (rad or m)")
    ax.set_ylabel("runs")
    ax.legend(fontsize=8)
    bf = s["balanced_fraction"]
    ax.set_title(f"{result.name}: {s['balanced']}/{s['completed']} balanced"
                 + (f" ({100 * bf:.1f} %)" if bf is not None else ""), fontsize=10)
    ax = axes[1]
    pts = [((r["lyapunov"] or {}).get("r"), (r["lyapunov"] or {}).get("max_error_after_convergence"))
           for r in balanced]
    pts = [(a, b) for a, b in pts if a is not None and b is not None]
    if pts:
        rr, ee = np.array(pts).T
        ax.loglog(rr, ee, "o", ms=3)
        lo, hi = min(rr.min(), ee.min()) / 2, max(rr.max(), ee.max()) * 2
        ax.loglog([lo, hi], [lo, hi], "k--", lw=0.8, label="max ‖e‖ = r")
        ax.legend(fontsize=8)
    ax.set_xlabel("Theorem 1 radius r")
    ax.set_ylabel("max ‖e‖ after convergence")
    eta = s["eta"]
    lo, hi = s["eta_interval"]
    ax.set_title("η = " + ("-" if eta is None else f"{eta:.3f} [{lo:.3f}, {hi:.3f}] (95 % Wilson)"), fontsize=10)
    return _finish(fig, Path(out_dir) / "montecarlo.png")
