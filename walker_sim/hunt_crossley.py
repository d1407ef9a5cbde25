"""The proposed model: two-link arc-foot walker with Hunt-Crossley contact and LuGre friction.

State (2.26), ramp frame (x down the ramp, y along the ramp normal):
    Q = [x_hip, y_hip, theta1, theta2, xdot, ydot, theta1dot, theta2dot, z1, z2]
Leg angles are measured from the ramp normal, positive when the foot is ahead of the hip.

Equations of motion A(q) qdd = B = F - H - G (2.8, 2.30, 2.31) with
    A = [[(M+2m) I2, C], [C^T, m(b^2+r_g^2) I2]],   C = m b [[cos th1, cos th2], [sin th1, sin th2]]   (2.10)
derived from the Lagrangian (2.3)-(2.6) (test_equations_of_motion.py re-derives them with sympy).
The printed inverse (2.32)/(A.4) is OCR-garbled, so A is not inverted in closed form: the 2x2 Schur
complement of the constant hip block is solved instead, which is exact and costs a few flops.

All functions are numba-compiled and allocation-free where they sit on the integrator's hot path; their
``.py_func`` attribute is the same code run by the interpreter, used as the plain-numpy reference path.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .params import P

# Packed parameter indices (see params.ARRAY_FIELDS); module constants are compile-time for numba.
_L = P["leg_length"]
_RHO = P["foot_radius"]
_DELTA = P["foot_offset"]
_GAMMA = P["ramp_angle"]
_M_LEG = P["leg_mass"]
_M_HIP = P["hip_mass"]
_B = P["com_distance"]
_RG = P["radius_of_gyration"]
_MU_S = P["static_friction"]
_MU_C = P["coulomb_friction"]
_KS = P["contact_stiffness"]
_KD = P["contact_damping"]
_SIG0 = P["bristle_stiffness"]
_SIG1 = P["bristle_damping"]
_VS = P["stribeck_velocity"]
_ALPHA0 = P["min_inner_leg_angle"]
_KV = P["sign_smoothing"]
_G = P["gravity"]
_COS_GAMMA = P["cos_ramp_angle"]
_SIN_GAMMA = P["sin_ramp_angle"]
_COS_DELTA = P["cos_foot_offset"]
_SIN_DELTA = P["sin_foot_offset"]

N_STATES = 10
TWO_OVER_PI = 2.0 / math.pi


@njit(cache=True)
def foot_geometry(p, theta):
    """Contact point of a leg's arc foot relative to the hip (2.14).

    Returns (cx, cy): cx = l sin(th) - rho sin(th - delta) is its offset down the ramp,
    cy = l cos(th) - rho (cos(th - delta) - 1) its depth below the hip. Note d(cy)/d(th) = -cx
    and d(cx)/d(th) = cy - rho.
    """
    cx = p[_L] * math.sin(theta) - p[_RHO] * math.sin(theta - p[_DELTA])
    return cx, _foot_depth(p, theta)


@njit(cache=True, inline="always")
def _foot_depth(p, theta):
    """c_y of (2.14) alone, m: two cosines (contact_height runs on every integrator step)."""
    return p[_L] * math.cos(theta) - p[_RHO] * (math.cos(theta - p[_DELTA]) - 1.0)


@njit(cache=True)
def contact_height(Q, p, leg):
    """Height c_y of leg ``leg``'s (0 or 1) lowest foot point above the ramp (2.15), m."""
    return Q[1] - _foot_depth(p, Q[2 + leg])


@njit(cache=True)
def contact_height_rate(Q, p, leg):
    """d(c_y)/dt of the foot's material contact point (2.16), m/s."""
    cx, cy = foot_geometry(p, Q[2 + leg])
    return Q[5] + Q[6 + leg] * cx


@njit(cache=True)
def slip_velocity(Q, p, leg):
    """Sliding velocity of the foot's material point on the ramp (2.24), m/s."""
    cx, cy = foot_geometry(p, Q[2 + leg])
    return Q[4] + Q[6 + leg] * cy


@njit(cache=True, inline="always")
def _carries_load(height, leg, stance, double_support):
    """Fig. 2.6: a foot carries load when it penetrates (height < 0) and is the stance foot or both may touch."""
    return height < 0.0 and (leg == stance or double_support)


@njit(cache=True)
def contact_enabled(Q, p, leg, stance, double_support):
    """Fig. 2.6 for the state Q (see :func:`_carries_load`)."""
    return _carries_load(contact_height(Q, p, leg), leg, stance, double_support)


@njit(cache=True)
def _stribeck(p, v):
    """g(v) of (2.23) (friction coefficient) and its derivative dg/dv."""
    vs = p[_VS]
    e = math.exp(-((v / vs) ** 2))
    g = p[_MU_C] + (p[_MU_S] - p[_MU_C]) * e
    dg = (p[_MU_S] - p[_MU_C]) * e * (-2.0 * v / (vs * vs))
    return g, dg


@njit(cache=True)
def _abs_velocity(p, v, smooth):
    """|v| (2.22) or its smooth form v (2/pi) arctan(k_v v) (4.11-4.12); and the derivative."""
    if smooth:
        kv = p[_KV]
        s = TWO_OVER_PI * math.atan(kv * v)
        ds = TWO_OVER_PI * kv / (1.0 + (kv * v) ** 2)
        return v * s, s + v * ds
    if v >= 0.0:
        return v, 1.0
    return -v, -1.0


@njit(cache=True)
def bristle_rate(p, v, z, smooth):
    """LuGre bristle dynamics dz/dt = v - sigma_0 |v| z / g(v) (2.22; 4.11 when smooth)."""
    g, _ = _stribeck(p, v)
    a, _ = _abs_velocity(p, v, smooth)
    return v - p[_SIG0] * a * z / g


@njit(cache=True)
def normal_force(p, penetration, penetration_rate):
    """Hunt-Crossley force (2.19) with n = p = 3/2, q = 1, clipped at zero (2.20), N."""
    if penetration <= 0.0:
        return 0.0
    h15 = penetration * math.sqrt(penetration)
    force = h15 * (p[_KS] + p[_KD] * penetration_rate)
    return force if force > 0.0 else 0.0


@njit(cache=True)
def _foot_forces(Q, p, leg, stance, double_support, smooth):
    """(normal, friction) force on one foot, N (2.19-2.21)."""
    if not contact_enabled(Q, p, leg, stance, double_support):
        return 0.0, 0.0
    h = -contact_height(Q, p, leg)
    hdot = -contact_height_rate(Q, p, leg)
    n = normal_force(p, h, hdot)
    if n == 0.0:
        return 0.0, 0.0
    v = slip_velocity(Q, p, leg)
    z = Q[8 + leg]
    zdot = bristle_rate(p, v, z, smooth)
    return n, -(p[_SIG0] * z + p[_SIG1] * zdot) * n


@njit(cache=True)
def contact_forces(Q, p, stance, double_support, smooth):
    """Normal and friction forces (N1, N2, Ff1, Ff2) on the feet, N (2.19-2.21)."""
    n1, f1 = _foot_forces(Q, p, 0, stance, double_support, smooth)
    n2, f2 = _foot_forces(Q, p, 1, stance, double_support, smooth)
    return n1, n2, f1, f2


@njit(cache=True, inline="always")
def _solve_mass_matrix(p, c1, s1, c2, s2, b0, b1, b2, b3):
    """Solve A(q) [xdd, ydd, th1dd, th2dd] = B (2.10) given cos/sin of both leg angles.

    Schur complement on the hip block a I2 (a = M + 2m): (d I - C^T C / a) w = B_w - C^T B_u / a,
    then u = (B_u - C w) / a. C^T C = (m b)^2 [[1, cos(th1-th2)], [cos(th1-th2), 1]].
    """
    m = p[_M_LEG]
    a = p[_M_HIP] + 2.0 * m
    mb = m * p[_B]
    d = m * (p[_B] ** 2 + p[_RG] ** 2)
    k = mb * mb / a
    s11 = d - k
    s12 = -k * (c1 * c2 + s1 * s2)  # cos(th1 - th2)
    r1 = b2 - mb * (c1 * b0 + s1 * b1) / a
    r2 = b3 - mb * (c2 * b0 + s2 * b1) / a
    det = s11 * s11 - s12 * s12
    w1 = (s11 * r1 - s12 * r2) / det
    w2 = (s11 * r2 - s12 * r1) / det
    u0 = (b0 - mb * (c1 * w1 + c2 * w2)) / a
    u1 = (b1 - mb * (s1 * w1 + s2 * w2)) / a
    return u0, u1, w1, w2


@njit(cache=True, inline="always")
def _foot_kinematics(l, rho, cd, sd, omega, y, xdot, ydot, sin_th, cos_th):
    """Per-foot quantities (2.14)-(2.16), (2.24) from the trigonometry of theta and delta (cd, sd = cos, sin of
    delta), done once per call: (cx, cy, height, height_rate, slip)."""
    s_td = sin_th * cd - cos_th * sd  # sin(theta - delta)
    c_td = cos_th * cd + sin_th * sd  # cos(theta - delta)
    cx = l * sin_th - rho * s_td
    cy = l * cos_th - rho * (c_td - 1.0)
    return cx, cy, y - cy, ydot + omega * cx, xdot + omega * cy


@njit(cache=True, inline="always")
def _angles(Q, p):
    """(cos, sin) of the ramp angle and of the foot offset (packed, params.DERIVED_FIELDS), then (sin, cos) of
    both leg angles: the trigonometry of one RHS or Jacobian call (the angle sums are expanded from these)."""
    return (
        p[_COS_GAMMA],
        p[_SIN_GAMMA],
        p[_COS_DELTA],
        p[_SIN_DELTA],
        math.sin(Q[2]),
        math.cos(Q[2]),
        math.sin(Q[3]),
        math.cos(Q[3]),
    )


@njit(cache=True)
def rhs_into(Q, p, stance, double_support, smooth, out):
    """State derivative (2.25)-(2.29) written into ``out``; allocation-free (the integrator's hot path).

    B = F - H - G of (2.31)/(A.5) with (2.11)-(2.13), then the mass-matrix solve. Four sines and cosines per
    call, of the leg angles; those of the ramp angle and the foot offset are packed with the parameters
    (params.DERIVED_FIELDS), the angle sums are expanded (the call took 8-19 before: ~25 % of its cost).
    """
    m = p[_M_LEG]
    mt = p[_M_HIP] + 2.0 * m
    mb = m * p[_B]
    g = p[_G]
    l = p[_L]
    rho = p[_RHO]
    sig0 = p[_SIG0]
    sig1 = p[_SIG1]
    cg, sg, cd, sd, s1, c1, s2, c2 = _angles(Q, p)
    b0 = g * mt * sg
    b1 = -g * mt * cg
    b_th0 = 0.0
    b_th1 = 0.0
    for leg in range(2):
        om = Q[6 + leg]
        sth = s1 if leg == 0 else s2
        cth = c1 if leg == 0 else c2
        cx, cy, height, height_rate, v = _foot_kinematics(l, rho, cd, sd, om, Q[1], Q[4], Q[5], sth, cth)
        z = Q[8 + leg]
        zdot = bristle_rate(p, v, z, smooth)
        out[8 + leg] = zdot
        b0 += mb * om * om * sth
        b1 -= mb * om * om * cth
        b_th = -m * g * p[_B] * (sth * cg - cth * sg)
        if _carries_load(height, leg, stance, double_support):
            n = normal_force(p, -height, -height_rate)
            if n > 0.0:
                ff = -(sig0 * z + sig1 * zdot) * n
                b0 += ff
                b1 += n
                b_th += ff * cy + n * cx
        if leg == 0:
            b_th0 = b_th
        else:
            b_th1 = b_th
    u0, u1, w1, w2 = _solve_mass_matrix(p, c1, s1, c2, s2, b0, b1, b_th0, b_th1)
    out[0] = Q[4]
    out[1] = Q[5]
    out[2] = Q[6]
    out[3] = Q[7]
    out[4] = u0
    out[5] = u1
    out[6] = w1
    out[7] = w2


@njit(cache=True)
def rhs(Q, p, stance, double_support, smooth):
    out = np.empty(N_STATES)
    rhs_into(Q, p, stance, double_support, smooth, out)
    return out


@njit(cache=True)
def jacobian_into(Q, p, stance, double_support, smooth, qdd, J, work):
    """Analytic Jacobian d f / d Q of the RHS (appendix A.2, A.15-A.47), given qdd = f[4:8].

    Rows 4-7 use d(qdd)/dQ = A^-1 (dB/dQ - (dA/dQ) qdd). The contact terms are chain-ruled through
    the penetration, its rate, the slip velocity and the bristle state, per foot.
    ``work`` is scratch of shape (10, 10).
    """
    m = p[_M_LEG]
    mb = m * p[_B]
    g = p[_G]
    rho = p[_RHO]
    sig0 = p[_SIG0]
    sig1 = p[_SIG1]
    for i in range(N_STATES):
        for j in range(N_STATES):
            J[i, j] = 0.0
    for i in range(4):
        J[i, 4 + i] = 1.0
    # dB/dQ, rows 0..3 = B components, columns = state index
    dB = work[0:4]
    dn = work[4]
    dphi = work[5]
    for i in range(6):
        for j in range(N_STATES):
            work[i, j] = 0.0
    cg, sg, cd, sd, s1, c1, s2, c2 = _angles(Q, p)
    for leg in range(2):
        om = Q[6 + leg]
        it = 2 + leg  # theta column
        iw = 6 + leg  # omega column
        iz = 8 + leg  # bristle column
        sth = s1 if leg == 0 else s2
        cth = c1 if leg == 0 else c2
        # centripetal (2.11) and gravity (2.12) terms
        dB[0, it] += mb * om * om * cth
        dB[0, iw] += 2.0 * mb * om * sth
        dB[1, it] += mb * om * om * sth
        dB[1, iw] += -2.0 * mb * om * cth
        dB[2 + leg, it] += -m * g * p[_B] * (cth * cg + sth * sg)  # cos(th - gamma)
        cx, cy, height, hrate, v = _foot_kinematics(p[_L], rho, cd, sd, om, Q[1], Q[4], Q[5], sth, cth)
        z = Q[8 + leg]
        gv, dgv = _stribeck(p, v)
        av, dav = _abs_velocity(p, v, smooth)
        zdot = v - sig0 * av * z / gv
        dzdot_dv = 1.0 - sig0 * z * (dav * gv - av * dgv) / (gv * gv)
        dzdot_dz = -sig0 * av / gv
        # bristle rows (2.28)-(2.29): dzdot/d(xdot, theta, omega, z); v = xdot + om cy, dv/dth = -om cx
        J[8 + leg, 4] = dzdot_dv
        J[8 + leg, it] = dzdot_dv * (-om * cx)
        J[8 + leg, iw] = dzdot_dv * cy
        J[8 + leg, iz] = dzdot_dz
        if not _carries_load(height, leg, stance, double_support):
            continue
        h = -height
        hdot = -hrate
        sh = math.sqrt(h)
        n = h * sh * (p[_KS] + p[_KD] * hdot)
        if n <= 0.0:
            continue
        dn_dh = 1.5 * sh * (p[_KS] + p[_KD] * hdot)
        dn_dhdot = p[_KD] * h * sh
        # h = cy - y: dh/dy = -1, dh/dth = -cx; hdot = -(ydot + om cx): dhdot/dydot = -1,
        # dhdot/dth = -om (cy - rho), dhdot/dom = -cx
        for k in range(N_STATES):
            dn[k] = 0.0
            dphi[k] = 0.0
        dn[1] = -dn_dh
        dn[it] = -dn_dh * cx - dn_dhdot * om * (cy - rho)
        dn[5] = -dn_dhdot
        dn[iw] = -dn_dhdot * cx
        phi = sig0 * z + sig1 * zdot
        dphi[4] = sig1 * dzdot_dv
        dphi[it] = sig1 * dzdot_dv * (-om * cx)
        dphi[iw] = sig1 * dzdot_dv * cy
        dphi[iz] = sig0 + sig1 * dzdot_dz
        ff = -phi * n
        for k in range(N_STATES):
            dff = -dphi[k] * n - phi * dn[k]
            dB[0, k] += dff
            dB[1, k] += dn[k]
            dB[2 + leg, k] += dff * cy + dn[k] * cx
        # lever arms depend on theta: d(ff cy + n cx)/dth adds ff (-cx) + n (cy - rho)
        dB[2 + leg, it] += -ff * cx + n * (cy - rho)
    # (dA/dth_i) qdd: A[0,2+i] = mb cos th_i, A[1,2+i] = mb sin th_i (and symmetric)
    for leg in range(2):
        sth = s1 if leg == 0 else s2
        cth = c1 if leg == 0 else c2
        it = 2 + leg
        dB[0, it] -= -mb * sth * qdd[2 + leg]
        dB[1, it] -= mb * cth * qdd[2 + leg]
        dB[2 + leg, it] -= -mb * sth * qdd[0] + mb * cth * qdd[1]
    # A^-1 once (four solves on the same trigonometry), then rows 4-7 = A^-1 dB
    Ainv = work[6:10, 0:4]
    for c in range(4):
        e0 = 1.0 if c == 0 else 0.0
        e1 = 1.0 if c == 1 else 0.0
        e2 = 1.0 if c == 2 else 0.0
        e3 = 1.0 if c == 3 else 0.0
        u0, u1, w1, w2 = _solve_mass_matrix(p, c1, s1, c2, s2, e0, e1, e2, e3)
        Ainv[0, c] = u0
        Ainv[1, c] = u1
        Ainv[2, c] = w1
        Ainv[3, c] = w2
    for k in range(N_STATES):
        for r in range(4):
            J[4 + r, k] = Ainv[r, 0] * dB[0, k] + Ainv[r, 1] * dB[1, k] + Ainv[r, 2] * dB[2, k] + Ainv[r, 3] * dB[3, k]


@njit(cache=True)
def jacobian(Q, p, stance, double_support, smooth):
    f = rhs(Q, p, stance, double_support, smooth)
    J = np.empty((N_STATES, N_STATES))
    jacobian_into(Q, p, stance, double_support, smooth, f[4:8], J, np.empty((10, N_STATES)))
    return J


@njit(cache=True)
def update_support(Q, p, stance, double_support):
    """Swing-leg ground-clearance state machine of 2.3.2 (figures 2.4 and 2.5).

    ``stance`` is 0 (leg 1) or 1 (leg 2). Returns the new (stance, double_support).
    Fig. 2.4: single -> double support once the swing foot is above the ramp and the swing leg leads
    the stance leg by more than alpha_0. Fig. 2.5: double -> single support on the other leg once the
    old stance foot is above the ramp and the other foot is in contact.
    """
    swing = 1 - stance
    if not double_support:
        if contact_height(Q, p, swing) > 0.0 and Q[2 + swing] - Q[2 + stance] > p[_ALPHA0]:
            return stance, True
        return stance, False
    if contact_height(Q, p, stance) > 0.0 and contact_height(Q, p, swing) < 0.0:
        return swing, False
    return stance, True


@njit(cache=True)
def initial_stance(Q):
    """2.3.2: the stance leg at the start is the leg with the larger angle (the leading leg)."""
    return 0 if Q[2] > Q[3] else 1


@njit(cache=True)
def mechanical_energy(Q, p):
    """Kinetic (2.3) plus potential (2.5) energy, J."""
    m = p[_M_LEG]
    M = p[_M_HIP]
    b = p[_B]
    g = p[_G]
    gamma = p[_GAMMA]
    x, y, th1, th2, xd, yd, w1, w2 = Q[0], Q[1], Q[2], Q[3], Q[4], Q[5], Q[6], Q[7]
    t = 0.5 * M * (xd * xd + yd * yd)
    v = M * g * (y * math.cos(gamma) - x * math.sin(gamma))
    for th, w in ((th1, w1), (th2, w2)):
        vx = xd + b * math.cos(th) * w
        vy = yd + b * math.sin(th) * w
        t += 0.5 * m * (vx * vx + vy * vy) + 0.5 * m * p[_RG] ** 2 * w * w
        v += m * g * (math.cos(gamma) * (y - b * math.cos(th)) - math.sin(gamma) * (x + b * math.sin(th)))
    return t + v


@njit(cache=True)
def mass_matrix(Q, p):
    """A(q) of (2.10), for checks and the angular momentum studies."""
    m = p[_M_LEG]
    a = p[_M_HIP] + 2.0 * m
    mb = m * p[_B]
    d = m * (p[_B] ** 2 + p[_RG] ** 2)
    A = np.zeros((4, 4))
    A[0, 0] = a
    A[1, 1] = a
    A[2, 2] = d
    A[3, 3] = d
    for leg in range(2):
        A[0, 2 + leg] = A[2 + leg, 0] = mb * math.cos(Q[2 + leg])
        A[1, 2 + leg] = A[2 + leg, 1] = mb * math.sin(Q[2 + leg])
    return A
