# ROS 2 parameters of the simulator node walker_sim with the parameter set trial_L6 (L#6).
#   ros2 run walker_sim sim --ros-args --params-file $(ros2 pkg prefix walker_sim)/share/walker_sim/config/sim_trial_L6.yaml
#   walker-sim --ros-args --params-file .venv/share/walker_sim/config/sim_trial_L6.yaml
# The values are the node's defaults (README, "Parameters of the sim node"); -p name:=value after the file wins.
/**/walker_sim:   # any namespace (-r __ns:=/rig1 too)
  ros__parameters:
    params: trial_L6                   # walker parameter set (walker_sim/params/trial_L6.yaml)
    model: hunt_crossley             # contact model: hunt_crossley (proposed) | impact
    impact_variant: thesis           # impact map of the impact model: thesis | derived | printed
    sample_rate: 1000.0              # Hz, sensor samples
    real_time: true                  # pace to wall time (false: as fast as possible, with /clock)
    rate_factor: 1.0                 # simulated s per wall s (real time)
    duration: 0.0                    # s of simulated time per trial (0: until stopped)
    publish_ground_truth: true
    encoder_counts_per_rev: 7200
    accel_noise_std: 0.05            # m/s^2 per axis
    accel_range_g: 50.0              # +- g
    accel_mount_distance: 0.1        # m from the hip along leg 1
    inclinometer_noise_std_deg: 0.1  # deg
    seed: 0                          # sensor-noise seed (-1: random)
    wait_for_subscribers: 0          # nodes on the encoders and the accelerometer before the trial starts
    wait_timeout: 30.0               # s
    heel_strike_timeout: 3.0         # s without a heel strike = the walker stopped
