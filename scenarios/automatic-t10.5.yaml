format: sprayarm-scenario/1
name: automatic-t10.5
description: >
  The automatic mode of the paper on a rough T10.5 wall: the arm scans the area, then a
  recorded operator moves the nozzle with two space-mouse axes along the wall (along the
  tunnel, down the profile, back, and down until the edge of the scan holds it); the
  controller keeps the 1.5 m stand-off and the jet normal to the measured wall. The pump
  runs while the operator drives; the second scan measures the layer.
method: nullspace
seed: 2
tunnel:
  profile: T10.5
  stations: {from: 0 m, to: 16 m}
  roughness: {rms: 100 mm, mean: 100 mm, correlation_length: 1 m, seed: 3}
trajectory:
  kind: automatic
  file: automatic.csv
  start: {station: 7.3 m, angle: 50 deg}
  station_from: 7 m
  station_to: 9 m
  from: 40 deg
  to: 80 deg
  stand_off: 1.5 m
  max_speed: 0.3 m/s
  timeout: 100 ms
  flow: 10 m3/h
  thickness: 100 mm
  scan: {station_step: 50 mm, angle_step: 35 deg, dust_dropout: 0.02}
