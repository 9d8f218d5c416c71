format: sprayarm-scenario/1
name: auto-spray-t10.5-wet-patch
description: >
  The area of auto-spray-t10.5 with a wet, dark patch of rock (0.4 m by 6 deg) that the
  scanner gets no return from: the patch stays unknown, the planner keeps the concrete
  out of it (pump off within 2 sigma of it) and the report shows it as no data.
method: nullspace
seed: 1
tunnel:
  profile: T10.5
  stations: {from: 0 m, to: 16 m}
  roughness: {rms: 100 mm, mean: 100 mm, correlation_length: 1 m, seed: 3}
  mesh_spacing: 0.1 m
  wet_patches:
    - {stations: {from: 7.8 m, to: 8.2 m}, angles: {from: 57 deg, to: 63 deg}}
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
