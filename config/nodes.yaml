# ROS parameters of the flexrobot nodes (SI units). Load with
#   <node> --ros-args --params-file config/nodes.yaml
# or `flexrobot launch --params config/nodes.yaml`. Every key has this default in the node; a
# value of the wrong type or out of range (README "Node parameters") stops the node at start.
sim_node:
  ros__parameters:
    robot: ""                    # robot YAML; "" = the shipped config/robot.yaml
    overrides: [""]              # KEY=VALUE robot overrides, e.g. "links.1.section.t=0.002"; [""] = none
    rate_hz: 1000.0              # output sample rate, Hz
    real_time_factor: 1.0        # sim s per wall s; 0 = as fast as the subscribers take the data
    cycles: 1                    # task cycles; 0 = loop forever
    batch_size: 100              # samples per JointTrajectory message
    chunk_s: 1.0                 # simulated time per integration chunk, s
    wait_for_subscribers: [""]   # "<topic>=<count>": start when matched; [""] = start at once
    wait_timeout_s: 30.0         # then start anyway (with a warning)
    ack_timeout_s: 30.0          # at the end, wait for the subscribers' acknowledgements

recorder_node:
  ros__parameters:
    # output: "run.mcap"         # default: flexrobot_<date>_<time>.mcap in the user data directory
                                 # ($FLEXROBOT_DATA_DIR, else ~/.local/share/flexrobot), never the cwd
    # topics: [...]              # default: everything sim_node publishes (topics.SIM_TOPICS + run info)
    log_time: "sim"              # sim: the message's sim-time stamp; receive: wall-clock receive time
    chunk_size: 1048576          # bytes per zstd chunk
    compression: "zstd"          # zstd, lz4 or none
    flush_interval_s: 1.0        # close a chunk at least this often (bounds what a hard kill loses)

player_node:
  ros__parameters:
    bag: ""                      # the MCAP to play (required)
    rate: 1.0                    # sim s per wall s; 0 = as fast as the subscribers keep up
    clock: true                  # publish /clock (synthesised from log times if not recorded)
    clock_period_s: 0.01
    wait_for_subscribers: [""]   # ["<topic>=<count>", ...]; none: wait_for_consumers decides
    wait_for_consumers: true     # start once /flexrobot/stress and /flexrobot/run_info have subscribers
    wait_timeout_s: 30.0         # then play anyway (with a warning)
    ack_timeout_s: 30.0
    allow_truncated: false       # play the intact part of a truncated MCAP (a damaged one: never)

fatigue_node:
  ros__parameters:
    material: ""                 # "" = per point from the run info (then the default material)
    haigh: "fkm"                 # fkm or goodman
    miner: "original"            # original, elementary or haibach
    materials_file: ""           # "" = the shipped config/materials.yaml
    publish_rate_hz: 1.0         # wall-clock rate while new data arrives (and at each task cycle end); 0 = cycle ends only
    warn_consumed: 0.5           # diagnostics WARN at this consumed life fraction
    error_consumed: 1.0          # diagnostics ERROR
    design_life_s: 0.0           # > 0: consumed = design_life_s / lifetime_s; 0: consumed = damage D
    replay_file: ""              # read the stresses from this MCAP instead of the topic; exit when done
    wait_for_subscribers: [""]   # replay_file only: publish the result once these are matched ("<topic>=<count>")
    wait_timeout_s: 30.0         # replay_file only
    ack_timeout_s: 30.0          # replay_file only: wait this long for the result's acknowledgements
    run_info_timeout_s: 5.0      # stresses wait this long for their run description
    hardware_id: "flexrobot"
    feed_block_samples: 1000     # accepted samples analysed together (same result; less cost per sample)

lifetime_monitor:
  ros__parameters:
    # state_file: "life.json"    # durable service-life state (created if missing); default:
                                 # lifetime_state.json in the user data directory (as above)
    design_life_s: 72000000.0    # 20000 h
    material: ""
    haigh: "fkm"
    miner: "original"
    materials_file: ""
    warn_consumed: 0.8
    error_consumed: 1.0
    publish_rate_hz: 1.0
    max_update_s: 0.05           # at most this much work per persisted update
    run_info_timeout_s: 5.0
    hardware_id: "flexrobot"
