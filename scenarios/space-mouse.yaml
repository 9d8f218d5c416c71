format: sprayarm-scenario/1
name: space-mouse
description: >
  A recorded space-mouse stream (space-mouse.csv, 50 Hz): the operator pushes the nozzle
  along the tunnel under the crown, tilts the jet, then moves it to the left; one sample
  is corrupt (NaN) and is rejected whole. Cartesian mode in the vehicle frame.
method: nullspace
control_rate: 1000 Hz
seed: 7
trajectory:
  kind: stream
  file: space-mouse.csv
  frame: vehicle
  start: {x: 7.5 m, y: 0 m, z: 5.8 m, alpha: 0 deg, beta: 0 deg}
  max_linear_speed: 0.3 m/s
  max_angular_speed: 0.3 rad/s
  timeout: 100 ms
