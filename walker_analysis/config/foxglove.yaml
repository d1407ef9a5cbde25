# ROS 2 parameters of the Foxglove view walker_foxglove (README, "Watching a trial in Foxglove").
#   ros2 run walker_analysis foxglove --ros-args --params-file $(ros2 pkg prefix walker_analysis)/share/walker_analysis/config/foxglove.yaml
/**/walker_foxglove:   # any namespace (-r __ns:=/rig1 too)
  ros__parameters:
    host: 127.0.0.1                  # this machine only; 0.0.0.0 = every interface (ask for it explicitly)
    port: 8765
    params: ""                       # scene geometry ("" = the trial's metadata / started event)
    scene_source: auto               # auto | ground_truth | sensors
    scene_rate: 30.0                 # Hz (wall)
    signal_rate: 200.0               # Hz of samples on /walker/foxglove/signals
    max_heel_strikes: 20
    retry_period: 2.0                # s between attempts while the port is taken
    mcap_output: ""                  # also write what is served to this new .mcap ("" = no file)
