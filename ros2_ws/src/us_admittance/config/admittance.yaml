# Parameters of admittance_node (us_admittance). Every entry is declared by the node with a
# descriptor (range, description); see docs/admittance.md for the control law and each parameter.
# Probe-frame 6-vectors are [x, y, z, rx, ry, rz]: x along the array, z along the beam into tissue.
# The test test_config_matches_the_defaults keeps this file equal to params.AdmittanceParams.
/**:
  ros__parameters:
    use_sim_time: true
    mode: hold                        # hand_guiding | tracking | hold (dynamic; or ~/set_mode/<mode>)
    control_rate_hz: 250.0            # fixed rate on the ROS (sim) clock; the sim steps at 500 Hz
    lockstep: false                   # true: one cycle per /joint_states + /ft/wrench pair (sim lockstep)
    status_rate_hz: 10.0
    robot:
      urdf_path: ""                   # "": us_common.robot_description.panda_probe_urdf_path()
    admittance:                       # M a + D v + K (x - x_ref) = W_ext - W_set, probe frame
      selected_axes: [true, true, true, true, true, true]
      mass: [2.0, 2.0, 0.5, 0.01, 0.01, 0.01]             # kg | kg m^2
      damping_ratio: [1.0, 1.0, 1.0, 1.0, 1.0, 1.0]       # axes with K > 0: D = 2 zeta sqrt(M K)
      damping: [100.0, 100.0, 300.0, 0.05, 0.05, 0.3]     # axes with K = 0 (free, force-regulated)
      stiffness: [1000.0, 1000.0, 0.0, 30.0, 30.0, 30.0]  # tracking and hold; z must be 0
    hand_guiding:
      stiffness: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]           # all free: the contact torque keeps the probe normal
    force:
      desired_n: 5.0                  # F_d (dynamic, ramped)
      ramp_rate_n_per_s: 5.0
      hard_limit_n: 20.0              # latches force_limit: stop, retract, wait for ~/reset
      contact_lost_n: 0.5
      approach_speed_mps: 0.005
    wrench:
      filter_time_constant_s: 0.01
      deadband_force_n: 0.2           # x, y only
      deadband_torque_nm: 0.005
      tare_on_activation: true
      tare_samples: 25
      tare_max_force_n: 1.0
    tool:                             # everything below ft_sensor_joint (us_common.robot_description.ProbeGeometry)
      mass_kg: 0.651
      com_m: [0.0, 0.0, -0.09447]     # probe frame
    safety:
      max_linear_velocity_mps: 0.05
      max_angular_velocity_radps: 0.5
      max_linear_acceleration_mps2: 0.5
      max_angular_acceleration_radps2: 5.0
      max_joint_step_rad: 0.004       # per control cycle
      retract_distance_m: 0.02
      retract_speed_mps: 0.01
    watchdog:                         # sim time since the last valid message
      wrench_timeout_s: 0.2
      joint_state_timeout_s: 0.2
      target_timeout_s: 0.2           # the navigator streams /scan/target_pose faster than this
    workspace:                        # world cylinder over the operation area (centre 0.5, 0; r 0.114 + breast 0.076)
      center_xy_m: [0.5, 0.0]
      radius_m: 0.22
      z_min_m: 0.005
      z_max_m: 0.4
      max_tilt_rad: 1.31
    ik:
      damping: 0.02
      joint_velocity_scale: 0.5
      joint_limit_margin_rad: 0.1
      posture: [0.0, -0.2, 0.0, -2.2, 0.0, 2.0, 0.7853981633974483]  # us_common.robot_description.REST_POSTURE
      posture_gain: 0.2
