"""The X3M inclinometer's PWM line: generating it (emulated board) and decoding it from a sampled digital input.

The Q8 has no PWM-capture input, so the line is read like any digital input, one level per board sample.
The decoder measures the run lengths of the line: a PWM *period* runs from one rising edge (first high
sample) to the next, its *high time* from the rising edge to the falling edge (first low sample). The duty
cycle over a sliding window of ``window`` samples is

    duty = sum(high times) / sum(period lengths)   over the complete periods inside the window,

which telescopes to (sum of high times) / (last end - first start): only the window's two outer rising
edges and the periods' falling edges carry quantisation error (up to one sample each), and when the PWM
period is not a whole number of samples the sub-sample phase of successive edges dithers, so the errors of
the ~window/period falling edges average out rather than add up. Resolution scale: one sample in
``window`` samples of duty. See walker_daq/config/hm2l_q8.yaml for the numbers of the HM2L rig.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


def pwm_levels(times: np.ndarray, period: float, origin: float, duties: np.ndarray, first_period: int) -> np.ndarray:
    """Levels (int8 0/1) of a PWM line at ``times`` (s).

    Period k starts at ``origin + k * period`` and is high for ``duties[k - first_period] * period``;
    ``duties`` must cover every period that ``times`` fall in.
    """
    if not period > 0:
        raise ValueError(f"period must be > 0 s, got {period}")
    x = (np.asarray(times, dtype=np.float64) - origin) / period
    k = np.floor(x).astype(np.int64)
    phase = x - k
    idx = k - first_period
    if idx.size and (idx.min() < 0 or idx.max() >= len(duties)):
        raise ValueError(
            f"duties cover periods {first_period}..{first_period + len(duties) - 1}, times need {k.min()}..{k.max()}"
        )
    return (phase < np.asarray(duties)[idx]).astype(np.int8)


def period_index(times: np.ndarray, period: float, origin: float) -> np.ndarray:
    """Index k of the PWM period each time falls in (period k starts at origin + k * period)."""
    return np.floor((np.asarray(times, dtype=np.float64) - origin) / period).astype(np.int64)


def edges(levels: np.ndarray, previous: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(rising, falling) edge positions in ``levels``: indices of the first high / first low sample.

    ``previous`` is the level before ``levels[0]`` (None: no edge at index 0).
    """
    lv = (np.asarray(levels) != 0).astype(np.int8)
    if lv.size == 0:
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
    prev = lv[0] if previous is None else (1 if previous else 0)
    d = np.diff(np.concatenate(([prev], lv)).astype(np.int8))
    return np.nonzero(d > 0)[0].astype(np.int64), np.nonzero(d < 0)[0].astype(np.int64)


def window_duty(
    starts: np.ndarray, highs: np.ndarray, ends: np.ndarray, query: np.ndarray, window: int, min_span: int
) -> np.ndarray:
    """Duty cycle over the complete periods inside each window ``(q - window, q]`` of sample indices.

    ``starts``/``highs``/``ends`` describe consecutive complete periods (ends[k] == starts[k + 1]), sorted.
    NaN where the periods inside a window span fewer than ``min_span`` samples (start-up, a stuck line).
    """
    q = np.asarray(query, dtype=np.int64)
    out = np.full(q.shape, np.nan)
    if len(starts) == 0 or q.size == 0:
        return out
    s = np.asarray(starts, dtype=np.int64)
    e = np.asarray(ends, dtype=np.int64)
    cum = np.concatenate(([0], np.cumsum(np.asarray(highs, dtype=np.int64))))
    j = np.searchsorted(e, q, side="right")  # periods 0..j-1 end at or before q
    i0 = np.searchsorted(s, q - window + 1, side="left")  # periods i0.. start inside the window
    ok = j > i0
    if not ok.any():
        return out
    jj, ii = j[ok], i0[ok]
    span = e[jj - 1] - s[ii]
    duty = (cum[jj] - cum[ii]) / np.maximum(span, 1)
    duty[span < min_span] = np.nan
    out[ok] = duty
    return out


@dataclass(frozen=True)
class PwmPeriod:
    start: int  # sample index of the rising edge
    high: int  # high samples
    end: int  # sample index of the next rising edge

    @property
    def length(self) -> int:
        return self.end - self.start

    @property
    def duty(self) -> float:
        return self.high / self.length


class PwmDecoder:
    """Streaming run-length decoder of a sampled PWM line (see the module docstring).

    ``feed(levels)`` consumes consecutive samples (sample indices count from 0 at the first fed sample);
    ``duty_at(indices)`` gives the windowed duty cycle at already fed indices; ``pop_periods()`` the complete
    periods found since the last call (the per-period duty, for noise statistics).
    """

    def __init__(self, window: int, min_span: int):
        if window <= 0:
            raise ValueError(f"window must be > 0 samples, got {window}")
        self.window = int(window)
        self.min_span = int(min_span)
        self.reset()

    def reset(self) -> None:
        """Forget everything (a new task: sample indices start at 0 again)."""
        self.samples = 0  # samples fed so far
        self.level: int | None = None  # level of the last fed sample
        self.last_edge: int | None = None  # index of the last edge seen
        self._rise: int | None = None
        self._fall: int | None = None
        self._starts: list[int] = []
        self._highs: list[int] = []
        self._ends: list[int] = []
        self._new: list[PwmPeriod] = []

    def feed(self, levels: np.ndarray) -> None:
        lv = (np.asarray(levels) != 0).astype(np.int8)
        if lv.size == 0:
            return
        rising, falling = edges(lv, self.level)
        base = self.samples
        if rising.size or falling.size:
            marks = np.concatenate((rising, falling))
            kinds = np.concatenate((np.ones(rising.size, dtype=np.int8), np.zeros(falling.size, dtype=np.int8)))
            order = np.argsort(marks, kind="stable")
            for pos, kind in zip(marks[order], kinds[order]):
                g = base + int(pos)
                if kind:
                    if self._rise is not None and self._fall is not None:
                        self._add(self._rise, self._fall - self._rise, g)
                    self._rise, self._fall = g, None
                elif self._rise is not None:
                    self._fall = g
                self.last_edge = g
        self.level = int(lv[-1])
        self.samples = base + lv.size
        self._trim()

    def _add(self, start: int, high: int, end: int) -> None:
        self._starts.append(start)
        self._highs.append(high)
        self._ends.append(end)
        self._new.append(PwmPeriod(start, high, end))

    def _trim(self) -> None:
        keep_from = self.samples - 2 * self.window
        if self._ends and self._ends[0] < keep_from:
            k = int(np.searchsorted(np.asarray(self._ends), keep_from))
            del self._starts[:k], self._highs[:k], self._ends[:k]
        if len(self._new) > 100000:  # nobody pops: bound the memory
            del self._new[:-1000]

    def duty_at(self, indices: np.ndarray) -> np.ndarray:
        """Windowed duty cycle at sample ``indices`` (NaN where not decodable). Only windows ending within
        the last ``window`` samples fed are answered reliably: older periods are dropped."""
        return window_duty(
            np.asarray(self._starts),
            np.asarray(self._highs),
            np.asarray(self._ends),
            np.asarray(indices),
            self.window,
            self.min_span,
        )

    def pop_periods(self) -> list[PwmPeriod]:
        new, self._new = self._new, []
        return new

    def mean_period(self) -> float:
        """Mean length of the periods of the last window, samples (NaN before the first period)."""
        if not self._starts:
            return math.nan
        s = np.asarray(self._starts)
        e = np.asarray(self._ends)
        sel = s >= self.samples - self.window
        if not sel.any():
            sel = np.zeros_like(sel)
            sel[-1] = True
        return float(np.mean(e[sel] - s[sel]))

    def samples_since_edge(self) -> int:
        """Samples since the last edge (all fed samples when there was none)."""
        return self.samples if self.last_edge is None else self.samples - self.last_edge
