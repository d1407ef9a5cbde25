# Walker parameters identified by walker-identify from trial truth (/tmp/tmpyqwr2pyb/kd_x2).
#   walker-sim --ros-args --params-file identified_params.yaml
#   ros2 run walker_sim sim --ros-args --params-file identified_params.yaml
# Every model parameter is given (SI units, rad); the base set only supplies the initial state (5.1).
# Fitted (free) parameters and their verdicts:
#       kd = 3.3319e+07 N s/m^2.5  95 % [3.307e+07, 3.366e+07]  identified
#       ks = 1.39578e+06 N/m^1.5  95 % [1.381e+06, 1.411e+06]  identified
#     mu_s = 0.380545 -  95 % [0.004665, 31.04]  not identifiable from these trials
#     mu_k = 0.240128 -  95 % [0.24, 0.2403]  identified
#    gamma = 0.0410211 rad  95 % [0.041, 0.04104]  identified
# Not identifiable from these trials, so kept at the start value: static_friction
/**/walker_sim:
  ros__parameters:
    params: trial_L4
    walker.leg_length: 0.4143
    walker.foot_radius: 0.086
    walker.foot_offset: 0.0
    walker.ramp_angle: 0.0410211303042255
    walker.leg_mass: 5.1587
    walker.hip_mass: 1.2826
    walker.com_distance: 0.193
    walker.radius_of_gyration: 0.1067
    walker.static_friction: 0.38
    walker.coulomb_friction: 0.24012780051060886
    walker.contact_stiffness: 1395783.297721167
    walker.contact_damping: 33318958.449305017
    walker.bristle_stiffness: 100000.0
    walker.bristle_damping: 632.4555320336759
    walker.stribeck_velocity: 0.0001
    walker.min_inner_leg_angle: 0.17453292519943295
    walker.sign_smoothing: 100000000.0
    walker.gravity: 9.81
