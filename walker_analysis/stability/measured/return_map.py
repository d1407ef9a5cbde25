"""Maximum Floquet multiplier from Poincare return maps of the measured state at mid-swing.

Section: alpha = 0 (legs together: phi is then the angle of both legs, independent of which leg is in stance).
Measured state x_k = (phi, |alpha'|, phi') there: the three slow coordinates (angle and both leg rates) of the
section. The inclinometer is on leg 1 only, so the step map differs between odd and even steps; the stride
map x_{k+2} = B x_k + c (least squares over steps) is the same every stride and its eigenvalues are the squares
of the step map's (a symmetric gait): lambda_max = sqrt(max |eig B|).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from .trial import MeasuredTrialError


@dataclass(frozen=True)
class Sections:
    times: np.ndarray  # s, alpha = 0 crossings
    states: np.ndarray  # (n, 3): phi [rad], |alpha'| [rad/s], phi' [rad/s]
    direction: np.ndarray  # +1 alpha rising (leg 1 swings forward), -1 falling


def midswing_sections(
    times: np.ndarray,
    alpha: np.ndarray,
    incl_times: np.ndarray,
    inclination: np.ndarray,
    smooth_window_s: float = 0.04,
    min_gap_s: float = 0.15,
) -> Sections:
    """alpha = 0 crossings (linear interpolation) with phi and |alpha'| there.

    alpha' is the slope of a least-squares line over ``smooth_window_s`` around the crossing (the encoders are
    quantised); phi is the inclinometer averaged over the same window. Crossings closer than ``min_gap_s``
    (quantisation chatter at the zero) are merged into the first.
    """
    a = np.asarray(alpha, dtype=float)
    t = np.asarray(times, dtype=float)
    positive = a >= 0.0  # (quantised encoders often read exactly 0)
    idx = np.nonzero(positive[:-1] != positive[1:])[0]
    keep: list[int] = []
    for i in idx.tolist():
        if not keep or t[i] - t[keep[-1]] > min_gap_s:
            keep.append(int(i))
    rows, tc, dirs = [], [], []
    half = 0.5 * smooth_window_s
    for i in keep:
        t0 = t[i] - a[i] * (t[i + 1] - t[i]) / (a[i + 1] - a[i])
        w = (t > t0 - half) & (t < t0 + half)
        wi = (incl_times > t0 - half) & (incl_times < t0 + half)
        if w.sum() < 3 or wi.sum() < 1:
            continue
        slope = np.polyfit(t[w] - t0, a[w], 1)[0]
        phi_rate = np.polyfit(incl_times[wi] - t0, inclination[wi], 1)[0] if wi.sum() >= 3 else math.nan
        rows.append((float(np.mean(inclination[wi])), abs(slope), float(phi_rate)))
        tc.append(t0)
        dirs.append(1 if a[i + 1] > a[i] else -1)
    return Sections(np.array(tc), np.array(rows).reshape(-1, 3), np.array(dirs, dtype=int))


def _chains(sections: Sections, max_gap_s: float) -> list[np.ndarray]:
    """Index runs of consecutive sections (alternating direction, no gap) - one per uninterrupted walk."""
    runs, current = [], [0] if sections.times.size else []
    for k in range(1, sections.times.size):
        ok = (
            sections.times[k] - sections.times[k - 1] <= max_gap_s
            and sections.direction[k] != sections.direction[k - 1]
        )
        if ok:
            current.append(k)
        else:
            runs.append(np.array(current))
            current = [k]
    if current:
        runs.append(np.array(current))
    return runs


def _stride_map_eigenvalues(X: np.ndarray, Y: np.ndarray) -> tuple[np.ndarray, float]:
    """Eigenvalues of B in Y = B X + c (least squares, in standardised coordinates) and the residual std."""
    finite = np.isfinite(X).all(axis=1) & np.isfinite(Y).all(axis=1)
    X, Y = X[finite], Y[finite]
    mean = X.mean(axis=0)
    scale = X.std(axis=0)
    scale[scale == 0] = 1.0
    Z = np.column_stack(((X - mean) / scale, np.ones(X.shape[0])))
    coef, *_ = np.linalg.lstsq(Z, (Y - mean) / scale, rcond=None)
    resid = (Y - mean) / scale - Z @ coef
    return np.linalg.eigvals(coef[:-1].T), float(resid.std())


def return_map_multiplier(
    sections: Sections, skip_sections: int = 10, max_gap_s: float = 1.5, coordinates: Sequence[int] = (0, 1, 2)
) -> dict[str, Any]:
    """Maximum Floquet multiplier |lambda| of the step map from least-squares stride maps of the sections.

    x_{k+2} = B x_k + c over the pairs of each parity (leg 1 swinging / in stance at mid-swing: the
    inclinometer reads differently, so each parity has its own B; both have the eigenvalues lambda_i^2) in each
    uninterrupted chain, after ``skip_sections`` (the start-up transient). Per parity
    |lambda_max| = sqrt(max |eig B|); ``max_multiplier`` is their mean.
    """
    pairs: dict[int, tuple[list, list]] = {1: ([], []), -1: ([], [])}
    for run in _chains(sections, max_gap_s):
        run = run[skip_sections:]
        for start in (0, 1):
            sub = run[start::2]
            if sub.size >= 2:
                d = int(sections.direction[sub[0]])
                pairs[d][0].append(sections.states[sub[:-1]][:, list(coordinates)])
                pairs[d][1].append(sections.states[sub[1:]][:, list(coordinates)])
    per_parity: dict[str, Any] = {}
    estimates = []
    for d, (X, Y) in pairs.items():
        n = sum(x.shape[0] for x in X)
        if n < 8:
            continue
        eig, resid = _stride_map_eigenvalues(np.vstack(X), np.vstack(Y))
        lam = math.sqrt(float(np.max(np.abs(eig))))
        estimates.append(lam)
        per_parity["leg1_swing" if d > 0 else "leg1_stance"] = {
            "max_multiplier": lam,
            "stride_eigenvalues": [[float(e.real), float(e.imag)] for e in eig],
            "stride_pairs": n,
            "residual_std": resid,
        }
    if not estimates:
        n = sum(sum(x.shape[0] for x in X) for X, _ in pairs.values())
        raise MeasuredTrialError(
            f"the return map needs >= 8 stride pairs of one parity after the transient, the trial has {n} in all"
        )
    return {"max_multiplier": float(np.mean(estimates)), "parities": per_parity}
