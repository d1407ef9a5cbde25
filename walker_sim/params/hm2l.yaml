# The HM2L rig's measured geometry and inertia (thesis Tables 3.1 and 3.2, leg weights at the highest position).
description: HM2L as measured (Tables 3.1/3.2); contact parameters as Table 5.2
label: "HM2L"
leg_length: 0.4064          # walker height l = 40.64 cm (Table 3.1)
foot_radius: 0.0813         # rho = 8.13 cm, without sole (Table 3.1)
foot_offset_deg: 0.0
ramp_angle_deg: 2.05
leg_mass: 5.158             # mean of inside 5.144 kg and outside 5.172 kg leg pairs (Table 3.2)
hip_mass: 1.282             # Table 3.2
com_distance: 0.13555       # mean of 13.59 cm and 13.52 cm from the hip (Table 3.2)
radius_of_gyration: 0.11925 # mean of 11.83 cm and 12.02 cm (Table 3.2)
static_friction: 0.38
coulomb_friction: 0.30
contact_stiffness: 9.3920e5
contact_damping: 1.6879e7
bristle_stiffness: 1.0e5
bristle_damping: 632.4555320336759
stribeck_velocity: 1.0e-4
min_inner_leg_angle_deg: 10.0
sign_smoothing: 1.0e8
walker_width: 0.3061        # w [m], Table 3.1 (not used by the planar model)
provenance:
  source: "thesis Tables 3.1 and 3.2"
  leg_mass: "the model has one mass per leg pair: the mean of the two pairs."
