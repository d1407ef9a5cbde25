"""Online heel-strike detector on the measured acceleration (thesis 3.4, figure 3.5).

The thesis takes each heel strike "from the peak of the measured acceleration". The peak comes several
milliseconds after the foot touches (the sole compresses: with the Table 5.1 walker the peak is 7-8 ms after
touchdown), so the detector finds the peak and then dates the strike at the *touchdown*, from the rising edge:
Hunt-Crossley contact (2.19, n = 3/2) makes the force, and so the acceleration rise above the running level,
grow as (t - t0)^(3/2); a straight-line fit of (a - level)^(2/3) against t over the rising edge gives t0.
When the rise is a single sample (an impulsive impact, e.g. the impact model), t0 is the middle of that sample
interval.

Detector, per sample of s = |specific force| (m/s^2):
* running level: exponential mean of s with time constant ``level_time_constant`` (s), fed only with samples
  below the threshold, so spikes do not raise it;
* threshold: ``threshold_ratio`` x level (relative to the running signal level);
* refractory period: no new candidate for ``refractory_fraction`` x the expected step period after a strike
  (the expected period is a running mean of measured periods, starting at ``expected_step_period``);
* peak confirmation: a candidate's maximum is confirmed when no larger sample follows within
  ``confirm_window`` s; the strike is reported at that (confirming) sample.
* touchdown: the rise is measured from the local signal 4-12 ms before the threshold crossing, and samples
  between ``onset_low`` and ``onset_high`` of the peak height above it enter the (t - t0)^(3/2) fit.

The core is compiled (numba) and processes chunks of any length, so the live node (one sample at a time) and
the offline tools (whole trials) run the same code.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np
from numba import njit

RING = 1024  # samples kept for the rising-edge fit (enough for confirm_window at 10 kHz)

# state vector layout
_LEVEL, _NLEVEL, _INCAND, _PEAKV, _PEAKT, _PEAKN, _REFRACT, _LASTHS, _EXPECT, _COUNT, _LASTT, _HEAD = range(12)
STATE_SIZE = 12
# event row layout
EV_TIME, EV_PEAK_TIME, EV_PEAK, EV_LEVEL, EV_SAMPLE = range(5)
EV_SIZE = 5


@dataclass
class DetectorConfig:
    threshold_ratio: float = 2.0  # candidate when s > ratio x running level
    level_time_constant: float = 1.0  # s
    refractory_fraction: float = 0.5  # x expected step period
    expected_step_period: float = 0.5  # s, before any period was measured
    confirm_window: float = 0.015  # s
    onset_low: float = 0.05  # rising-edge samples used for the fit: between these fractions
    onset_high: float = 0.7  #   of the peak height above the level
    max_gap: float = 0.1  # s: a longer pause in the data restarts the detector

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f"{f.name}: must be a positive number, got {value!r}")
        if self.threshold_ratio <= 1.0:
            raise ValueError(f"threshold_ratio: must be > 1, got {self.threshold_ratio}")
        if not self.onset_low < self.onset_high < 1.0:
            raise ValueError("onset_low < onset_high < 1 required")

    def as_array(self) -> np.ndarray:
        return np.array([float(getattr(self, f.name)) for f in fields(self)])


@njit(cache=True)
def _onset(ring_t, ring_s, head, peak_n, count, level, threshold, peak, low, high):
    """Touchdown time from the rising edge before the peak sample (global index peak_n).

    The rise is measured from the local signal just before it (the mean over 4-12 ms before the threshold
    crossing), not from the running level: the swing phase leaves the signal above or below its mean.
    """
    back = count - 1 - peak_n  # samples after the peak already in the ring
    ip = (head - 1 - back) % RING  # ring position of the peak
    limit = min(peak_n, RING - back - 2)  # how far back the ring goes
    # threshold crossing before the peak
    j_cross = 0
    for j in range(1, limit + 1):
        if ring_s[(ip - j) % RING] <= threshold:
            j_cross = j
            break
    t_cross = ring_t[(ip - j_cross) % RING]
    base = 0.0
    nb = 0
    for j in range(j_cross, limit + 1):
        k = (ip - j) % RING
        age = t_cross - ring_t[k]
        if age > 0.012:
            break
        if age >= 0.004:
            base += ring_s[k]
            nb += 1
    base = base / nb if nb > 0 else level
    amp = peak - base
    n = 0
    sx = 0.0
    sy = 0.0
    sxx = 0.0
    sxy = 0.0
    t_ref = ring_t[ip]
    first_low = -1.0
    k_first = ip
    for j in range(1, limit + 1):
        k = (ip - j) % RING
        rise = ring_s[k] - base
        if rise <= low * amp:
            first_low = ring_t[k]
            break
        k_first = k
        if rise < high * amp:
            x = ring_t[k] - t_ref
            y = rise ** (2.0 / 3.0)
            n += 1
            sx += x
            sy += y
            sxx += x * x
            sxy += x * y
    if n >= 2:
        det = n * sxx - sx * sx
        if det > 0.0:
            a = (n * sxy - sx * sy) / det
            b = (sy - a * sx) / n
            if a > 0.0:
                t0 = t_ref - b / a
                lo_bound = first_low - (ring_t[ip] - ring_t[(ip - 1) % RING]) if first_low > -1.0 else t_ref - 0.05
                if lo_bound <= t0 <= t_ref:
                    return t0
    # impulsive rise: the middle of the interval before the first sample above the low mark
    prev = (k_first - 1) % RING
    return 0.5 * (ring_t[prev] + ring_t[k_first])


@njit(cache=True)
def detect(times, signal, state, cfg, ring_t, ring_s, events):
    """Feed samples (times s, signal m/s^2); confirmed strikes are written to ``events``. Returns their number."""
    ratio, tau, refr_frac, _, confirm, low, high, max_gap = (
        cfg[0],
        cfg[1],
        cfg[2],
        cfg[3],
        cfg[4],
        cfg[5],
        cfg[6],
        cfg[7],
    )
    n_ev = 0
    for i in range(times.shape[0]):
        t = times[i]
        s = signal[i]
        count = int(state[_COUNT])
        if count > 0 and t - state[_LASTT] > max_gap:
            # a pause in the data: forget the candidate and the step timing, keep the level
            state[_INCAND] = 0.0
            state[_REFRACT] = -1e300
            state[_LASTHS] = -1e300
        head = int(state[_HEAD])
        ring_t[head] = t
        ring_s[head] = s
        state[_HEAD] = (head + 1) % RING
        state[_COUNT] = count + 1
        dt = t - state[_LASTT] if count > 0 else 0.0
        state[_LASTT] = t
        if state[_NLEVEL] < 20.0:  # start-up: plain mean of the first samples
            state[_LEVEL] = (state[_LEVEL] * state[_NLEVEL] + s) / (state[_NLEVEL] + 1.0)
            state[_NLEVEL] += 1.0
            continue
        level = state[_LEVEL]
        threshold = ratio * level
        if state[_INCAND] > 0.5:
            if s > state[_PEAKV]:
                state[_PEAKV] = s
                state[_PEAKT] = t
                state[_PEAKN] = count
            elif t - state[_PEAKT] >= confirm:
                t0 = _onset(
                    ring_t,
                    ring_s,
                    int(state[_HEAD]),
                    int(state[_PEAKN]),
                    count + 1,
                    level,
                    threshold,
                    state[_PEAKV],
                    low,
                    high,
                )
                if n_ev < events.shape[0]:
                    events[n_ev, 0] = t0
                    events[n_ev, 1] = state[_PEAKT]
                    events[n_ev, 2] = state[_PEAKV]
                    events[n_ev, 3] = level
                    events[n_ev, 4] = count
                    n_ev += 1
                period = t0 - state[_LASTHS]
                if 0.1 < period < 4.0 * state[_EXPECT]:
                    state[_EXPECT] = 0.7 * state[_EXPECT] + 0.3 * period
                state[_LASTHS] = t0
                state[_REFRACT] = t0 + refr_frac * state[_EXPECT]
                state[_INCAND] = 0.0
            continue
        if s > threshold and t >= state[_REFRACT]:
            state[_INCAND] = 1.0
            state[_PEAKV] = s
            state[_PEAKT] = t
            state[_PEAKN] = count
            continue
        if s <= threshold and dt > 0.0:
            a = 1.0 - math.exp(-dt / tau)
            state[_LEVEL] = level + a * (s - level)
    return n_ev


class HeelStrikeDetector:
    """Stateful wrapper: ``feed(times, accel_magnitude)`` returns the confirmed strikes as event rows."""

    def __init__(self, config: DetectorConfig | None = None):
        self.configure(config or DetectorConfig())
        self.reset()

    def configure(self, config: DetectorConfig) -> None:
        """New settings, effective from the next sample (the state, e.g. the running level, is kept)."""
        self.config = config
        self._cfg = config.as_array()

    def reset(self) -> None:
        self.state = np.zeros(STATE_SIZE)
        self.state[_EXPECT] = self.config.expected_step_period
        self.state[_REFRACT] = -1e300
        self.state[_LASTHS] = -1e300
        self.ring_t = np.zeros(RING)
        self.ring_s = np.zeros(RING)
        self._events = np.zeros((64, EV_SIZE))

    def restart_timing(self) -> None:
        """Forget the step timing (after a fall), keep the signal level."""
        self.state[_INCAND] = 0.0
        self.state[_REFRACT] = -1e300
        self.state[_LASTHS] = -1e300

    @property
    def level(self) -> float:
        return float(self.state[_LEVEL])

    @property
    def samples_seen(self) -> int:
        """Samples fed since the last reset: the global index of the next sample (event column EV_SAMPLE)."""
        return int(self.state[_COUNT])

    def snapshot(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """A copy of the detector's state, for :meth:`restore` (re-feeding part of a chunk)."""
        return self.state.copy(), self.ring_t.copy(), self.ring_s.copy()

    def restore(self, snapshot: tuple[np.ndarray, np.ndarray, np.ndarray]) -> None:
        state, ring_t, ring_s = snapshot
        self.state[:] = state
        self.ring_t[:] = ring_t
        self.ring_s[:] = ring_s

    def feed(self, times: np.ndarray, signal: np.ndarray) -> np.ndarray:
        times = np.ascontiguousarray(times, dtype=np.float64)
        signal = np.ascontiguousarray(signal, dtype=np.float64)
        if self._events.shape[0] < times.shape[0] // 50 + 64:
            self._events = np.zeros((times.shape[0] // 50 + 64, EV_SIZE))
        n = detect(times, signal, self.state, self._cfg, self.ring_t, self.ring_s, self._events)
        return self._events[:n].copy()


def warm_up(config: DetectorConfig | None = None) -> None:
    """Load (or compile, on a fresh checkout: seconds) the detector's machine code now.

    The live node calls it before it subscribes, so that a publisher waiting for its subscription
    (walker-sim's ``wait_for_subscribers``) never streams into a node that is still compiling.
    """
    times = np.arange(64) * 1e-3
    HeelStrikeDetector(config).feed(times, np.full(64, 9.81))
