# Thesis trial L#6: constant parameters of Table 5.2, centre of mass and radius of gyration of Table 5.3.
description: HM2L validation trial L#6 (thesis section 5.4)
label: "L#6"
leg_length: 0.4143
foot_radius: 0.0860
foot_offset_deg: 0.0
ramp_angle_deg: 2.05
leg_mass: 5.1587
hip_mass: 1.2826
com_distance: 0.2313          # b [m], Table 5.3 (b/l = 55.83%)
radius_of_gyration: 0.1146   # r_g [m], Table 5.3
static_friction: 0.38
coulomb_friction: 0.30
contact_stiffness: 9.3920e5
contact_damping: 1.6879e7
bristle_stiffness: 1.0e5
bristle_damping: 632.4555320336759
stribeck_velocity: 1.0e-4
min_inner_leg_angle_deg: 10.0
sign_smoothing: 1.0e8
initial_state_hunt_crossley: [0.000, 0.4114, -0.1399, 0.0512, 0.1708, 0.0048, 2.8056, -0.4126, 3.000e-6, 0.493e-6]
initial_state_impact: [0.2414, -0.2414, -1.7314, -0.7318]
initial_state_from: table5_1   # both initial states are the Table 5.1 walker's (5.1)/(5.2), not this walker's
provenance:
  source: "thesis Tables 5.2 and 5.3 (text lines ~1683-1710)"
  exponents_and_decimals: "Table 5.2 has the OCR losses of Table 5.1 (same walker); read as in table5_1.yaml."
  initial_state_hunt_crossley: "the thesis gives no initial condition per trial; (5.1) of the Table 5.1 walker (= L#4) is the default start, continuation in b is the thesis's own method (5.2)."
