format: sprayarm-scenario/1
name: wall-raster
description: >
  A raster over a patch of the left wall, 7 to 9 m ahead of the base, from 90 deg (the
  side wall) up to 50 deg from the crown, passes 0.25 m apart, 1.5 m from the wall.
method: nullspace
control_rate: 1000 Hz
seed: 4
trajectory:
  kind: raster
  station_from: 7 m
  station_to: 9 m
  from: 90 deg
  to: 50 deg
  spacing: 0.25 m
  stand_off: 1.5 m
  speed: 0.3 m/s
