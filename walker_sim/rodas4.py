"""The one Rodas4 driver of the compiled walker integrators: step, error control, touchdown, support update.

Used by the simulator (:func:`walker_sim.hc_integrator.advance`) and the variational integrator of the
stability studies (:func:`walker_analysis.stability.variational.advance_variational`), so both take exactly
the same steps on the same trajectory. A driver loop is

    J, jwork, W, Winv, work6, K, ystage, fstage, rhs_v, ynew, fnew, tmp = new_workspace()
    t, h, stance, double = load_control(ctrl)
    while t < t_end:
        outcome, h, err, last = try_step(y, f, t, h, t_end, True, hmax, p, stance, double, smooth, rtol, atol,
                                         J, jwork, W, Winv, work6, K, ystage, fstage, rhs_v, ynew, fnew)
        if outcome == STEP_REJECTED: continue            # h already reduced
        if outcome != STEP_ACCEPTED: status = outcome; break   # STATUS_STEP_UNDERFLOW / STATUS_NOT_FINITE
        ... touchdown_fraction(y, f, ynew, fnew, h, p, stance, double, -1, tmp); dense output: hermite ...
        t = t_end if last else t + h
        commit_step(y, f, ynew, fnew, ctrl)
        stance, double, h, fell = next_step(y, f, p, stance, double, smooth, h, err)
    store_control(ctrl, t, h, stance, double)

Why this integrator: the model is stiff (bristle modes of ~1e5 1/s, contact modes of ~1e2-1e3 1/s,
thesis 2.3.1 used ode15s) and its support phase changes with the state (2.3.2). A Rosenbrock method
needs no Newton iteration, one 6x6 inversion per step and, being one-step, restarts for free after a mode switch.
Rodas4 (Hairer & Wanner, Solving ODEs II, 1996, order 4 with an embedded order-3 estimate, L-stable,
stiffly accurate) with the analytic Jacobian of :mod:`walker_sim.hunt_crossley`. The support state machine
is checked after every accepted step, as the thesis does. Dense output between accepted steps is a cubic
Hermite interpolant of (y, f) at both ends.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from . import hunt_crossley as hc
from .params import P

N = hc.N_STATES
_LEG_LENGTH = P["leg_length"]  # index into the packed parameter array (compile-time constant)

# Rodas4 coefficients in the "K-form" used by many Rosenbrock codes:
#   (I/(h gamma) - J) K_i = f(y + sum_j A_ij K_j) + sum_j C_ij K_j / h,  y1 = y + sum M_i K_i, err = sum E_i K_i
_GAMMA = 0.25
_A = np.zeros((6, 6))
_C = np.zeros((6, 6))
_A[1, 0] = 1.544
_A[2, 0] = 0.9466785280815826
_A[2, 1] = 0.2557011698983284
_A[3, 0] = 3.314825187068521
_A[3, 1] = 2.896124015972201
_A[3, 2] = 0.9986419139977817
_A[4, 0] = 1.221224509226641
_A[4, 1] = 6.019134481288629
_A[4, 2] = 12.53708332932087
_A[4, 3] = -0.687886036105895
_A[5, 0:4] = _A[4, 0:4]
_A[5, 4] = 1.0
_C[1, 0] = -5.6688
_C[2, 0] = -2.430093356833875
_C[2, 1] = -0.2063599157091915
_C[3, 0] = -0.1073529058151375
_C[3, 1] = -9.594562251023355
_C[3, 2] = -20.47028614809616
_C[4, 0] = 7.496443313967647
_C[4, 1] = -10.24680431464352
_C[4, 2] = -33.99990352819905
_C[4, 3] = 11.7089089320616
_C[5, 0] = 8.083246795921522
_C[5, 1] = -7.981132988064893
_C[5, 2] = -31.52159432874371
_C[5, 3] = 16.31930543123136
_C[5, 4] = -6.058818238834054
_M = np.array([_A[4, 0], _A[4, 1], _A[4, 2], _A[4, 3], 1.0, 1.0])
_E = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 1.0])

# Status codes of a driver loop (:func:`walker_sim.hc_integrator.advance`, the variational integrator)
STATUS_OK = 0
STATUS_FELL = 1  # hip below half the leg length or a leg beyond +-90 deg
STATUS_STEP_UNDERFLOW = 2
STATUS_NOT_FINITE = 3

# Layout of the integrator's control vector (persistent between calls)
CTRL_T = 0  # current time, s
CTRL_H = 1  # next step size, s
CTRL_STANCE = 2  # 0 = leg 1, 1 = leg 2
CTRL_DOUBLE = 3  # 1.0 when both feet may carry load
CTRL_NSTEPS = 4  # accepted steps so far
CTRL_NREJECT = 5  # rejected steps so far
CTRL_SIZE = 6


@njit(cache=True, inline="always")
def _pivot_row(W, k):
    """Partial pivoting: the row >= k with the largest |W[i, k]|, or -1 when that column is zero from row k on."""
    imax = k
    vmax = abs(W[k, k])
    for i in range(k + 1, W.shape[0]):
        if abs(W[i, k]) > vmax:
            vmax = abs(W[i, k])
            imax = i
    return -1 if vmax == 0.0 else imax


@njit(cache=True, inline="always")
def _swap_rows(W, a, b):
    if a != b:
        for j in range(W.shape[1]):
            tmp = W[a, j]
            W[a, j] = W[b, j]
            W[b, j] = tmp


@njit(cache=True)
def lu_factor(W, piv):
    """LU factorisation with partial pivoting of W in place (pivots in ``piv``); False when singular."""
    n = W.shape[0]
    for k in range(n):
        imax = _pivot_row(W, k)
        piv[k] = imax
        if imax < 0:
            return False
        _swap_rows(W, k, imax)
        inv = 1.0 / W[k, k]
        for i in range(k + 1, n):
            W[i, k] *= inv
            lik = W[i, k]
            if lik != 0.0:
                for j in range(k + 1, n):
                    W[i, j] -= lik * W[k, j]
    return True


@njit(cache=True)
def _reduce_w(J, hg, Wr):
    """Reduced 6x6 iteration matrix for unknowns K[4:10].

    W = I/(h gamma) - J with J[0:4] = [0 I 0] (qdot = v): rows 0-3 give K_q = h gamma (r_q + K_v), which
    substituted into rows 4-9 leaves Wr K[4:10] = r[4:10] + J[4:10, 0:4] h gamma r_q.
    """
    for r in range(6):
        for c in range(6):
            Wr[r, c] = -J[4 + r, 4 + c]
        for c in range(4):
            Wr[r, c] -= hg * J[4 + r, c]
        Wr[r, r] += 1.0 / hg


@njit(cache=True)
def invert_into(W, Winv):
    """W^-1 into ``Winv`` by Gauss-Jordan elimination with partial pivoting (W is overwritten); False if singular.

    The step solves six systems with one matrix: with the explicit inverse each is a 6x6 product (independent
    multiply-adds) instead of a pivoted forward and back substitution (a chain of dependent ones). Measured in
    the compiled driver loop on a walking trajectory: a whole step ~18 % cheaper than with the LU solves; the
    steps agree with them to 3e-16 relative.
    """
    n = W.shape[0]
    for i in range(n):
        for j in range(n):
            Winv[i, j] = 1.0 if i == j else 0.0
    for k in range(n):
        imax = _pivot_row(W, k)
        if imax < 0:
            return False
        _swap_rows(W, k, imax)
        _swap_rows(Winv, k, imax)
        inv = 1.0 / W[k, k]
        for j in range(n):
            W[k, j] *= inv
            Winv[k, j] *= inv
        for i in range(n):
            if i != k:
                lik = W[i, k]
                if lik != 0.0:
                    for j in range(n):
                        W[i, j] -= lik * W[k, j]
                        Winv[i, j] -= lik * Winv[k, j]
    return True


@njit(cache=True, inline="always")
def _reduced_solve(J, hg, Winv, rhs, work6):
    """Solve (I/(h gamma) - J) K = rhs in place with the inverse of the reduced matrix (:func:`_reduce_w`)."""
    for r in range(6):
        acc = rhs[4 + r]
        for c in range(4):
            acc += J[4 + r, c] * hg * rhs[c]
        work6[r] = acc
    for r in range(6):
        acc = 0.0
        for c in range(6):
            acc += Winv[r, c] * work6[c]
        rhs[4 + r] = acc
    for c in range(4):
        rhs[c] = hg * (rhs[c] + rhs[4 + c])


@njit(cache=True)
def hermite(y0, f0, y1, f1, h, s, out):
    """Cubic Hermite interpolant at fraction s in [0, 1] of a step of size h."""
    s2 = s * s
    s3 = s2 * s
    h00 = 2.0 * s3 - 3.0 * s2 + 1.0
    h10 = s3 - 2.0 * s2 + s
    h01 = -2.0 * s3 + 3.0 * s2
    h11 = s3 - s2
    for i in range(y0.shape[0]):
        out[i] = h00 * y0[i] + h10 * h * f0[i] + h01 * y1[i] + h11 * h * f1[i]


@njit(cache=True)
def bisect_crossing(y0, f0, y1, f1, h, p, leg, k, sign, tmp):
    """Fraction s of the step (dense output) where g goes from > 0 to <= 0, by bisection to 1e-13.

    g = the contact height of the foot of ``leg`` (2.15) when leg >= 0 (touchdown), else sign * state[k]
    (a section of the Poincare map: a state component crossing zero).
    """
    lo = 0.0
    hi = 1.0
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        hermite(y0, f0, y1, f1, h, mid, tmp)
        g = hc.contact_height(tmp, p, leg) if leg >= 0 else sign * tmp[k]
        if g > 0.0:
            lo = mid
        else:
            hi = mid
        if hi - lo < 1e-13:
            break
    return hi


@njit(cache=True)
def section_index(section, stance):
    """State index whose zero is the Poincare section of event E1..E4 (walker_analysis.stability.basin.poi, Table 4.1
    as read there) under ``stance``, and the crossing direction: E1 swing leg rearmost (theta_dot_sw = 0
    rising), E2 swing leg vertical (theta_sw = 0 rising), E3 stance leg vertical (theta_st = 0 falling), E4
    swing leg foremost (theta_dot_sw = 0 falling)."""
    swing = 1 - stance
    if section == 1:
        return 6 + swing, 1.0
    if section == 2:
        return 2 + swing, 1.0
    if section == 3:
        return 2 + stance, -1.0
    return 6 + swing, -1.0


@njit(cache=True)
def step_factor(err):
    """Next step size over this one after an accepted step of error norm ``err`` (order-4 controller)."""
    return 5.0 if err == 0.0 else min(5.0, max(0.2, 0.9 * err**-0.25))


@njit(cache=True)
def has_fallen(y, leg_length):
    """The walker is down: the hip below half the leg length, or a leg past 90 deg from the ramp normal."""
    return y[1] < 0.5 * leg_length or abs(y[2]) > 0.5 * math.pi or abs(y[3]) > 0.5 * math.pi


# Outcomes of :func:`try_step` (the failures equal the STATUS_* codes a driver returns).
# The small per-step helpers are inlined into the loops (numba IR inlining); try_step is one plain call per
# step, like the step attempt it contains (inlining it costs reference counts of its arrays, ~8 % slower).
STEP_ACCEPTED = -1
STEP_REJECTED = -2


@njit(cache=True)
def new_workspace():
    """Scratch arrays of one driver loop: (J, jwork, W, Winv, work6, K, ystage, fstage, rhs_v, ynew, fnew, tmp).

    Unpack it once per loop and pass the arrays on (:func:`try_step` takes the first eleven): taking them out
    of the tuple per step costs reference counting (measured ~10 % of a simulator step). ``tmp`` is the caller's.
    """
    return (
        np.empty((N, N)),
        np.empty((10, N)),
        np.empty((6, 6)),
        np.empty((6, 6)),
        np.empty(6),
        np.empty((6, N)),
        np.empty(N),
        np.empty(N),
        np.empty(N),
        np.empty(N),
        np.empty(N),
        np.empty(N),
    )


@njit(cache=True, inline="always")
def load_control(ctrl):
    """(t s, next h s, stance leg, double support) from the persistent control vector."""
    return ctrl[CTRL_T], ctrl[CTRL_H], int(ctrl[CTRL_STANCE]), ctrl[CTRL_DOUBLE] > 0.5


@njit(cache=True, inline="always")
def store_control(ctrl, t, h, stance, double):
    ctrl[CTRL_T] = t
    ctrl[CTRL_H] = h
    ctrl[CTRL_STANCE] = stance
    ctrl[CTRL_DOUBLE] = 1.0 if double else 0.0


@njit(cache=True)
def try_step(
    y,
    f,
    t,
    h,
    t_end,
    clamp,
    hmax,
    p,
    stance,
    double,
    smooth,
    rtol,
    atol,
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
):
    """One Rodas4 step attempt from (t, y, f): returns (outcome, h, err, last); scratch arrays from the workspace.

    h is capped at hmax and, when ``clamp``, shortened to end on t_end (then ``last`` is True: the caller
    sets t = t_end exactly). STEP_ACCEPTED: ynew/fnew hold the end state and its derivative, ``err`` the
    error norm for :func:`next_step`. STEP_REJECTED: h is reduced (singular matrix or not finite: by 4;
    error too large: by the order-4 controller); try again. STATUS_STEP_UNDERFLOW / STATUS_NOT_FINITE: stop.
    The error norm is the RMS of the embedded order-3 estimate scaled by atol + rtol max(|y|, |y_new|).
    """
    if h > hmax:
        h = hmax
    last = False
    if clamp and t + h >= t_end:
        h = t_end - t
        last = True
    if h < 1e-14 * max(1.0, abs(t)):
        return STATUS_STEP_UNDERFLOW, h, 0.0, last
    # the step (one call per step: the loops pass these arrays once, not through a wrapper)
    hc.jacobian_into(y, p, stance, double, smooth, f[4:8], J, jwork)
    hg = h * _GAMMA
    _reduce_w(J, hg, W)
    if not invert_into(W, Winv):
        return STEP_REJECTED, h * 0.25, -1.0, last  # singular iteration matrix
    inv_h = 1.0 / h
    for s in range(6):
        if s == 0:
            for i in range(N):
                fstage[i] = f[i]
        else:
            for i in range(N):
                acc = y[i]
                for j in range(s):
                    acc += _A[s, j] * K[j, i]
                ystage[i] = acc
            hc.rhs_into(ystage, p, stance, double, smooth, fstage)
        for i in range(N):
            acc = fstage[i]
            for j in range(s):
                acc += _C[s, j] * inv_h * K[j, i]
            rhs_v[i] = acc
        _reduced_solve(J, hg, Winv, rhs_v, work6)
        for i in range(N):
            K[s, i] = rhs_v[i]
    finite = True
    err = 0.0
    for i in range(N):
        # stiffly accurate: M = A[5] + e_6, so y1 = (the last stage's state) + K_6, and the error is K_6 (_E)
        e = K[5, i]
        acc = ystage[i] + e
        ynew[i] = acc
        if not math.isfinite(acc):
            finite = False
        sc = atol[i] + rtol * max(abs(y[i]), abs(acc))
        err += (e / sc) ** 2
    err = math.sqrt(err / N)
    if not finite or not math.isfinite(err):
        h *= 0.25
        if h < 1e-14:
            return STATUS_NOT_FINITE, h, math.inf, last
        return STEP_REJECTED, h, math.inf, last
    if err > 1.0:
        return STEP_REJECTED, h * max(0.2, 0.9 * err**-0.25), err, last
    hc.rhs_into(ynew, p, stance, double, smooth, fnew)
    return STEP_ACCEPTED, h, err, last


@njit(cache=True, inline="always")
def touchdown_fraction(y, f, ynew, fnew, h, p, stance, double, ignore_leg, tmp):
    """Fraction of the accepted step (y, f) -> (ynew, fnew) where the swing foot reaches the ramp, or -1.0.

    A heel strike (2.3.2) needs double support enabled and the swing foot above the ramp at the start and
    at or below it at the end; strikes by ``ignore_leg`` (-1: none) do not count. ``tmp``: scratch (N,).
    """
    swing = 1 - stance
    if not double or swing == ignore_leg:
        return -1.0
    if hc.contact_height(y, p, swing) > 0.0 and hc.contact_height(ynew, p, swing) <= 0.0:
        return bisect_crossing(y, f, ynew, fnew, h, p, swing, 0, 1.0, tmp)
    return -1.0


@njit(cache=True, inline="always")
def commit_step(y, f, ynew, fnew, ctrl):
    """y, f <- the accepted step's end state and derivative; counts the step in ctrl."""
    for i in range(N):
        y[i] = ynew[i]
        f[i] = fnew[i]
    ctrl[CTRL_NSTEPS] += 1.0


@njit(cache=True, inline="always")
def next_step(y, f, p, stance, double, smooth, h, err):
    """After a committed step: support update (2.3.2, f recomputed on a switch), next h, fall check.

    Returns (stance, double, h_next, fell).
    """
    new_stance, new_double = hc.update_support(y, p, stance, double)
    if new_stance != stance or new_double != double:
        stance = new_stance
        double = new_double
        hc.rhs_into(y, p, stance, double, smooth, f)
    return stance, double, h * step_factor(err), has_fallen(y, p[_LEG_LENGTH])


def default_atol(scale: float = 1.0) -> np.ndarray:
    """Absolute tolerances per state: m and rad 1e-9, velocities 1e-8, bristles 1e-13 (they are ~1e-6 m)."""
    return scale * np.array([1e-9, 1e-9, 1e-9, 1e-9, 1e-8, 1e-8, 1e-8, 1e-8, 1e-13, 1e-13])
