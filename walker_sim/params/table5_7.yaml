# Thesis Table 5.7 "Anthropomorphic passive walker parameters" (section 5.6.2), total mass 2m + M = 80 kg.
description: Human-like walker (thesis section 5.6.2)
label: "Table 5.7"
leg_length: 0.8471            # l [m]
foot_radius: 0.16942          # rho = l (0.20) [m]
foot_offset_deg: 0.0
ramp_angle_deg: 0.6
leg_mass: 12.56               # m = (2m+M)(0.157) [kg]
hip_mass: 54.88               # M = (2m+M)(0.686) [kg]
com_distance: 0.3718769       # b = l (0.439) [m]
radius_of_gyration: 0.2685307 # r_g = l (0.317) [m]
static_friction: 0.38
coulomb_friction: 0.26
contact_stiffness: 8.0e6
contact_damping: 8.0e7
bristle_stiffness: 1.0e5
bristle_damping: 632.4555320336759
stribeck_velocity: 1.0e-4
min_inner_leg_angle_deg: 10.0
sign_smoothing: 1.0e8
provenance:
  source: "thesis Table 5.7 (text lines ~2000-2015)"
  ramp_angle: "printed '06°': 0.6 deg."
  contact_stiffness: "printed '8x10^? N/m^(3/2)': 8e6 gives a static deflection of 2.1 mm under 80 kg x g, like the other walkers."
  contact_damping: "printed '8x10^?': 8e7, damping factor k_d/k_s = 10 s/m as for Table 5.5."
  bristle_stiffness: "printed '10^? [N/m]': 1e5 as in Table 5.1."
  masses: "m = 0.157 x 80 = 12.56 kg, M = 0.686 x 80 = 54.88 kg (0.157 + 0.157 + 0.686 = 1)."
