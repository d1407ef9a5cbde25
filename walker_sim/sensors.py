"""Sensor models of the HM2L rig (thesis 3.4): what the encoders, the accelerometer and the inclinometer
would read on the simulated walker. Pure functions over SAMPLE_COLUMNS rows (see simulation.py).

* Encoders: 7200 counts/rev, each measuring a leg pair against the (non-rotating) hip frame, zeroed with
  the feet locked together, so encoder1 - encoder2 = theta1 - theta2 = alpha, the inner-leg angle.
* Accelerometer (Kistler triaxial, +-50 g) on leg 1 at ``accel_mount_distance`` from the hip: the specific
  force (acceleration minus gravity) of its mount point in the sensor frame, x forward-normal to the leg,
  y up the leg towards the hip, z lateral. The acceleration is the mean over the sample interval (the
  velocity difference of consecutive samples over dt), which is what a band-limited sensor sampled at the
  rate reports; heel strikes then appear as spikes in both models (an impulse in the impact model).
* Inclinometer (US Digital X3M): a MEMS accelerometer that reports the direction of the specific force in
  its frame — so heel-strike vibration corrupts it, as the thesis found (5.3) — low-pass filtered, zeroed
  to the ramp normal (3.5): it reads leg 1's angle from the ramp normal when the walker stands still.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .params import ParameterError

STANDARD_GRAVITY = 9.80665  # m/s^2, for g units of the accelerometer range


@dataclass
class SensorConfig:
    encoder_counts_per_rev: int = 7200
    encoder_zero_offsets: tuple[float, float] = (0.0, 0.0)  # rad, encoder reading with the feet together
    accel_mount_distance: float = 0.10  # m from the hip along leg 1
    accel_noise_std: float = 0.05  # m/s^2 per axis (white, per sample)
    accel_range: float = 50.0 * STANDARD_GRAVITY  # m/s^2, +-50 g
    accel_lsb: float = 0.0122 * STANDARD_GRAVITY  # m/s^2: 14-bit Q8 ADC over +-10 V at 100 mV/g
    inclinometer_noise_std: float = math.radians(0.1)  # rad
    inclinometer_time_constant: float = 0.01  # s, first-order filter of the X3M output
    seed: int | None = 0

    def __post_init__(self) -> None:
        if not (isinstance(self.encoder_counts_per_rev, int) and self.encoder_counts_per_rev > 0):
            raise ParameterError(
                "encoder_counts_per_rev", f"must be a positive integer, got {self.encoder_counts_per_rev!r}"
            )
        for name in (
            "accel_noise_std",
            "inclinometer_noise_std",
            "inclinometer_time_constant",
            "accel_lsb",
            "accel_mount_distance",
        ):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ParameterError(name, f"must be a finite number >= 0, got {value!r}")
        if not (self.accel_range > 0.0):
            raise ParameterError("accel_range", f"must be > 0 m/s^2, got {self.accel_range!r}")


def quantize_encoder(angle: np.ndarray, counts_per_rev: int, zero_offset: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """(counts, angle in rad as the DAQ reports it) of an ideal incremental encoder."""
    counts = np.round((np.asarray(angle) - zero_offset) * counts_per_rev / (2.0 * math.pi)).astype(np.int64)
    return counts, counts * (2.0 * math.pi / counts_per_rev)


def mount_point_velocity(samples: np.ndarray, distance: float) -> np.ndarray:
    """Ramp-frame velocity (n, 2) of a point on leg 1 at ``distance`` from the hip, m/s."""
    th = samples[:, 3]
    w = samples[:, 7]
    return np.column_stack((samples[:, 5] + distance * w * np.cos(th), samples[:, 6] + distance * w * np.sin(th)))


def specific_force(
    samples: np.ndarray,
    previous_velocity: np.ndarray | None,
    dt: float,
    distance: float,
    ramp_angle: float,
    gravity: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Specific force (n, 3) in the sensor frame of leg 1, and the last mount-point velocity.

    ``previous_velocity`` is the mount-point velocity of the sample before the first one (None: take the
    first sample's own, i.e. zero mean acceleration for it).
    """
    vel = mount_point_velocity(samples, distance)
    prev = np.vstack(([vel[0] if previous_velocity is None else previous_velocity], vel[:-1]))
    acc = (vel - prev) / dt
    g_vec = gravity * np.array([math.sin(ramp_angle), -math.cos(ramp_angle)])
    f = acc - g_vec  # ramp frame
    th = samples[:, 3]
    fx = f[:, 0] * np.cos(th) + f[:, 1] * np.sin(th)  # along (cos th, sin th)
    fy = -f[:, 0] * np.sin(th) + f[:, 1] * np.cos(th)  # along (-sin th, cos th), up the leg
    return np.column_stack((fx, fy, np.zeros_like(fx))), vel[-1]


class SensorModel:
    """Stateful sensor chain for a stream of samples (keeps the last velocity, filter state, RNG)."""

    def __init__(self, config: SensorConfig, ramp_angle: float, gravity: float, sample_period: float):
        self.config = config
        self.ramp_angle = ramp_angle
        self.gravity = gravity
        self.dt = sample_period
        self.rng = np.random.default_rng(config.seed)
        self._last_velocity: np.ndarray | None = None
        self._incl_state: float | None = None

    def reset(self) -> None:
        self._last_velocity = None
        self._incl_state = None

    def read(self, samples: np.ndarray) -> dict[str, np.ndarray]:
        """Sensor readings for consecutive samples: encoder counts/angles (n, 2), accel (n, 3), incl (n,)."""
        c = self.config
        n = samples.shape[0]
        counts = np.empty((n, 2), dtype=np.int64)
        angles = np.empty((n, 2))
        for leg in range(2):
            counts[:, leg], angles[:, leg] = quantize_encoder(
                samples[:, 3 + leg], c.encoder_counts_per_rev, c.encoder_zero_offsets[leg]
            )
        force, self._last_velocity = specific_force(
            samples, self._last_velocity, self.dt, c.accel_mount_distance, self.ramp_angle, self.gravity
        )
        measured = force + self.rng.normal(0.0, c.accel_noise_std, size=force.shape) if c.accel_noise_std > 0 else force
        if c.accel_lsb > 0:
            measured = np.round(measured / c.accel_lsb) * c.accel_lsb
        measured = np.clip(measured, -c.accel_range, c.accel_range)
        # inclinometer: direction of its own specific force (mounted with the accelerometer), zeroed to the
        # ramp normal: a still leg at theta reads atan2(fx, fy) = theta - gamma, plus gamma from the zeroing
        raw = np.arctan2(force[:, 0], force[:, 1]) + self.ramp_angle
        alpha = 1.0 if c.inclinometer_time_constant == 0 else 1.0 - math.exp(-self.dt / c.inclinometer_time_constant)
        incl = np.empty(n)
        state = raw[0] if self._incl_state is None else self._incl_state
        for i in range(n):
            state += alpha * (raw[i] - state)
            incl[i] = state
        self._incl_state = state
        if c.inclinometer_noise_std > 0:
            incl = incl + self.rng.normal(0.0, c.inclinometer_noise_std, size=n)
        return {"encoder_counts": counts, "encoder_angles": angles, "specific_force": measured, "inclination": incl}
