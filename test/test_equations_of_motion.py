"""The proposed model's equations: re-derived here from the Lagrangian (2.3)-(2.6) with sympy and compared
with the compiled closed-form solve, the printed matrices (reference path) and the analytic Jacobian."""

import math

import numpy as np
import pytest
import sympy as sp

from walker_sim import hunt_crossley as hc
from walker_sim.params import load_params
from walker_sim.reference import reference_rhs

pytestmark = pytest.mark.slow  # a numerical study or CLI runs of several seconds each


@pytest.fixture(scope="module")
def lagrangian_eom():
    x, y, t1, t2, xd, yd, w1, w2 = sp.symbols("x y t1 t2 xd yd w1 w2")
    m, M, b, rg, g, gam = sp.symbols("m M b r_g g gamma", positive=True)
    q, qd = [x, y, t1, t2], [xd, yd, w1, w2]
    T = sp.Rational(1, 2) * M * (xd**2 + yd**2)
    V = M * g * (y * sp.cos(gam) - x * sp.sin(gam))
    for th, w in ((t1, w1), (t2, w2)):
        vx = xd + b * sp.cos(th) * w  # (2.2)
        vy = yd + b * sp.sin(th) * w
        T += sp.Rational(1, 2) * m * (vx**2 + vy**2) + sp.Rational(1, 2) * m * rg**2 * w**2  # (2.3)
        V += m * g * (sp.cos(gam) * (y - b * sp.cos(th)) - sp.sin(gam) * (x + b * sp.sin(th)))  # (2.5)
    L = T - V
    mass = sp.Matrix(4, 4, lambda i, j: sp.diff(L, qd[i], qd[j]))
    # d/dt dL/dqd - dL/dq = mass qdd + rest; rest collects velocity and gravity terms
    rest = sp.Matrix(
        [sum(sp.diff(sp.diff(L, qd[i]), q[k]) * qd[k] for k in range(4)) - sp.diff(L, q[i]) for i in range(4)]
    )
    args = (x, y, t1, t2, xd, yd, w1, w2, m, M, b, rg, g, gam)
    return sp.lambdify(args, mass, "numpy"), sp.lambdify(args, rest, "numpy")


def _state_without_contact(rng):
    q = np.zeros(10)
    q[1] = 2.0  # hip far above the ramp: no foot touches
    q[2:4] = rng.uniform(-0.6, 0.6, 2)
    q[4:8] = rng.uniform(-2.0, 2.0, 4)
    q[8:] = rng.uniform(-3e-6, 3e-6, 2)
    return q


def test_mass_matrix_and_free_dynamics_match_the_lagrangian(lagrangian_eom):
    mass_f, rest_f = lagrangian_eom
    p = load_params("table5_1")
    pa = p.as_array()
    rng = np.random.default_rng(1)
    for _ in range(20):
        q = _state_without_contact(rng)
        args = (*q[:8], p.leg_mass, p.hip_mass, p.com_distance, p.radius_of_gyration, p.gravity, p.ramp_angle)
        mass = np.array(mass_f(*args), dtype=float)
        np.testing.assert_allclose(hc.mass_matrix(q, pa), mass, rtol=1e-12, atol=1e-12)  # (2.10)
        qdd = np.linalg.solve(mass, -np.array(rest_f(*args), dtype=float).ravel())  # F = 0 in flight
        f = hc.rhs(q, pa, 0, False, False)
        np.testing.assert_allclose(f[4:8], qdd, rtol=1e-10, atol=1e-10)


@pytest.mark.parametrize("foot_offset", [0.0, 0.05])
def test_compiled_rhs_matches_the_printed_matrices_with_contact(foot_offset):
    """Fast RHS (Schur solve, the angle sums' trigonometry expanded) vs the plain-numpy form of (2.10)-(2.13);
    a foot offset delta != 0 checks the expanded sin/cos(theta - delta)."""
    p = load_params("table5_1", foot_offset=foot_offset)
    pa = p.as_array()
    rng = np.random.default_rng(2)
    q0 = np.array(p.initial_state_hunt_crossley)
    for _ in range(50):
        q = q0 + rng.normal(0, 1, 10) * np.array([0, 2e-3, 0.05, 0.05, 0.1, 0.05, 0.5, 0.5, 1e-6, 1e-6])
        for stance in (0, 1):
            for double in (False, True):
                np.testing.assert_allclose(
                    hc.rhs(q, pa, stance, double, False), reference_rhs(q, p, stance, double), rtol=1e-9, atol=1e-9
                )


@pytest.mark.parametrize("smooth,foot_offset", [(False, 0.0), (True, 0.0), (False, 0.05)])
def test_analytic_jacobian_matches_finite_differences(smooth, foot_offset):
    p = load_params("table5_1", foot_offset=foot_offset)
    pa = p.as_array()
    q = np.array(p.initial_state_hunt_crossley)
    q[4] += 0.01  # a sliding stance foot exercises every friction term
    for double in (False, True):
        J = hc.jacobian(q, pa, 1, double, smooth)
        Jn = np.zeros((10, 10))
        for k in range(10):
            h = 1e-7 * max(1e-3, abs(q[k])) if k < 8 else 1e-13
            dq = np.zeros(10)
            dq[k] = h
            Jn[:, k] = (hc.rhs(q + dq, pa, 1, double, smooth) - hc.rhs(q - dq, pa, 1, double, smooth)) / (2 * h)
        scale = np.abs(Jn).max(axis=1, keepdims=True) + 1e-12
        assert np.max(np.abs(J - Jn) / scale) < 1e-5


def test_smooth_lugre_has_a_negligible_effect_on_the_gait():
    """4.2.2: k_v = 1e8 was chosen as the smallest value with a negligible effect on the solution."""
    from walker_sim.simulation import simulate

    p = load_params("table5_1")
    exact = simulate(p, duration=6.0)
    smooth = simulate(p, duration=6.0, smooth=True)
    assert len(exact.steps) == len(smooth.steps) >= 10
    for a, b in zip(exact.steps, smooth.steps):
        assert b.step_period == pytest.approx(a.step_period, rel=1e-5)
        assert b.step_length == pytest.approx(a.step_length, rel=1e-5)
    # the smoothing itself is real: a small k_v changes the bristle dynamics of a slow foot
    pa = p.as_array()
    q = np.array(p.initial_state_hunt_crossley)
    coarse = hc.rhs(q, load_params("table5_1", sign_smoothing=10.0).as_array(), 1, False, True)
    assert np.abs(coarse[8:] - hc.rhs(q, pa, 1, False, False)[8:]).max() > 1e-6


def test_contact_height_is_the_foot_geometry_depth():
    """contact_height takes only c_y of (2.14) (it runs on every integrator step); both it and foot_geometry
    against (2.14)-(2.15) written out here."""
    rng = np.random.default_rng(4)
    for delta in (0.0, 0.05, -0.1):
        p = load_params("table5_1", foot_offset=delta)
        pa = p.as_array()
        l, rho = p.leg_length, p.foot_radius
        for _ in range(20):
            q = np.zeros(10)
            q[1] = rng.uniform(0.3, 0.5)
            q[2:4] = rng.uniform(-0.6, 0.6, 2)
            for leg in (0, 1):
                th = q[2 + leg]
                depth = l * math.cos(th) - rho * (math.cos(th - delta) - 1.0)
                offset = l * math.sin(th) - rho * math.sin(th - delta)
                assert hc.contact_height(q, pa, leg) == pytest.approx(q[1] - depth, abs=1e-15)
                assert hc.foot_geometry(pa, th) == pytest.approx((offset, depth), abs=1e-15)


def test_hunt_crossley_force_is_clipped_at_zero():
    pa = load_params("table5_1").as_array()
    assert hc.normal_force(pa, 1e-3, 0.0) == pytest.approx(9.392e5 * 1e-3**1.5)
    assert hc.normal_force(pa, 1e-3, -1.0) == 0.0  # fast restitution: (2.20)
    assert hc.normal_force(pa, -1e-3, 0.0) == 0.0


def test_support_state_machine_follows_figures_2_4_and_2_5():
    p = load_params("table5_1")
    pa = p.as_array()
    q = np.array(p.initial_state_hunt_crossley)  # stance leg 2 (index 1), swing foot just above the ramp
    assert hc.initial_stance(q) == 1
    assert hc.update_support(q, pa, 1, False) == (1, False)  # swing leg behind: no double support yet
    q2 = q.copy()
    q2[2] = q[3] + math.radians(12)  # swing leg leads by > alpha_0 and its foot is up
    q2[1] = max(q2[1], p.leg_length * math.cos(q2[2]) - p.foot_radius * (math.cos(q2[2]) - 1) + 1e-4)
    assert hc.update_support(q2, pa, 1, False) == (1, True)
    q3 = q.copy()
    q3[2] = 0.2  # leg 1 down in the ramp, leg 2 lifted
    q3[3] = -0.2
    q3[1] = p.leg_length * math.cos(0.2) - p.foot_radius * (math.cos(0.2) - 1) - 1e-3
    q3[3] = -0.35
    assert hc.contact_height(q3, pa, 1) > 0 > hc.contact_height(q3, pa, 0)
    assert hc.update_support(q3, pa, 1, True) == (0, False)  # single support on leg 1


def test_a_rodas4_step_is_the_tableau_combination():
    """The step takes y1 = (last stage state) + K_6 and error K_6: exact because Rodas4 is stiffly accurate
    (M = A[5] + e_6, E = e_6); checked on the tableau and against sum M_i K_i of the step's own stages. The
    stages solve (I/(h gamma) - J) K_i = ... through the reduced matrix's explicit inverse: the first stage's
    residual is checked on the full 10x10 system."""
    from walker_sim import rodas4 as r4

    e6 = np.eye(6)[5]
    np.testing.assert_array_equal(r4._M, r4._A[5] + e6)
    np.testing.assert_array_equal(r4._E, e6)
    p = load_params("table5_1")
    pa = p.as_array()
    q = np.array(p.initial_state_hunt_crossley)
    f = hc.rhs(q, pa, 1, False, False)
    J, jwork, W, Winv, work6, K, ystage, fstage, rhs_v, ynew, fnew, tmp = r4.new_workspace()
    outcome, h, err, last = r4.try_step(
        q,
        f,
        0.0,
        1e-5,
        1.0,
        True,
        1.0,
        pa,
        1,
        False,
        False,
        1e-6,
        r4.default_atol(),
        J,
        jwork,
        W,
        Winv,
        work6,
        K,
        ystage,
        fstage,
        rhs_v,
        ynew,
        fnew,
    )
    assert outcome == r4.STEP_ACCEPTED
    np.testing.assert_allclose(ynew, q + r4._M @ K, rtol=0, atol=1e-15 * (1 + np.abs(q)).max())
    matrix = np.eye(10) / (h * r4._GAMMA) - hc.jacobian(q, pa, 1, False, False)
    residual = matrix @ K[0] - f
    assert np.max(np.abs(residual)) < 1e-12 * np.max(np.abs(f))
