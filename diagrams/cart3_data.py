"""Data runs of the triple cart's learned models (docs/gp.md#triple-cart-reproduce-ceic-gp).

The robot with the scenario's reality gap under the flat CEIC (tuned gains) on a given model
plus an input dither, one run per ``data_runs`` entry (the reference's amplitude and frequency
varied); a run that falls is kept up to its fall (:func:`data_runs`, the identification) or up
to :data:`~eic_drake.gp.data.FALL_MARGIN` s before it (:func:`collect_cart_data`, the ``plain``
GP's targets, as :func:`eic_drake.gp.data.collect` does for the Furuta and the leg).
"""

import dataclasses
import sys

import numpy as np

from eic_drake.closed_loop import build_closed_loop
from eic_drake.controllers.ceic import CascadeGains, CeicController
from eic_drake.dynamics import DynamicsModel
from eic_drake.errors import ConfigurationError
from eic_drake.experiment import initial_conditions
from eic_drake.gp.data import FALL_MARGIN, DitheredController, filter_like_acceleration
from eic_drake.gp.estimator import acceleration_extra
from eic_drake.trajectory import SumOfSinusoids



def data_reference(scenario) -> list:
    """The reference of the data runs (the default one when the scenario has none, as in ``analyze``).

    Parameters
    ----------
    scenario : CeicGpScenario
        The scenario.
    """
    return scenario.reference.get("x") or [[2.0, 0.8]]


def training_scenario(scenario):
    """The scenario of the data runs (its ``training_gap_options`` as the gap options).

    Parameters
    ----------
    scenario : CeicGpScenario
        The scenario.
    """
    if scenario.training_gap_options is None:
        return scenario
    return dataclasses.replace(scenario, gap_options=dict(scenario.training_gap_options), training_gap_options=None)


def data_runs(scenario, model: DynamicsModel, gains, initial_state: dict, progress: bool = False):
    """The data runs on the robot with the scenario's gap: the flat CEIC on ``model`` with the
    tuned gains plus the input dither, one run per ``data_runs`` entry, each cut at its fall.

    Returns ``[(log, keep_fall, keep_margin)]``: the run's log, the samples before the fall
    (all of them when it balanced) and those up to :data:`~eic_drake.gp.data.FALL_MARGIN` s
    before it.

    Parameters
    ----------
    scenario : CeicGpScenario
        The scenario (``data_runs``, ``dither``, ``data_duration``, gap and seed).
    model : DynamicsModel
        The data controller's model.
    gains : (sequence, sequence)
        The flat cascade's ``(a0..a3, b0..b3)``.
    initial_state : dict
        Initial joint offsets of every run.
    progress : bool
        A line on stderr for each run that falls.
    """
    from eic_drake.simulation import simulate

    scenario = training_scenario(scenario)
    T, bw = 1.0 / scenario.rate, scenario.estimator_bandwidth
    base_scenario = dataclasses.replace(scenario, variant="flat")
    out = []
    for amp, freq in scenario.data_runs:
        terms = [[[float(t[0]) * amp, float(t[1]) * freq] for t in data_reference(scenario)]]

        def factory():
            ctrl = CeicController(model, CascadeGains(list(gains[0]), list(gains[1])), scenario.rate, variant="flat")
            return DitheredController(ctrl, [scenario.dither], T)

        loop = build_closed_loop(scenario.robot, lambda partition: factory(), rate=scenario.rate,
                                 gap=base_scenario.reality_gap(), seed=scenario.seed, reference_terms=terms,
                                 input_limit=scenario.input_limit, estimator_bandwidth=bw, extra=acceleration_extra)
        q0, v0 = initial_conditions(dataclasses.replace(base_scenario, initial_state=dict(initial_state)),
                                    loop.partition, SumOfSinusoids(terms))
        log = simulate(loop, scenario.data_duration, q0, v0, label="cart data")
        if log.status == "interrupted":
            raise KeyboardInterrupt("cart data run interrupted")
        keep = keep_margin = len(log.t)
        if log.status != "ok":
            keep = int(np.searchsorted(log.t, log.diverged_at))
            keep_margin = int(np.searchsorted(log.t, log.diverged_at - FALL_MARGIN))
            if progress:
                print(f"  cart data run (reference × [{amp}, {freq}], model '{model.name}') fell at "
                      f"{log.diverged_at:.2f} s: its samples before the fall are kept", file=sys.stderr, flush=True)
        out.append((log, keep, keep_margin))
    return out


def collect_cart_data(scenario, model: DynamicsModel, gains, initial_state: dict):
    """Data runs of the cart (module comment above); returns ``(X, Y, t)`` in plant coordinates.

    Targets ``H^e = B ũ − D(q̂) q̂̈ − H(q̂, q̂̇)`` for ``model`` (default: the physical model),
    which also runs the data controller. A run that falls keeps its samples up to
    :data:`~eic_drake.gp.data.FALL_MARGIN` s before the fall (as :func:`eic_drake.gp.data.collect`).

    Parameters
    ----------
    scenario : CeicGpScenario
        The scenario.
    model : DynamicsModel
        The model of the data controller and of the targets.
    gains : (sequence, sequence)
        The data controller's ``(a0..a3, b0..b3)``.
    initial_state : dict
        Initial joint offsets of every run.

    Raises
    ------
    ConfigurationError
        If no run keeps a sample after the first second.
    """
    physical = model
    N = physical.n + physical.m
    T, bw = 1.0 / scenario.rate, scenario.estimator_bandwidth
    Xs, Ys, ts = [], [], []
    for log, _, keep in data_runs(scenario, physical, gains, initial_state):
        u_f = filter_like_acceleration(log.u, T, bw)
        q = filter_like_acceleration(log.estimate[:, :N], T, bw)
        v = filter_like_acceleration(log.estimate[:, N:], T, bw)
        a = log.extra["a_est"]
        B = physical.partition.actuation_matrix()
        Y = np.empty_like(q)
        for k in range(len(log.t)):
            D, H = physical.plant_dynamics(q[k], v[k])
            Y[k] = B @ u_f[k] - D @ a[k] - H
        use = (log.t >= 1.0) & (np.arange(len(log.t)) < keep)  # causal filters: the cut keeps what it keeps
        Xs.append(np.hstack([q, v, a])[use])
        Ys.append(Y[use])
        ts.append(log.t[use])
    if sum(len(t) for t in ts) == 0:
        raise ConfigurationError("every cart data run lost balance within its first second: reduce the dither "
                                 "or the reference")
    return np.vstack(Xs), np.vstack(Ys), np.concatenate(ts)
