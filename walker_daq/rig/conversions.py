"""Pure conversions between the rig's raw signals and SI quantities (and back, for the emulated board).

* encoder counts <-> leg angle, rad (sign, zero, counts per revolution)
* accelerometer volts <-> specific force, m/s^2 (per-axis offset V and sensitivity V/g)
* the Q8's ADC: quantisation to ``bits`` over the input range, clipping at the rails
* X3M PWM duty cycle <-> inclination angle, rad (linear map between two calibration points)
* decimation of board samples to published samples (block last / block mean)

No state, no ROS; numpy in, numpy out. The PWM line decoder (run lengths) is in :mod:`walker_daq.rig.pwm`.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

STANDARD_GRAVITY = 9.80665  # m/s^2 per g, for the accelerometer's V/g sensitivity
TWO_PI = 2.0 * math.pi


def counts_to_angle(
    counts: np.ndarray, zero_counts: np.ndarray | float, counts_per_rev: int, sign: np.ndarray | float = 1
) -> np.ndarray:
    """Leg angle in rad from encoder counts: ``sign * (counts - zero_counts) * 2 pi / counts_per_rev``.

    ``counts`` may be (n, k) with per-column ``zero_counts`` and ``sign`` of length k.
    """
    if counts_per_rev <= 0:
        raise ValueError(f"counts_per_rev must be > 0, got {counts_per_rev}")
    c = np.asarray(counts, dtype=np.float64) - np.asarray(zero_counts, dtype=np.float64)
    return np.asarray(sign, dtype=np.float64) * c * (TWO_PI / counts_per_rev)


def angle_to_counts(angle: np.ndarray, counts_per_rev: int, sign: np.ndarray | float = 1) -> np.ndarray:
    """Counter reading (int64) of an incremental encoder at ``angle`` rad from where it read 0.

    An incremental encoder counts edges, so the reading is the floor of the continuous position in counts;
    ``counts_to_angle`` of it is within one count (2 pi / counts_per_rev rad) of the true angle.
    """
    x = np.asarray(sign, dtype=np.float64) * np.asarray(angle, dtype=np.float64) * (counts_per_rev / TWO_PI)
    return np.floor(x + 1e-9).astype(np.int64)


def volts_to_specific_force(
    volts: np.ndarray, offset_v: np.ndarray | float, sensitivity_v_per_g: np.ndarray | float
) -> np.ndarray:
    """Specific force in m/s^2 from accelerometer volts: ``(volts - offset) / sensitivity * g``."""
    return (
        (np.asarray(volts, dtype=np.float64) - np.asarray(offset_v, dtype=np.float64))
        / np.asarray(sensitivity_v_per_g, dtype=np.float64)
        * STANDARD_GRAVITY
    )


def specific_force_to_volts(
    force: np.ndarray, offset_v: np.ndarray | float, sensitivity_v_per_g: np.ndarray | float
) -> np.ndarray:
    """Accelerometer output in V for a specific force in m/s^2 (inverse of :func:`volts_to_specific_force`)."""
    return (
        np.asarray(offset_v, dtype=np.float64)
        + np.asarray(sensitivity_v_per_g, dtype=np.float64) * np.asarray(force, dtype=np.float64) / STANDARD_GRAVITY
    )


def adc_lsb(v_min: float, v_max: float, bits: int) -> float:
    """Volts per ADC code over the input range [v_min, v_max]."""
    return (v_max - v_min) / (2**bits)


def adc_quantize(volts: npt.ArrayLike, v_min: float, v_max: float, bits: int) -> np.ndarray:
    """What the ADC reports for ``volts``: the nearest code (clipped to the range) in V.

    Codes run from ``v_min`` to ``v_max - lsb``, so an input beyond the range reads at a rail.
    """
    lsb = adc_lsb(v_min, v_max, bits)
    codes = np.clip(np.round((np.asarray(volts, dtype=np.float64) - v_min) / lsb), 0, 2**bits - 1)
    return v_min + codes * lsb


def duty_to_angle(
    duty: np.ndarray | float, duty_min: float, duty_max: float, angle_min: float, angle_max: float
) -> np.ndarray:
    """Inclination in rad from a PWM duty cycle (0..1), linear through (duty_min, angle_min), (duty_max, angle_max)."""
    if not duty_max > duty_min:
        raise ValueError(f"duty_max ({duty_max}) must be > duty_min ({duty_min})")
    return angle_min + (np.asarray(duty, dtype=np.float64) - duty_min) * (
        (angle_max - angle_min) / (duty_max - duty_min)
    )


def angle_to_duty(
    angle: np.ndarray | float, duty_min: float, duty_max: float, angle_min: float, angle_max: float
) -> np.ndarray:
    """PWM duty cycle for an angle in rad (inverse of :func:`duty_to_angle`), clamped to [duty_min, duty_max]
    as a sensor clamps its output at the ends of its range."""
    if not angle_max > angle_min:
        raise ValueError(f"angle_max ({angle_max}) must be > angle_min ({angle_min})")
    d = duty_min + (np.asarray(angle, dtype=np.float64) - angle_min) * ((duty_max - duty_min) / (angle_max - angle_min))
    return np.clip(d, duty_min, duty_max)


def block_last(x: np.ndarray, block: int) -> np.ndarray:
    """The last row of each block of ``block`` consecutive rows (len(x) must be a multiple of block)."""
    x = np.asarray(x)
    if block <= 0 or x.shape[0] % block:
        raise ValueError(f"{x.shape[0]} rows are not a whole number of blocks of {block}")
    return x[block - 1 :: block]


def block_mean(x: np.ndarray, block: int) -> np.ndarray:
    """The mean of each block of ``block`` consecutive rows (len(x) must be a multiple of block)."""
    x = np.asarray(x, dtype=np.float64)
    if block <= 0 or x.shape[0] % block:
        raise ValueError(f"{x.shape[0]} rows are not a whole number of blocks of {block}")
    return x.reshape((x.shape[0] // block, block) + x.shape[1:]).mean(axis=1)


def deinterleave(buffer: np.ndarray, num_samples: int, num_channels: int) -> np.ndarray:
    """(num_samples, num_channels) view of a HIL task buffer, which holds sample 0's channels, then sample 1's..."""
    return np.asarray(buffer)[: num_samples * num_channels].reshape(num_samples, num_channels)
