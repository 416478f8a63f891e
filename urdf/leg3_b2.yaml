# Description of leg3_b2.urdf (schema: docs/robots.md#schema).
summary: "3-link rotary inverted pendulum, literal Appendix-B2 geometry"
upright: {theta1: 0.0, theta2: 0.0, theta3: 0.0}
push: {body: link3, point: [0.0, 0.0, 0.25]}
friction: {coulomb_actuated: 0.025, coulomb_unactuated: 0.0015, viscous_actuated: 0.005, viscous_unactuated: 0.0005}
absolute_chains: {theta3: theta2}
input: {kind: effort, limit: 20.0}
gains: {kp1: 15.0, kd1: 3.0, kp2: 1000.0, kd2: 100.0}
nominal_models: []
coordinates: absolute
bem_velocity: reference
