"""Usable sections of a trial: the runs down the ramp (thesis 3.6, post-processing step 3).

The thesis's criteria, read on the inner-leg angle alpha:

(a) oscillations of alpha with a period of 0.3 to 1.0 s -- alpha swings from one extreme to the other once per
    step (its sign is the leading leg), so "period" is read as the time between consecutive opposite extrema,
    the step period (the full alpha cycle is two steps, ~1 s, which would put the thesis's own gaits at the
    edge of the range);
(b) a minimum amplitude of alpha of 20 deg -- half the swing between consecutive extrema
    (|alpha_max - alpha_min| / 2; the walking gaits here swing +-29 deg);
(c) at least four steps, i.e. four peaks (extrema of alpha) in a row meeting (a) and (b).

A run is a maximal chain of consecutive extrema whose every swing meets (a) and (b); with >= 4 extrema it is
usable. Everything between runs is reported as a rejected section with the reason.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.signal import find_peaks


@dataclass(frozen=True)
class SectionCriteria:
    min_period: float = 0.3  # s, between opposite extrema (a)
    max_period: float = 1.0  # s (a)
    min_amplitude: float = math.radians(20.0)  # rad, half swing (b)
    min_peaks: int = 4  # (c)
    extremum_prominence: float = math.radians(5.0)  # rad: smaller wiggles are not extrema (noise, vibration)
    still_range: float = math.radians(1.0)  # rad: alpha range below which a section is "still"


@dataclass
class Section:
    start: float  # s
    end: float  # s
    usable: bool
    reason: str  # why rejected ("" for a usable run)
    peak_times: np.ndarray  # s, the extrema of alpha in it
    peak_values: np.ndarray  # rad

    @property
    def peaks(self) -> int:
        return int(self.peak_times.size)

    @property
    def mean_half_period(self) -> float:
        return float(np.mean(np.diff(self.peak_times))) if self.peak_times.size > 1 else math.nan


def alpha_extrema(times: np.ndarray, alpha: np.ndarray, prominence: float) -> tuple[np.ndarray, np.ndarray]:
    """Alternating maxima/minima of alpha (times s, values rad); of two same-kind neighbours the larger stays."""
    hi, _ = find_peaks(alpha, prominence=prominence)
    lo, _ = find_peaks(-alpha, prominence=prominence)
    idx = np.concatenate((hi, lo))
    kind = np.concatenate((np.ones(hi.size), -np.ones(lo.size)))
    order = np.argsort(idx, kind="stable")
    idx, kind = idx[order], kind[order]
    keep: list[int] = []
    keep_kind: list[float] = []
    for i, k in zip(idx.tolist(), kind.tolist()):
        if keep and keep_kind[-1] == k:
            if k * alpha[i] > k * alpha[keep[-1]]:
                keep[-1] = i
            continue
        keep.append(i)
        keep_kind.append(k)
    ii = np.asarray(keep, dtype=np.int64)
    return times[ii], alpha[ii]


def _longest_good_chain(pt: np.ndarray, pv: np.ndarray, c: SectionCriteria) -> int:
    """Number of good swings in the longest chain of consecutive good swings."""
    good = _good_swings(pt, pv, c)
    best = run = 0
    for g in good.tolist():
        run = run + 1 if g else 0
        best = max(best, run)
    return best


def _good_swings(pt: np.ndarray, pv: np.ndarray, c: SectionCriteria) -> np.ndarray:
    half = np.diff(pt)
    amp = np.abs(np.diff(pv)) / 2
    return (half >= c.min_period) & (half <= c.max_period) & (amp >= c.min_amplitude)


def _reason(
    times: np.ndarray, alpha: np.ndarray, t0: float, t1: float, pt: np.ndarray, pv: np.ndarray, c: SectionCriteria
) -> str:
    """Why a section is not a usable run."""
    sel = (times >= t0) & (times <= t1)
    a = alpha[sel]
    if a.size == 0 or float(a.max() - a.min()) < c.still_range:
        return f"no oscillation of alpha (walker still: alpha range < {math.degrees(c.still_range):.0f} deg)"
    if pt.size < 2:
        return "no oscillation of alpha (fewer than two extrema)"
    good = _longest_good_chain(pt, pv, c)
    if good:
        return f"only {good + 1} peaks of alpha in a row meet the period and amplitude criteria (< {c.min_peaks} steps)"
    amp = np.abs(np.diff(pv)) / 2
    half = np.diff(pt)
    if amp.max() < c.min_amplitude:
        return f"alpha amplitude at most {math.degrees(amp.max()):.1f} deg < {math.degrees(c.min_amplitude):.0f} deg"
    fastest = half[amp >= c.min_amplitude].min()
    return (
        f"alpha swings of >= {math.degrees(c.min_amplitude):.0f} deg take {fastest:.2f} s "
        f"or more, outside {c.min_period}-{c.max_period} s"
    )


def find_sections(times: np.ndarray, alpha: np.ndarray, criteria: SectionCriteria | None = None) -> list[Section]:
    """Partition the trial into usable runs and rejected sections (in time order), see the module docstring.

    Rejected stretches between runs are split at still stretches (>= 1 s), so that standing, carrying and
    short runs are reported separately, each with its reason.
    """
    from .trial import still_windows

    c = criteria or SectionCriteria()
    times = np.asarray(times, dtype=np.float64)
    alpha = np.asarray(alpha, dtype=np.float64)
    pt, pv = alpha_extrema(times, alpha, c.extremum_prominence)
    good = _good_swings(pt, pv, c)
    half = np.diff(pt)
    runs: list[tuple[float, float, int, int]] = []
    i = 0
    while i < good.size:
        if not good[i]:
            i += 1
            continue
        j = i
        while j < good.size and good[j]:
            j += 1
        if j - i + 1 >= c.min_peaks:  # extrema i..j
            pad = 0.5 * float(np.mean(half[i:j]))
            runs.append((float(pt[i]) - pad, float(pt[j]) + pad, i, j))
        i = j
    sections: list[Section] = []
    cursor = float(times[0])

    def reject(t0: float, t1: float) -> None:
        sel = (times >= t0) & (times <= t1)
        edges = [t0]
        for w0, w1 in still_windows(times[sel], alpha[sel]):
            edges += [w0, w1]
        edges.append(t1)
        for a, b in zip(edges[:-1], edges[1:]):
            if b - a > 0.05:
                psel = (pt >= a) & (pt <= b)
                sections.append(
                    Section(a, b, False, _reason(times, alpha, a, b, pt[psel], pv[psel], c), pt[psel], pv[psel])
                )

    for start, end, i, j in runs:
        start, end = max(start, cursor), min(end, float(times[-1]))
        if start - cursor > 0.05:
            reject(cursor, start)
        sections.append(Section(start, end, True, "", pt[i : j + 1], pv[i : j + 1]))
        cursor = end
    if float(times[-1]) - cursor > 0.05:
        reject(cursor, float(times[-1]))
    merged: list[Section] = []
    for sec in sections:  # neighbours rejected for the same reason are one section
        last = merged[-1] if merged else None
        if last is not None and not last.usable and not sec.usable and last.reason == sec.reason:
            merged[-1] = Section(
                last.start,
                sec.end,
                False,
                last.reason,
                np.concatenate((last.peak_times, sec.peak_times)),
                np.concatenate((last.peak_values, sec.peak_values)),
            )
        else:
            merged.append(sec)
    return merged
