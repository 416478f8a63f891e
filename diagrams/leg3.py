"""3-link rotary inverted pendulum experiments (paper 000 section 6.2; docs/platforms.md, docs/findings.md).

All use docs/findings.md's working recipe on the "riser" geometry (``leg3.urdf``): the unactuated
coordinate is the absolute link-3 angle ``θ2 + θ3`` (``coordinates: absolute``), the BEM
uses the reference actuated velocities (``bem_velocity: reference``), gains
``k_p1 = 15 I, k_d1 = 3 I, k_p2 = 1000, k_d2 = 100`` (the paper's 25 / 5.5 balance gains
are unstable, docs/findings.md), no BEM feed-forward, and the actuated joints start at the
reference velocity. 200 Hz. ``--set robot=leg3_b2`` runs the literal Appendix-B2 geometry.

- ``leg3-eic``: plain EIC, which drifts in ``ker D_ua`` (Lemma 1) and falls;
- ``leg3-peic``: PEIC with ``q_au = [theta2]``;
- ``leg3-neic``: NEIC with ``alpha`` (default 1).
"""


from eic_drake.eic_setup import EicScenario, NeicScenario, PeicScenario, build_eic_setup
from eic_drake.experiment import Experiment
from eic_drake.scenario import Gains
from eic_drake.simulation import fixed_step_rk2


def _common(cls, **extra):
    # Fixed-step RK2 at the control period (docs/simulation.md#integrator).
    return cls(
        robot="leg3", duration=30.0, seed=0, gap="mild",
        reference={"theta1": [[0.5, 1.5]], "theta2": [[0.4, 3.0]]},
        gains=Gains(kp1=15.0, kd1=3.0, kp2=1000.0, kd2=100.0),
        initial_state={"theta1": 0.0, "theta2": 0.0, "theta3": 0.0},
        start_at_reference_velocity=True, disturbance=None,
        rate=200.0, estimator_bandwidth=100.0, input_limit=20.0, steady_window=5.0,
        unactuated_bound=1.2, actuated_bound=3.0, coordinates="absolute", bem_velocity="reference",
        motor=False, simulator_config=fixed_step_rk2(), **extra)


def leg3_eic_scenario() -> EicScenario:
    """Default scenario of ``leg3-eic``."""
    return _common(EicScenario, controller="eic")


def leg3_peic_scenario() -> PeicScenario:
    """Default scenario of ``leg3-peic`` (``q_au = [theta2]``)."""
    return _common(PeicScenario, controller="peic", q_au=["theta2"])


def leg3_neic_scenario() -> NeicScenario:
    """Default scenario of ``leg3-neic`` (``alpha = 1``)."""
    return _common(NeicScenario, controller="neic", alpha=1.0)


leg3_eic = Experiment("leg3-eic", "3-link leg, plain EIC: drifts in ker(D_ua) and falls (Lemma 1)",
                      leg3_eic_scenario, build_eic_setup)
leg3_peic = Experiment("leg3-peic", "3-link leg, PEIC with q_au = [theta2]", leg3_peic_scenario, build_eic_setup)
leg3_neic = Experiment("leg3-neic", "3-link leg, NEIC (alpha)", leg3_neic_scenario, build_eic_setup)
