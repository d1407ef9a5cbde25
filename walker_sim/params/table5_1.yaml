# Thesis Table 5.1 "Walker simulation parameters" with the initial conditions (5.1) and (5.2).
# These are also the parameters of trial L#4 (Tables 5.2/5.3: b = 0.1930 m, r_g = 0.1067 m).
description: Table 5.1 simulation walker (thesis section 5.2), initial conditions (5.1)/(5.2)
label: "Table 5.1"
leg_length: 0.4143          # l [m]
foot_radius: 0.0860         # rho [m]
foot_offset_deg: 0.0        # delta [deg]
ramp_angle_deg: 2.05        # gamma [deg]
leg_mass: 5.1587            # m [kg]
hip_mass: 1.2826            # M [kg]
com_distance: 0.1930        # b [m]
radius_of_gyration: 0.1067  # r_g [m]
static_friction: 0.38       # mu_s
coulomb_friction: 0.30      # mu_c
contact_stiffness: 9.3920e5 # k_s [N/m^1.5]
contact_damping: 1.6879e7   # k_d [N s/m^2.5]
bristle_stiffness: 1.0e5    # sigma_0 [1/m] (force per unit normal force per metre)
bristle_damping: 632.4555320336759  # sigma_1 = 2 sqrt(sigma_0) [s/m]
stribeck_velocity: 1.0e-4   # v_s [m/s]
min_inner_leg_angle_deg: 10.0  # alpha_0 [deg]
sign_smoothing: 1.0e8       # k_v of (4.12) [s/m]
# Q = [x_hip, y_hip, theta1, theta2, xdot, ydot, theta1dot, theta2dot, z1, z2], eq. (5.1)
initial_state_hunt_crossley: [0.000, 0.4114, -0.1399, 0.0512, 0.1708, 0.0048, 2.8056, -0.4126, 3.000e-6, 0.493e-6]
# [theta_st, theta_sw, theta_st_dot, theta_sw_dot], eq. (5.2)
initial_state_impact: [0.2414, -0.2414, -1.7314, -0.7318]
provenance:
  source: "thesis Table 5.1 and eqs. (5.1), (5.2), section 5.2 (text lines ~1600-1650)"
  hip_mass: "printed 'M = 12826 kg': decimal point lost; Table 3.2 gives a hip mass of 1.282 kg, so 1.2826 kg."
  ramp_angle: "printed '2.0%' (Table 5.1) and '205' (Table 5.2, same walker): read as 2.05 deg."
  contact_stiffness: >-
    printed '9.3920x10^? N/m^(3/2)', exponent lost. From (5.3) the static deflection of one foot carrying
    the walker is h = ((2m+M) g cos(gamma)/k_s)^(2/3). With 9.392e4 h = 11 mm, with 9.392e5 h = 2.45 mm, with 9.392e6 h = 0.53 mm.
    The stance foot of (5.1) (leg 2, theta2 = 0.0512 rad) penetrates y_hip - (l cos(theta2) - rho(cos(theta2) - 1)) = 2.47 mm,
    which matches k_s = 9.3920e5 (h = 2.45 mm). Read as 9.3920e5 N/m^1.5.
  bristle_stiffness: >-
    printed 'sigma_0 = 10^? N/m', exponent lost. In (5.1) the swing foot's bristle state is z1 = 3.000e-6 m, exactly the
    sliding steady state mu_c/sigma_0 = 0.30/sigma_0 of the trailing foot dragging at lift-off, which gives sigma_0 = 1e5 1/m;
    the stance foot's z2 = 0.493e-6 m then carries sigma_0 z2 = 0.049 of the normal force, a plausible tangential load on a
    2 deg ramp. The fastest exponent of Table 5.4 (-7413 1/s) is of the order of the stance foot's bristle mode
    (sigma_1 F_N / m ~ 6e3 1/s) with this value. Units: (2.21) normalises by F_N, so sigma_0 is in 1/m and sigma_1 in s/m.
  bristle_damping: "printed 'sigma_1 = 2 sqrt(sigma_0)' (critical damping of the bristle); 632.46 s/m."
  contact_damping: >-
    printed '1.6879x10^? N s/m^(5/2)', exponent lost. Candidates 1e5..1e8 change the Hunt-Crossley damping factor
    k_d/k_s from 0.18 to 180 s/m. Chosen by simulation: the exponent whose limit cycle passes closest to (5.1)
    (see the physics core's issue note and test_thesis_gait.py). 1.6879e7 gives k_d/k_s = 18 s/m, a nearly plastic heel strike.
  initial_state_hunt_crossley: >-
    printed '[0.000 04114 01399 00512 01708 0.0048 28056 -0.4126 3000x10^-6 0.493x10^-6]': decimal points lost, and signs.
    Read as x = 0, y = 0.4114 m, theta1 = -0.1399 rad, theta2 = 0.0512 rad, xdot = 0.1708 m/s, ydot = 0.0048 m/s,
    theta1dot = 2.8056 rad/s, theta2dot = -0.4126 rad/s, z1 = 3.000e-6 m, z2 = 0.493e-6 m. Reasons: leg 2 rolling without slip
    at theta2dot = -0.4126 rad/s moves the hip at -theta2dot (l cos(theta2) - rho cos(theta2) + rho) = 0.1709 m/s (printed 0.1708)
    and lifts it at -theta2dot (l - rho) sin(theta2) = +0.0069 m/s only if theta2 > 0; leg 2 is then the stance leg (the leg
    with the larger angle, 2.3.2) penetrating 2.47 mm (the static deflection), leg 1 is the trailing leg just lifted off
    (its foot 0.3 mm above the ramp with theta1 = -0.1399) swinging forward at 2.8 rad/s, its bristle saturated at mu_c/sigma_0.
  initial_state_impact: >-
    printed '[0.2414 -0.2414 -1.7314 -0.7318]'; used as printed (both legs on the ramp at heel strike). It is the
    post-impact state of the impact model's gait with the 'thesis' impact map (point-mass legs in the impact):
    fixed point [0.24136, -1.73142, -0.73271] on the post-impact section (docs/physics.md, docs/results/impact_model.md).
  sign_smoothing: "printed 'k_v = 108' in 4.2.2: read as 10^8 (must be >> 1/v_s = 10^4 for a negligible effect)."
  stribeck_velocity: "printed '1074 [m/s]': read as 10^-4 m/s."
  min_inner_leg_angle: "printed 'a° = 10': alpha_0 = 10 deg."
