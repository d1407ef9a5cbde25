"""The traced edge: the polygon, the evaluations and what each protocol did."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .geometry import closed_path, polygon_area

Chord = tuple[list[float], list[float]]


@dataclass
class EdgeResult:
    centre: np.ndarray  # (2,) the attractor (axis 1, axis 2)
    edge: np.ndarray  # (n, 2) the edge points, clockwise, in the oracle's units
    scale: np.ndarray  # (2,) the plane's scale (first edge distances)
    evaluations: int
    closed: bool
    message: str = ""
    reverse_events: int = 0  # reverse protocol: steps searched again with a finer arm
    sweep_events: int = 0  # ... of which the finest arm needed the full arm sweep
    backtrack_events: int = 0  # backtracking protocol: the path crossed itself
    recovery_events: int = 0  # a lost edge (no edge round the last point) recovered by stepping back
    cuts: list[tuple[list[float], list[float], float]] = field(default_factory=list)  # filament cuts: chord
    #                                        from, to (oracle units) and the arm (scaled units) that found it
    band_crossings: list[Chord] = field(default_factory=list)  # loop break: segments taken across the path
    #                                        (from, to; oracle units)
    guided_events: int = 0  # band following: lost edges found next to the path already traced
    loop_breaks: int = 0  # loop break: steps met again after their backtracking
    band_strides: int = 0  # band stride: thin bands strode along
    band_stations: int = 0  # ... their stations (two edge points each)
    band_evaluations: int = 0  # ... the oracle calls of the strides (not of the probes)
    band_rejections: dict[str, int] = field(default_factory=dict)  # ... stations tried and not taken, by reason
    # the oracle's verdicts, in the oracle's units (not serialised: up to max_evaluations points)
    stable_points: list[tuple[float, float]] = field(default_factory=list, repr=False, metadata={"serialise": False})
    unstable_points: list[tuple[float, float]] = field(default_factory=list, repr=False, metadata={"serialise": False})

    def area(self, max_axis1_offset: float | None = None) -> float:
        """Area inside the edge (units axis1 x axis2); optionally only where |axis 1 - centre| < max_axis1_offset."""
        return polygon_area(self.edge, self.centre, max_axis1_offset)

    def cut_area_bound(self) -> float:
        """Upper bound of the area the filament cuts put inside the edge (units axis1 x axis2): a half disc of
        each cut's arm; the filaments cut off (thinner than the finest sweep) are outside it."""
        return float(sum(0.5 * math.pi * arm**2 for _, _, arm in self.cuts) * np.prod(self.scale))

    def band_area_bound(self) -> float:
        """Upper bound of the area the band crossings can move (units axis1 x axis2). A segment taken across the
        path is one arm long and lies inside the band: the polygon's signed area differs from the band's true
        one only in the slivers between that chord and the crossed chords, each within the disc of one arm round
        the segment's start (bounded by pi arm^2 per crossing)."""
        total = 0.0
        for start, end in self.band_crossings:
            arm = math.hypot(*((np.asarray(end) - np.asarray(start)) / self.scale))
            total += math.pi * arm**2
        return float(total * np.prod(self.scale))

    def contains(self, points: np.ndarray) -> np.ndarray:
        return closed_path(self.edge).contains_points(np.atleast_2d(points))

    def to_dict(self) -> dict[str, Any]:
        """The fields (``dataclasses.asdict``) as JSON-able values, without the oracle's verdicts."""
        skip = [f.name for f in dataclasses.fields(self) if not f.metadata.get("serialise", True)]
        emptied: dict[str, Any] = {name: [] for name in skip}
        out = dataclasses.asdict(dataclasses.replace(self, **emptied))
        return {k: v.tolist() if isinstance(v, np.ndarray) else v for k, v in out.items() if k not in skip}
