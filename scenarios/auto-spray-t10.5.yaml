format: sprayarm-scenario/1
name: auto-spray-t10.5
description: >
  Automatic area spraying of the upper wall and shoulder of a T10.5 road tunnel with a
  rough blasted rock wall: scan the area, plan a raster for a 100 mm layer, spray it in
  the closed loop (null-space method, hydraulics), scan again and measure the layer.
method: nullspace
seed: 1
tunnel:
  profile: T10.5
  stations: {from: 0 m, to: 16 m}
  roughness: {rms: 100 mm, mean: 100 mm, correlation_length: 1 m, seed: 3}
  mesh_spacing: 0.1 m
trajectory:
  kind: area
  station_from: 7 m
  station_to: 9 m
  from: 40 deg
  to: 80 deg
  stand_off: 1.5 m
  thickness: 100 mm
  flow: 20 m3/h
  scan:
    station_step: 50 mm
    angle_step: 35 deg
    dust_dropout: 0.02
