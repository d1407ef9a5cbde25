"""State + variational equations of the Hunt-Crossley walker along a trajectory, compiled.

The state is integrated by the same Rodas4 step, error control and support state machine as
:mod:`walker_sim.hc_integrator` (so the trajectory is the simulator's). After each accepted step the
variational equation Phi' = J(y(t)) Phi (thesis 4.2, the linearised equations of 4.2.1 with the
analytic Jacobian of A.2) is advanced over that step by the fourth-order Magnus integrator

    Omega = h/2 (J1 + J2) + sqrt(3)/12 h^2 [J2, J1],   Phi_{n+1} = expm(Omega) Phi_n,

with J1, J2 the Jacobians at the two Gauss points (states from the step's cubic Hermite interpolant).
Why Magnus and not the Rosenbrock step itself: the bristle modes reach -4.5e5 1/s while the
accepted steps are ~1e-3 s long, so h*lambda ~ -700. Rodas4's stability function maps that to ~1e-3
instead of e^-700 and would report a bristle exponent that is wrong by orders of magnitude; the
exponential keeps exp(h lambda), and tr(Omega) = integral of tr J by Gauss quadrature (Liouville).

The step's factor expm(Omega) is too ill-conditioned for one Gram-Schmidt pass (singular values
spread over e^700), so for the Lyapunov/product-QR work it is applied as k equal pieces
expm(Omega/k), k chosen so that one piece spreads the columns by at most ``PIECE_SPREAD`` (e-folds),
each followed by the re-orthonormalisation (4.4)-(4.8).

Hybrid events: the Hunt-Crossley force is zero at zero penetration and the support switches
(fig. 2.4/2.5) happen only while the affected foot is above the ramp, where its force is zero in both
modes; the bristle states are never reset. So the vector field is continuous through every switch
and the saltation matrix is the identity; only the Poincare section's time variation needs handling
(:func:`project_onto_section`).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from walker_sim import hc_integrator as integ
from walker_sim import hunt_crossley as hc

N = hc.N_STATES

MODE_STATE = 0        # state only
MODE_PHI = 1          # Phi <- expm(Omega) Phi, and each step's Omega stored (for product QR)
MODE_BENETTIN = 2     # Q <- pieces of expm(Omega) Q with Gram-Schmidt after each (4.4)-(4.9)

# Accumulator layout (persistent between calls)
ACC_TRACE = 0         # integral of tr J dt
ACC_PIECES = 1        # Gram-Schmidt re-orthonormalisations done
ACC_T_REORTH = 2      # time of the last re-orthonormalisation (fixed-interval Benettin)
ACC_OMEGAS = 3        # Omega matrices stored so far
ACC_SIZE = 4

#: e-folds by which one piece may spread its columns before Gram-Schmidt (precision ~ eps e^spread)
PIECE_SPREAD = 20.0

_SQ3 = math.sqrt(3.0)
_G1 = 0.5 - _SQ3 / 6.0
_G2 = 0.5 + _SQ3 / 6.0


SECTION_HEEL_STRIKE = 0
#: Sections at the points of interest of table 4.1 as poi.py reads them: event -> (state index offset from the
#: swing (+) / stance (-) leg's angle (2) or rate (6), crossing direction)
#:   E1 swing leg rearmost (theta_dot_sw = 0 rising), E2 swing leg vertical (theta_sw = 0 rising),
#:   E3 stance leg vertical (theta_st = 0 falling), E4 swing leg foremost (theta_dot_sw = 0 falling)
SECTION_EVENTS = {1: ("swing", 6, +1.0), 2: ("swing", 2, +1.0), 3: ("stance", 2, -1.0), 4: ("swing", 6, -1.0)}


@njit(cache=True)
def section_index(section, stance):
    """State index whose zero is the POI section E1..E4, and the crossing direction."""
    swing = 1 - stance
    if section == 1:
        return 6 + swing, 1.0
    if section == 2:
        return 2 + swing, 1.0
    if section == 3:
        return 2 + stance, -1.0
    return 6 + swing, -1.0


@njit(cache=True)
def _locate_event(y0, f0, y1, f1, h, section, stance, tmp):
    """Fraction of the step where the POI section is crossed in its direction (bisection), or -1."""
    k, direction = section_index(section, stance)
    if not (direction * y0[k] < 0.0 and direction * y1[k] >= 0.0):
        return -1.0
    lo = 0.0
    hi = 1.0
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        integ.hermite(y0, f0, y1, f1, h, mid, tmp)
        if direction * tmp[k] < 0.0:
            lo = mid
        else:
            hi = mid
        if hi - lo < 1e-13:
            break
    return hi


@njit(cache=True)
def _matmul(A, B, out):
    n = A.shape[0]
    m = B.shape[1]
    for i in range(n):
        for j in range(m):
            s = 0.0
            for k in range(A.shape[1]):
                s += A[i, k] * B[k, j]
            out[i, j] = s


@njit(cache=True)
def expm_into(A, out, work1, work2):
    """Matrix exponential by scaling and squaring of a degree-14 Taylor polynomial (|A/2^s|_1 <= 0.5)."""
    n = A.shape[0]
    norm = 0.0
    for j in range(n):
        c = 0.0
        for i in range(n):
            c += abs(A[i, j])
        if c > norm:
            norm = c
    s = 0
    if norm > 0.5:
        s = int(math.ceil(math.log2(norm / 0.5)))
    scale = 2.0 ** (-s)
    # Horner: out = I + X (I + X/2 (I + X/3 (...)))
    for i in range(n):
        for j in range(n):
            out[i, j] = 1.0 if i == j else 0.0
    for k in range(14, 0, -1):
        _matmul(A, out, work1)
        f = scale / k
        for i in range(n):
            for j in range(n):
                out[i, j] = work1[i, j] * f + (1.0 if i == j else 0.0)
    for _ in range(s):
        _matmul(out, out, work1)
        for i in range(n):
            for j in range(n):
                out[i, j] = work1[i, j]


@njit(cache=True)
def gram_schmidt(V, Q, log_norms):
    """Re-orthonormalise the columns of V into Q (4.4)-(4.8), modified Gram-Schmidt; log ||z_i|| out."""
    n = V.shape[0]
    m = V.shape[1]
    for i in range(n):
        for j in range(m):
            Q[i, j] = V[i, j]
    for j in range(m):
        for k in range(j):
            d = 0.0
            for i in range(n):
                d += Q[i, k] * Q[i, j]
            for i in range(n):
                Q[i, j] -= d * Q[i, k]
        nrm = 0.0
        for i in range(n):
            nrm += Q[i, j] * Q[i, j]
        nrm = math.sqrt(nrm)
        log_norms[j] = math.log(nrm) if nrm > 0.0 else -1e300
        if nrm > 0.0:
            for i in range(n):
                Q[i, j] /= nrm


@njit(cache=True)
def magnus_omega(y, f, ynew, fnew, h, p, stance, double, smooth, Om, J1, J2, jwork, tmp, ftmp):
    """Fourth-order Magnus exponent of one step (Gauss points on the step's Hermite interpolant)."""
    integ.hermite(y, f, ynew, fnew, h, _G1, tmp)
    hc.rhs_into(tmp, p, stance, double, smooth, ftmp)
    hc.jacobian_into(tmp, p, stance, double, smooth, ftmp[4:8], J1, jwork)
    integ.hermite(y, f, ynew, fnew, h, _G2, tmp)
    hc.rhs_into(tmp, p, stance, double, smooth, ftmp)
    hc.jacobian_into(tmp, p, stance, double, smooth, ftmp[4:8], J2, jwork)
    c = _SQ3 / 12.0 * h * h
    tr = 0.0
    for i in range(N):
        tr += 0.5 * h * (J1[i, i] + J2[i, i])
        for j in range(N):
            comm = 0.0
            for k in range(N):
                comm += J2[i, k] * J1[k, j] - J1[i, k] * J2[k, j]
            Om[i, j] = 0.5 * h * (J1[i, j] + J2[i, j]) + c * comm
    return tr


@njit(cache=True)
def apply_in_pieces(Om, Q, logsum, k_hint, E, V, w1, w2, lognorm, Ow):
    """Q <- expm(Om) Q as k pieces expm(Om/k), Gram-Schmidt after each; adds log||z_i|| to logsum.

    k starts at ``k_hint`` and doubles until no piece spreads the columns by more than PIECE_SPREAD
    e-folds. Returns the k used (the caller's next hint).
    """
    k = max(1, k_hint)
    Qsave = V.copy()
    for i in range(N):
        for j in range(N):
            Qsave[i, j] = Q[i, j]
    while True:
        for i in range(N):
            for j in range(N):
                Ow[i, j] = Om[i, j] / k
        expm_into(Ow, E, w1, w2)
        ok = True
        for i in range(N):
            lognorm[i] = 0.0
        acc = np.zeros(N)
        for _ in range(k):
            _matmul(E, Q, V)
            gram_schmidt(V, Q, lognorm)
            lo = 1e300
            hi = -1e300
            for i in range(N):
                acc[i] += lognorm[i]
                lo = min(lo, lognorm[i])
                hi = max(hi, lognorm[i])
            if hi - lo > PIECE_SPREAD and k < (1 << 20):
                ok = False
                break
        if ok:
            for i in range(N):
                logsum[i] += acc[i]
            return k
        for i in range(N):
            for j in range(N):
                Q[i, j] = Qsave[i, j]
        k *= 2


@njit(cache=True)
def advance_variational(y, f, ctrl, acc, p, smooth, t_target, rtol, atol, hmax, stop_at_strike, mode,
                        Phi, omegas, logsum, reorth_interval, ignore_strike_leg, section=0, require_stance=-1):
    """Integrate state (and Phi / the Benettin basis) from ctrl[CTRL_T] to t_target, in place.

    mode MODE_PHI: Phi <- expm(Omega_n) Phi each accepted step, Omega_n stored in ``omegas`` rows
    while there is room (acc[ACC_OMEGAS] counts them). mode MODE_BENETTIN: Phi holds the orthonormal
    basis; with reorth_interval <= 0 it is re-orthonormalised in pieces (see module doc), else Phi is
    propagated unnormalised and re-orthonormalised once reorth_interval s have passed (the thesis's
    fixed t_step of 4.2.1); log ||z_i|| is accumulated in ``logsum``.
    stop_at_strike: end exactly at the first heel strike (the step is retaken to land on it), not counting
    strikes by ``ignore_strike_leg`` (the leg that struck at the start, still at the section; -1: none).
    ``section`` SECTION_HEEL_STRIKE or an event E1..E4 of :data:`SECTION_EVENTS` (then only crossings while
    ``require_stance`` is the stance leg count; -1: any).
    Returns (status, struck) with struck = 1 when it stopped at a heel strike.
    """
    t = ctrl[integ.CTRL_T]
    h = ctrl[integ.CTRL_H]
    stance = int(ctrl[integ.CTRL_STANCE])
    double = ctrl[integ.CTRL_DOUBLE] > 0.5
    J = np.empty((N, N))
    J1 = np.empty((N, N))
    J2 = np.empty((N, N))
    Om = np.empty((N, N))
    E = np.empty((N, N))
    V = np.empty((N, N))
    w1 = np.empty((N, N))
    w2 = np.empty((N, N))
    Ow = np.empty((N, N))
    lognorm = np.empty(N)
    jwork = np.empty((10, N))
    Wr = np.empty((6, 6))
    piv = np.empty(6, dtype=np.int64)
    work6 = np.empty(6)
    K = np.empty((6, N))
    ystage = np.empty(N)
    fstage = np.empty(N)
    ynew = np.empty(N)
    fnew = np.empty(N)
    tmp = np.empty(N)
    ftmp = np.empty(N)
    rhs_v = np.empty(N)
    l = p[hc._L]
    status = integ.STATUS_OK
    struck = 0
    landing = False
    k_hint = 1
    while t < t_target:
        if h > hmax:
            h = hmax
        last = landing
        if not landing and t + h >= t_target:
            h = t_target - t
            last = True
        if h < 1e-14 * max(1.0, abs(t)):
            status = integ.STATUS_STEP_UNDERFLOW
            break
        # the simulator's own Rodas4 step (walker_sim.hc_integrator): the same trajectory, step for step
        err = integ.rodas4_attempt(y, f, p, stance, double, smooth, h, rtol, atol, J, jwork, Wr, piv, work6, K,
                                   ystage, fstage, rhs_v, ynew)
        if err < 0.0:                 # singular iteration matrix
            h *= 0.25
            landing = False
            continue
        if not math.isfinite(err):
            h *= 0.25
            landing = False
            if h < 1e-14:
                status = integ.STATUS_NOT_FINITE
                break
            continue
        if err > 1.0:
            h *= max(0.2, 0.9 * err ** -0.25)
            landing = False
            continue
        hc.rhs_into(ynew, p, stance, double, smooth, fnew)
        if stop_at_strike and not landing:
            frac = -1.0
            if section == SECTION_HEEL_STRIKE:
                if double and (1 - stance) != ignore_strike_leg:
                    swing = 1 - stance
                    if hc.contact_height(y, p, swing) > 0.0 and hc.contact_height(ynew, p, swing) <= 0.0:
                        frac = integ._locate_touchdown(y, f, ynew, fnew, h, p, swing, tmp)
            elif require_stance < 0 or stance == require_stance:
                frac = _locate_event(y, f, ynew, fnew, h, section, stance, tmp)
            if frac >= 0.0:
                # retake the step to end on the section of the Poincare map
                h = frac * h
                landing = True
                continue
        t_new = t_target if (last and not landing) else t + h
        if mode != MODE_STATE:
            acc[ACC_TRACE] += magnus_omega(y, f, ynew, fnew, h, p, stance, double, smooth, Om, J1, J2,
                                           jwork, tmp, ftmp)
            if mode == MODE_PHI:
                expm_into(Om, E, w1, w2)
                _matmul(E, Phi, V)
                for i in range(N):
                    for j in range(N):
                        Phi[i, j] = V[i, j]
                n_om = int(acc[ACC_OMEGAS])
                if n_om < omegas.shape[0]:
                    for i in range(N):
                        for j in range(N):
                            omegas[n_om, i, j] = Om[i, j]
                    acc[ACC_OMEGAS] += 1.0
            elif reorth_interval <= 0.0:
                k_hint = apply_in_pieces(Om, Phi, logsum, k_hint, E, V, w1, w2, lognorm, Ow)
                acc[ACC_PIECES] += k_hint
                k_hint = max(1, k_hint // 2)
            else:
                expm_into(Om, E, w1, w2)
                _matmul(E, Phi, V)
                for i in range(N):
                    for j in range(N):
                        Phi[i, j] = V[i, j]
                if t_new - acc[ACC_T_REORTH] >= reorth_interval * (1.0 - 1e-9):
                    gram_schmidt(V, Phi, lognorm)
                    for i in range(N):
                        logsum[i] += lognorm[i]
                    acc[ACC_PIECES] += 1.0
                    acc[ACC_T_REORTH] = t_new
        t = t_new
        for i in range(N):
            y[i] = ynew[i]
            f[i] = fnew[i]
        ctrl[integ.CTRL_NSTEPS] += 1.0
        if landing:
            struck = 1
            break
        new_stance, new_double = hc.update_support(y, p, stance, double)
        if new_stance != stance or new_double != double:
            stance = new_stance
            double = new_double
            hc.rhs_into(y, p, stance, double, smooth, f)
        h = h * integ.step_factor(err)
        if integ.has_fallen(y, l):
            status = integ.STATUS_FELL
            break
    ctrl[integ.CTRL_T] = t
    ctrl[integ.CTRL_H] = h
    ctrl[integ.CTRL_STANCE] = stance
    ctrl[integ.CTRL_DOUBLE] = 1.0 if double else 0.0
    return status, struck


@njit(cache=True)
def product_qr_cycles(omegas, n_omegas, permutation, Q, cycles, per_cycle_logs):
    """Product QR of one cycle's factors expm(Omega_n) (pieces as in :func:`apply_in_pieces`), repeated.

    Each cycle applies the step's factors in order and then the leg relabelling ``permutation``
    (row i of the result is row permutation[i]); per_cycle_logs[c] receives sum log ||z_i|| of cycle c.
    Iterating the cycle converges Q to the Schur basis of the monodromy, so the last cycles' logs are
    ln|mu_i| for every multiplier, however small (no dense eigen-solve of the product involved).
    """
    E = np.empty((N, N))
    V = np.empty((N, N))
    w1 = np.empty((N, N))
    w2 = np.empty((N, N))
    Ow = np.empty((N, N))
    lognorm = np.empty(N)
    logsum = np.empty(N)
    k_hint = 1
    for c in range(cycles):
        for i in range(N):
            logsum[i] = 0.0
        for n in range(n_omegas):
            k_hint = apply_in_pieces(omegas[n], Q, logsum, k_hint, E, V, w1, w2, lognorm, Ow)
            k_hint = max(1, k_hint // 2)
        for i in range(N):
            for j in range(N):
                V[i, j] = Q[permutation[i], j]
        for i in range(N):
            for j in range(N):
                Q[i, j] = V[i, j]
        for i in range(N):
            per_cycle_logs[c, i] = logsum[i]


#: Leg relabelling of the state: (x, y, th1, th2, xd, yd, w1, w2, z1, z2) -> legs swapped
LEG_SWAP = np.array([0, 1, 3, 2, 4, 5, 7, 6, 9, 8], dtype=np.int64)


def section_gradient(state: np.ndarray, p: np.ndarray, swing_leg: int) -> np.ndarray:
    """Gradient of the heel-strike section g = c_y(swing foot) = y - cy(theta_swing) (2.15); d cy/d th = -cx."""
    cx, _ = hc.foot_geometry(p, float(state[2 + swing_leg]))
    grad = np.zeros(N)
    grad[1] = 1.0
    grad[2 + swing_leg] = cx
    return grad


def project_onto_section(state: np.ndarray, field: np.ndarray, phi: np.ndarray, p: np.ndarray,
                         swing_leg: int, section: int = SECTION_HEEL_STRIKE) -> tuple[np.ndarray, np.ndarray, float]:
    """Land a state near the section exactly on it and give the Poincare map's Jacobian.

    The time to the section varies with the initial state: dP = (I - f grad_g^T / (grad_g . f)) Phi
    (the standard Poincare-map derivative). Returns (state on the section, dP, time offset dt in s).
    """
    if section == SECTION_HEEL_STRIKE:
        grad = section_gradient(state, p, swing_leg)
        g = float(hc.contact_height(state, p, swing_leg))
        direction = -1.0
    else:
        k, direction = section_index(section, 1 - swing_leg)
        grad = np.zeros(N)
        grad[k] = 1.0
        g = float(state[k])
    rate = float(grad @ field)
    if direction * rate <= 0.0:
        raise ValueError("the trajectory does not cross the section in its direction")
    dt = -g / rate
    on = state + dt * field
    proj = np.eye(N) - np.outer(field, grad) / rate
    return on, proj @ phi, dt
