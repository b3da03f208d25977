# Parameters of sim_node (us_sim_bridge). Every entry is declared by the node with a descriptor
# (range, description); see docs/sim.md. The test test_config_matches_the_specs keeps this file
# equal to us_sim_bridge.sim_params.SPECS. The sim node is the clock: it never uses sim time itself.
/**:
  ros__parameters:
    use_sim_time: false
    physics_rate_hz: 500.0            # fixed PyBullet step
    state_rate_hz: 250.0              # /clock, /joint_states, /ft/wrench, /probe/pose (sim time)
    image_rate_hz: 30.0               # /us/image + /sim/ground_truth/* (sim time); 0 = no images
    real_time_factor: 1.0             # dynamic; 0 = as fast as possible
    lockstep:                         # us_sim_bridge.lockstep (off: the sim runs on at real_time_factor)
      enabled: false
      frame_consumers: "navigator"    # comma-separated names whose /sim/frame_done each image waits for
      hand: false                     # also wait for the clinician's /sim/hand_wrench after each state sample
      timeout_s: 1.0                  # wall s before a silent participant is no longer waited for
    pause_at_s: -1.0                  # dynamic; hold still at this time since the last reset (-1 = never)
    image_start_s: 0.0                # dynamic; a placement's first image this long after its reset (s)
    reset_clock_grid_s: 0.0           # > 0: each reset starts the clock at the next multiple of this
    reset_clock_base_s: 0.0           # no reset starts the clock before this (s)
    clock_offset_s: 0.0               # dynamic; added to /clock and every stamp: a change = a clock jump (faults)
    patient_motion:                   # dynamic; fault injection: the patient moves (kept across resets)
      shift_xy_m: [0.0, 0.0]          # the phantom's shift from its placement, world x-y (m)
      turn_rad: 0.0                   # its turn about the vertical (rad)
      speed_mps: 0.01                 # how fast it moves there
      angular_speed_radps: 0.17453292519943295  # how fast it turns (10 deg/s)
    command_timeout_s: 0.1            # stale /velocity_controller/commands -> zero joint velocity
    hand_wrench_timeout_s: 0.1        # stale /sim/hand_wrench -> the hand lets go
    scenario_file: ""                 # dynamic, read at start and on ~/reset; "" = draw with seed
    scenario_index: 0                 # dynamic
    seed: 0                           # dynamic
    start_force_n: 2.0                # the probe starts pressed in with this static force
    payload_kg: 0.0                   # extra mass at the probe face centre
    operation_area:
      center_xy_m: [0.5, 0.0]         # world frame (m)
      radius_m: 0.114
    contact:                          # tissue: F = k d^1.5 (1 + c d_dot), friction mu
      stiffness_n_per_m_1_5: 30000.0
      damping_s_per_m: 2.0
      friction_coefficient: 0.1
    image:
      gain_db: 0.0
      noise_amplitude: 0.02
      dynamic_range_db: 55.0
