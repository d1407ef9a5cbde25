# Walker parameters identified by walker-identify from trial L1 (/tmp/tmpyqwr2pyb/L1).
#   walker-sim --ros-args --params-file identified_params.yaml
#   ros2 run walker_sim sim --ros-args --params-file identified_params.yaml
# Every model parameter is given (SI units, rad); the base set only supplies the initial state (5.1).
# Fitted (free) parameters and their verdicts:
#       kd = 1.35148e+07 N s/m^2.5  95 % [1.351e+07, 1.352e+07]  identified
/**/walker_sim:
  ros__parameters:
    params: trial_L1
    walker.leg_length: 0.4143
    walker.foot_radius: 0.086
    walker.foot_offset: 0.0
    walker.ramp_angle: 0.03577924966588375
    walker.leg_mass: 5.1587
    walker.hip_mass: 1.2826
    walker.com_distance: 0.1356
    walker.radius_of_gyration: 0.1192
    walker.static_friction: 0.38
    walker.coulomb_friction: 0.3
    walker.contact_stiffness: 939200.0
    walker.contact_damping: 13514843.796084065
    walker.bristle_stiffness: 100000.0
    walker.bristle_damping: 632.4555320336759
    walker.stribeck_velocity: 0.0001
    walker.min_inner_leg_angle: 0.17453292519943295
    walker.sign_smoothing: 100000000.0
    walker.gravity: 9.81
