# Parameters of clinician_node (us_sim_bridge): the simulated clinician who hand-guides the probe.
# Every entry is declared by the node with a descriptor (range, description); see docs/sim.md
# "Clinician". The test test_config_matches_the_specs keeps this file equal to
# us_sim_bridge.clinician_params.SPECS.
/**:
  ros__parameters:
    use_sim_time: true
    control_rate_hz: 250.0            # /sim/hand_wrench while guiding (sim time)
    lockstep: false                   # true: answer each /probe/pose with a stamped /sim/hand_wrench (the sim's lockstep.hand)
    status_rate_hz: 10.0              # /scan/status (and at once on a change of state)
    start_on_launch: false            # true: demonstrate the first scenario without ~/start
    seed: 0                           # the expert path's variation, with the scenario's content
    set_controller_mode: true         # on start, call controller_mode_service
    controller_mode_service: /admittance/set_mode/hand_guiding
    controller_status_name: admittance
    controller_status_timeout_s: 1.0
    force_settled_n: 0.3              # ready: |contact force - set force| below this, set force steady
    pose_timeout_s: 0.1
    require_image_centred: false      # true: centred also needs /us/features to show it
    image_centred_tolerance_m: 0.001
    features_timeout_s: 0.5
    expert:
      duration_s: [4.0, 9.0]          # range of the expert path's duration
    operation_area:
      center_xy_m: [0.5, 0.0]         # as the sim's (places the phantom of /sim/scenario)
    hand:                             # F = K e + K_i int(e) on the surface; roll PI about the beam
      stiffness_n_per_m: 1500.0
      integral_gain_n_per_m_s: 6000.0
      max_force_n: 15.0
      max_integral_force_n: 6.0
      roll_stiffness_nm_per_rad: 1.5
      roll_integral_gain_nm_per_rad_s: 4.0
      max_torque_nm: 0.3
      max_integral_torque_nm: 0.1
      slow_down_error_m: [0.0006, 0.0014]   # the path's clock slows from here, stops there
      centred_position_tolerance_m: 0.0003
      centred_roll_tolerance_rad: 0.017453292519943295
      centred_speed_mps: 0.001
      centred_dwell_s: 0.3
      settle_timeout_s: 5.0
      prepare_timeout_s: 5.0
      off_path_error_m: 0.01
      contact_lost_timeout_s: 0.5
      stale_pose_timeout_s: 0.5
      speed_filter_time_constant_s: 0.05
      max_period_s: 0.02               # a longer period (node held up) advances the path by this only
