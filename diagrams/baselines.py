"""Model-based baselines beside the EIC family (docs/baselines.md).

- ``furuta-tvlqr``, ``leg3-tvlqr``: Drake's finite-horizon (time-varying) LQR along the
  model's own rollout of ``furuta-eic``, ``leg3-peic`` (gap ``none``, no push): a
  dynamically feasible trajectory for the reference
  (:class:`~eic_drake.controllers.lqr.TvlqrController`);
- ``cart3-tvlqr``: the same along ``cart3-lqr``'s model rollout, designed in discrete time
  (:func:`~eic_drake.controllers.riccati.discrete_tvlqr`: Drake's continuous Riccati
  integration diverges on the cart, docs/baselines.md#tvlqr);
- ``leg3-lqr``: the discrete LQR with output-regulation feed-forward
  (:class:`~eic_drake.controllers.lqr.LqrController`) on the 3-link leg, same robot, gap,
  reference, coordinates and rate as ``leg3-peic``.

(``furuta-lqr`` lives in :mod:`diagrams.furuta`, ``cart3-lqr`` in :mod:`diagrams.cart3`.)
"""

import dataclasses

from eic_drake.experiment import Experiment
from eic_drake.lqr_setup import LqrScenario, LqrWeights, TvlqrScenario, build_lqr_setup, build_tvlqr_setup

from .cart3 import SMALL_INITIAL_STATE, Cart3LqrScenario, _setup, cart3_metrics, cart_model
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


@dataclasses.dataclass
class Cart3TvlqrScenario(Cart3LqrScenario):
    """TVLQR on the cart: ``cart3-lqr``'s scenario and weights, a nominal trajectory (docs/baselines.md#tvlqr).

    Attributes
    ----------
    trajectory_from : str
        Experiment whose model rollout (gap ``none``, no push) is the nominal trajectory.
    """

    trajectory_from: str = "cart3-lqr"


def cart3_tvlqr_scenario() -> Cart3TvlqrScenario:
    """Default of ``cart3-tvlqr``: ``cart3-lqr``'s scenario and weights, trajectory from ``cart3-lqr``."""
    return Cart3TvlqrScenario(initial_state=dict(SMALL_INITIAL_STATE))


def build_cart3_tvlqr(scenario: Cart3TvlqrScenario):
    """Closed loop of the cart's TVLQR (discrete-time design along the model rollout).

    Parameters
    ----------
    scenario : Cart3TvlqrScenario
        The scenario.
    """
    from eic_drake.controllers.lqr import TvlqrController
    from eic_drake.lqr_setup import feasible_trajectory
    from eic_drake.robots import make_plant

    model = cart_model(scenario)
    t, x0, u0 = feasible_trajectory(scenario)
    return _setup(scenario, lambda: TvlqrController(model, scenario.rate, scenario.lqr_q, scenario.lqr_r, t, x0, u0,
                                                    make_plant(scenario.robot),
                                                    bem_gains=(scenario.gains.kp1, scenario.gains.kd1),
                                                    discrete=True), model)


cart3_tvlqr = Experiment("cart3-tvlqr", "triple cart, time-varying LQR (discrete-time design) along cart3-lqr's "
                         "model rollout (baseline)", cart3_tvlqr_scenario, build_cart3_tvlqr, cart3_metrics)
