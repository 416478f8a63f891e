# Description of leg3.urdf (schema: docs/robots.md#schema).
summary: "3-link rotary inverted pendulum, balanceable 'riser' geometry"
upright: {theta1: 0.0, theta2: 0.0, theta3: 0.0}
push: {body: link3, point: [0.0, 0.0, 0.25]}
# Halved from twice these values: with them, model-based PEIC/NEIC fell within 1.3 s.
friction: {coulomb_actuated: 0.025, coulomb_unactuated: 0.0015, viscous_actuated: 0.005, viscous_unactuated: 0.0005}
absolute_chains: {theta3: theta2}
input: {kind: effort, limit: 20.0}
gains: {kp1: 15.0, kd1: 3.0, kp2: 1000.0, kd2: 100.0}
nominal_models: [leg3, leg3-literal, leg3_riser]
# The leg's working recipe: absolute link-3 angle, BEM at the reference velocities.
coordinates: absolute
bem_velocity: reference
