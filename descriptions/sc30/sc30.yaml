# sprayarm robot description: what the URDF cannot hold.
# Every number is explained, with its source, in README.md beside this file.
# Joints are named by their URDF joint names; fractions may be written as "a/b".
format: sprayarm-description/1
name: sc30
urdf: sc30.urdf
base_link: base_link
tip_link: nozzle_tip            # tool centre point, jet along its z axis

# Joint 9 of the paper: circles the jet for a better spread; not in the kinematic model.
nozzle_circling:
  joint: nozzle_circling
  frequency_hz: 1.0
  cone_half_angle_deg: 6.5

redundancy:
  # Paper eq. (14): W = diag(37, 78, 100, 39, 25, 25, 12, 9), cost qdot^T W qdot (eq. 13).
  weights:
    boom_slew: 37
    main_boom_lift: 78
    telescope_1: 100
    knuckle_lift: 39
    outer_boom_swing: 25
    telescope_2: 25
    head_rotation: 12
    nozzle_tilt: 9

  # Paper 3.1: static constraints solved with the task by Newton-Raphson.
  # Each constraint is  sum_j coefficient_j * q_j + constant = 0.
  # hold: the joint keeps a value given before the task (eq. 5).
  static_constraints:
    - name: "eq3: q5 + q1/3 = 0"
      coefficients: {outer_boom_swing: 1, boom_slew: "1/3"}
      constant: 0
    - name: "eq4: q4 - (1 + q2)/6 = 0"
      coefficients: {knuckle_lift: 1, main_boom_lift: "-1/6"}
      constant: "-1/6"
    - name: "eq5: q3 = const"
      hold: telescope_1          # value given per solve; default: its value in the seed

  # Paper 3.2.2: the same relations kept through the null space, eq. (16).
  # drive: the joint whose entry of phi_dot carries the constraint (eq. 16 rows 1-3).
  # gain: k_i of eq. (16) [1/s]: phi_dot[drive] = k_i * (constraint residual).
  nullspace_constraints:
    - name: "eq3: q5 + q1/3 = 0"
      coefficients: {outer_boom_swing: 1, boom_slew: "1/3"}
      constant: 0
      drive: boom_slew
      gain: 1.0
    - name: "eq4: q4 - (1 + q2)/6 = 0"
      coefficients: {knuckle_lift: 1, main_boom_lift: "-1/6"}
      constant: "-1/6"
      drive: main_boom_lift
      gain: 1.0
    - name: "eq15: q6/3 - q3/1.85 = 0"
      coefficients: {telescope_2: "1/3", telescope_1: "-1/1.85"}
      constant: 0
      drive: telescope_1
      gain: 1.0

  # Feedback of the task error when joint velocities are integrated [1/s].
  task_feedback_gain: 5.0

# Hydraulic plant (sprayarm.hydraulics): one actuator per kinematic joint (joint 9 is not
# modelled) and one load-sensing pump. Units as in the keys (datasheet units); SI inside.
# Every number, with its reasoning, is in README.md, section Hydraulics.
# lever: L(q) = sqrt(ra^2 + rb^2 - 2 ra rb cos(q + phi0)), ra = base_pivot_m,
#        rb = rod_pivot_m, phi0 = angle_offset_deg; telescope: L(q) = length_at_zero_m + q.
# valve: deadband and saturation are fractions of the command; the spool is closed up to
#        the deadband and fully open from the saturation on.
hydraulics:
  pump:
    max_flow_lpm: 160
    pressure_bar: 200
  actuators:
    boom_slew:
      kind: rotary
      displacement_cm3_per_rad: 4400
      valve: {rated_flow_lpm: 40, deadband: 0.10, saturation: 1.0, time_constant_s: 0.05}
      encoder: {counts_per_rev: 16384, noise_sigma_counts: 0.5}
    main_boom_lift:
      kind: cylinder
      bore_mm: 140
      rod_mm: 90
      stroke_mm: 710
      lever: {base_pivot_m: 1.55, rod_pivot_m: 0.50, angle_offset_deg: 52}
      valve: {rated_flow_lpm: 55, deadband: 0.10, saturation: 1.0, time_constant_s: 0.05}
      encoder: {counts_per_rev: 16384, noise_sigma_counts: 0.5}
    telescope_1:
      kind: cylinder
      bore_mm: 100
      rod_mm: 70
      stroke_mm: 1850
      telescope: {length_at_zero_m: 2.25}
      valve: {rated_flow_lpm: 120, deadband: 0.10, saturation: 1.0, time_constant_s: 0.05}
      encoder: {counts_per_m: 10000, noise_sigma_counts: 0.5}
    knuckle_lift:
      kind: cylinder
      bore_mm: 100
      rod_mm: 63
      stroke_mm: 430
      lever: {base_pivot_m: 1.10, rod_pivot_m: 0.30, angle_offset_deg: 64}
      valve: {rated_flow_lpm: 28, deadband: 0.10, saturation: 1.0, time_constant_s: 0.05}
      encoder: {counts_per_rev: 16384, noise_sigma_counts: 0.5}
    outer_boom_swing:
      kind: cylinder
      bore_mm: 80
      rod_mm: 50
      stroke_mm: 360
      lever: {base_pivot_m: 1.00, rod_pivot_m: 0.25, angle_offset_deg: 80}
      valve: {rated_flow_lpm: 15, deadband: 0.10, saturation: 1.0, time_constant_s: 0.05}
      encoder: {counts_per_rev: 16384, noise_sigma_counts: 0.5}
    telescope_2:
      kind: cylinder
      bore_mm: 63
      rod_mm: 40
      stroke_mm: 3000
      telescope: {length_at_zero_m: 3.30}
      valve: {rated_flow_lpm: 65, deadband: 0.10, saturation: 1.0, time_constant_s: 0.05}
      encoder: {counts_per_m: 10000, noise_sigma_counts: 0.5}
    head_rotation:
      kind: rotary
      displacement_cm3_per_rad: 415
      valve: {rated_flow_lpm: 15, deadband: 0.10, saturation: 1.0, time_constant_s: 0.05}
      encoder: {counts_per_rev: 16384, noise_sigma_counts: 0.5}
    nozzle_tilt:
      kind: rotary
      displacement_cm3_per_rad: 275
      valve: {rated_flow_lpm: 10, deadband: 0.10, saturation: 1.0, time_constant_s: 0.05}
      encoder: {counts_per_rev: 16384, noise_sigma_counts: 0.5}

# Laser scanner near the jet (paper 5; process.md): a SICK LMS200-class 2D scanner. Read by
# sprayarm.tunnel.scanner_from_mapping. The mount and the noise are assumptions (README).
scanner:
  model: LMS200-class
  mount:                      # T_tcp_scanner: the scanner frame in tip_link (nozzle_tip)
    xyz_m: [0.0, 0.0, -0.30]  # 0.3 m behind the tip, on the jet axis
    rpy_deg: [0.0, 0.0, 0.0]  # beams in the tip's y-z plane: the fan contains the jet
  fan_deg: 180
  beams: 361                  # 181 or 361
  scan_rate_hz: 75            # 5-75
  range_max_m: 80
  range_resolution_m: 0.01    # 1 mm to 8 m, 10 mm to 80 m
  range_noise_sigma_m: 0.005  # 1 sigma, assumption
