format: sprayarm-scenario/1
name: tunnel-translation
description: >
  A long translation along the tunnel under the crown, jet straight up, from 7 m to
  10.5 m ahead of the base: it needs the telescopes, joint 3 among them, the joint whose
  oil use the paper calls very high.
method: nullspace
control_rate: 1000 Hz
seed: 3
trajectory:
  kind: line
  from: {x: 7 m, y: 0 m, z: 5.95 m, alpha: 0 deg, beta: 0 deg}
  to: {x: 10.5 m, y: 0 m, z: 5.95 m, alpha: 0 deg, beta: 0 deg}
  speed: 0.3 m/s
