# ROS 2 parameters of the recorder node walker_record (trials as bags; walker_daq/bags/README.md).
#   ros2 run walker_daq record --ros-args --params-file $(ros2 pkg prefix walker_analysis)/share/walker_analysis/config/record.yaml -p output:=trials/L4
#   walker-record --ros-args --params-file .venv/share/walker_analysis/config/record.yaml -p output:=trials/L4
/**/walker_record:   # any namespace (-r __ns:=/rig1 too)
  ros__parameters:
    output: ""                       # bag directory, must not exist ("" = walker_<label>_<time> here)
    storage: mcap                    # mcap | sqlite3
    compression: zstd                # mcap chunks: zstd (level 1) | lz4 | none; chunk/data/summary CRCs always
    record_walker_types: true        # also every discovered walker_msgs topic of the namespace
    timestamps: header               # header (header.stamp of the stamped topics) | receive
    flush_period: 0.5                # s between writes through to the OS (a SIGKILL loses at most this)
    queue_depth: 20000               # per topic: 20 s at 1 kHz of slack
    duration: 0.0                    # wall s (0: until SIGINT/SIGTERM)
    trial_label: ""                  # e.g. "L#4"
    params: ""                       # walker parameter set ("" = the one the simulator reports)
    operator_notes: ""
    source: ""                       # simulation | rig | ... ("" = simulation once a simulator is seen, else rig)
    sim_node: walker_sim             # node whose parameters describe a simulated trial ("" = don't ask)
