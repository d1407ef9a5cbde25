"""State + variational equations of the Hunt-Crossley walker along a trajectory, compiled.

The state is integrated by the simulator's Rodas4 driver (:mod:`walker_sim.rodas4`: the same step, error
control, touchdown and support state machine, so the trajectory is the simulator's). After each accepted step the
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

from walker_sim import hunt_crossley as hc
from walker_sim import rodas4 as r4

N = hc.N_STATES

MODE_STATE = 0  # state only
MODE_PHI = 1  # Phi <- expm(Omega) Phi, and each step's Omega stored (for product QR)
MODE_BENETTIN = 2  # Q <- pieces of expm(Omega) Q with Gram-Schmidt after each (4.4)-(4.9)

# Accumulator layout (persistent between calls)
ACC_TRACE = 0  # integral of tr J dt
ACC_PIECES = 1  # Gram-Schmidt re-orthonormalisations done
ACC_T_REORTH = 2  # time of the last re-orthonormalisation (fixed-interval Benettin)
ACC_OMEGAS = 3  # Omega matrices stored so far
ACC_SIZE = 4

#: e-folds by which one piece may spread its columns before Gram-Schmidt (precision ~ eps e^spread)
PIECE_SPREAD = 20.0
#: spread (e-folds) per piece aimed at when the next step's number of pieces is chosen (< PIECE_SPREAD: margin)
PIECE_TARGET = 18.0
#: Columns of the Benettin basis propagated by default (adaptive pieces): all but the last. The pieces are
#: needed because one step spreads the columns by (lambda_1 - lambda_last) h e-folds; the last column (the
#: stance bristle, -2.9e5 1/s) alone sets 5/6 of that spread. Its exponent follows from Liouville's formula
#: instead: sum_i lambda_i = <tr J> (4.9 summed; exact per step for the Magnus factor, det expm(Omega) =
#: e^{tr Omega}, and tr Omega is the Gauss quadrature of tr J since the commutator is traceless).
LIOUVILLE_COLUMNS = N - 1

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
def _locate_event(y0, f0, y1, f1, h, p, section, stance, tmp):
    """Fraction of the step where the POI section is crossed in its direction (bisection), or -1."""
    k, direction = r4.section_index(section, stance)
    if not (direction * y0[k] < 0.0 and direction * y1[k] >= 0.0):
        return -1.0
    return r4.bisect_crossing(y0, f0, y1, f1, h, p, -1, k, -direction, tmp)


@njit(cache=True)
def _matmul(A, B, out, rows=N):
    """out = A B for N x N matrices (N a compile-time constant, so the loops unroll; i-k-j order).

    ``rows`` < N: only out's first rows (A's first rows times B)."""
    for i in range(rows):
        for j in range(N):
            out[i, j] = 0.0
        for k in range(N):
            a = A[i, k]
            for j in range(N):
                out[i, j] += a * B[k, j]


@njit(cache=True)
def _even_odd_part(out, c6, c4, c2, c0, A6, A4, A2, add):
    """out = c6 A6 + c4 A4 + c2 A2 + c0 I, added to out when ``add``."""
    for i in range(N):
        for j in range(N):
            v = c6 * A6[i, j] + c4 * A4[i, j] + c2 * A2[i, j]
            out[i, j] = out[i, j] + v if add else v
        out[i, i] += c0


#: Pade [13/13] coefficients and the 1-norm up to which it is accurate to double precision without scaling
#: (Higham, "The scaling and squaring method for the matrix exponential revisited", SIAM J. Matrix Anal.
#: Appl. 26, 2005, table 2.3 and algorithm 2.3; scipy.linalg.expm and MATLAB's expm use the same)
_PADE13 = np.array(
    [
        64764752532480000.0,
        32382376266240000.0,
        7771770303897600.0,
        1187353796428800.0,
        129060195264000.0,
        10559470521600.0,
        670442572800.0,
        33522128640.0,
        1323241920.0,
        40840800.0,
        960960.0,
        16380.0,
        182.0,
        1.0,
    ]
)
_THETA13 = 5.371920351148152


def expm_workspace(n: int = N) -> np.ndarray:
    """Scratch for :func:`expm_into`: seven n x n matrices."""
    return np.empty((7, n, n))


@njit(cache=True)
def expm_into(A, out, work):
    """Exponential of an N x N matrix by scaling and squaring of the [13/13] Pade approximant (Higham 2005).

    ``work``: :func:`expm_workspace`. 6 products, one LU solve and ceil(log2(|A|_1 / 5.37)) squarings; the
    Taylor polynomial of degree 14 it replaces needed 14 products and 3.4 more squarings at the same precision.
    """
    n = N
    norm = 0.0
    for j in range(n):
        c = 0.0
        for i in range(n):
            c += abs(A[i, j])
        norm = max(norm, c)
    s = 0
    if norm > _THETA13:
        s = int(math.ceil(math.log2(norm / _THETA13)))
    sc = 2.0 ** (-s)
    As = work[0]
    A2 = work[1]
    A4 = work[2]
    A6 = work[3]
    U = work[4]
    V = work[5]
    T = work[6]
    for i in range(n):
        for j in range(n):
            As[i, j] = A[i, j] * sc
    _matmul(As, As, A2)
    _matmul(A2, A2, A4)
    _matmul(A2, A4, A6)
    b = _PADE13
    _even_odd_part(T, b[13], b[11], b[9], 0.0, A6, A4, A2, False)
    _matmul(A6, T, U)
    _even_odd_part(U, b[7], b[5], b[3], b[1], A6, A4, A2, True)
    _matmul(As, U, T)  # T = U, the odd part
    _even_odd_part(U, b[12], b[10], b[8], 0.0, A6, A4, A2, False)
    _matmul(A6, U, V)
    _even_odd_part(V, b[6], b[4], b[2], b[0], A6, A4, A2, True)
    # the approximant X solves (V - U) X = V + U (U is in T); the substitutions run on whole rows of X
    for i in range(n):
        for j in range(n):
            u = T[i, j]
            v = V[i, j]
            As[i, j] = v - u
            out[i, j] = v + u
    piv = np.empty(n, dtype=np.int64)
    r4.lu_factor(As, piv)
    for k in range(n):
        i = piv[k]
        if i != k:
            for j in range(n):
                tmp = out[k, j]
                out[k, j] = out[i, j]
                out[i, j] = tmp
    for i in range(n):
        for k in range(i):
            lik = As[i, k]
            for j in range(n):
                out[i, j] -= lik * out[k, j]
    for i in range(n - 1, -1, -1):
        for k in range(i + 1, n):
            uik = As[i, k]
            for j in range(n):
                out[i, j] -= uik * out[k, j]
        d = As[i, i]  # divide, not times 1/d: e_x (J's zero column 0) must stay exact
        for j in range(n):
            out[i, j] /= d
    for q in range(s):  # ping-pong between out and T; an odd count ends with one copy
        if q % 2 == 0:
            _matmul(out, out, T)
        else:
            _matmul(T, T, out)
    if s % 2 == 1:
        for i in range(n):
            for j in range(n):
                out[i, j] = T[i, j]


@njit(cache=True)
def balance_in_place(A, d, sweeps=3):
    """Parlett-Reinsch balancing by powers of two (LAPACK gebal without permutations): A <- D^-1 A D, D = diag(d).

    Exact in floating point (the scalings are powers of 2). A step's Omega mixes positions (m), velocities and
    stiff contact terms, so its 1-norm is ~1e4-1e5 and scaling and squaring needs ~12 squarings; balanced, the
    norm is near the spectral radius and ~3 are left. expm(A) = D expm(D^-1 A D) D^-1.
    """
    for i in range(N):
        d[i] = 1.0
    for _ in range(sweeps):
        done = True
        for i in range(N):
            c = 0.0
            r = 0.0
            for j in range(N):
                if j != i:
                    c += abs(A[j, i])
                    r += abs(A[i, j])
            if c == 0.0 or r == 0.0:
                continue
            total = c + r
            g = r / 2.0
            fac = 1.0
            while c < g:
                fac *= 2.0
                c *= 4.0
            g = r * 2.0
            while c >= g:
                fac /= 2.0
                c /= 4.0
            if (c + r) / fac < 0.95 * total:
                done = False
                d[i] *= fac
                for j in range(N):
                    A[j, i] *= fac
                    A[i, j] /= fac
        if done:
            break


@njit(cache=True)
def _gram_schmidt_rows(W, log_norms, rows=N):
    """Modified Gram-Schmidt (4.4)-(4.8) of the first ``rows`` rows of W in place (contiguous); log ||z_i|| out."""
    for j in range(rows):
        for k in range(j):
            d = 0.0
            for i in range(N):
                d += W[k, i] * W[j, i]
            for i in range(N):
                W[j, i] -= d * W[k, i]
        nrm = 0.0
        for i in range(N):
            nrm += W[j, i] * W[j, i]
        nrm = math.sqrt(nrm)
        log_norms[j] = math.log(nrm) if nrm > 0.0 else -1e300
        if nrm > 0.0:
            for i in range(N):
                W[j, i] /= nrm


@njit(cache=True)
def gram_schmidt(V, Q, log_norms):
    """Re-orthonormalise the N columns of V (N x N) into Q (4.4)-(4.8), modified Gram-Schmidt; log ||z_i|| out."""
    W = V.T.copy()
    _gram_schmidt_rows(W, log_norms)
    for i in range(N):
        for j in range(N):
            Q[i, j] = W[j, i]


@njit(cache=True)
def magnus_omega(y, f, ynew, fnew, h, p, stance, double, smooth, Om, J1, J2, jwork, tmp, ftmp, C):
    """Fourth-order Magnus exponent of one step (Gauss points on the step's Hermite interpolant); C: scratch N x N."""
    r4.hermite(y, f, ynew, fnew, h, _G1, tmp)
    hc.rhs_into(tmp, p, stance, double, smooth, ftmp)
    hc.jacobian_into(tmp, p, stance, double, smooth, ftmp[4:8], J1, jwork)
    r4.hermite(y, f, ynew, fnew, h, _G2, tmp)
    hc.rhs_into(tmp, p, stance, double, smooth, ftmp)
    hc.jacobian_into(tmp, p, stance, double, smooth, ftmp[4:8], J2, jwork)
    c = _SQ3 / 12.0 * h * h
    _matmul(J2, J1, Om)
    _matmul(J1, J2, C)
    tr = 0.0
    for i in range(N):
        tr += 0.5 * h * (J1[i, i] + J2[i, i])
        for j in range(N):
            Om[i, j] = 0.5 * h * (J1[i, j] + J2[i, j]) + c * (Om[i, j] - C[i, j])
    return tr


@njit(cache=True)
def apply_in_pieces(Om, Q, logsum, k_hint, E, V, expm_work, lognorm, Ow, Qsave, acc, rows=N, trace=0.0):
    """Q <- expm(Om) Q as k pieces expm(Om/k), Gram-Schmidt after each; adds log||z_i|| to logsum.

    k starts at ``k_hint``; a try in which a piece spreads the columns by more than PIECE_SPREAD e-folds
    restarts from ``Qsave`` with twice as many pieces. Returns (k used, the next step's hint): as many
    pieces as this step's summed spread needs at PIECE_TARGET e-folds each (a piece's spread is about
    proportional to its length and consecutive steps are alike, so a retry is rare, and fewer pieces are
    done than with powers of two).

    ``rows`` = N - 1: only the first N - 1 columns are propagated; the last column's log is Liouville's
    ``trace`` (= tr Omega = ln det expm(Omega)) minus theirs, and the column itself is the orthogonal
    complement of the others (see :data:`LIOUVILLE_COLUMNS`).
    """
    # worked on transposed (basis vectors as rows, so Gram-Schmidt runs along contiguous memory):
    # rows of Q^T E^T are (E q_j)^T, the same products summed in the same order as E Q
    k = max(1, k_hint)
    dscale = np.empty(N)
    for i in range(N):
        for j in range(N):
            Qsave[j, i] = Q[i, j]
    while True:
        for i in range(N):
            for j in range(N):
                Ow[i, j] = Om[i, j] / k
        balance_in_place(Ow, dscale)
        expm_into(Ow, E, expm_work)
        for i in range(N):
            for j in range(N):
                Ow[j, i] = E[i, j] * dscale[i] / dscale[j]
                Q[i, j] = Qsave[i, j]
        ok = True
        total = 0.0
        for i in range(N):
            acc[i] = 0.0
        for piece in range(k):
            if piece % 2 == 0:  # ping-pong between Q and V
                _matmul(Q, Ow, V, rows)
                _gram_schmidt_rows(V, lognorm, rows)
            else:
                _matmul(V, Ow, Q, rows)
                _gram_schmidt_rows(Q, lognorm, rows)
            lo = 1e300
            hi = -1e300
            for i in range(rows):
                acc[i] += lognorm[i]
                lo = min(lo, lognorm[i])
                hi = max(hi, lognorm[i])
            total += hi - lo
            if hi - lo > PIECE_SPREAD and k < (1 << 20):
                ok = False
                break
        if ok:
            if k % 2 == 0:  # the rows ended in Q: gather them in V
                for i in range(rows):
                    for j in range(N):
                        V[i, j] = Q[i, j]
            last = 0.0
            for i in range(rows):
                logsum[i] += acc[i]
                last += acc[i]
            if rows < N:
                logsum[N - 1] += trace - last
                # the complement: the previous one, orthogonalised twice against the new rows
                for j in range(N):
                    V[N - 1, j] = Qsave[N - 1, j]
                for _ in range(2):
                    for r in range(N - 1):
                        d = 0.0
                        for j in range(N):
                            d += V[r, j] * V[N - 1, j]
                        for j in range(N):
                            V[N - 1, j] -= d * V[r, j]
                    nrm = 0.0
                    for j in range(N):
                        nrm += V[N - 1, j] * V[N - 1, j]
                    nrm = math.sqrt(nrm)
                    for j in range(N):
                        V[N - 1, j] /= nrm
            for i in range(N):
                for j in range(N):
                    Q[i, j] = V[j, i]
            return k, max(1, int(math.ceil(total / PIECE_TARGET)))
        k *= 2


@njit(cache=True)
def advance_variational(
    y,
    f,
    ctrl,
    acc,
    p,
    smooth,
    t_target,
    rtol,
    atol,
    hmax,
    stop_at_strike,
    mode,
    Phi,
    omegas,
    logsum,
    reorth_interval,
    ignore_strike_leg,
    section=0,
    require_stance=-1,
    columns=N,
):
    """Integrate state (and Phi / the Benettin basis) from ctrl[CTRL_T] to t_target, in place.

    mode MODE_PHI: Phi <- expm(Omega_n) Phi each accepted step, Omega_n stored in ``omegas`` rows
    while there is room (acc[ACC_OMEGAS] counts them). mode MODE_BENETTIN: Phi holds the orthonormal
    basis; with reorth_interval <= 0 it is re-orthonormalised in pieces (see module doc), else Phi is
    propagated unnormalised and re-orthonormalised once reorth_interval s have passed (the thesis's
    fixed t_step of 4.2.1); log ||z_i|| is accumulated in ``logsum``. ``columns`` = LIOUVILLE_COLUMNS (adaptive
    pieces only): the last column's log from tr Omega (see :func:`apply_in_pieces`).
    stop_at_strike: end exactly at the first heel strike (the step is retaken to land on it), not counting
    strikes by ``ignore_strike_leg`` (the leg that struck at the start, still at the section; -1: none).
    ``section`` SECTION_HEEL_STRIKE or an event E1..E4 of :data:`SECTION_EVENTS` (then only crossings while
    ``require_stance`` is the stance leg count; -1: any).
    Returns (status, struck) with struck = 1 when it stopped at a heel strike.
    """
    J, jwork, W, Winv, work6, K, ystage, fstage, rhs_v, ynew, fnew, tmp = r4.new_workspace()
    t, h, stance, double = r4.load_control(ctrl)
    J1 = np.empty((N, N))
    J2 = np.empty((N, N))
    Om = np.empty((N, N))
    E = np.empty((N, N))
    V = np.empty((N, N))
    ew = np.empty((7, N, N))  # expm_workspace()
    Ow = np.empty((N, N))
    Qsave = np.empty((N, N))
    accp = np.empty(N)
    lognorm = np.empty(N)
    ftmp = np.empty(N)
    status = r4.STATUS_OK
    struck = 0
    landing = False
    k_hint = 1
    while t < t_target:
        # landing: retaking a step shortened to end on the section, so no clamp to t_target
        outcome, h, err, last = r4.try_step(
            y,
            f,
            t,
            h,
            t_target,
            not landing,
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
        )
        if outcome == r4.STEP_REJECTED:
            landing = False
            continue
        if outcome != r4.STEP_ACCEPTED:
            status = outcome
            break
        if stop_at_strike and not landing:
            frac = -1.0
            if section == SECTION_HEEL_STRIKE:
                frac = r4.touchdown_fraction(y, f, ynew, fnew, h, p, stance, double, ignore_strike_leg, tmp)
            elif require_stance < 0 or stance == require_stance:
                frac = _locate_event(y, f, ynew, fnew, h, p, section, stance, tmp)
            if frac >= 0.0:
                # retake the step to end on the section of the Poincare map
                h = frac * h
                landing = True
                continue
        t_new = t_target if last else t + h
        if mode != MODE_STATE:
            tr = magnus_omega(y, f, ynew, fnew, h, p, stance, double, smooth, Om, J1, J2, jwork, tmp, ftmp, E)
            acc[ACC_TRACE] += tr
            if mode == MODE_PHI:
                expm_into(Om, E, ew)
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
                k_used, k_hint = apply_in_pieces(
                    Om, Phi, logsum, k_hint, E, V, ew, lognorm, Ow, Qsave, accp, columns, tr
                )
                acc[ACC_PIECES] += k_used
            else:
                expm_into(Om, E, ew)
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
        r4.commit_step(y, f, ynew, fnew, ctrl)
        if landing:
            struck = 1
            break
        stance, double, h, fell = r4.next_step(y, f, p, stance, double, smooth, h, err)
        if fell:
            status = r4.STATUS_FELL
            break
    r4.store_control(ctrl, t, h, stance, double)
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
    ew = np.empty((7, N, N))  # expm_workspace()
    Ow = np.empty((N, N))
    Qsave = np.empty((N, N))
    accp = np.empty(N)
    lognorm = np.empty(N)
    logsum = np.empty(N)
    k_hint = 1
    for c in range(cycles):
        for i in range(N):
            logsum[i] = 0.0
        for n in range(n_omegas):
            _, k_hint = apply_in_pieces(omegas[n], Q, logsum, k_hint, E, V, ew, lognorm, Ow, Qsave, accp)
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


def project_onto_section(
    state: np.ndarray,
    field: np.ndarray,
    phi: np.ndarray,
    p: np.ndarray,
    swing_leg: int,
    section: int = SECTION_HEEL_STRIKE,
) -> tuple[np.ndarray, np.ndarray, float]:
    """Land a state near the section exactly on it and give the Poincare map's Jacobian.

    The time to the section varies with the initial state: dP = (I - f grad_g^T / (grad_g . f)) Phi
    (the standard Poincare-map derivative). Returns (state on the section, dP, time offset dt in s).
    """
    if section == SECTION_HEEL_STRIKE:
        grad = section_gradient(state, p, swing_leg)
        g = float(hc.contact_height(state, p, swing_leg))
        direction = -1.0
    else:
        k, direction = r4.section_index(section, 1 - swing_leg)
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
