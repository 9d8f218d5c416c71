format: sprayarm-scenario/1
name: crown-arc
description: >
  The nozzle sweeps the crown of a 10.5 m wide circular section 8 m ahead of the base,
  from -60 to +60 deg, 1.5 m from the wall with the jet normal to it (paper 3.2).
method: nullspace
control_rate: 1000 Hz
plant_substeps: 4
seed: 1
start:
  q3: 0.6 m
wall:
  radius: 5.25 m
  centre_height: 2.2 m
trajectory:
  kind: arc
  station: 8 m
  from: -60 deg
  to: 60 deg
  stand_off: 1.5 m
  speed: 0.3 m/s
