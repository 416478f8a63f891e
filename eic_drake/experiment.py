"""Experiments: a named scenario plus a builder, run into logs, metrics and plots.

An :class:`Experiment` pairs a default scenario (dataclass) with ``build(scenario) ->
Setup``. The papers' experiments live in ``eic_drake.diagrams`` (one module per platform)
and are named in the string table :data:`eic_drake.registry.EXPERIMENTS`; an experiment's
module is imported only when that experiment is asked for (docs/architecture.md#registry).
:func:`run_experiment` simulates a setup and returns a :class:`RunResult`;
:func:`save_result` writes ``log.npz``, ``metrics.json`` and the PNG plots.

``log.npz`` keys (public contract): ``t`` (T), ``q``, ``v`` (true plant positions and
velocities, T×N, columns in ``joint_names`` order), ``u`` (T×n, applied after saturation),
``q_ref`` (T×n), ``q_bem`` (T×m, controller coordinates), ``joint_names``, ``actuated``;
and, added: ``v_ref``, ``q_ctrl`` (true state in controller coordinates),
``coordinate_names``, ``q_est``, ``v_est``, ``null_space`` (``V_nᵀ e_a``),
``diagnostics``, ``diagnostics_names``, ``joint_units`` and ``coordinate_units`` (``rad``
or ``m`` beside ``joint_names`` and ``coordinate_names``, docs/robots.md#units), and any
extra logs of the experiment.
"""

from __future__ import annotations

import copy
import dataclasses
from pathlib import Path
from typing import Callable, Optional

import numpy as np

from . import registry
from .closed_loop import ClosedLoop, build_closed_loop
from .errors import ConfigurationError
from .operating_point import upright_of
from .outputs import OUTPUT_PATTERNS, remove_stale_outputs  # noqa: F401  (public: used by ``run``)
from .push import Impact
from .robot_description import robot_weld
from .run_inputs import impact_of, initial_conditions, reference_terms  # noqa: F401  (public)
from .run_record import compute_metrics, log_arrays  # noqa: F401  (public)
from .scenario import Scenario, apply_overrides
from .simulation import RunLog, simulate
from .trajectory import SumOfSinusoids


@dataclasses.dataclass
class Setup:
    """A built experiment, ready to simulate.

    Attributes
    ----------
    loop : ClosedLoop
        The closed-loop diagram and its handles (:func:`~eic_drake.closed_loop.build_closed_loop`).
    q0, v0 : (N,) ndarray
        Initial plant positions and velocities (plant joint order).
    impact : Impact, optional
        The tip push, if the scenario has a disturbance (a ``push`` block of the loop).
    bem_guess : (m,) ndarray, optional
        Warm start of the controller's first BEM solve (controller coordinates).
    input_unit : str
        Unit of ``u`` (``"V"`` behind a DC motor, else ``"N m"`` or ``"N"``).
    unactuated_bound : float
        Balance is lost when an unactuated coordinate exceeds this (rad).
    actuated_bound : float, optional
        Also stop when an actuated coordinate exceeds this.
    upright : (N,) ndarray, optional
        The balanced configuration (plant order) that bounds, analysis and metrics are
        measured from (docs/robots.md#upright); ``None``: ``q = 0``.
    """

    loop: ClosedLoop
    q0: np.ndarray
    v0: np.ndarray
    impact: Optional[Impact] = None
    bem_guess: Optional[np.ndarray] = None
    input_unit: str = "N m"
    unactuated_bound: float = 1.2
    actuated_bound: Optional[float] = None
    upright: Optional[np.ndarray] = None


@dataclasses.dataclass
class Experiment:
    """A named experiment: default scenario and builder.

    Attributes
    ----------
    name : str
        Registry key (``eic-drake list``).
    description : str
        One line for ``eic-drake list``.
    default : callable
        ``default() -> Scenario``: a fresh default scenario.
    build : callable
        ``build(scenario) -> Setup``: the closed loop of a scenario.
    """

    name: str
    description: str
    default: Callable[[], Scenario]
    build: Callable[[Scenario], Setup]
    #: Extra metrics from a result: ``extra_metrics(result) -> dict`` (optional).
    extra_metrics: Optional[Callable] = None


#: Experiments added at run time with :func:`register` (name -> Experiment); the
#: papers' experiments are the string table :data:`eic_drake.registry.EXPERIMENTS`.
_ADDED: dict = {}
_LOADED: dict = {}


def register(experiment: Experiment) -> Experiment:
    """Add an experiment at run time (by name), beside those of :data:`eic_drake.registry.EXPERIMENTS`.

    Parameters
    ----------
    experiment : Experiment
        Registered under ``experiment.name`` (replacing one of the same name).

    Returns
    -------
    Experiment
        The argument, so that a module can write ``X = register(Experiment(...))``.
    """
    _ADDED[experiment.name] = experiment
    return experiment


def experiment_names() -> list:
    """Names of all experiments, sorted, without importing any experiment module."""
    return sorted(set(registry.EXPERIMENTS) | set(_ADDED))


def _load(name: str) -> Experiment:
    if name in _ADDED:
        return _ADDED[name]
    if name not in _LOADED:
        experiment = registry.load(registry.EXPERIMENTS[name])
        if not isinstance(experiment, Experiment) or experiment.name != name:
            raise ConfigurationError(f"registry entry of '{name}' ({registry.EXPERIMENTS[name]}) "
                                     "is not the Experiment of that name")
        _LOADED[name] = experiment
    return _LOADED[name]


def experiments() -> dict:
    """All experiments by name (imports every experiment module of the registry)."""
    return {name: _load(name) for name in experiment_names()}


def get_experiment(name: str) -> Experiment:
    """An experiment by name; :class:`ConfigurationError` naming the known ones otherwise.

    Only the module of that experiment is imported.

    Parameters
    ----------
    name : str
        Experiment name (``eic-drake list``).
    """
    if name not in _ADDED and name not in registry.EXPERIMENTS:
        raise ConfigurationError(f"unknown experiment '{name}': use one of {', '.join(experiment_names())}")
    return _load(name)


def make_scenario(name: str, overrides: Optional[dict] = None, duration: Optional[float] = None,
                  seed: Optional[int] = None) -> Scenario:
    """The default scenario of an experiment with overrides applied and validated.

    Parameters
    ----------
    name : str
        Experiment name (``eic-drake list``).
    overrides : dict, optional
        Nested scenario overrides (as parsed from ``--set KEY=VALUE``).
    duration : float, optional
        Shortcut for the ``duration`` key (simulated seconds).
    seed : int, optional
        Shortcut for the ``seed`` key.

    Returns
    -------
    Scenario
        A new scenario (the experiment's dataclass), checked by :meth:`Scenario.validate`.
    """
    scenario = get_experiment(name).default()
    over = copy.deepcopy(overrides) if overrides else {}
    if duration is not None:
        over["duration"] = duration
    if seed is not None:
        over["seed"] = seed
    return apply_overrides(scenario, over)


@dataclasses.dataclass
class RunResult:
    """Arrays (``log.npz``), metrics (``metrics.json``) and the scenario of a run.

    Attributes
    ----------
    name : str
        Experiment name.
    scenario : Scenario
        The scenario that was run.
    arrays : dict
        The ``log.npz`` content (module docstring lists the keys).
    metrics : dict
        The ``metrics.json`` content.
    setup : Setup
        The built closed loop (diagram, plant, controller handles).
    log : RunLog
        The raw simulation log.
    """

    name: str
    scenario: Scenario
    arrays: dict
    metrics: dict
    setup: Setup
    log: RunLog
    #: Files :func:`save_result` wrote for this run.
    written: list = dataclasses.field(default_factory=list)

    @property
    def input_unit(self) -> str:
        return self.setup.input_unit


# ----------------------------------------------------------------------------- helpers

def closed_loop_setup(scenario: Scenario, controller_factory: Callable, model, *, motor=None, extra=None,
                      input_unit: Optional[str] = None) -> Setup:
    """The closed loop of a scenario around a controller: the shared tail of every builder.

    Wires the scenario's robot, reality gap, seed, reference, input limit and estimator
    into :func:`~eic_drake.closed_loop.build_closed_loop`, and sets the initial state,
    impact and divergence bounds of the :class:`Setup`.

    Parameters
    ----------
    scenario : Scenario
        The scenario.
    controller_factory : callable
        ``controller_factory(partition) -> LeafSystem``.
    model : DynamicsModel
        The controller's model (its partition orders the reference; its unit names ``u``).
    motor : DcMotorParameters, optional
        DC motor between the saturation and the plant (then ``u`` is in volts).
    extra : callable, optional
        Passed to :func:`~eic_drake.closed_loop.build_closed_loop`.
    input_unit : str, optional
        Unit of ``u`` (default: V with a motor, else the model's).

    Returns
    -------
    Setup
    """
    from .robots import make_plant, partition_of

    terms = reference_terms(scenario, model.partition)
    reference = SumOfSinusoids(terms)
    robot_plant = make_plant(scenario.robot, weld=robot_weld(scenario))
    robot_partition = partition_of(robot_plant, source=str(scenario.robot))
    q_up = upright_of(scenario, robot_plant, robot_partition, reference)
    impact = impact_of(scenario, scenario.robot, robot_plant, robot_partition, q_up)
    loop = build_closed_loop(scenario.robot, controller_factory, rate=scenario.rate, gap=scenario.reality_gap(),
                             seed=scenario.seed, reference_terms=terms, input_limit=scenario.input_limit,
                             estimator_bandwidth=scenario.estimator_bandwidth, motor=motor, extra=extra,
                             impact=impact, weld=robot_weld(scenario))
    q0, v0 = initial_conditions(scenario, loop.partition, reference, q_up)
    if input_unit is None:
        input_unit = "V" if motor is not None else model.actuator.unit
    coords = getattr(model, "coordinates", None)
    T = coords.T if coords is not None else loop.partition.permutation()
    bem_guess = (T @ q_up)[loop.partition.n:] if np.any(q_up != 0) else None
    return Setup(loop=loop, q0=q0, v0=v0, impact=impact, input_unit=input_unit,
                 unactuated_bound=scenario.unactuated_bound, actuated_bound=scenario.actuated_bound,
                 upright=q_up, bem_guess=bem_guess)


def check_output_dir(out_dir) -> Path:
    """Create ``out_dir`` and check it is writable (before any simulation).

    Parameters
    ----------
    out_dir : str or pathlib.Path
        Output folder (created with its parents).

    Returns
    -------
    pathlib.Path
    """
    path = Path(out_dir)
    try:
        path.mkdir(parents=True, exist_ok=True)
        probe = path / ".eic_drake_write_test"
        probe.write_text("ok")
        probe.unlink()
    except OSError as exc:
        import errno

        if exc.errno == errno.ENOSPC:
            from .errors import DiskFullError

            raise DiskFullError(f"disk full: output folder '{path}' cannot be written") from None
        raise ConfigurationError(f"output folder '{path}' cannot be written: {exc.strerror or exc}") from None
    return path


# ----------------------------------------------------------------------------- running

def run_setup(name: str, scenario: Scenario, setup: Setup, progress: bool = False,
              extra_metrics: Optional[Callable] = None) -> RunResult:
    """Simulate a built setup and compute arrays and metrics.

    Parameters
    ----------
    name : str
        Experiment name (labels the result and progress lines).
    scenario : Scenario
        The scenario the setup was built from (duration, steady window).
    setup : Setup
        The built closed loop.
    progress : bool
        Progress lines on stderr.
    extra_metrics : callable, optional
        ``extra_metrics(result) -> dict`` merged into the metrics.

    Returns
    -------
    RunResult
    """
    log = simulate(setup.loop, scenario.duration, setup.q0, setup.v0,
                   unactuated_bound=setup.unactuated_bound, actuated_bound=setup.actuated_bound,
                   progress=progress, bem_guess=setup.bem_guess, label=name,
                   simulator_config=scenario.simulator_config, wall_limit=scenario.wall_limit,
                   upright=setup.upright)
    arrays = log_arrays(setup.loop, log)
    metrics = compute_metrics(name, scenario, setup, log, arrays)
    result = RunResult(name, scenario, arrays, metrics, setup, log)
    if extra_metrics is not None:
        metrics.update(extra_metrics(result))
    for hook in _hooks(registry.METRICS_HOOKS, _METRICS_HOOKS):
        metrics.update(hook(result) or {})
    return result


def run_experiment(name: str, overrides: Optional[dict] = None, *, duration: Optional[float] = None,
                   seed: Optional[int] = None, scenario: Optional[Scenario] = None, out_dir=None,
                   progress: bool = False, plots: bool = True) -> RunResult:
    """Build and run an experiment; write its files to ``out_dir`` when given.

    Parameters
    ----------
    name : str
        Experiment name (``eic-drake list``).
    overrides : dict, optional
        Nested scenario overrides (as from ``--set``).
    duration, seed : optional
        Shortcuts for the ``duration`` and ``seed`` keys.
    scenario : Scenario, optional
        A complete scenario (then ``overrides`` apply on top of it).
    out_dir : path, optional
        Folder for ``log.npz``, ``metrics.json`` and plots (checked before simulating).
    progress : bool
        Progress lines on stderr.
    plots : bool
        Write PNG plots with the files.
    """
    experiment = get_experiment(name)
    if scenario is None:
        scenario = make_scenario(name, overrides, duration, seed)
    else:
        over = copy.deepcopy(overrides) if overrides else {}
        if duration is not None:
            over["duration"] = duration
        if seed is not None:
            over["seed"] = seed
        scenario = apply_overrides(scenario, over)
    from .interrupts import raise_if_pending

    raise_if_pending()  # the command was interrupted during an earlier run: stop before building
    setup = experiment.build(scenario)  # a robot or controller that cannot be built creates no folder
    created = out_dir is not None and not Path(out_dir).exists()
    path = check_output_dir(out_dir) if out_dir is not None else None
    if path is not None:
        from .io import clear_previous_run

        clear_previous_run(path)  # an earlier run's files never sit beside this run's
    try:
        result = run_setup(name, scenario, setup, progress, experiment.extra_metrics)
        if path is not None:
            save_result(result, path, plots=plots)
    except KeyboardInterrupt:
        # Interrupted outside the simulation (before it started, while its metrics were
        # computed, or while the staged files were written): nothing complete was saved, so
        # the folder this call created goes too.
        if created and path.is_dir() and not any(path.iterdir()):
            path.rmdir()
        raise
    return result


def save_result(result: RunResult, out_dir, plots: bool = True) -> list:
    """Write ``log.npz``, the PNG plots and ``metrics.json`` (last) atomically; return the paths.

    The files are staged in the folder and renamed into place, ``metrics.json`` last with
    the names and sha256 of the run's files (docs/errors.md#output-folders); an
    interrupt or a full disk leaves no partial file (:class:`~eic_drake.errors.DiskFullError`).

    Parameters
    ----------
    result : RunResult
        The run.
    out_dir : str or pathlib.Path
        Output folder (created).
    plots : bool
        Also write the PNG plots (and those of registered plot hooks).
    """
    # Imported here: importing plotting selects matplotlib's file backend (Agg), which must
    # not happen when a notebook merely imports the run machinery.
    from .io import StagedRun, clear_previous_run
    from .plotting import plot_run

    path = check_output_dir(out_dir)
    clear_previous_run(path)  # an earlier run saved here (e.g. verify --out) is replaced, not mixed in
    with StagedRun(path) as stage:
        stage.write_npz("log.npz", result.arrays)
        if plots:
            stage.adopt(plot_run(result, stage.staging))
            for hook in _hooks(registry.PLOT_HOOKS, _PLOT_HOOKS):
                stage.adopt(list(hook(result, stage.staging) or []))
        written = stage.commit("metrics.json", result.metrics)
    result.written = [written[0], written[-1]] + written[1:-1]
    return list(result.written)


#: Functions ``hook(result, out_dir) -> [paths]`` adding plots to every saved run.
_PLOT_HOOKS: list = []


def add_plot_hook(hook: Callable):
    """Register a function that writes more plots for every saved run.

    Parameters
    ----------
    hook : callable
        ``hook(result, out_dir) -> list of paths``.
    """
    if hook not in _PLOT_HOOKS:
        _PLOT_HOOKS.append(hook)


#: Functions ``hook(result) -> dict`` whose items are added to every run's metrics
#: (after the experiment's ``extra_metrics``); a hook must not raise for a run it cannot
#: analyse but say why in its section.
_METRICS_HOOKS: list = []


def add_metrics_hook(hook: Callable):
    """Register a function whose dictionary is merged into every run's ``metrics.json``.

    Parameters
    ----------
    hook : callable
        ``hook(result) -> dict``; must not raise for a run it cannot analyse.
    """
    if hook not in _METRICS_HOOKS:
        _METRICS_HOOKS.append(hook)


def _hooks(entries, added) -> list:
    """The hooks of a registry table (loaded) followed by those added at run time, once each."""
    out = []
    for hook in [registry.load(e) for e in entries] + list(added):
        if hook not in out:
            out.append(hook)
    return out

