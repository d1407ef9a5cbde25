"""Band stride (not in the thesis): bands thinner than the finest arm strode along in cross-sections.

After ``band_probe_every`` set-arm steps that each turn less than a degree, one point ``band_thin`` set arms
(1/16: the finest arm) inside the edge, across the last segment, is tried (after a try that finds no band the
next waits twice as long, up to 8x). If it is unstable and no side traced so far lies on that line, the edge
runs along a band thinner than the finest arm: its other side is located on the line, and the band is measured
in cross-sections (:func:`..stride.stride_band`) instead of traced out and back at the set arm. The stations'
outer points join the path; their other sides wait (``pending``) until the trace, round the band's tip or its
wide part, walks back on that side (within half the band's width of its chords), and join the path there
(:func:`splice_index`). The edge does not close while a side waits. Where the band ends within a stride thinner
than the finest arm's sweep can see, its end is cut across at the last station (a filament cut in
``EdgeResult.cuts``) and the other side joins at once. The stance-leg basins of b/l 16 % end in such bands:
0.0003-0.003 first edge distances wide and ~300 long. Off by default (``default = False``); on in the walker's
basins.
"""

from __future__ import annotations

import math
from typing import ClassVar

import numpy as np

from ..geometry import append_points, crosses_path, heading
from ..oracle import CountingOracle
from ..settings import EdgeSettings
from ..state import COARSEST_STEP, TraceState
from ..stride import BandStride, right_normal, side_offset, stride_band
from .base import Protocol


def enter_band(oracle: CountingOracle, points: list, settings: EdgeSettings) -> BandStride | None:
    """A thin band at the last point: the probe ``band_thin`` set arms inside the edge across the last segment is
    unstable, no side of the band traced so far lies there, and the band's other side is found on that line;
    then its stations (:func:`..stride.stride_band`). None: no thin band here."""
    arm0 = settings.arm_radius
    p = points[-1]
    along = math.atan2(*(p - points[-2])[::-1])
    normal = right_normal(along)  # into the basin (clockwise trace)
    thin = settings.band_thin * arm0
    tol = settings.resolution * arm0
    far = p + thin * normal
    if crosses_path(p, far, np.asarray(points[:-1])) or oracle(far):
        return None
    width = side_offset(oracle, p, normal, 0.5 * thin, 0.25 * thin, tol, thin)
    if width is None or width < 8.0 * tol:
        return None
    # alone: no second band within half an arm on either side (POI 3 at b/l 16 %: layers 0.1 apart)
    if oracle(p - 0.5 * arm0 * normal) or oracle(p + (width + 0.5 * arm0) * normal):
        return None
    # the traced side's curvature over its last straight steps: the first stations' turn
    back = np.asarray(points[-settings.band_probe_every - 1 :])
    headings = np.unwrap(np.arctan2(*np.diff(back, axis=0).T[::-1]))
    length = float(np.sum(np.hypot(*np.diff(back, axis=0).T)))
    curvature = float(headings[-1] - headings[0]) / (
        length - 0.5 * (math.hypot(*(back[1] - back[0])) + math.hypot(*(back[-1] - back[-2])))
    )
    return stride_band(
        oracle,
        p,
        p + width * normal,
        along,
        thin=thin,
        tol=tol,
        first_stride=2.0 * arm0,
        min_stride=arm0,
        max_stride=settings.band_max_stride * arm0,
        crosses=lambda a, b: crosses_path(a, b, np.asarray(points)),
        curvature=curvature,
        isolation=0.5 * arm0,
    )


def splice_index(p: np.ndarray, walking: float, inner: list, arm: float) -> int | None:
    """Where the trace, walking back along a strode band's other side (``inner``, stations in the stride's
    order), takes over its stations: the last station at least half an arm ahead of ``p``, once ``p`` walks
    (direction ``walking``) against the stride (more than 120 degrees from it) within half an arm of that
    side's chords (the stations checked that no second band lies that close). None: not yet."""
    along = np.array([math.cos(walking), math.sin(walking)])
    for i in range(len(inner) - 2, -1, -1):
        a, b = inner[i], inner[i + 1]
        d = b - a
        length = math.hypot(*d)
        if length == 0.0:
            continue
        u = d / length
        t = min(1.0, max(0.0, float((p - a) @ u) / length))
        if math.hypot(*(p - a - t * d)) > 0.5 * arm or float(along @ u) > -0.5:
            continue
        for j in range(i + 1, -1, -1):
            if float((p - inner[j]) @ u) >= 0.5 * arm:
                return j
        return None
    return None


class BandStrideProtocol(Protocol):
    default: ClassVar[bool] = False

    def __init__(self, settings: EdgeSettings) -> None:
        super().__init__(settings)
        self.straight = 0  # set-arm steps in a row turning less than a degree
        self.since_probe = 0  # steps since the last probe for a thin band
        self.probe_gap = settings.band_probe_every  # ... doubling (up to 8x) after each probe that found none
        self.pending: list[tuple[int, list]] = []  # strode bands whose other side the trace has not reached:
        #                                              (len(points) at the stride's start, the side's stations)

    def holds_open(self, t: TraceState) -> bool:
        return bool(self.pending)

    def before_step(self, t: TraceState) -> bool:
        points, pending = t.points, self.pending
        while pending and len(points) <= pending[-1][0]:
            pending.pop()  # a backtracking or recovery dropped the stride's start
        if pending and len(points) < pending[-1][0] + len(pending[-1][1]) - 1:
            # ... or some of its stations: only the other sides of those kept wait (the rest is traced again)
            start, inner = pending[-1]
            pending[-1] = (start, inner[: len(points) - start + 1])
        if pending:
            j = splice_index(points[-1], t.previous, pending[-1][1], t.arm0)
            if j is not None:
                # back along a strode band's other side: its stations are the edge from here
                t.winding += append_points(points, pending.pop()[1][j::-1])
                t.previous = heading(points)
                t.arm, t.step0, t.clean, self.straight = t.arm0, COARSEST_STEP, 0, 0
                return True
        if t.arm == t.arm0 and self.straight >= self.settings.band_probe_every and self.since_probe >= self.probe_gap:
            return self._probe(t)
        return False

    def _probe(self, t: TraceState) -> bool:
        every = self.settings.band_probe_every
        self.since_probe = 0
        band = enter_band(t.oracle, t.points, self.settings)
        self.probe_gap = every if band is not None and len(band) else min(8 * every, 2 * self.probe_gap)
        if band is None or not len(band):
            return False
        start = len(t.points)
        t.winding += append_points(t.points, band.outer)
        if band.ended == "tip" and band.widths[-1] < t.arm_min * math.pi / 32.0:
            # the band ends (or turns away) within a stride and is there thinner than the finest arm's sweep can
            # see (its pi/32 steps): the arm would lose it and cut it anyway. Its end is cut across at the last
            # station, a filament cut (its chord the band's width: the half disc of that width bounds what it
            # adds; the sliver beyond is left out, as the filament cut leaves it)
            t.result.cuts.append(
                (t.oracle.to_oracle_units(band.outer[-1]), t.oracle.to_oracle_units(band.inner[-1]), band.widths[-1])
            )
            t.winding += append_points(t.points, band.inner[::-1])
        else:
            self.pending.append((start, band.inner))
        t.result.band_strides += 1
        t.result.band_stations += len(band)
        t.result.band_evaluations += band.evaluations
        for reason, count in band.rejected.items():
            t.result.band_rejections[reason] = t.result.band_rejections.get(reason, 0) + count
        t.previous = heading(t.points)
        t.step0, t.clean, self.straight = COARSEST_STEP, 0, 0
        return True

    def stepped(self, t: TraceState, turn: float, arm: float) -> None:
        self.straight = self.straight + 1 if arm == t.arm0 and abs(turn) < math.radians(1.0) else 0
        self.since_probe += 1
