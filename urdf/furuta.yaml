# Description of furuta.urdf (schema: docs/robots.md#schema).
summary: "Quanser rotary (Furuta) pendulum: arm theta1 actuated, pendulum theta2"
upright: {theta1: 0.0, theta2: 0.0}
push: {body: pendulum, point: [0.0, 0.0, 0.337]}
# "hardware" gap preset (N m, N m s/rad); "mild" uses a quarter.
friction: {coulomb_actuated: 0.02, coulomb_unactuated: 0.0008, viscous_actuated: 0.002, viscous_unactuated: 0.0005}
input: {kind: motor, limit: 10.0}
gains: {kp1: 10.0, kd1: 3.0, kp2: 1000.0, kd2: 100.0}
nominal_models: [n1, n2, n1-literal, n2-literal]
