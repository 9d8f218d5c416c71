format: sprayarm-scenario/1
name: side-wall-stroke
description: >
  A vertical stroke on the left side wall, jet horizontal towards the wall (alpha = -90
  deg), from 1.5 m to 4.0 m above the road, 8 m ahead of the base.
method: nullspace
control_rate: 1000 Hz
seed: 2
trajectory:
  kind: line
  from: {x: 8 m, y: 3.5 m, z: 1.5 m, alpha: -90 deg, beta: 0 deg}
  to: {x: 8 m, y: 3.5 m, z: 4.0 m, alpha: -90 deg, beta: 0 deg}
  speed: 0.3 m/s
