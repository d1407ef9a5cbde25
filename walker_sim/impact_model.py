"""The standard impact model of thesis 2.4: rolling arc foot, swing dynamics, instantaneous heel strike.

State x = [theta_st, theta_sw, theta_st_dot, theta_sw_dot] (rad, rad/s), angles from the ramp normal.

Swing dynamics (2.45)-(2.54) are formed here by Kane's method from the kinematics of the rolling
stance foot (the hip moves with velocity -theta_st_dot (cy(theta_st), cx(theta_st)), with cx, cy of
(2.14)) — test_impact_model.py checks them against the printed (2.46)-(2.54) as read.

Impact (2.55)-(2.63): Q+(q) qdot+ = Q-(q) qdot-, angular momentum of the whole walker about the new
contact point and of the trailing (old stance) leg about the hip, the new stance foot rolling without slip;
then the leg swap (2.56). Three variants:

* ``thesis`` (default): the momentum balances with point-mass legs, i.e. r_g = 0 inside the impact map only
  (the swing phase keeps r_g). This is (2.57)-(2.63) as printed — no r_g term on either side (the OCR shows
  'mc', 'MLF', 'ml' for m c^2, m b^2, m b^2 in Q+) — with two readings fixed: Q+ is in the post-impact
  angles (invisible with delta = 0), and the rho-linear bracket of Q+11 has the sign of (2.46)'s (the text
  prints '- rho(2((m+M)l + mc)(cos st - cos d) + mb(...))'). With it (5.2) is the gait's post-impact state
  to 4 digits (docs/physics.md); :func:`impact_matrices_thesis`.
* ``derived``: both sides formed from the same kinematics as the swing dynamics, with the legs' rotational
  inertia, so angular momentum about the contact point is conserved exactly (:func:`impact_matrices_derived`).
* ``printed``: the printed matrices as first read (r_g inserted into Q+, pre-impact angles, the printed
  minus sign): kept for comparison with the earlier results, not physical (:func:`impact_matrices_printed`).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .errors import WalkerSimError
from .hunt_crossley import foot_geometry
from .params import P

# packed parameter indices (params.P) as module constants: numba compiles them in
_L, _RHO, _DELTA, _GAMMA, _M_LEG, _M_HIP, _B, _RG, _G = (
    P[name]
    for name in (
        "leg_length",
        "foot_radius",
        "foot_offset",
        "ramp_angle",
        "leg_mass",
        "hip_mass",
        "com_distance",
        "radius_of_gyration",
        "gravity",
    )
)

from .names import IMPACT_VARIANTS  # noqa: E402,F401  (impact maps; the CLIs read them without numba)


@njit(cache=True)
def _point_jacobians(p, th_st, th_sw):
    """Velocity Jacobians (2x2: rows x, y; columns st, sw) of hip, stance CoM and swing CoM, and
    their velocity-product accelerations per unit angular rate squared (for Kane's method)."""
    cx, cy = foot_geometry(p, th_st)
    rho = p[_RHO]
    b = p[_B]
    J_hip = np.zeros((2, 2))
    J_hip[0, 0] = -cy
    J_hip[1, 0] = -cx
    J_st = J_hip.copy()
    J_st[0, 0] += b * math.cos(th_st)
    J_st[1, 0] += b * math.sin(th_st)
    J_sw = J_hip.copy()
    J_sw[0, 1] = b * math.cos(th_sw)
    J_sw[1, 1] = b * math.sin(th_sw)
    return J_hip, J_st, J_sw, cx, cy, rho


@njit(cache=True)
def swing_dynamics(x, p):
    """Mass matrix M (2x2), velocity terms h and gravity terms G: M xdd + h + G = 0 (2.45)."""
    th_st, th_sw, w_st, w_sw = x[0], x[1], x[2], x[3]
    m = p[_M_LEG]
    M = p[_M_HIP]
    b = p[_B]
    g = p[_G]
    gamma = p[_GAMMA]
    J_hip, J_st, J_sw, cx, cy, rho = _point_jacobians(p, th_st, th_sw)
    # velocity-product accelerations: d/dt of J applied to qdot
    a_hip = np.array([cx * w_st * w_st, -(cy - rho) * w_st * w_st])
    a_st = a_hip + b * w_st * w_st * np.array([-math.sin(th_st), math.cos(th_st)])
    a_sw = a_hip + b * w_sw * w_sw * np.array([-math.sin(th_sw), math.cos(th_sw)])
    Mm = M * J_hip.T @ J_hip + m * J_st.T @ J_st + m * J_sw.T @ J_sw
    Mm[0, 0] += m * p[_RG] ** 2
    Mm[1, 1] += m * p[_RG] ** 2
    h = M * J_hip.T @ a_hip + m * J_st.T @ a_st + m * J_sw.T @ a_sw
    gvec = np.array([g * math.sin(gamma), -g * math.cos(gamma)])
    G = -(M * J_hip.T @ gvec + m * J_st.T @ gvec + m * J_sw.T @ gvec)
    return Mm, h, G


@njit(cache=True)
def rhs(x, p):
    """dx/dt of the swing phase."""
    Mm, h, G = swing_dynamics(x, p)
    acc = np.linalg.solve(Mm, -(h + G))
    return np.array([x[2], x[3], acc[0], acc[1]])


@njit(cache=True)
def swing_foot_height(x, p):
    """Height of the swing foot's lowest point above the ramp while the stance foot rolls on it, m."""
    _, cy_st = foot_geometry(p, x[0])
    _, cy_sw = foot_geometry(p, x[1])
    return cy_st - cy_sw


@njit(cache=True)
def hip_position(x, p, x_contact):
    """Hip (x, y) in the ramp frame for a stance foot whose contact point is at x_contact, m."""
    cx, cy = foot_geometry(p, x[0])
    return x_contact - cx, cy


@njit(cache=True)
def _cross(ax, ay, bx, by):
    return ax * by - ay * bx


@njit(cache=True)
def impact_matrices_derived(q, p):
    """Q- and Q+ (2x2) from conservation of angular momentum, formed from the model's kinematics.

    Row 0: whole walker about the new contact point (the swing foot's lowest point). Row 1: the old
    stance leg about the hip. Columns of Q-: pre-impact [theta_st_dot, theta_sw_dot]; of Q+: post-impact
    [theta_st_dot+, theta_sw_dot+] where the new stance leg is the old swing leg (2.56).
    """
    th_st, th_sw = q[0], q[1]
    m = p[_M_LEG]
    M = p[_M_HIP]
    b = p[_B]
    inertia = m * p[_RG] ** 2
    # positions relative to the hip
    cx_sw, cy_sw = foot_geometry(p, th_sw)
    Px, Py = cx_sw, -cy_sw
    rst = (b * math.sin(th_st), -b * math.cos(th_st))
    rsw = (b * math.sin(th_sw), -b * math.cos(th_sw))
    Qm = np.zeros((2, 2))
    Qp = np.zeros((2, 2))
    # pre-impact kinematics: old stance leg rolls
    J_hip, J_st, J_sw, _, _, _ = _point_jacobians(p, th_st, th_sw)
    for j in range(2):
        hip_v = (J_hip[0, j], J_hip[1, j])
        st_v = (J_st[0, j], J_st[1, j])
        sw_v = (J_sw[0, j], J_sw[1, j])
        Qm[0, j] = (
            M * _cross(-Px, -Py, hip_v[0], hip_v[1])
            + m * _cross(rst[0] - Px, rst[1] - Py, st_v[0], st_v[1])
            + m * _cross(rsw[0] - Px, rsw[1] - Py, sw_v[0], sw_v[1])
        )
        Qm[1, j] = m * _cross(rst[0], rst[1], st_v[0], st_v[1])
    Qm[0, 0] += inertia
    Qm[0, 1] += inertia
    Qm[1, 0] += inertia
    # post-impact kinematics: the old swing leg (new stance, angle th_sw) rolls; new swing = old stance
    J_hip2, J_st2, J_sw2, _, _, _ = _point_jacobians(p, th_sw, th_st)
    for j in range(2):
        hip_v = (J_hip2[0, j], J_hip2[1, j])
        nst_v = (J_st2[0, j], J_st2[1, j])  # CoM of the new stance leg (= rsw)
        nsw_v = (J_sw2[0, j], J_sw2[1, j])  # CoM of the new swing leg (= rst)
        Qp[0, j] = (
            M * _cross(-Px, -Py, hip_v[0], hip_v[1])
            + m * _cross(rsw[0] - Px, rsw[1] - Py, nst_v[0], nst_v[1])
            + m * _cross(rst[0] - Px, rst[1] - Py, nsw_v[0], nsw_v[1])
        )
        Qp[1, j] = m * _cross(rst[0], rst[1], nsw_v[0], nsw_v[1])
    Qp[0, 0] += inertia
    Qp[0, 1] += inertia
    Qp[1, 1] += inertia
    return Qm, Qp


@njit(cache=True)
def _printed_constants(p):
    """m, M, l, b, rho, delta, c = l - b, 2m + M, (m + M) l + m c: the groups of (2.46)-(2.63)."""
    m, M, l, b = p[_M_LEG], p[_M_HIP], p[_L], p[_B]
    c = l - b
    return m, M, l, b, p[_RHO], p[_DELTA], c, 2.0 * m + M, (m + M) * l + m * c


@njit(cache=True)
def _q_minus_printed(q, p):
    """Q- of (2.57)-(2.59) at the pre-impact angles st, sw (c = l - b); no r_g term (point-mass legs)."""
    st, sw = q[0], q[1]
    m, M, l, b, rho, d, c, mt, k = _printed_constants(p)
    Qm = np.zeros((2, 2))
    Qm[0, 0] = (
        rho * rho * mt * (1.0 - math.cos(st - d) - math.cos(sw - d) + math.cos(st - sw))
        + rho
        * (
            k * (math.cos(st) + math.cos(sw) - math.cos(st - sw - d) - math.cos(st - sw + d))
            + m * b * (math.cos(d) - math.cos(st))
        )
        + (2.0 * m * l * c + M * l * l) * math.cos(st - sw)
        - m * b * c
    )
    Qm[0, 1] = m * rho * b * (math.cos(d) - math.cos(sw)) - m * b * c
    Qm[1, 0] = m * rho * b * (math.cos(d) - math.cos(st)) - m * b * c
    Qm[1, 1] = 0.0
    return Qm


@njit(cache=True)
def impact_matrices_thesis(q, p):
    """Q- and Q+ of (2.57)-(2.63) with point-mass legs (r_g = 0 in the impact only), c = l - b: ``thesis``.

    With st, sw the pre-impact angles (Q-, (2.57)-(2.59)) and A = sw, S = st the post-impact stance and
    swing angles (Q+, (2.60)-(2.63)):
      Q-11 = rho^2 (2m+M)(1 - cos(st-d) - cos(sw-d) + cos(st-sw))
             + rho[((m+M) l + m c)(cos st + cos sw - cos(st-sw-d) - cos(st-sw+d)) + m b (cos d - cos st)]
             + (2 m l c + M l^2) cos(st-sw) - m b c                                       (2.57)
      Q-12 = m rho b (cos d - cos sw) - m b c                                             (2.58)
      Q-21 = m rho b (cos d - cos st) - m b c,   Q-22 = 0                                 (2.59)
      Q+11 = 2 rho^2 (2m+M)(1 - cos(A-d)) + rho[2((m+M) l + m c)(cos A - cos d)
             + m b (cos(A-S-d) - cos S)] + (m+M) l^2 + m c^2 - m l b cos(A-S)               (2.60)
      Q+12 = m rho b (cos(A-S-d) - cos S) + m b^2 - m l b cos(A-S)                        (2.61)
      Q+21 = m rho b (cos(A-S-d) - cos S) - m l b cos(A-S)                                (2.62)
      Q+22 = m b^2                                                                        (2.63)
    Where this differs from the text: the rho-linear bracket of Q+11 is printed with '-' (the momentum
    balance, and the same bracket in M11 (2.46), have '+'); the text does not say which angles Q+ takes
    (with delta = 0 the strike is symmetric, sw = -st, and both readings agree). Equal to
    :func:`impact_matrices_derived` with r_g = 0 (test_impact_model.py).
    """
    st, sw = q[0], q[1]
    m, M, l, b, rho, d, c, mt, k = _printed_constants(p)
    Qm = _q_minus_printed(q, p)
    Qp = np.zeros((2, 2))
    A, S = sw, st  # post-impact stance and swing angles (2.56)
    cross = m * rho * b * (math.cos(A - S - d) - math.cos(S))
    Qp[0, 0] = (
        2.0 * rho * rho * mt * (1.0 - math.cos(A - d))
        + 2.0 * rho * k * (math.cos(A) - math.cos(d))
        + cross
        + (m + M) * l * l
        + m * c * c
        - m * l * b * math.cos(A - S)
    )
    Qp[0, 1] = cross + m * b * b - m * l * b * math.cos(A - S)
    Qp[1, 0] = cross - m * l * b * math.cos(A - S)
    Qp[1, 1] = m * b * b
    return Qm, Qp


@njit(cache=True)
def impact_matrices_printed(q, p):
    """Q- and Q+ of (2.57)-(2.63) as first read from the OCR'd text (c = l - b): the ``printed`` variant.

    Read as:
      Q-11 = rho^2 (2m+M)(1 - cos(st-d) - cos(sw-d) + cos(st-sw))
             + rho[((m+M) l + m c)(cos st + cos sw - cos(st-sw-d) - cos(st-sw+d)) + m b (cos d - cos st)]
             + (2 m l c + M l^2) cos(st-sw) - m b c                                       (2.57)
      Q-12 = m rho b (cos d - cos sw) - m b c                                             (2.58)
      Q-21 = m rho b (cos d - cos st) - m b c,   Q-22 = 0                                 (2.59)
      Q+11 = 2 rho^2 (2m+M)(1 - cos(st-d)) - rho[2((m+M) l + m c)(cos st - cos d)
             + m b (cos(st-sw-d) - cos sw)] + (m+M) l^2 + m (c^2 + r_g^2) - m l b cos(st-sw) (2.60)
      Q+12 = m rho b (cos(st-sw-d) - cos sw) + m (b^2 + r_g^2) - m l b cos(st-sw)          (2.61)
      Q+21 = m rho b (cos(st-sw-d) - cos sw) - m l b cos(st-sw)                            (2.62)
      Q+22 = m (b^2 + r_g^2)                                                               (2.63)
    where st, sw are the pre-impact angles. The OCR shows 'mc' and 'ml'/'MLF' where this reading puts the
    r_g terms of Q+; Q- shows none. It differs from :func:`impact_matrices_thesis` in three places: the r_g^2
    terms of Q+11, Q+12, Q+22 (not printed), the sign of Q+11's rho-linear bracket (printed '-', the
    momentum balance needs '+', as in (2.46)) and Q+ taken at the pre- instead of the post-impact angles.
    Not a momentum balance of this walker; kept to compare with results obtained with it.
    """
    st, sw = q[0], q[1]
    m, M, l, b, rho, d, c, mt, k = _printed_constants(p)
    rg2 = p[_RG] ** 2
    Qm = _q_minus_printed(q, p)
    Qp = np.zeros((2, 2))
    Qp[0, 0] = (
        2.0 * rho * rho * mt * (1.0 - math.cos(st - d))
        - rho * (2.0 * k * (math.cos(st) - math.cos(d)) + m * b * (math.cos(st - sw - d) - math.cos(sw)))
        + (m + M) * l * l
        + m * (c * c + rg2)
        - m * l * b * math.cos(st - sw)
    )
    Qp[0, 1] = m * rho * b * (math.cos(st - sw - d) - math.cos(sw)) + m * (b * b + rg2) - m * l * b * math.cos(st - sw)
    Qp[1, 0] = m * rho * b * (math.cos(st - sw - d) - math.cos(sw)) - m * l * b * math.cos(st - sw)
    Qp[1, 1] = m * (b * b + rg2)
    return Qm, Qp


@njit(cache=True)
def _apply_impact(x, Qm, Qp):
    qd_minus = np.array([x[2], x[3]])
    qd_plus = np.linalg.solve(Qp, Qm @ qd_minus)
    # (2.56): the legs swap roles
    return np.array([x[1], x[0], qd_plus[0], qd_plus[1]])


@njit(cache=True)
def impact_map_derived(x, p):
    Qm, Qp = impact_matrices_derived(x[:2], p)
    return _apply_impact(x, Qm, Qp)


@njit(cache=True)
def impact_map_thesis(x, p):
    Qm, Qp = impact_matrices_thesis(x[:2], p)
    return _apply_impact(x, Qm, Qp)


@njit(cache=True)
def impact_map_printed(x, p):
    Qm, Qp = impact_matrices_printed(x[:2], p)
    return _apply_impact(x, Qm, Qp)


#: variant name -> compiled map (pre-impact state, parameter array) -> post-impact state
IMPACT_MAPS = {"thesis": impact_map_thesis, "derived": impact_map_derived, "printed": impact_map_printed}


def impact_map(x: np.ndarray, p: np.ndarray, variant: str = "thesis") -> np.ndarray:
    """Post-impact state (legs swapped) from the pre-impact state, for the named variant."""
    if variant not in IMPACT_MAPS:
        raise ValueError(f"impact variant must be one of {IMPACT_VARIANTS}, got {variant!r}")
    return IMPACT_MAPS[variant](np.asarray(x, dtype=np.float64), p)


@njit(cache=True)
def angular_momentum_about_point(x, p, px, py):
    """Whole-walker angular momentum about a point (px, py) given relative to the hip, kg m^2/s."""
    th_st, th_sw, w_st, w_sw = x[0], x[1], x[2], x[3]
    m = p[_M_LEG]
    M = p[_M_HIP]
    b = p[_B]
    J_hip, J_st, J_sw, _, _, _ = _point_jacobians(p, th_st, th_sw)
    qd = np.array([w_st, w_sw])
    vh = J_hip @ qd
    vst = J_st @ qd
    vsw = J_sw @ qd
    rst = (b * math.sin(th_st), -b * math.cos(th_st))
    rsw = (b * math.sin(th_sw), -b * math.cos(th_sw))
    return (
        M * _cross(-px, -py, vh[0], vh[1])
        + m * _cross(rst[0] - px, rst[1] - py, vst[0], vst[1])
        + m * _cross(rsw[0] - px, rsw[1] - py, vsw[0], vsw[1])
        + m * p[_RG] ** 2 * (w_st + w_sw)
    )


@njit(cache=True)
def mechanical_energy(x, p):
    """Kinetic plus potential energy of the rolling walker (hip height from the rolling contact), J."""
    th_st, th_sw, w_st, w_sw = x[0], x[1], x[2], x[3]
    m = p[_M_LEG]
    M = p[_M_HIP]
    b = p[_B]
    g = p[_G]
    gamma = p[_GAMMA]
    Mm, _, _ = swing_dynamics(x, p)
    qd = np.array([w_st, w_sw])
    kinetic = 0.5 * qd @ Mm @ qd
    # positions: hip x from rolling, x_hip = -(rho th + l sin th - rho sin(th - d)) + const
    rho = p[_RHO]
    cx, cy = foot_geometry(p, th_st)
    xh = -rho * th_st - cx
    yh = cy
    pot = M * g * (yh * math.cos(gamma) - xh * math.sin(gamma))
    for th in (th_st, th_sw):
        xc = xh + b * math.sin(th)
        yc = yh - b * math.cos(th)
        pot += m * g * (yc * math.cos(gamma) - xc * math.sin(gamma))
    return kinetic + pot


# --- one step of the impact model, for the Poincare map of the stability studies ------------------
class NoHeelStrike(WalkerSimError, RuntimeError):
    """A swing phase that ends without a heel strike; ``status`` is "fell" or "no_heel_strike"."""

    def __init__(self, status: str, message: str):
        super().__init__(message)
        self.status = status


def swing_to_heel_strike(
    x: np.ndarray, p: np.ndarray, min_inner_leg_angle: float, *, rtol: float = 1e-12, t_max: float = 3.0
) -> tuple[float, np.ndarray]:
    """Integrate the swing phase (2.45) from ``x`` to the next heel strike: (time [s], pre-impact state).

    The strike is the swing foot reaching the ramp (:func:`swing_foot_height` falling through 0) once the
    inner-leg angle theta_sw - theta_st exceeds alpha_0 (2.3.2's clearance rule, as the simulator applies
    it: earlier crossings are scuffing at mid-stance). Raises :class:`NoHeelStrike` when the stance leg
    passes 90 deg or no strike comes within ``t_max`` s.
    """
    from scipy.integrate import solve_ivp

    def fun(t: float, y: np.ndarray) -> np.ndarray:
        return rhs(y, p)

    def fall(t: float, y: np.ndarray) -> float:
        return 0.5 * math.pi - abs(y[0])

    fall.terminal = True  # type: ignore[attr-defined]  # solve_ivp reads it off the function

    def clearance(t: float, y: np.ndarray) -> float:
        return y[1] - y[0] - min_inner_leg_angle

    clearance.terminal = True  # type: ignore[attr-defined]  # solve_ivp reads it off the function
    clearance.direction = 1.0  # type: ignore[attr-defined]  # solve_ivp reads it off the function

    def touchdown(t: float, y: np.ndarray) -> float:
        return swing_foot_height(y, p)

    touchdown.terminal = True  # type: ignore[attr-defined]  # solve_ivp reads it off the function
    touchdown.direction = -1.0  # type: ignore[attr-defined]  # solve_ivp reads it off the function

    y = np.array(x, dtype=np.float64)
    t = 0.0
    for event in ((clearance,) if y[1] - y[0] <= min_inner_leg_angle else ()) + (touchdown,):
        sol = solve_ivp(fun, (t, t_max), y, method="DOP853", rtol=rtol, atol=rtol * 1e-2, events=(event, fall))
        if sol.status < 0:
            raise NoHeelStrike("solver", f"solver failure in the swing phase: {sol.message}")
        t, y = float(sol.t[-1]), sol.y[:, -1].copy()
        if sol.t_events[1].size:
            raise NoHeelStrike("fell", f"fell: the stance leg passed 90 deg at t = {t:.4f} s")
        if not sol.t_events[0].size:
            raise NoHeelStrike("no_heel_strike", f"no heel strike within {t_max:g} s of swing")
    return t, y


def contact_partner_angle(theta: float, p: np.ndarray) -> float:
    """The other leg angle whose foot touches the ramp with the one at ``theta`` (both at the same depth
    below the hip, (3.1)/(3.2)): -theta for delta = 0, rad. ``theta`` must lie beyond the apex of cy."""
    from scipy.optimize import brentq

    rho, l, d = p[_RHO], p[_L], p[_DELTA]
    apex = math.atan2(-rho * math.sin(d), l - rho * math.cos(d))  # cx(apex) = 0, the deepest foot point
    if abs(d) == 0.0:
        return -theta
    depth = foot_geometry(p, theta)[1]
    mirror = 2.0 * apex - theta  # the partner of a symmetric foot; cy is monotonic on each side
    reach = 0.5 * abs(theta - apex) + 1e-9
    if theta > apex:
        lo, hi = mirror - reach, apex
    else:
        lo, hi = apex, mirror + reach
    return float(brentq(lambda a: foot_geometry(p, a)[1] - depth, lo, hi, xtol=1e-15))
