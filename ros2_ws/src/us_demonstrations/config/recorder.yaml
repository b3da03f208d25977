# Parameters of recorder_node (us_demonstrations): records the demonstration topics into one
# rosbag2 MCAP bag per ~/start / ~/stop (docs/demonstrations.md, "Recording"). Every entry is
# declared by the node with a descriptor; the test test_config_matches_the_specs keeps this file
# equal to us_demonstrations.recorder_node.SPECS. Set out_dir, bag_name, scenario_* before ~/start.
/**:
  ros__parameters:
    use_sim_time: true                # receive times (of the unstamped topics) on the sim clock
    out_dir: bags                     # dynamic, read at ~/start
    bag_name: ""                      # dynamic; "" = demo_<scenario_index> or demo_<start time>
    images: true                      # dynamic: record /us/image and /us/mask
    scenario_index: -1                # dynamic; -1 = none
    scenario_name: ""                 # dynamic; ~/start waits until /sim/scenario names it
    recorded_by: recorder_node        # dynamic
    queue_depth: 10000                # keep-last depth of the non-latched subscriptions (a busy recorder's backlog)
    status_rate_hz: 5.0               # ~/status (wall time)
