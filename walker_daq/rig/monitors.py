"""Health monitors of the DAQ's channels (no ROS): what /diagnostics reports besides the board state.

* :class:`EncoderStaleMonitor`: an encoder that never changes while the other one moves.
* :class:`RailMonitor`: an analog input (accelerometer axis) that stays at a rail of its input range.
* :class:`ThresholdPeakCounter`: heel strikes counted as peaks of the acceleration magnitude above a fixed
  threshold, by sample index: the step boundaries of :class:`StepNoiseMonitor` and the heel-strike count of
  the DAQ's events. Not the gait measurement: that is :mod:`walker_analysis.gait.heel_strike`, a layer
  above (it must not be imported here), which adapts its threshold to the signal level, confirms peaks and
  dates each strike at touchdown from the rising edge. This one only needs "a strike happened about here",
  cheaply, inside the acquisition loop.
* :class:`StepNoiseMonitor`: the inclinometer's noise over each step (between heel strikes), from the
  per-PWM-period readings; the thesis (5.3) found the X3M unusable under heel-strike vibration.
* :class:`RateMonitor`: samples per second achieved.
"""

from __future__ import annotations

import math
import time
from collections import deque

import numpy as np


class EncoderStaleMonitor:
    """Flags an encoder whose count did not change over ``window`` samples while the other one moved by at
    least ``min_counts``."""

    def __init__(self, window: int, min_counts: int):
        self.window = int(window)
        self.min_counts = int(min_counts)
        self._chunks: deque[tuple[int, np.ndarray, np.ndarray]] = deque()  # (samples, min, max) per leg
        self._samples = 0
        self.stuck = [False, False]

    def reset(self) -> None:
        self._chunks.clear()
        self._samples = 0
        self.stuck = [False, False]

    def update(self, counts: np.ndarray) -> list[bool]:
        c = np.asarray(counts)
        if c.shape[0]:
            self._chunks.append((c.shape[0], c.min(axis=0), c.max(axis=0)))
            self._samples += c.shape[0]
        while self._chunks and self._samples - self._chunks[0][0] >= self.window:
            self._samples -= self._chunks.popleft()[0]
        if self._samples < self.window or not self._chunks:
            return self.stuck
        lo = np.min([m for _, m, _ in self._chunks], axis=0)
        hi = np.max([m for _, _, m in self._chunks], axis=0)
        moved = hi - lo
        self.stuck = [bool(moved[i] == 0 and moved[1 - i] >= self.min_counts) for i in range(2)]
        return self.stuck


class RailMonitor:
    """Flags analog inputs that stay within ``margin`` V of a rail of [v_min, v_max] for ``hold`` samples."""

    def __init__(self, v_min: float, v_max: float, margin: float, hold: int, channels: int):
        self.v_min, self.v_max, self.margin = float(v_min), float(v_max), float(margin)
        self.hold = max(1, int(hold))
        self._run = np.zeros(channels, dtype=np.int64)
        self.stuck = [False] * channels
        self.level = [0.0] * channels  # volts of the last sample

    def reset(self) -> None:
        self._run[:] = 0
        self.stuck = [False] * len(self.stuck)

    def update(self, volts: np.ndarray) -> list[bool]:
        v = np.asarray(volts, dtype=np.float64)
        if v.shape[0] == 0:
            return self.stuck
        at_rail = (v >= self.v_max - self.margin) | (v <= self.v_min + self.margin)
        for ch in range(v.shape[1]):
            col = at_rail[:, ch]
            if col.all():
                self._run[ch] += col.size  # still at the rail
            else:  # the trailing run at the rail
                self._run[ch] = col.size - 1 - int(np.nonzero(~col)[0][-1])
            self.stuck[ch] = bool(self._run[ch] >= self.hold)
            self.level[ch] = float(v[-1, ch])
        return self.stuck


class ThresholdPeakCounter:
    """Peaks of the acceleration magnitude above a fixed ``threshold`` m/s^2, at most one per ``refractory``
    samples: the DAQ's own heel-strike marks (see the module docstring for why this is not the gait
    pipeline's detector). ``update`` returns the sample indices of the peaks completed in the chunk."""

    def __init__(self, threshold: float, refractory: int):
        self.threshold = float(threshold)
        self.refractory = int(refractory)
        self._in_peak = False
        self._peak_value = 0.0
        self._peak_index = -1
        self._last = -(10**12)
        self.count = 0

    def reset(self) -> None:
        self._in_peak = False
        self._last = -(10**12)

    def update(self, magnitude: np.ndarray, first_index: int) -> list[int]:
        found: list[int] = []
        mag = np.asarray(magnitude, dtype=np.float64)
        above = mag > self.threshold
        if not above.any() and not self._in_peak:
            return found
        for i in range(mag.size):
            g = first_index + i
            if above[i]:
                if not self._in_peak:
                    if g - self._last < self.refractory:
                        continue
                    self._in_peak, self._peak_value, self._peak_index = True, mag[i], g
                elif mag[i] > self._peak_value:
                    self._peak_value, self._peak_index = mag[i], g
            elif self._in_peak:
                self._in_peak = False
                self._last = self._peak_index
                self.count += 1
                found.append(self._peak_index)
        return found


def step_noise(angles: np.ndarray) -> float:
    """Noise (std, same unit as ``angles``) of a smooth signal's samples: from second differences, which
    remove a linear trend (var(x[k+1] - 2 x[k] + x[k-1]) = 6 sigma^2 for white noise). NaN for < 4 samples."""
    a = np.asarray(angles, dtype=np.float64)
    a = a[np.isfinite(a)]
    if a.size < 4:
        return math.nan
    d2 = a[2:] - 2.0 * a[1:-1] + a[:-2]
    return float(math.sqrt(np.mean(d2**2) / 6.0))


class StepNoiseMonitor:
    """Inclinometer noise per step: per-PWM-period readings between consecutive heel strikes."""

    def __init__(self, usable: float, history: int = 50):
        self.usable = float(usable)
        self._angles: list[tuple[int, float]] = []  # (sample index of the period end, angle)
        self.noise: deque[float] = deque(maxlen=history)
        self._last_strike: int | None = None

    def reset(self) -> None:
        self._angles = []
        self._last_strike = None

    def add(self, index: int, angle: float) -> None:
        self._angles.append((int(index), float(angle)))
        if len(self._angles) > 10000:
            del self._angles[:5000]

    def strike(self, index: int) -> float | None:
        """A heel strike at ``index``: the noise of the step that it ends (None for the first strike)."""
        result = None
        if self._last_strike is not None:
            values = [a for i, a in self._angles if self._last_strike <= i < index]
            noise = step_noise(np.array(values))
            if math.isfinite(noise):
                self.noise.append(noise)
                result = noise
        self._angles = [(i, a) for i, a in self._angles if i >= index]
        self._last_strike = int(index)
        return result

    @property
    def last(self) -> float:
        return self.noise[-1] if self.noise else math.nan

    @property
    def mean(self) -> float:
        return float(np.mean(self.noise)) if self.noise else math.nan

    @property
    def usable_now(self) -> bool:
        return not (self.noise and self.last > self.usable)


class RateMonitor:
    """Samples per second over the last ``span`` s of wall time."""

    def __init__(self, span: float = 2.0):
        self.span = float(span)
        self._events: deque[tuple[float, int]] = deque()
        self.total = 0

    def add(self, n: int, now: float | None = None) -> None:
        t = time.monotonic() if now is None else now
        self._events.append((t, int(n)))
        self.total += int(n)
        while self._events and t - self._events[0][0] > self.span:
            self._events.popleft()

    def rate(self, now: float | None = None) -> float:
        t = time.monotonic() if now is None else now
        while self._events and t - self._events[0][0] > self.span:
            self._events.popleft()
        if len(self._events) < 2:
            return 0.0
        elapsed = t - self._events[0][0]
        return sum(n for _, n in list(self._events)[1:]) / elapsed if elapsed > 0 else 0.0
