# Description of triple_cart.urdf (schema: docs/robots.md#schema).
summary: "triple inverted pendulum on a cart: x actuated, theta1..3"
upright: {x: 0.0, theta1: 0.0, theta2: 0.0, theta3: 0.0}
push: {body: link3, point: [0.0, 0.0, 0.720]}
# N on the cart (N s/m), N m on the links (N m s/rad).
friction: {coulomb_actuated: 1.0, coulomb_unactuated: 0.005, viscous_actuated: 0.5, viscous_unactuated: 0.001}
absolute_chains: {theta2: theta1, theta3: theta2}
input: {kind: effort, limit: 200.0}
# Paper 001's cascade: tracking level (a0, b0), deepest level (a3, b3).
gains: {kp1: 0.8, kd1: 2.5, kp2: 50.0, kd2: 15.0}
nominal_models: []
# The paper's absolute link angles.
coordinates: absolute
