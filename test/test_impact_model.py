"""The standard impact model (thesis 2.4): swing dynamics against the printed (2.46)-(2.54), the three impact
maps (thesis: point-mass legs; derived; printed as first read), conservation laws, (5.2) on the thesis map."""

import math

import numpy as np
import pytest

from walker_sim import impact_model as im
from walker_sim.params import load_params


def printed_swing_dynamics(x, p):
    """(2.46)-(2.54) as read from the thesis (c = l - b)."""
    st, sw, wst, wsw = x
    m, M, l, b, rho, d, g, gam = (
        p.leg_mass,
        p.hip_mass,
        p.leg_length,
        p.com_distance,
        p.foot_radius,
        p.foot_offset,
        p.gravity,
        p.ramp_angle,
    )
    c, rg2, mt = l - b, p.radius_of_gyration**2, 2 * m + M
    k = (m + M) * l + m * c
    M11 = (
        (m + M) * l * l
        + m * (c * c + rg2)
        + 2 * rho**2 * mt * (1 - math.cos(st - d))
        + 2 * rho * k * (math.cos(st) - math.cos(d))
    )
    M12 = -m * l * b * math.cos(st - sw) + m * rho * b * (math.cos(st - sw - d) - math.cos(sw))
    M22 = m * (b * b + rg2)
    H11 = rho**2 * mt * math.sin(st - d) - rho * k * math.sin(st)
    H12 = -m * l * b * math.sin(st - sw) + m * rho * b * (math.sin(st - sw - d) + math.sin(sw))
    H21 = m * l * b * math.sin(st - sw) - m * rho * b * math.sin(st - sw - d)
    G1 = g * (-k * math.sin(st - gam) + rho * mt * (math.sin(st - d - gam) + math.sin(gam)))
    G2 = g * m * b * math.sin(sw - gam)
    mass = np.array([[M11, M12], [M12, M22]])
    h = np.array([H11 * wst**2 + H12 * wsw**2, H21 * wst**2])
    return mass, h, np.array([G1, G2])


@pytest.mark.parametrize("offset_deg", [0.0, 7.0])
def test_swing_dynamics_match_the_printed_equations(offset_deg):
    p = load_params("table5_1", foot_offset=math.radians(offset_deg))
    pa = p.as_array()
    rng = np.random.default_rng(3)
    for _ in range(30):
        x = np.array([*rng.uniform(-0.4, 0.4, 2), *rng.uniform(-3, 3, 2)])
        M_d, h_d, G_d = im.swing_dynamics(x, pa)
        M_p, h_p, G_p = printed_swing_dynamics(x, p)
        np.testing.assert_allclose(M_d, M_p, rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(h_d, h_p, rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(G_d, G_p, rtol=1e-10, atol=1e-12)


@pytest.mark.slow
def test_swing_phase_conserves_energy():
    from scipy.integrate import solve_ivp

    pa = load_params("table5_1").as_array()
    x0 = np.array([0.24, -0.24, -1.7, -0.7])
    sol = solve_ivp(lambda t, x: im.rhs(x, pa), (0, 0.3), x0, method="DOP853", rtol=1e-11, atol=1e-12)
    e = [im.mechanical_energy(sol.y[:, i], pa) for i in range(sol.y.shape[1])]
    assert np.ptp(e) < 1e-8 * abs(e[0]) + 1e-9
    assert abs(sol.y[0, -1] - x0[0]) > 0.1  # it moved


def _pre_impact(p):
    from walker_sim.simulation import simulate

    r = simulate(p, "impact", 0.6, impact_variant="derived")
    s, leg = r.heel_strikes[0].sample, r.heel_strikes[0].leg
    return np.array([s[3 + 1 - leg], s[3 + leg], s[7 + 1 - leg], s[7 + leg]])


@pytest.mark.slow
def test_derived_map_conserves_angular_momentum_about_the_new_contact():
    p = load_params("table5_1")
    pa = p.as_array()
    pre = _pre_impact(p)
    post = im.impact_map(pre, pa, "derived")
    # new contact point relative to the hip: the swing foot's lowest point
    cx = p.leg_length * math.sin(pre[1]) - p.foot_radius * math.sin(pre[1] - p.foot_offset)
    cy = p.leg_length * math.cos(pre[1]) - p.foot_radius * (math.cos(pre[1] - p.foot_offset) - 1)
    h_pre = im.angular_momentum_about_point(pre, pa, cx, -cy)
    h_post = im.angular_momentum_about_point(post, pa, cx, -cy)
    assert h_post == pytest.approx(h_pre, rel=1e-12)
    # heel strike is inelastic: kinetic energy is lost
    kin = lambda x: 0.5 * x[2:] @ im.swing_dynamics(x, pa)[0] @ x[2:]  # noqa: E731
    assert kin(post) < kin(pre)
    # legs swapped (2.56)
    assert post[0] == pre[1] and post[1] == pre[0]


@pytest.mark.parametrize("offset_deg", [0.0, 7.0])
def test_thesis_matrices_are_the_point_mass_momentum_balance(offset_deg):
    """(2.57)-(2.63) as the thesis variant reads them equal the momentum balances formed from the kinematics
    with r_g = 0, for any angles and foot offset (Q+ in the post-impact angles)."""
    p = load_params("table5_1", foot_offset=math.radians(offset_deg)).replace(radius_of_gyration=0.0)
    pa = p.as_array()
    rng = np.random.default_rng(5)
    for _ in range(30):
        q = rng.uniform(-0.4, 0.4, 2)
        Qm_t, Qp_t = im.impact_matrices_thesis(q, pa)
        Qm_d, Qp_d = im.impact_matrices_derived(q, pa)
        np.testing.assert_allclose(Qm_t, Qm_d, rtol=1e-12, atol=1e-14)
        np.testing.assert_allclose(Qp_t, Qp_d, rtol=1e-12, atol=1e-14)
    # the thesis map ignores r_g: the legs are point masses inside the impact only
    q = np.array([-0.24, 0.24])
    full = load_params("table5_1", foot_offset=math.radians(offset_deg)).as_array()
    np.testing.assert_array_equal(
        np.array(im.impact_matrices_thesis(q, full)), np.array(im.impact_matrices_thesis(q, pa))
    )


def test_printed_as_read_map_differs_in_the_rho_sign_of_q_plus_11():
    """The printed map as first read differs from the thesis map only in Q+: its r_g^2 terms (not printed)
    and the sign of Q+11's rho-linear bracket (printed '-'). With r_g = 0 and delta = 0 the difference is
    exactly -2 rho [2((m+M) l + m c)(cos A - cos d) + m b (cos(A - S - d) - cos S)]."""
    p = load_params("table5_1").replace(radius_of_gyration=0.0)
    pa = p.as_array()
    m, M, l, b, rho, d = p.leg_mass, p.hip_mass, p.leg_length, p.com_distance, p.foot_radius, p.foot_offset
    k = (m + M) * l + m * (l - b)
    for st in (-0.3, -0.24, -0.1):
        q = np.array([st, -st])
        Qm_p, Qp_p = im.impact_matrices_printed(q, pa)
        Qm_t, Qp_t = im.impact_matrices_thesis(q, pa)
        np.testing.assert_allclose(Qm_p, Qm_t, rtol=1e-12, atol=1e-14)
        A, S = q[1], q[0]
        bracket = 2 * k * (math.cos(A) - math.cos(d)) + m * b * (math.cos(A - S - d) - math.cos(S))
        assert Qp_p[0, 0] - Qp_t[0, 0] == pytest.approx(-2 * rho * bracket, rel=1e-10)
        np.testing.assert_allclose(Qp_p.flat[1:], Qp_t.flat[1:], rtol=1e-12, atol=1e-14)
    # with the walker's r_g the printed-as-read Q- is not the derived (rotational inertia left out)
    Qm_p, _ = im.impact_matrices_printed(q, load_params("table5_1").as_array())
    Qm_d, _ = im.impact_matrices_derived(q, load_params("table5_1").as_array())
    assert not np.allclose(Qm_p, Qm_d, rtol=1e-3)


def test_thesis_map_returns_5_2_from_its_first_heel_strike():
    """An independent implementation of the thesis map: (5.2) -> first impact [0.24137, -1.73123, -0.73194]; (5.2) reads
    [0.2414, -1.7314, -0.7318]."""
    p = load_params("table5_1")
    pa = p.as_array()
    t, pre = im.swing_to_heel_strike(np.array(p.initial_state_impact), pa, p.min_inner_leg_angle)
    post = im.impact_map(pre, pa, "thesis")
    np.testing.assert_allclose(post[[0, 2, 3]], [0.24137, -1.73123, -0.73194], atol=2e-5)
    np.testing.assert_allclose(post, p.initial_state_impact, atol=1e-3)
    assert t == pytest.approx(0.4614, abs=1e-4)
    for variant in ("derived", "printed"):  # neither other map has (5.2) on its cycle
        assert np.max(np.abs(im.impact_map(pre, pa, variant) - p.initial_state_impact)) > 0.1


def test_swing_to_heel_strike_is_the_simulators_strike():
    from walker_sim.simulation import simulate

    p = load_params("table5_1")
    r = simulate(p, "impact", 0.6, rtol=1e-12)
    t, pre = im.swing_to_heel_strike(np.array(p.initial_state_impact), p.as_array(), p.min_inner_leg_angle)
    s, leg = r.heel_strikes[0].sample, r.heel_strikes[0].leg
    assert t == pytest.approx(r.heel_strikes[0].time, abs=1e-9)
    np.testing.assert_allclose(pre, [s[3 + 1 - leg], s[3 + leg], s[7 + 1 - leg], s[7 + leg]], atol=1e-8)
    with pytest.raises(im.NoHeelStrike, match="fell"):
        im.swing_to_heel_strike(np.array([0.1, -0.1, 3.0, 0.0]), p.as_array(), p.min_inner_leg_angle)


@pytest.mark.parametrize("offset_deg", [0.0, 7.0, -5.0])
def test_contact_partner_angle_puts_both_feet_on_the_ramp(offset_deg):
    p = load_params("table5_1", foot_offset=math.radians(offset_deg))
    pa = p.as_array()
    for lead in (0.1, 0.24, 0.35):
        trail = im.contact_partner_angle(lead, pa)
        assert trail < lead
        assert im.swing_foot_height(np.array([trail, lead, 0.0, 0.0]), pa) == pytest.approx(0.0, abs=1e-13)
    if offset_deg == 0.0:
        assert im.contact_partner_angle(0.24, pa) == -0.24


def test_point_foot_limit_is_the_compass_gait_map():
    """rho = 0, r_g = 0: Goswami's compass-gait transition (the model the thesis cites as [5])."""
    p = load_params("table5_1", foot_radius=1e-9).replace(radius_of_gyration=0.0)
    pa = p.as_array()
    m, M, l, b = p.leg_mass, p.hip_mass, p.leg_length, p.com_distance
    a = l - b
    st, sw = -0.2, 0.2
    cos2 = math.cos(st - sw)
    Qm_ref = np.array([[(M * l * l + 2 * m * a * l) * cos2 - m * a * b, -m * a * b], [-m * a * b, 0.0]])
    Qp_ref = np.array(
        [[(m + M) * l * l + m * a * a - m * b * l * cos2, m * b * b - m * b * l * cos2], [-m * b * l * cos2, m * b * b]]
    )
    for variant in (im.impact_matrices_thesis, im.impact_matrices_derived, im.impact_matrices_printed):
        Qm, Qp = variant(np.array([st, sw]), pa)
        np.testing.assert_allclose(Qm, Qm_ref, rtol=1e-6, atol=1e-8)
        np.testing.assert_allclose(Qp, Qp_ref, rtol=1e-6, atol=1e-8)


def test_impact_model_hip_travels_as_a_rolling_foot():
    """No slip in the impact model: the measured hip velocity equals the rolling estimate (3.4) exactly, and the
    hip path is continuous across heel strikes."""
    from walker_sim import gait
    from walker_sim.simulation import simulate

    p = load_params("table5_1")
    r = simulate(p, "impact", 6.0, sample_rate=1000)
    for prev, step in zip(r.steps, r.steps[1:]):
        v34 = gait.hip_velocity_rolling(
            prev.lead_angle, step.trail_angle, step.step_period, p.leg_length, p.foot_radius, p.foot_offset
        )
        assert step.hip_velocity == pytest.approx(v34, rel=1e-9)
    x = r.samples[:, 1]
    assert np.abs(np.diff(x)).max() < 1e-3  # < 1 mm per ms: no jump at the strikes
    t = r.samples[:, 0]
    away = np.ones(t.size, dtype=bool)
    for h in r.heel_strikes:  # the hip velocity jumps at an impact
        away &= np.abs(t - h.time) > 0.002
    slope = np.gradient(x, t)
    np.testing.assert_allclose(slope[away][2:-2], r.samples[away, 5][2:-2], atol=5e-3)
