"""Rotary (Furuta) pendulum experiments (paper 000 section 6.1; docs/platforms.md, docs/platforms.md#rotary-pendulum, docs/findings.md).

``furuta-eic``: EIC on the URDF's physical model behind the SRV02 motor's voltage map,
400 Hz, paper gains (10, 3, 1000, 100), ``θ1^d = 0.5 sin t + 0.3 sin 1.5t``, an impact at
17 s (1 N for 50 ms at the pendulum tip).
"""


import dataclasses

from eic_drake.eic_setup import EicScenario, build_eic_setup
from eic_drake.experiment import Experiment
from eic_drake.lqr_setup import LqrScenario, LqrWeights, build_lqr_setup
from eic_drake.scenario import Disturbance, Gains
from eic_drake.simulation import fixed_step_rk2


def furuta_eic_scenario() -> EicScenario:
    """Default scenario of ``furuta-eic`` (fixed-step RK2 at the control period, docs/simulation.md#integrator)."""
    return EicScenario(
        robot="furuta", duration=30.0, seed=0, gap="mild",
        reference={"theta1": [[0.5, 1.0], [0.3, 1.5]]},
        gains=Gains(kp1=10.0, kd1=3.0, kp2=1000.0, kd2=100.0),
        initial_state={"theta1": 0.0, "theta2": 0.0},
        disturbance=Disturbance(time=17.0, impulse=0.05, duration=0.05),
        rate=400.0, estimator_bandwidth=150.0, input_limit=10.0, steady_window=5.0,
        unactuated_bound=1.2, controller="eic", coordinates="joint", bem_velocity="measured",
        motor=True, simulator_config=fixed_step_rk2())


furuta_eic = Experiment(
    name="furuta-eic",
    description="Furuta pendulum, EIC on the physical model (volts through the DC motor), 400 Hz",
    default=furuta_eic_scenario,
    build=build_eic_setup)


def furuta_lqr_scenario() -> LqrScenario:
    """Default scenario of ``furuta-lqr``: same robot, gap, reference and impact as ``furuta-eic``."""
    base = furuta_eic_scenario()
    fields = {f.name: getattr(base, f.name) for f in dataclasses.fields(LqrScenario)
              if hasattr(base, f.name) and f.name != "lqr"}
    return LqrScenario(**fields, lqr=LqrWeights(q=[100.0, 50.0, 2.0, 1.0], r=[1.0]))


furuta_lqr = Experiment(
    name="furuta-lqr",
    description="Furuta pendulum, discrete LQR with output-regulation feed-forward (volts), 400 Hz (baseline)",
    default=furuta_lqr_scenario,
    build=build_lqr_setup)
