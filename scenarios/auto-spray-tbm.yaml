format: sprayarm-scenario/1
name: auto-spray-tbm
description: >
  Automatic area spraying of the crown of a circular TBM tunnel (10.5 m diameter, axis
  2.2 m above the road) with a mildly rough wall: 60 deg of crown over 2 m, 100 mm.
method: nullspace
seed: 4
tunnel:
  profile: {kind: circular, diameter: 10.5 m, centre_height: 2.2 m}
  stations: {from: 0 m, to: 16 m}
  roughness: {rms: 50 mm, mean: 50 mm, correlation_length: 1.5 m, seed: 5}
trajectory:
  kind: area
  station_from: 7 m
  station_to: 9 m
  from: -30 deg
  to: 30 deg
  thickness: 100 mm
  flow: 20 m3/h
  scan: {station_step: 50 mm, angle_step: 35 deg, dust_dropout: 0.02}
