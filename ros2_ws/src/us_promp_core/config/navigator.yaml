# Parameters of promp_navigator (us_promp_core): the scan's navigator node (docs/navigation.md).
# Every entry is declared by the node with a descriptor (range, description); the test
# test_navigator_node.py::test_config_matches_the_specs keeps this file equal to
# us_promp_core.navigator_node.SPECS.
/**:
  ros__parameters:
    use_sim_time: true
    method: servo                     # iprompt | interval (model_path) | servo; dynamic while no scan runs
    model_path: ""                    # iprompt.npz / interval.npz as written by usscan train; dynamic
    publish_rate_hz: 20.0             # /scan/target_pose between images (>= 10: the 0.2 s admittance watchdog)
    timeout_s: 60.0                   # not centred after this long: failed (timeout); dynamic
    stale_timeout_s: 10.0             # perception stale this long: failed (stale); dynamic
    controller_timeout_s: 2.0         # no controller status this long: failed (fault); dynamic
    controller_status_name: admittance
    set_controller_mode: true         # tracking_service at the start of a scan, hold_service at its end
    tracking_service: /admittance/set_mode/tracking
    hold_service: /admittance/set_mode/hold
    lockstep: false                   # true: decide once per image, then /sim/frame_done (the sim's lockstep)
    lockstep_inputs: "segmentation,confidence"  # nodes whose /sim/frame_done completes an image
    lockstep_lagged_inputs: ""        # of those, whose answer only a later image uses: an image waits for their done with the image before it
    lockstep_latency_s: 0.03333333333333333  # lockstep: a target takes effect this long after its image (>= image period)
