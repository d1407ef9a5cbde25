"""alpha and its first and second derivatives by a moving-window partial Fourier series fit (thesis 3.6 step 8,
5.4 figure 5.5).

Reading of the OCR text "The moving window was set at 116 of the step period and only one set of the series
was used": the window is 1/6 of the step period (the slash lost: "1/6" -> "116"; "1/16" would have left a
digit more), and "one set of the series" is one harmonic: in each window

    alpha(t_i + tau) ~ a0 + a1 cos(w tau) + b1 sin(w tau),   |tau| <= T_step / 12,

fitted by least squares to the samples of the window centred on t_i. The frequency is alpha's own: alpha
changes sign every step, so its period is two steps and w = pi / T_step. The fit's values at tau = 0 give

    alpha_i = a0 + a1,   alpha_dot_i = w b1,   alpha_ddot_i = -w^2 a1.

On a uniform grid this is a fixed linear filter (the least-squares solution is linear in the samples), so it
is applied as three convolutions. Samples within half a window of the ends are NaN.
"""

from __future__ import annotations

import math

import numpy as np

WINDOW_FRACTION = 1.0 / 6.0  # of the step period


def fourier_filters(
    step_period: float, sample_period: float, window_fraction: float = WINDOW_FRACTION
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Weights (odd length m) giving alpha, alpha_dot (per s), alpha_ddot (per s^2) at the window centre."""
    if not (step_period > 0 and sample_period > 0 and math.isfinite(step_period)):
        raise ValueError(f"step_period and sample_period must be > 0 s, got {step_period}, {sample_period}")
    half = max(2, int(round(0.5 * window_fraction * step_period / sample_period)))
    tau = np.arange(-half, half + 1) * sample_period
    w = math.pi / step_period
    design = np.column_stack((np.ones_like(tau), np.cos(w * tau), np.sin(w * tau)))
    coef = np.linalg.pinv(design)  # (3, m): [a0, a1, b1] = coef @ samples
    return coef[0] + coef[1], w * coef[2], -w * w * coef[1]


def fourier_derivatives(
    times: np.ndarray, alpha: np.ndarray, step_period: float, window_fraction: float = WINDOW_FRACTION
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(t, alpha, alpha_dot, alpha_ddot) on a uniform grid at the median sample period of ``times`` (s, rad,
    rad/s, rad/s^2); alpha is interpolated onto it when the samples are not uniform."""
    times = np.asarray(times, dtype=np.float64)
    alpha = np.asarray(alpha, dtype=np.float64)
    if times.size < 5:
        nan = np.full(times.size, np.nan)
        return times, nan, nan.copy(), nan.copy()
    dt = float(np.median(np.diff(times)))
    grid = times[0] + np.arange(int(math.floor((times[-1] - times[0]) / dt + 1e-9)) + 1) * dt
    values = (
        alpha if grid.size == times.size and np.allclose(grid, times, atol=1e-3 * dt) else np.interp(grid, times, alpha)
    )
    filters = fourier_filters(step_period, dt, window_fraction)
    m = filters[0].size
    out = []
    for f in filters:
        full = np.full(grid.size, np.nan)
        if grid.size >= m:
            full[m // 2 : grid.size - m // 2] = np.correlate(values, f, mode="valid")
        out.append(full)
    return grid, out[0], out[1], out[2]
