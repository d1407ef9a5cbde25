# ROS 2 parameters of the live gait analysis node walker_analysis (README, "Live gait analysis").
#   ros2 run walker_analysis analysis --ros-args --params-file $(ros2 pkg prefix walker_analysis)/share/walker_analysis/config/analysis.yaml
#   walker-analysis --ros-args --params-file .venv/share/walker_analysis/config/analysis.yaml
# Geometry: `params` (a parameter set) wins over leg_length/foot_radius/foot_offset; a replayed trial's
# metadata (walker/trial_metadata) wins over both.
/**/walker_analysis:   # any namespace (-r __ns:=/rig1 too)
  ros__parameters:
    params: table5_1                 # walker parameter set for the geometry ("" = the three values below)
    leg_length: 0.4143               # l, m
    foot_radius: 0.086               # rho, m
    foot_offset: 0.0                 # delta, rad
    threshold_ratio: 2.0             # heel-strike candidate: |a| above this x the running level
    level_time_constant: 1.0         # s
    refractory_fraction: 0.5         # x the expected step period
    expected_step_period: 0.5        # s, until one is measured
    confirm_window: 0.015            # s
    max_gap: 0.1                     # s: a longer pause in the data breaks the step chain
    max_step_period: 1.5             # s
    fall_timeout: 2.0                # s without a heel strike = stopped or fell
    stale_timeout: 0.5               # s: a sensor stream older than this is stale
    summary_window: 10               # steps in walker/gait/summary
