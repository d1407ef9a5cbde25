# Walker parameters identified by walker-identify from trial truth (/tmp/tmpyqwr2pyb/kd_x2).
#   walker-sim --ros-args --params-file identified_params.yaml
#   ros2 run walker_sim sim --ros-args --params-file identified_params.yaml
# Every model parameter is given (SI units, rad); the base set only supplies the initial state (5.1).
# Fitted (free) parameters and their verdicts:
#   sigma1 = 642.128 s/m  95 % [637, 655.9]  identified
/**/walker_sim:
  ros__parameters:
    params: table5_1
    walker.leg_length: 0.4143
    walker.foot_radius: 0.086
    walker.foot_offset: 0.0
    walker.ramp_angle: 0.04101523742186674
    walker.leg_mass: 5.1587
    walker.hip_mass: 1.2826
    walker.com_distance: 0.193
    walker.radius_of_gyration: 0.1067
    walker.static_friction: 0.30400000000000005
    walker.coulomb_friction: 0.24
    walker.contact_stiffness: 1408800.0
    walker.contact_damping: 33758000.0
    walker.bristle_stiffness: 100000.0
    walker.bristle_damping: 642.1275976029581
    walker.stribeck_velocity: 0.0001
    walker.min_inner_leg_angle: 0.17453292519943295
    walker.sign_smoothing: 100000000.0
    walker.gravity: 9.81
