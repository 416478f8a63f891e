"""Scenario copies for the analyses: at the upright, or deterministic (docs/bounds.md#certified-bound)."""

from __future__ import annotations

import copy


def deterministic_copy(scenario):
    """A copy of a scenario without Coulomb friction, quantisation and noise (all else kept).

    Parameters
    ----------
    scenario : Scenario
        A validated scenario (left unchanged).
    """
    s = copy.deepcopy(scenario)
    if getattr(s, "training_gap_options", False) is None:  # a learned model keeps its training data
        s.training_gap_options = dict(s.gap_options)
    s.gap_options = dict(s.gap_options, noise_std=0.0, encoder_counts=0,
                         coulomb_actuated=0.0, coulomb_unactuated=0.0)
    return s.validate()


def analysis_copy(scenario):
    """A copy of a scenario at the upright: :func:`deterministic_copy` with zero reference, no
    push and no initial offset.

    Parameters
    ----------
    scenario : Scenario
        A validated scenario (left unchanged).
    """
    s = deterministic_copy(scenario)
    s.reference = {}
    s.disturbance = None
    s.initial_state = {}
    s.initial_velocity = {}
    return s.validate()
