"""The standard impact model (thesis 2.4): swing dynamics against the printed (2.46)-(2.54), the two impact
maps, conservation laws."""

import math

import numpy as np
import pytest

from walker_sim import impact_model as im
from walker_sim.params import load_params


def printed_swing_dynamics(x, p):
    """(2.46)-(2.54) as read from the thesis (c = l - b)."""
    st, sw, wst, wsw = x
    m, M, l, b, rho, d, g, gam = (p.leg_mass, p.hip_mass, p.leg_length, p.com_distance, p.foot_radius,
                                  p.foot_offset, p.gravity, p.ramp_angle)
    c, rg2, mt = l - b, p.radius_of_gyration ** 2, 2 * m + M
    k = (m + M) * l + m * c
    M11 = ((m + M) * l * l + m * (c * c + rg2) + 2 * rho ** 2 * mt * (1 - math.cos(st - d))
           + 2 * rho * k * (math.cos(st) - math.cos(d)))
    M12 = -m * l * b * math.cos(st - sw) + m * rho * b * (math.cos(st - sw - d) - math.cos(sw))
    M22 = m * (b * b + rg2)
    H11 = rho ** 2 * mt * math.sin(st - d) - rho * k * math.sin(st)
    H12 = -m * l * b * math.sin(st - sw) + m * rho * b * (math.sin(st - sw - d) + math.sin(sw))
    H21 = m * l * b * math.sin(st - sw) - m * rho * b * math.sin(st - sw - d)
    G1 = g * (-k * math.sin(st - gam) + rho * mt * (math.sin(st - d - gam) + math.sin(gam)))
    G2 = g * m * b * math.sin(sw - gam)
    mass = np.array([[M11, M12], [M12, M22]])
    h = np.array([H11 * wst ** 2 + H12 * wsw ** 2, H21 * wst ** 2])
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


def test_swing_phase_conserves_energy():
    from scipy.integrate import solve_ivp
    pa = load_params("table5_1").as_array()
    x0 = np.array([0.24, -0.24, -1.7, -0.7])
    sol = solve_ivp(lambda t, x: im.rhs(x, pa), (0, 0.3), x0, method="DOP853", rtol=1e-11, atol=1e-12)
    e = [im.mechanical_energy(sol.y[:, i], pa) for i in range(sol.y.shape[1])]
    assert np.ptp(e) < 1e-8 * abs(e[0]) + 1e-9
    assert abs(sol.y[0, -1] - x0[0]) > 0.1        # it moved


def _pre_impact(p):
    from walker_sim.simulation import simulate
    r = simulate(p, "impact", 0.6, impact_variant="derived")
    s, leg = r.heel_strikes[0].sample, r.heel_strikes[0].leg
    return np.array([s[3 + 1 - leg], s[3 + leg], s[7 + 1 - leg], s[7 + leg]])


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
    kin = lambda x: 0.5 * x[2:] @ im.swing_dynamics(x, pa)[0] @ x[2:]   # noqa: E731
    assert kin(post) < kin(pre)
    # legs swapped (2.56)
    assert post[0] == pre[1] and post[1] == pre[0]


def test_printed_pre_impact_matrix_is_the_point_mass_momentum():
    """With r_g = 0 the printed Q- (2.57)-(2.59) equals the derived one: the printed form leaves out the legs'
    rotational inertia, which is where the two maps part (plus the rho terms of Q+11)."""
    p = load_params("table5_1")
    q = np.array([-0.24, 0.24])
    Qm_t, Qp_t = im.impact_matrices_thesis(q, p.replace(radius_of_gyration=0.0).as_array())
    Qm_d, Qp_d = im.impact_matrices_derived(q, p.replace(radius_of_gyration=0.0).as_array())
    np.testing.assert_allclose(Qm_t, Qm_d, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(Qp_t[1], Qp_d[1], rtol=1e-12, atol=1e-14)
    Qm_t, _ = im.impact_matrices_thesis(q, p.as_array())
    Qm_d, _ = im.impact_matrices_derived(q, p.as_array())
    assert not np.allclose(Qm_t, Qm_d, rtol=1e-3)


def test_point_foot_limit_is_the_compass_gait_map():
    """rho = 0, r_g = 0: Goswami's compass-gait transition (the model the thesis cites as [5])."""
    p = load_params("table5_1", foot_radius=1e-9).replace(radius_of_gyration=0.0)
    pa = p.as_array()
    m, M, l, b = p.leg_mass, p.hip_mass, p.leg_length, p.com_distance
    a = l - b
    st, sw = -0.2, 0.2
    cos2 = math.cos(st - sw)
    Qm_ref = np.array([[(M * l * l + 2 * m * a * l) * cos2 - m * a * b, -m * a * b], [-m * a * b, 0.0]])
    Qp_ref = np.array([[(m + M) * l * l + m * a * a - m * b * l * cos2, m * b * b - m * b * l * cos2],
                       [-m * b * l * cos2, m * b * b]])
    for variant in (im.impact_matrices_thesis, im.impact_matrices_derived):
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
        v34 = gait.hip_velocity_rolling(prev.lead_angle, step.trail_angle, step.step_period, p.leg_length,
                                        p.foot_radius, p.foot_offset)
        assert step.hip_velocity == pytest.approx(v34, rel=1e-9)
    x = r.samples[:, 1]
    assert np.abs(np.diff(x)).max() < 1e-3            # < 1 mm per ms: no jump at the strikes
    t = r.samples[:, 0]
    away = np.ones(t.size, dtype=bool)
    for h in r.heel_strikes:                          # the hip velocity jumps at an impact
        away &= np.abs(t - h.time) > 0.002
    slope = np.gradient(x, t)
    np.testing.assert_allclose(slope[away][2:-2], r.samples[away, 5][2:-2], atol=5e-3)
