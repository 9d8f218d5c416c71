# sprayarm site file: the host parameters of one site (docs/parameters.md lists every key).
# Every dimensional value carries its unit ("1.5 m", "25 L/min", "30 deg/s"); a bare number
# is refused for it. A parameter the file does not name keeps the robot description's
# default. The file ends with the line '...' (YAML's end of document): a file cut off in
# its transfer has none and is refused whole.
# Read with HostParameters.from_description(robot, hydraulics).with_site_file(path).
format: sprayarm-site/2
name: example road tunnel T10.5
description: drill-and-blast heading, shotcrete lining at 1.5 m, null-space method
parameters:
  stand_off: 1.5 m                # jet to wall
  method: nullspace               # nullspace (paper 3.2) | constrained (paper 3.1)
  measurements_per_scan: 361      # beams of the LMS200-class scanner
  scan_station_step: 50 mm
  scan_angle_step: 35 deg
  max_linear_speed: 0.3 m/s       # Cartesian mode, full deflection of one axis
  max_angular_speed: 20 deg/s
  max_tcp_speed: 0.4 m/s
  automatic_max_speed: 0.25 m/s   # automatic mode along the scanned wall
  manual_speed_scale: 0.8
  pump_limit: 150 L/min           # of the pump's 160 L/min
...
