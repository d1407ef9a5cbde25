# Thesis Table 5.5 "Basin of attraction - parameters", with the centre-of-mass positions of Table 5.6.
description: Basin-of-attraction walker (thesis section 5.5.2), b from Table 5.6
label: "Table 5.5"
leg_length: 0.4064          # l [m], HM2L height of Table 3.1 (40.64 cm)
foot_radius: 0.0813         # rho [m], Table 3.1 (8.13 cm)
foot_offset_deg: 0.0
ramp_angle_deg: 2.00
leg_mass: 5.000
hip_mass: 0.0
com_distance: 0.1422        # b [m]: the grid-search case b/l = 0.35 of section 5.5.2
radius_of_gyration: 0.1138
static_friction: 0.38
coulomb_friction: 0.26
contact_stiffness: 1.0e6
contact_damping: 1.0e7
bristle_stiffness: 1.0e5
bristle_damping: 632.4555320336759
stribeck_velocity: 1.0e-4
min_inner_leg_angle_deg: 10.0
sign_smoothing: 1.0e8
basin_com_distances: [0.0650, 0.0813, 0.1016, 0.1219, 0.1422, 0.1626, 0.1829, 0.2032]  # Table 5.6 [m]
provenance:
  source: "thesis Tables 5.5 and 5.6 (text lines ~1802-1890)"
  leg_length: "printed '04064': 0.4064 m (Table 3.1's walker height 40.64 cm)."
  foot_radius: "printed '00813': 0.0813 m (Table 3.1's foot radius 8.13 cm)."
  ramp_angle: "printed '200°': 2.00 deg."
  leg_mass: "printed '5000 [kg]': 5.000 kg."
  hip_mass: "printed 'M = 0 kg'; kept as printed (no hip mass), a digit may be lost."
  contact_stiffness: "printed '10^? N/m^(3/2)': 1e6 gives a static deflection of 2.1 mm for 2m g = 98 N, like the Table 5.1 walker (2.5 mm)."
  contact_damping: "printed '10^? N s/m^(5/2)': 1e7, the same damping factor k_d/k_s = 10 s/m order as Table 5.1's 18 s/m."
  bristle_stiffness: "printed '10^? [N/m]': 1e5 as in Table 5.1."
  com_distance: "Table 5.5 lists b through Table 5.6; the default is the b/l = 0.35 case of figure 5.8."
