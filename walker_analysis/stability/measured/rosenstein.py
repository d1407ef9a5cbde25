"""Maximum finite-time Lyapunov exponent of a series by Rosenstein's method (Rosenstein, Collins, De Luca 1993):
delay embedding, nearest neighbours more than a step period apart, slope of the mean log divergence (1/s)."""

from __future__ import annotations

from typing import Any

import numpy as np
from scipy.spatial import cKDTree

from .trial import MeasuredTrialError


def delay_embed(x: np.ndarray, dimension: int, lag: int) -> np.ndarray:
    """Delay vectors (n - (d-1) lag, d) of a scalar series."""
    n = x.size - (dimension - 1) * lag
    if n <= 0:
        raise MeasuredTrialError(f"series of {x.size} samples too short for dimension {dimension}, lag {lag}")
    return np.column_stack([x[i * lag : i * lag + n] for i in range(dimension)])


def rosenstein_lyapunov(
    x: np.ndarray,
    dt: float,
    mean_period_s: float,
    *,
    dimension: int = 5,
    lag_s: float | None = None,
    horizon_steps: float = 0.5,
    fit_start_s: float = 0.0,
) -> dict[str, Any]:
    """Maximum finite-time Lyapunov exponent [1/s] of a series by Rosenstein's method.

    Embedding: ``dimension`` delays of ``lag_s`` (default a quarter of the mean step period). Each point's
    nearest neighbour more than one mean period away in time; d_j(i) their distance i samples later;
    y(i) = <ln d_j(i)>; the exponent is the least-squares slope of y over [fit_start_s, horizon_steps x period]
    (the gait's short-term exponent: from 0 over half a step; a chaotic system's: after the initial transient,
    e.g. Lorenz from 0.5 s, checked in test_measured.py).
    """
    x = np.asarray(x, dtype=float)
    lag = max(1, int(round((lag_s if lag_s is not None else 0.25 * mean_period_s) / dt)))
    Y = delay_embed(x, dimension, lag)
    horizon = max(2, int(round(horizon_steps * mean_period_s / dt)))
    m = Y.shape[0] - horizon
    if m < 10:
        raise MeasuredTrialError("series too short for the Rosenstein horizon")
    tree = cKDTree(Y[:m])
    k = 12
    dist, nbr = tree.query(Y[:m], k=k)
    exclusion = int(round(mean_period_s / dt))
    idx = np.arange(m)
    chosen = np.full(m, -1)
    for j in range(1, k):
        ok = (chosen < 0) & (np.abs(nbr[:, j] - idx) > exclusion) & (dist[:, j] > 0)
        chosen[ok] = nbr[ok, j]
    valid = chosen >= 0
    if valid.sum() < 10:
        # few close neighbours outside the exclusion window in the k nearest: a full search for the rest
        for i in np.nonzero(~valid)[0]:
            d = np.linalg.norm(Y[:m] - Y[i], axis=1)
            d[max(0, i - exclusion) : i + exclusion + 1] = np.inf
            chosen[i] = int(np.argmin(d))
        valid = np.isfinite(chosen)
    a, b = idx[valid], chosen[valid]
    steps = np.arange(horizon + 1)
    logd = np.empty(steps.size)
    for s in steps:
        d = np.linalg.norm(Y[a + s] - Y[b + s], axis=1)
        logd[s] = np.mean(np.log(d[d > 0]))
    first = min(int(round(fit_start_s / dt)), horizon - 2)
    slope = np.polyfit(steps[first:] * dt, logd[first:], 1)[0]
    return {
        "lyapunov_per_s": float(slope),
        "lyapunov_per_step": float(slope * mean_period_s),
        "divergence_time_s": (steps * dt).tolist(),
        "mean_log_divergence": logd.tolist(),
        "pairs": int(valid.sum()),
        "dimension": dimension,
        "lag_s": lag * dt,
    }
