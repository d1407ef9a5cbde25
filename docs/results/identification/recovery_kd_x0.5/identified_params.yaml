# Walker parameters identified by walker-identify from trial truth (/tmp/tmpyqwr2pyb/kd_x0.5).
#   walker-sim --ros-args --params-file identified_params.yaml
#   ros2 run walker_sim sim --ros-args --params-file identified_params.yaml
# Every model parameter is given (SI units, rad); the base set only supplies the initial state (5.1).
# Fitted (free) parameters and their verdicts:
#       kd = 8.44512e+06 N s/m^2.5  95 % [8.435e+06, 8.455e+06]  identified
#       ks = 1.40858e+06 N/m^1.5  95 % [1.407e+06, 1.41e+06]  identified
#     mu_s = 0.380542 -  95 % [0.03258, 4.445]  not identifiable from these trials
#     mu_k = 0.239959 -  95 % [0.2394, 0.2405]  identified
#    gamma = 0.0410015 rad  95 % [0.04098, 0.04102]  identified
# Not identifiable from these trials, so kept at the start value: static_friction
/**/walker_sim:
  ros__parameters:
    params: trial_L4
    walker.leg_length: 0.4143
    walker.foot_radius: 0.086
    walker.foot_offset: 0.0
    walker.ramp_angle: 0.04100149796756595
    walker.leg_mass: 5.1587
    walker.hip_mass: 1.2826
    walker.com_distance: 0.193
    walker.radius_of_gyration: 0.1067
    walker.static_friction: 0.38
    walker.coulomb_friction: 0.2399588094527088
    walker.contact_stiffness: 1408584.700774076
    walker.contact_damping: 8445121.379659848
    walker.bristle_stiffness: 100000.0
    walker.bristle_damping: 632.4555320336759
    walker.stribeck_velocity: 0.0001
    walker.min_inner_leg_angle: 0.17453292519943295
    walker.sign_smoothing: 100000000.0
    walker.gravity: 9.81
