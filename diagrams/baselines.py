"""Model-based baselines beside the EIC family (docs/baselines.md).

- ``furuta-tvlqr``, ``leg3-tvlqr``: Drake's finite-horizon (time-varying) LQR along the
  model's own rollout of ``furuta-eic``, ``leg3-peic`` (gap ``none``, no push): a
  dynamically feasible trajectory for the reference
  (:class:`~eic_drake.controllers.lqr.TvlqrController`). On the triple cart the Riccati
  integration diverges from the final time on (docs/baselines.md#tvlqr), so there is no
  ``cart3-tvlqr`` yet;
- ``leg3-lqr``: the discrete LQR with output-regulation feed-forward
  (:class:`~eic_drake.controllers.lqr.LqrController`) on the 3-link leg, same robot, gap,
  reference, coordinates and rate as ``leg3-peic``.

(``furuta-lqr`` lives in :mod:`diagrams.furuta`, ``cart3-lqr`` in :mod:`diagrams.cart3`.)
"""

import dataclasses

from eic_drake.experiment import Experiment
from eic_drake.lqr_setup import LqrScenario, LqrWeights, TvlqrScenario, build_lqr_setup, build_tvlqr_setup

from .furuta import furuta_lqr_scenario
from .leg3 import leg3_peic_scenario

#: LQR weights of the leg (controller coordinates [θ1, θ2, θ3_abs, θ̇1, θ̇2, θ̇3_abs]; inputs N m).
LEG3_LQR_Q = [100.0, 100.0, 100.0, 1.0, 1.0, 1.0]
LEG3_LQR_R = [1.0, 1.0]


def _lqr_from(base, q, r) -> LqrScenario:
    fields = {f.name: getattr(base, f.name) for f in dataclasses.fields(LqrScenario)
              if hasattr(base, f.name) and f.name != "lqr"}
    return LqrScenario(**fields, lqr=LqrWeights(q=list(q), r=list(r)))


def leg3_lqr_scenario() -> LqrScenario:
    """Default scenario of ``leg3-lqr``: ``leg3-peic``'s robot, gap, reference, coordinates and rate."""
    return _lqr_from(leg3_peic_scenario(), LEG3_LQR_Q, LEG3_LQR_R)


leg3_lqr = Experiment("leg3-lqr", "3-link leg, discrete LQR with output-regulation feed-forward (baseline)",
                      leg3_lqr_scenario, build_lqr_setup)


def _tvlqr_from(base, q, r, source: str) -> TvlqrScenario:
    fields = {f.name: getattr(base, f.name) for f in dataclasses.fields(TvlqrScenario)
              if hasattr(base, f.name) and f.name not in ("lqr", "trajectory_from")}
    return TvlqrScenario(**fields, lqr=LqrWeights(q=list(q), r=list(r)), trajectory_from=source)


def furuta_tvlqr_scenario() -> TvlqrScenario:
    """Default of ``furuta-tvlqr``: ``furuta-lqr``'s scenario and weights, trajectory from ``furuta-eic``."""
    base = furuta_lqr_scenario()
    return _tvlqr_from(base, base.lqr.q, base.lqr.r, "furuta-eic")


def leg3_tvlqr_scenario() -> TvlqrScenario:
    """Default of ``leg3-tvlqr``: ``leg3-lqr``'s scenario and weights, trajectory from ``leg3-peic``."""
    return _tvlqr_from(leg3_peic_scenario(), LEG3_LQR_Q, LEG3_LQR_R, "leg3-peic")


furuta_tvlqr = Experiment("furuta-tvlqr", "Furuta pendulum, time-varying LQR along the model's rollout (baseline)",
                          furuta_tvlqr_scenario, build_tvlqr_setup)
leg3_tvlqr = Experiment("leg3-tvlqr", "3-link leg, time-varying LQR along the model's rollout of PEIC (baseline)",
                        leg3_tvlqr_scenario, build_tvlqr_setup)
