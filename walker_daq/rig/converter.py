"""Raw reader-task buffers -> the samples the DAQ publishes (decimated, in SI units, calibrated).

One :class:`Converter` per reader task (``reset()`` when a task restarts: sample indices start at 0 again).
Per block of ``decimation`` board samples it gives one published sample:

* encoders: the counts of the block's last sample -> rad (sign, zero counts of the calibration); NaN while
  the encoders are not referenced (no zero since the board was opened);
* accelerometer: the mean of the block's volts -> m/s^2 (per-axis offset and sensitivity);
* inclinometer: the PWM duty cycle over the decode window ending at the block's last sample -> rad (the
  X3M map, sign, minus the calibration offset); NaN where the line cannot be decoded.

Stamps: a published sample is stamped with the time of its block's last board sample, ``offset`` seconds
after the task's sample 0.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import conversions as cv
from .calibration import Calibration
from .config import DaqConfig
from .pwm import PwmDecoder


@dataclass
class Samples:
    """Published samples of one chunk (n = chunk / decimation)."""

    first_block: int  # index (in the task) of the first published sample
    offsets: np.ndarray  # (n,) s from the task's sample 0
    counts: np.ndarray  # (n, 2) raw encoder counts (int64)
    angles: np.ndarray  # (n, 2) leg angles, rad (NaN: not referenced)
    volts: np.ndarray  # (n, 3) accelerometer volts, block means
    accel: np.ndarray  # (n, 3) specific force, m/s^2
    incl_raw: np.ndarray  # (n,) inclinometer, rad, sign applied, no offset (NaN: not decodable)
    incl: np.ndarray  # (n,) inclinometer, rad, calibrated
    ready: np.ndarray  # (n,) bool: the decoder has produced a reading since the task started
    period_ends: np.ndarray  # sample indices (board) of the PWM periods completed in the chunk
    period_angles: np.ndarray  # their per-period angles, rad (sign applied, no offset)
    referenced: bool = True  # the encoder zero was known when the chunk was converted

    def __len__(self) -> int:
        return int(self.offsets.size)


class Converter:
    def __init__(self, config: DaqConfig, calibration: Calibration):
        self.config = config
        self.calibration = calibration
        self.decimation = config.board.decimation
        window = config.window_samples
        min_span = int(window - 1.5 * config.pwm_period_samples())
        self.decoder = PwmDecoder(window, max(1, min_span))
        self.reset()

    def reset(self) -> None:
        self.decoder.reset()
        self.index = 0  # board samples converted in this task
        self.ready = False

    def _angle(self, duty: np.ndarray) -> np.ndarray:
        ic = self.config.inclinometer
        return ic.sign * cv.duty_to_angle(duty, ic.duty_min, ic.duty_max, ic.angle_min, ic.angle_max)

    def convert(self, volts: np.ndarray, counts: np.ndarray, levels: np.ndarray) -> Samples:
        """``volts`` (n, 3), ``counts`` (n, 2), ``levels`` (n,): consecutive board samples, n a multiple of the
        decimation."""
        cfg = self.config
        d = self.decimation
        n = int(np.asarray(levels).shape[0])
        ec, ac = cfg.encoders, cfg.accelerometer
        last_counts = cv.block_last(np.asarray(counts, dtype=np.int64), d)
        zero = self.calibration.encoder_zero_counts  # read once: a calibration may set it meanwhile
        if zero is None:
            angles = np.full(last_counts.shape, np.nan)
        else:
            angles = cv.counts_to_angle(last_counts, np.array(zero), ec.counts_per_rev, np.array(ec.signs))
        vmean = cv.block_mean(volts, d)
        accel = cv.volts_to_specific_force(vmean, np.array(ac.offsets), np.array(ac.sensitivity))
        self.decoder.feed(levels)
        query = self.index + np.arange(d - 1, n, d)
        raw = self._angle(self.decoder.duty_at(query))
        incl = raw - self.calibration.inclinometer_offset
        finite = np.isfinite(raw)
        ready = np.ones(query.size, dtype=bool) if self.ready else np.maximum.accumulate(finite)
        self.ready = self.ready or bool(finite.any())
        periods = self.decoder.pop_periods()
        ends = np.array([p.end for p in periods], dtype=np.int64)
        p_angles = self._angle(np.array([p.duty for p in periods])) if periods else np.zeros(0)
        out = Samples(
            first_block=self.index // d,
            offsets=query / cfg.board.sample_rate,
            counts=last_counts,
            angles=angles,
            volts=vmean,
            accel=accel,
            incl_raw=raw,
            incl=incl,
            ready=ready,
            period_ends=ends,
            period_angles=p_angles,
            referenced=zero is not None,
        )
        self.index += n
        return out
