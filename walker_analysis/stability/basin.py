"""The BoA edge algorithm of thesis 4.3.1, a grid search to check it, and the basin's area (5.5.2).

Everything here is a pure function of a ``stable(point) -> bool`` oracle on a plane (axis 1, axis 2) with
the attractor at ``centre``: nothing is model-specific, so the test curve (4.21)-(4.22) and the tongue curves
(:class:`TongueCurve`) check it exactly. Every evaluation goes through one call, ``stable(point)``, in
``_CountingOracle``: a faster oracle (or a batched one) replaces only that.
The walker's oracle (a leg-angle / leg-velocity offset on a Poincare section) is in :mod:`.poi`.

How the text of 4.3.1 was read (see docs/stability_basins.md):

* Algorithm 1 (binary search for an edge point): from a known stable point, the offset doubles while the
  guesses are stable and halves while they are unstable; once a stable and an unstable guess bracket the
  edge, the next guess is half way between the closest stable and unstable ones, until the step is below
  ``step_min``. :func:`binary_edge_search` implements it for any 1-D parameter.
* Step 1: the first edge point along the positive direction of axis 2 from the centre.
* Step 2: a search arm of set radius from the last edge point; its angle is found by the same binary
  search, rotating clockwise after an unstable point and counterclockwise after a stable one, so the edge
  is traced clockwise with the basin on the right of the path. The "relative angular error" ``resolution``
  is the half-width of the final angle bracket in radians, so every edge point lies within
  resolution x arm of the edge (the radial first point is located to the same distance). Algorithm 1's
  first angular offset is twice the last guess's error (at least 2 x resolution, at most pi/16).
* Reverse protocol: if the arm finds no edge within the widest turn searched (``max_turn``), or only one
  turning more than a right angle from the previous line ("cannot find the edge within an obtuse angle":
  a tongue's tip, a notch's bottom, or a jump across a tongue narrower than the arm), the step is searched
  again with half the arm radius, down to ``min_arm_fraction``, so that the thin part is followed and not
  skipped (figure 4.7). At the finest arm the turn is taken; with no edge at all there, the arm is swept
  clockwise from the outside in pi/32 steps (the outermost edge). The radius doubles back after 2 clean steps.
* Backtracking protocol: if a new segment crosses the path already traced, drop the last 2^n points and
  divide the arm radius by 2^n, n counting the crossings in a row (reset after 8 clean steps).
* Bands narrower than the arm (not in the thesis; issue 14, fourth round). A stable band traced out and back
  has its return side within an arm of its outgoing side. (i) ``follow_bands``: when the finest arm finds no
  edge round a point, before the sweeps: where the path already traced crosses the arm's circle ahead, the band
  is next to it, narrower than the sweep's pi/32 steps; directions at resolution x 2^k (k = 0..9) on both sides
  of each such crossing are tried, and the edge is found by Algorithm 1 from the first stable one
  (``EdgeResult.guided_events``). (ii) ``break_backtrack_loops``: when the same step (the same point and the same
  new point) crosses the path again after its backtracking, the protocol has come back to where it started (the
  arm grew back on the way) and would loop until the budget is spent (POI 6 at b/l 30 % in the third round: 235
  backtracking events in a cycle of ~290 evaluations). The step is searched again from that point with half the
  arm; should it repeat at the finest arm (a band thinner than the sag of the chords, where the return side's
  chords cross the outgoing side's) the segment is taken as it is and counted (``EdgeResult.band_crossings``,
  the area it can move bounded by :meth:`EdgeResult.band_area_bound`).
* Thin bands strode along (not in the thesis; issue 14, twelfth round; ``stride_bands``, on in the walker's
  payload). After ``band_probe_every`` set-arm steps that each turn less than a degree, one point ``band_thin``
  set arms (1/16: the finest arm) inside the edge, across the last segment, is tried (after a try that finds no
  band the next waits twice as long, up to 8x). If it is unstable and no side traced so far lies on that line,
  the edge runs along a band thinner than the finest arm: its other side is located on the line, and the band is
  measured in cross-sections (:func:`.band_stride.stride_band`) instead of traced out and back at the set arm.
  The stations' outer points join the path; their other sides wait (``pending``) until the trace, round the
  band's tip or its wide part, walks back on that side (within half the band's width of its chords), and join
  the path there (``_splice_index``). The edge does not close while a side waits. Where the band ends within a
  stride thinner than the finest arm's sweep can see, its end is cut across at the last station (a filament cut
  in ``cuts``) and the other side joins at once. The stance-leg basins of b/l 16 % end in such bands: 0.0003-0.003
  first edge distances wide and ~300 long.
* Lost edge (not in the thesis; issue 14): when the finest arm's sweeps find no edge round the last point, it
  sits on a sliver thinner than the sweep's steps: drop it (2^(k-1) points at the k-th loss in a row) and go on
  from the point before with the finest arm, at most ``max_recoveries`` times per edge (a tongue that tapers
  below the sweep's steps is lost again each time: without the cap it spent the evaluation budget).
* Filament cut (not in the thesis; issue 14, third round; ``cut_filaments``): once the recoveries are spent, a
  lost edge is a filament the sweep cannot resolve. It is cut where it is wide enough: from the lost point or
  one 1, 2, 4, ... points back, an arm (finest first, doubling up to the first arm) is swept clockwise from the
  line into the filament over half a turn, and the first unstable -> stable change, the edge on the filament's
  right, is the next point. The chord leaves out the filament beyond it and takes in at most the half disc of
  that arm (``EdgeResult.cuts`` keeps each chord and its arm, so the area's uncertainty is bounded and reported).
* Next-angle guess: a straight line through the last two points, or a circle arc with the smallest
  curvature of the last three points when they all turn the same way (:func:`next_angle_guess`; the
  thesis's polynomial fit through up to 20 points extrapolated worse, see there).

The search runs in a plane scaled so that the first edge distances along +axis 2 and +axis 1 are 1: the
two axes of the walker's basin (rad and rad/s) differ in size by ~10x and one arm radius must fit both.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Callable, Sequence

import numpy as np
from matplotlib.path import Path as MplPath
from matplotlib.transforms import Bbox

from .band_stride import BandStride, right_normal, side_offset, stride_band

Point = np.ndarray
StableOracle = Callable[[np.ndarray], bool]


class BasinSearchError(RuntimeError):
    """The edge algorithm cannot proceed (the centre is not stable, the edge is lost, evaluation budget spent)."""


# ---------------------------------------------------------------------------------------------------------
# Algorithm 1

@dataclass(frozen=True)
class EdgeBracket:
    stable: float          # the closest stable parameter value found
    unstable: float        # the closest unstable one
    evaluations: int

    @property
    def edge(self) -> float:
        return 0.5 * (self.stable + self.unstable)


def binary_edge_search(stable_at: Callable[[float], bool], initial_step: float, step_min: float, *,
                       start: float = 0.0, start_is_stable: bool = True, max_step: float = math.inf,
                       max_evaluations: int = 200) -> EdgeBracket | None:
    """Algorithm 1 (thesis 4.3.1): the edge between ``start`` and ``start + s`` along a 1-D parameter.

    The first guess is ``start + initial_step`` (its sign is the search direction). Until a crossover the
    offset doubles while the guesses are of the same kind as the start and halves otherwise (stable start:
    doubles while stable, halves while unstable); after the crossover each guess is half way between the
    closest stable and unstable values. Stops when half the bracket is below ``step_min``. Returns None when no crossover is found
    before the step leaves ``max_step`` (or underflows below ``step_min``) or the evaluations run out.
    """
    if not (initial_step != 0 and step_min > 0):
        raise ValueError(f"initial_step must be non-zero and step_min > 0, got {initial_step}, {step_min}")
    last_stable_value = start if start_is_stable else None
    last_unstable_value = None if start_is_stable else start
    offset = initial_step
    n = 0
    while n < max_evaluations:
        value = start + offset
        point_stable = bool(stable_at(value))
        n += 1
        if point_stable:
            last_stable_value = value
        else:
            last_unstable_value = value
        if last_stable_value is not None and last_unstable_value is not None:
            break
        # no crossover yet: move away from the start while the guesses agree with it, closer otherwise
        offset = offset * 2.0 if point_stable == start_is_stable else offset * 0.5
        if abs(offset) > max_step or abs(offset) < step_min:
            return None
    else:
        return None
    s, u = float(last_stable_value), float(last_unstable_value)
    while 0.5 * abs(u - s) > step_min and n < max_evaluations:
        mid = 0.5 * (s + u)
        if stable_at(mid):
            s = mid
        else:
            u = mid
        n += 1
    return EdgeBracket(s, u, n)


# ---------------------------------------------------------------------------------------------------------
# the edge algorithm

@dataclass(frozen=True)
class EdgeSettings:
    resolution: float = 1e-2          # relative angular error of the arm search (the thesis's 1e-2, 1e-4):
    #                                   the arm angle to +-resolution rad, so each edge point lies within
    #                                   resolution x arm of the edge
    arm_radius: float = 0.1           # search arm radius, in units of the first edge distances
    first_step: float = 0.1           # Algorithm 1's first offset for step 1, in units of `scale`
    max_turn_deg: float = 135.0       # the widest turn from the previous line the arm search looks at
    sharp_turn_deg: float = 90.0      # "an obtuse angle": a turn beyond it starts the reverse protocol
    min_arm_fraction: float = 1.0 / 16.0   # finest arm radius of the reverse and backtracking protocols
    fit_points: int = 3               # previous points in the next-angle guess's curvature fit
    max_evaluations: int = 20000
    max_points: int = 5000
    max_recoveries: int = 8           # lost-edge recoveries per edge (stepping back 1, 2, 4, ... points)
    cut_filaments: bool = True        # after max_recoveries, cut a lost edge's filament at its base (see module doc)
    follow_bands: bool = True         # a lost edge is looked for next to the path already traced (module doc)
    break_backtrack_loops: bool = True   # a step that crosses the path again after its backtracking is searched
    #                                      with half the arm, then taken at the finest arm (module doc)
    stride_bands: bool = False        # a band thinner than band_thin x arm is strode along (module doc)
    band_thin: float = 1.0 / 16.0     # ... in units of the set arm (the finest arm, min_arm_fraction)
    band_max_stride: float = 16.0     # the longest stride along a band, in set arms
    band_probe_every: int = 16        # straight set-arm steps between probes for a thin band
    wall_time_limit: float = math.inf   # s for the whole edge; past it the result is returned unclosed


@dataclass
class EdgeResult:
    centre: np.ndarray                     # (2,) the attractor (axis 1, axis 2)
    edge: np.ndarray                       # (n, 2) the edge points, clockwise, in the oracle's units
    scale: np.ndarray                      # (2,) the plane's scale (first edge distances)
    evaluations: int
    closed: bool
    stable_points: list[tuple[float, float]] = field(default_factory=list)
    unstable_points: list[tuple[float, float]] = field(default_factory=list)
    reverse_events: int = 0                # reverse protocol: steps searched again with a finer arm
    sweep_events: int = 0                  # ... of which the finest arm needed the full arm sweep
    backtrack_events: int = 0              # backtracking protocol: the path crossed itself
    recovery_events: int = 0               # a lost edge (no edge round the last point) recovered by stepping back
    cuts: list[tuple[list[float], list[float], float]] = field(default_factory=list)   # filament cuts: chord
    #                                        from, to (oracle units) and the arm (scaled units) that found it
    band_crossings: list[tuple[list[float], list[float]]] = field(default_factory=list)   # segments taken
    #                                        across the path (from, to; oracle units), break_backtrack_loops
    guided_events: int = 0                 # lost edges found next to the path already traced (follow_bands)
    loop_breaks: int = 0                   # steps met again after their backtracking (break_backtrack_loops)
    band_strides: int = 0                  # thin bands strode along (stride_bands)
    band_stations: int = 0                 # ... their stations (two edge points each)
    band_evaluations: int = 0              # ... the oracle calls of the strides (not of the probes)
    band_rejections: dict[str, int] = field(default_factory=dict)   # ... stations tried and not taken, by reason
    message: str = ""

    def area(self, max_axis1_offset: float | None = None) -> float:
        """Area inside the edge (units axis1 x axis2); optionally only where |axis 1 - centre| < max_axis1_offset."""
        return polygon_area(self.edge, self.centre, max_axis1_offset)

    def cut_area_bound(self) -> float:
        """Upper bound of the area the filament cuts put inside the edge (units axis1 x axis2): a half disc of
        each cut's arm; the filaments cut off (thinner than the finest sweep) are outside it."""
        return float(sum(0.5 * math.pi * arm ** 2 for _, _, arm in self.cuts) * np.prod(self.scale))

    def band_area_bound(self) -> float:
        """Upper bound of the area the band crossings can move (units axis1 x axis2). A segment taken across the
        path is one arm long and lies inside the band: the polygon's signed area differs from the band's true
        one only in the slivers between that chord and the crossed chords, each within the disc of one arm round
        the segment's start (bounded by pi arm^2 per crossing)."""
        total = 0.0
        for start, end in self.band_crossings:
            arm = math.hypot(*((np.asarray(end) - np.asarray(start)) / self.scale))
            total += math.pi * arm ** 2
        return float(total * np.prod(self.scale))

    def contains(self, points: np.ndarray) -> np.ndarray:
        return _closed_path(self.edge).contains_points(np.atleast_2d(points))

    def to_dict(self) -> dict:
        return {"centre": self.centre.tolist(), "edge": self.edge.tolist(), "scale": self.scale.tolist(),
                "evaluations": self.evaluations, "closed": self.closed, "reverse_events": self.reverse_events,
                "sweep_events": self.sweep_events, "backtrack_events": self.backtrack_events, "cuts": self.cuts,
                "band_crossings": self.band_crossings, "guided_events": self.guided_events,
                "loop_breaks": self.loop_breaks, "band_strides": self.band_strides,
                "band_stations": self.band_stations, "band_evaluations": self.band_evaluations,
                "band_rejections": self.band_rejections,
                "message": self.message, "stable_points": self.stable_points,
                "unstable_points": self.unstable_points}


def _closed_path(vertices: np.ndarray) -> MplPath:
    # a closed matplotlib Path ignores its last vertex (CLOSEPOLY): repeat the first one there
    v = np.asarray(vertices, dtype=float)
    return MplPath(np.vstack([v, v[:1]]), closed=True)


class _CountingOracle:
    """Wraps the oracle: counts evaluations, keeps the points tried, maps the scaled plane to the oracle's.

    The only place the tracer calls ``stable``: one point in, one bool out (a faster oracle drops in here)."""

    def __init__(self, stable: StableOracle, centre: np.ndarray, budget: int, wall_time_limit: float = math.inf):
        self.deadline = time.monotonic() + wall_time_limit
        self.wall_time_limit = wall_time_limit
        self.stable = stable
        self.centre = centre
        self.scale = np.ones(2)
        self.budget = budget
        self.n = 0
        self.stable_points: list[tuple[float, float]] = []
        self.unstable_points: list[tuple[float, float]] = []

    def __call__(self, u: np.ndarray) -> bool:
        if self.n >= self.budget:
            raise BasinSearchError(f"evaluation budget of {self.budget} spent")
        if time.monotonic() > self.deadline:
            raise BasinSearchError(f"wall-time limit of {self.wall_time_limit:g} s reached")
        p = self.centre + self.scale * np.asarray(u, dtype=float)
        self.n += 1
        ok = bool(self.stable(p))
        (self.stable_points if ok else self.unstable_points).append((float(p[0]), float(p[1])))
        return ok


def _segments_cross(a: np.ndarray, b: np.ndarray, c: np.ndarray, d: np.ndarray) -> bool:
    """Proper intersection of segments ab and cd (shared end points do not count)."""
    return _crosses_path(a, b, np.array([c, d], dtype=float))


def _crosses_path(a: np.ndarray, b: np.ndarray, path: np.ndarray) -> bool:
    """Whether segment ab properly crosses any segment of the polyline ``path`` ((n, 2); shared end points do not
    count), all segments at once (at 5000 points a Python loop over them took 27 ms a step, this 1.3 ms)."""
    if len(path) < 2:
        return False
    c, d = path[:-1], path[1:]

    def orient(p, q, r):
        return (q[..., 0] - p[..., 0]) * (r[..., 1] - p[..., 1]) - (q[..., 1] - p[..., 1]) * (r[..., 0] - p[..., 0])
    o1, o2, o3, o4 = orient(a, b, c), orient(a, b, d), orient(c, d, a), orient(c, d, b)
    return bool(np.any((o1 * o2 < 0) & (o3 * o4 < 0)))


def _wrap(angle: float) -> float:
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


def _direction(angle: float) -> np.ndarray:
    return np.array([math.cos(angle), math.sin(angle)])


def next_angle_guess(points: Sequence[np.ndarray], arm: float, previous_angle: float, max_points: int = 3) -> float:
    """The next-angle guess: the direction from the last edge point to the curve through the previous ones, one
    arm radius further.

    A straight line through two points; from three on, a circle arc: the path's curvature (its turn at a point
    over the mean of the two segments there) at the last ``max_points`` points, the smallest of them if they all
    turn the same way, else a straight line (a corner or a tongue's tip among them says nothing about the next
    turn). The thesis's polynomial "curve fit up to 20 points" was tried first: in arc length it extrapolates a
    circle worse the more points it fits (0.055 rad off with 20 points 0.08 apart on the unit circle), and its
    guesses after a tongue's corners were off by more than a radian. An unreasonable guess (turning > 90 degrees
    from ``previous_angle``, or not finite) falls back to ``previous_angle``.
    """
    pts = np.asarray(points[-(max_points + 2):], dtype=float)
    if len(pts) < 2:
        return previous_angle
    d = np.diff(pts, axis=0)
    # math's hypot (CPython's own, correctly rounded) and atan2 (the C library's), not numpy's: numpy picks
    # SIMD kernels by CPU, and a last-bit difference here changes a 1e-4 trace's path after ~1000 evaluations
    # (issue 14, tenth round: the recorded-verdict tests failed on an AVX2 machine)
    length = np.array([math.hypot(dx, dy) for dx, dy in d])
    if np.any(length <= 0):
        return previous_angle
    heading = np.array([math.atan2(dy, dx) for dx, dy in d])
    guess = float(heading[-1])
    if len(pts) >= 3:
        turn = (np.diff(heading) + math.pi) % (2.0 * math.pi) - math.pi
        kappa = turn / (0.5 * (length[:-1] + length[1:]))
        if np.all(kappa > 0) or np.all(kappa < 0):
            guess += float(kappa[np.argmin(np.abs(kappa))]) * 0.5 * (length[-1] + arm)
    if not math.isfinite(guess):
        return previous_angle
    return guess if abs(_wrap(guess - previous_angle)) < 0.5 * math.pi else previous_angle


def find_edge(stable: StableOracle, centre: Sequence[float], settings: EdgeSettings = EdgeSettings(),
              scale: Sequence[float] | None = None) -> EdgeResult:
    """Trace the edge of the (non-riddled) basin around ``centre`` clockwise (thesis 4.3.1, steps 1-2).

    ``stable`` takes a point (axis 1, axis 2) and says whether it reaches the attractor. ``scale``: the
    plane's units; by default the first edge distances along +axis 2 and +axis 1 (found by Algorithm 1).
    """
    c = np.asarray(centre, dtype=float)
    oracle = _CountingOracle(stable, c, settings.max_evaluations, settings.wall_time_limit)
    result = EdgeResult(c, np.zeros((0, 2)), np.ones(2), 0, False)
    try:
        _trace(oracle, settings, scale, result)
    except BasinSearchError as exc:
        result.message = str(exc)
    result.evaluations = oracle.n
    result.stable_points = oracle.stable_points
    result.unstable_points = oracle.unstable_points
    result.scale = oracle.scale.copy()
    return result


def _radial_edge(oracle: _CountingOracle, direction: np.ndarray, settings: EdgeSettings) -> float:
    # Algorithm 1 along a ray from the centre, to a relative error resolution x arm of the edge distance (in
    # the scaled plane the first edge point is then as accurate as the arm's: resolution x arm)
    def at(r: float) -> bool:
        return oracle(r * direction)
    tol = settings.resolution * settings.arm_radius
    bracket = binary_edge_search(at, settings.first_step, settings.first_step * tol, max_step=1e6,
                                 max_evaluations=80)
    if bracket is None:
        raise BasinSearchError(f"no basin edge along {direction.tolist()} from the centre")
    s, u = bracket.stable, bracket.unstable
    while 0.5 * abs(u - s) > tol * max(s, 0.5 * u):
        mid = 0.5 * (s + u)
        if at(mid):
            s = mid
        else:
            u = mid
    return 0.5 * (s + u)


def _sweep_clockwise(stable_at: Callable[[float], bool], previous: float, step: float,
                     tol: float, start: float | None = None, span: float | None = None) -> EdgeBracket | None:
    """The arm swept from previous + (pi - step) clockwise to previous - (pi - step) in ``step`` increments
    (or from ``start`` over ``span`` rad); the first unstable -> stable change (the outermost edge) is refined
    by bisection to ``tol``."""
    if start is None:
        start = previous + math.pi - step
    if span is None:
        span = 2.0 * (math.pi - step)
    n = int(math.floor(span / step + 1e-9)) + 1      # + 1e-9: a span of whole steps ends on its last step
    last_unstable = None
    count = 0
    for j in range(n):
        a = start - j * step
        count += 1
        if not stable_at(a):
            last_unstable = a
        elif last_unstable is not None:
            s, u = a, last_unstable
            while 0.5 * abs(u - s) > tol:
                mid = 0.5 * (s + u)
                count += 1
                if stable_at(mid):
                    s = mid
                else:
                    u = mid
            return EdgeBracket(s, u, count)
    return None


def _circle_crossings(points: list, centre: np.ndarray, radius: float, skip: int) -> list[float]:
    """Angles (about ``centre``) where the polyline ``points`` (less its last ``skip`` segments) crosses the
    circle of ``radius`` round ``centre``."""
    angles = []
    for i in range(len(points) - 1 - skip):
        a, d = points[i], points[i + 1] - points[i]
        f = a - centre
        # products written out, not numpy's dot (OpenBLAS picks its kernels, FMA or not, by CPU)
        (dx, dy), (fx, fy) = d.tolist(), f.tolist()
        qa, qb, qc = dx * dx + dy * dy, 2.0 * (fx * dx + fy * dy), fx * fx + fy * fy - radius * radius
        disc = qb * qb - 4.0 * qa * qc
        if qa == 0.0 or disc < 0.0:
            continue
        root = math.sqrt(disc)
        for t in ((-qb - root) / (2.0 * qa), (-qb + root) / (2.0 * qa)):
            if 0.0 <= t <= 1.0:
                q = f + t * d
                angles.append(math.atan2(q[1], q[0]))
    return angles


def _path_guided_search(stable_at: Callable[[float], bool], points: list, arm: float, previous: float,
                        settings: EdgeSettings, doublings: int = 10) -> EdgeBracket | None:
    """A lost edge looked for next to the path already traced (module doc, bands (ii)): the crossings of the
    path with the arm's circle ahead (within a right angle of ``previous``, nearest first), directions at
    resolution x 2^k on both sides of each, then Algorithm 1 counterclockwise from the first stable one."""
    p = points[-1]
    ahead = [a for a in _circle_crossings(points, p, arm, skip=2) if abs(_wrap(a - previous)) <= 0.5 * math.pi]
    tol = settings.resolution
    max_turn = math.radians(settings.max_turn_deg)
    for phi in sorted(ahead, key=lambda a: abs(_wrap(a - previous)))[:4]:
        for k in range(doublings):
            for side in (1.0, -1.0):
                alpha = phi + side * tol * 2.0 ** k
                if stable_at(alpha):
                    bracket = binary_edge_search(stable_at, tol, tol, start=alpha, start_is_stable=True,
                                                 max_step=max_turn, max_evaluations=200)
                    if bracket is not None and abs(_wrap(bracket.edge - previous)) <= max_turn:
                        return bracket
                    return None
    return None


def _cut_filament(oracle: _CountingOracle, points: list, arm_min: float, arm_max: float,
                  settings: EdgeSettings) -> tuple[int, float, EdgeBracket] | None:
    """A lost edge's filament cut at its base (module doc): (points to drop, arm, bracket of the next point's
    angle from the new last point), or None when no base on the path has an edge on its right."""
    step = math.pi / 32.0
    back = 0
    while back <= len(points) - 2:
        base = points[-1 - back]
        line = math.atan2(*(base - points[-2 - back])[::-1])
        arm = arm_min
        while arm <= arm_max * (1.0 + 1e-12):
            bracket = _sweep_clockwise(lambda a, r=arm, q=base: oracle(q + r * _direction(a)), line, step,
                                       settings.resolution, start=line - step, span=math.pi - 2.0 * step)
            if bracket is not None:
                return back, arm, bracket
            arm *= 2.0
        back = max(1, 2 * back)
    return None


def _enter_band(oracle: _CountingOracle, points: list, settings: EdgeSettings) -> BandStride | None:
    """A thin band at the last point (module doc, ``stride_bands``): the probe ``band_thin`` set arms inside the
    edge across the last segment is unstable, no side of the band traced so far lies there, and the band's other
    side is found on that line; then its stations (:func:`.band_stride.stride_band`). None: no thin band here."""
    arm0 = settings.arm_radius
    p = points[-1]
    heading = math.atan2(*(p - points[-2])[::-1])
    normal = right_normal(heading)                                   # into the basin (clockwise trace)
    thin = settings.band_thin * arm0
    tol = settings.resolution * arm0
    far = p + thin * normal
    if _crosses_path(p, far, np.asarray(points[:-1])) or oracle(far):
        return None
    width = side_offset(oracle, p, normal, 0.5 * thin, 0.25 * thin, tol, thin)
    if width is None or width < 8.0 * tol:
        return None
    # alone: no second band within half an arm on either side (POI 3 at b/l 16 %: layers 0.1 apart)
    if oracle(p - 0.5 * arm0 * normal) or oracle(p + (width + 0.5 * arm0) * normal):
        return None
    # the traced side's curvature over its last straight steps: the first stations' turn
    back = np.asarray(points[-settings.band_probe_every - 1:])
    headings = np.unwrap(np.arctan2(*np.diff(back, axis=0).T[::-1]))
    length = float(np.sum(np.hypot(*np.diff(back, axis=0).T)))
    curvature = float(headings[-1] - headings[0]) / (length - 0.5 * (math.hypot(*(back[1] - back[0]))
                                                                    + math.hypot(*(back[-1] - back[-2]))))
    return stride_band(oracle, p, p + width * normal, heading, thin=thin, tol=tol, first_stride=2.0 * arm0,
                       min_stride=arm0, max_stride=settings.band_max_stride * arm0,
                       crosses=lambda a, b: _crosses_path(a, b, np.asarray(points)), curvature=curvature,
                       isolation=0.5 * arm0)


def _splice_index(p: np.ndarray, heading: float, inner: list, arm: float) -> int | None:
    """Where the trace, walking back along a strode band's other side (``inner``, stations in the stride's
    order), takes over its stations: the last station at least half an arm ahead of ``p``, once ``p`` walks
    against the stride (more than 120 degrees from it) within half an arm of that side's chords (the stations
    checked that no second band lies that close). None: not yet."""
    direction = np.array([math.cos(heading), math.sin(heading)])
    for i in range(len(inner) - 2, -1, -1):
        a, b = inner[i], inner[i + 1]
        d = b - a
        length = math.hypot(*d)
        if length == 0.0:
            continue
        u = d / length
        t = min(1.0, max(0.0, float((p - a) @ u) / length))
        if math.hypot(*(p - a - t * d)) > 0.5 * arm or float(direction @ u) > -0.5:
            continue
        for j in range(i + 1, -1, -1):
            if float((p - inner[j]) @ u) >= 0.5 * arm:
                return j
        return None
    return None


def _append_points(points: list, new: Sequence[np.ndarray]) -> float:
    """Append ``new`` to ``points``; returns the clockwise winding about the centre they add."""
    winding = 0.0
    for q in new:
        winding += _wrap(math.atan2(points[-1][1], points[-1][0]) - math.atan2(q[1], q[0]))
        points.append(q)
    return winding


def _drop_points(points: list, count: int) -> float:
    """Pop ``count`` points; returns the clockwise winding about the centre they had added."""
    winding = 0.0
    for _ in range(count):
        q = points.pop()
        winding += _wrap(math.atan2(points[-1][1], points[-1][0]) - math.atan2(q[1], q[0]))
    return winding


def _trace(oracle: _CountingOracle, settings: EdgeSettings, scale: Sequence[float] | None,
           result: EdgeResult) -> None:
    points: list[np.ndarray] = []
    try:
        _trace_points(oracle, settings, scale, result, points)
    finally:
        if points:
            result.edge = oracle.centre + oracle.scale * np.array(points)
            # a cut or band crossing whose point a later backtracking or recovery dropped is not part of the edge
            def kept(point: list[float]) -> bool:
                return bool(np.any(np.all(np.isclose(result.edge, point, rtol=0.0, atol=1e-15), axis=1)))
            result.cuts = [c for c in result.cuts if kept(c[1])]
            result.band_crossings = [c for c in result.band_crossings if kept(c[1])]


def _arm_search(oracle: _CountingOracle, p: np.ndarray, arm: float, guess: float, previous: float,
                first_step: float, settings: EdgeSettings) -> EdgeBracket | None:
    """Step 2's binary search in the arm angle (Algorithm 1 in angle) from ``guess``: an unstable guess turns the
    arm clockwise (towards the basin), a stable one counterclockwise, the offset doubling from ``first_step``
    until the kind changes, then bisection to +-resolution rad. None: no edge within ``max_turn`` of the
    previous line."""
    max_turn = math.radians(settings.max_turn_deg)

    def stable_at(angle: float) -> bool:
        return oracle(p + arm * _direction(angle))
    guess_stable = stable_at(guess)
    bracket = binary_edge_search(stable_at, first_step if guess_stable else -first_step, settings.resolution,
                                 start=guess, start_is_stable=guess_stable,
                                 max_step=max_turn + abs(_wrap(guess - previous)), max_evaluations=200)
    if bracket is None or abs(_wrap(bracket.edge - previous)) > max_turn:
        return None
    return bracket


def _trace_points(oracle: _CountingOracle, settings: EdgeSettings, scale: Sequence[float] | None,
                  result: EdgeResult, points: list) -> None:
    if not oracle(np.zeros(2)):
        raise BasinSearchError("the centre (the attractor's own state) is not stable: no basin to trace")
    up = np.array([0.0, 1.0])
    if scale is None:
        oracle.scale = np.ones(2)
        r2 = _radial_edge(oracle, up, settings)
        r1 = _radial_edge(oracle, np.array([1.0, 0.0]), settings)
        oracle.scale = np.array([r1, r2])
        first = np.array([0.0, 1.0])          # the +axis 2 edge point, in the scaled plane
    else:
        oracle.scale = np.asarray(scale, dtype=float)
        first = _radial_edge(oracle, up, settings) * up
    points.append(first)
    arm0 = settings.arm_radius
    arm = arm0
    arm_min = arm0 * settings.min_arm_fraction
    sharp = math.radians(settings.sharp_turn_deg)
    coarsest_step = math.pi / 16.0
    step0 = coarsest_step                            # Algorithm 1's first angular offset, adapted below
    previous = 0.0                                   # clockwise along the top of the basin: towards +axis 1
    winding = 0.0                                    # clockwise angle swept about the centre
    backtrack_level = 0
    since_backtrack = 0                              # steps since the last backtracking
    lost_in_a_row = 0                                # lost-edge recoveries since the last 8 clean steps
    clean = 0                                        # steps since the last reverse/backtracking event or growth
    crossed: set[tuple[float, float, float, float]] = set()   # (point, new point) of every backtracked step
    straight = 0                                     # set-arm steps in a row turning less than a degree
    since_probe = 0                                  # steps since the last probe for a thin band
    probe_gap = settings.band_probe_every            # ... doubling (up to 8x) after each probe that found none
    pending: list[tuple[int, list]] = []             # strode bands whose other side the trace has not reached:
    #                                                  (len(points) at the stride's start, the side's stations)
    while len(points) < settings.max_points:
        while pending and len(points) <= pending[-1][0]:
            pending.pop()                            # a backtracking or recovery dropped the stride's start
        if pending and len(points) < pending[-1][0] + len(pending[-1][1]) - 1:
            # ... or some of its stations: only the other sides of those kept wait (the rest is traced again)
            start, inner = pending[-1]
            pending[-1] = (start, inner[:len(points) - start + 1])
        p = points[-1]
        if pending:
            j = _splice_index(p, previous, pending[-1][1], arm0)
            if j is not None:
                # back along a strode band's other side: its stations are the edge from here
                winding += _append_points(points, pending.pop()[1][j::-1])
                previous = math.atan2(*(points[-1] - points[-2])[::-1])
                arm, step0, clean, straight = arm0, coarsest_step, 0, 0
                continue
        if (settings.stride_bands and arm == arm0 and straight >= settings.band_probe_every
                and since_probe >= probe_gap):
            since_probe = 0
            band = _enter_band(oracle, points, settings)
            probe_gap = (settings.band_probe_every if band is not None and len(band)
                         else min(8 * settings.band_probe_every, 2 * probe_gap))
            if band is not None and len(band):
                start = len(points)
                winding += _append_points(points, band.outer)
                if band.ended == "tip" and band.widths[-1] < arm_min * math.pi / 32.0:
                    # the band ends (or turns away) within a stride and is there thinner than the finest arm's
                    # sweep can see (its pi/32 steps): the arm would lose it and cut it anyway. Its end is cut
                    # across at the last station, a filament cut (its chord the band's width: the half disc of
                    # that width bounds what it adds; the sliver beyond is left out, as the filament cut leaves it)
                    result.cuts.append(((oracle.centre + oracle.scale * band.outer[-1]).tolist(),
                                        (oracle.centre + oracle.scale * band.inner[-1]).tolist(),
                                        band.widths[-1]))
                    winding += _append_points(points, band.inner[::-1])
                else:
                    pending.append((start, band.inner))
                result.band_strides += 1
                result.band_stations += len(band)
                result.band_evaluations += band.evaluations
                for reason, count in band.rejected.items():
                    result.band_rejections[reason] = result.band_rejections.get(reason, 0) + count
                previous = math.atan2(*(points[-1] - points[-2])[::-1])
                step0, clean, straight = coarsest_step, 0, 0
                continue
        pending_cut = 0.0                            # the arm of a filament cut taken this step
        guess = next_angle_guess(points, arm, previous, settings.fit_points)
        bracket = _arm_search(oracle, p, arm, guess, previous, step0, settings)
        if bracket is None or abs(_wrap(bracket.edge - previous)) > sharp:
            # reverse protocol: no edge within the obtuse angle, or one turning beyond it (a tip, a notch's
            # bottom, or a jump across a tongue narrower than the arm, fig. 4.7): the same step again with half
            # the arm, down to the finest arm; there the turn is taken, and a lost edge is found by sweeping
            # the arm clockwise from the outside (the outermost edge first)
            if arm > arm_min:
                result.reverse_events += 1
                arm = max(arm_min, 0.5 * arm)
                step0 = coarsest_step
                clean = 0
                continue
            if bracket is None and settings.follow_bands and len(points) > 3:
                bracket = _path_guided_search(lambda a, r=arm: oracle(p + r * _direction(a)), points, arm,
                                              previous, settings)
                result.guided_events += bracket is not None
            if bracket is None:
                result.sweep_events += 1
                # no edge on the finest arm's circle: the band or tip here is narrower than the circle's pi/32
                # steps or lies inside it (issue 14: 2 of 7 stance-leg basins at 1e-4 were lost so); the sweep
                # again with 1/2 and 1/4 of that arm before giving up, the step taken at the arm that found it
                for _ in range(3):
                    bracket = _sweep_clockwise(lambda a, r=arm: oracle(p + r * _direction(a)), previous,
                                               math.pi / 32.0, settings.resolution)
                    if bracket is not None:
                        break
                    arm *= 0.5
                if bracket is None:
                    # the last point is on a sliver narrower than the sweep's steps (or is one): step back over
                    # it (2^(k-1) points at the k-th recovery in a row) and go on with the finest arm
                    if len(points) > 2 and result.recovery_events < settings.max_recoveries:
                        lost_in_a_row += 1
                        result.recovery_events += 1
                        winding -= _drop_points(points, min(len(points) - 2, 2 ** (lost_in_a_row - 1)))
                        arm = arm_min
                        previous = math.atan2(*(points[-1] - points[-2])[::-1])
                        step0 = coarsest_step
                        clean = since_backtrack = 0
                        continue
                    cut = (_cut_filament(oracle, points, arm_min, arm0, settings)
                           if settings.cut_filaments and len(points) > 2 else None)
                    if cut is None:
                        raise BasinSearchError(f"edge lost at point {len(points)}: no edge in any direction "
                                               f"at arm radius {2.0 * arm:.3g} and above")
                    back, arm, bracket = cut
                    winding -= _drop_points(points, back)
                    p = points[-1]
                    pending_cut = arm
                    clean = since_backtrack = 0
        angle = bracket.edge
        # the next search starts with an offset matched to how far this guess was off (Algorithm 1 doubles it
        # back when that was too optimistic): few evaluations where the edge is smooth
        step0 = (coarsest_step if pending_cut else
                 min(coarsest_step, max(2.0 * settings.resolution, 2.0 * abs(_wrap(angle - guess)))))
        new = p + arm * _direction(angle)
        if pending_cut:             # kept only if its point survives (see _trace)
            result.cuts.append(((oracle.centre + oracle.scale * p).tolist(),
                                (oracle.centre + oracle.scale * new).tolist(), pending_cut))
        # closing: the path has gone round the centre and reaches the first point again
        step_winding = _wrap(math.atan2(p[1], p[0]) - math.atan2(new[1], new[0]))
        if not pending and winding + step_winding > 1.5 * math.pi and (
                math.hypot(*(new - first)) <= 1.5 * arm
                or (len(points) > 2 and _segments_cross(p, new, points[0], points[1]))):
            points.append(new)
            result.closed = True
            break
        # backtracking protocol: the new segment crosses the path traced so far
        crosses = _crosses_path(p, new, np.asarray(points[:-1]))
        step_key = (float(p[0]), float(p[1]), float(new[0]), float(new[1]))
        repeated = crosses and settings.break_backtrack_loops and step_key in crossed
        result.loop_breaks += repeated
        if repeated and arm > arm_min:
            # the same step crossed again after its backtracking (the arm had grown back on the way): the step
            # again from the same point with half the arm, not the same drops once more
            arm = max(arm_min, 0.5 * arm)
            step0 = coarsest_step
            clean = since_backtrack = 0
            continue
        if repeated:
            # ... and so at the finest arm: a band thinner than the chords' sag (module doc), the step taken
            # (kept only if its point survives, like a cut: see _trace)
            result.band_crossings.append(((oracle.centre + oracle.scale * p).tolist(),
                                          (oracle.centre + oracle.scale * new).tolist()))
        elif crosses:
            crossed.add(step_key)
            result.backtrack_events += 1
            backtrack_level += 1
            winding -= _drop_points(points, min(len(points) - 1, 2 ** backtrack_level))
            arm = max(arm_min, arm * 0.5 ** backtrack_level)
            previous = (math.atan2(*(points[-1] - points[-2])[::-1]) if len(points) > 1 else 0.0)
            step0 = coarsest_step
            clean = since_backtrack = 0
            continue
        winding += step_winding
        points.append(new)
        straight = straight + 1 if arm == arm0 and abs(_wrap(angle - previous)) < math.radians(1.0) else 0
        since_probe += 1
        previous = angle
        clean += 1
        since_backtrack += 1
        if clean >= 2 and arm < arm0:          # the edge is followed again: coarser steps back
            arm = min(arm0, arm * 2.0)
            clean = 0
        if since_backtrack >= 8:
            backtrack_level = 0
            lost_in_a_row = 0
    else:
        raise BasinSearchError(f"{settings.max_points} edge points without closing the edge")
    result.message = "closed"


# ---------------------------------------------------------------------------------------------------------
# grid search and areas

@dataclass
class GridResult:
    axis1: np.ndarray            # (n1,) grid values
    axis2: np.ndarray            # (n2,)
    stable: np.ndarray           # (n2, n1) bool
    evaluations: int

    def points(self) -> np.ndarray:
        g1, g2 = np.meshgrid(self.axis1, self.axis2)
        return np.column_stack([g1.ravel(), g2.ravel()])

    def to_dict(self) -> dict:
        return {"axis1": self.axis1.tolist(), "axis2": self.axis2.tolist(),
                "stable": self.stable.astype(int).tolist(), "evaluations": self.evaluations}


def grid_search(stable: StableOracle, axis1: Sequence[float], axis2: Sequence[float],
                progress: Callable[[int, int], None] | None = None) -> GridResult:
    """The simple grid search of 4.3.1: every (axis 1, axis 2) combination tested."""
    a1, a2 = np.asarray(axis1, dtype=float), np.asarray(axis2, dtype=float)
    out = np.zeros((a2.size, a1.size), dtype=bool)
    total = out.size
    for j, v2 in enumerate(a2):
        for i, v1 in enumerate(a1):
            out[j, i] = bool(stable(np.array([v1, v2])))
        if progress is not None:
            progress((j + 1) * a1.size, total)
    return GridResult(a1, a2, out, total)


def grid_agreement(edge: EdgeResult, grid: GridResult) -> float:
    """Fraction of grid points on which the edge polygon (inside = stable) and the grid search agree."""
    inside = edge.contains(grid.points()).reshape(grid.stable.shape)
    return float(np.mean(inside == grid.stable))


def polygon_area(edge: np.ndarray, centre: Sequence[float] | None = None,
                 max_axis1_offset: float | None = None) -> float:
    """Area of a closed polygon (shoelace); optionally clipped to |axis 1 - centre[0]| < max_axis1_offset
    (5.5.2 counts only the part of the BoA with an angular offset below pi/2)."""
    pts = np.asarray(edge, dtype=float)
    if len(pts) < 3:
        return 0.0
    if max_axis1_offset is not None:
        c1 = float(centre[0]) if centre is not None else 0.0
        big = 1e12
        box = Bbox([[c1 - max_axis1_offset, -big], [c1 + max_axis1_offset, big]])
        clipped = _closed_path(pts).clip_to_bbox(box, inside=True)
        pts = clipped.vertices
        if len(pts) < 3:
            return 0.0
    x, y = pts[:, 0], pts[:, 1]
    return float(0.5 * abs(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))))


# ---------------------------------------------------------------------------------------------------------
# the test curve (4.20)-(4.22)

def test_curve(c: float = 0.77, d: float = 15.0, n: int = 20001) -> np.ndarray:
    """The thesis's test curve (4.20)-(4.22), 0 <= phi <= 2 pi, as an (n, 2) polyline.

    Read from the OCR as x = -cos(phi + c), y = -sin(phi) sin(phi/2) (d + sgn(sin phi) sin^5(phi/2) (d - 1)):
    a closed, simple curve round the origin with an acute tip and a corner, as the text says it was made.
    """
    phi = np.linspace(0.0, 2.0 * math.pi, n)
    s = np.sin(0.5 * phi)
    x = -np.cos(phi + c)
    y = -np.sin(phi) * s * (d + np.sign(np.sin(phi)) * s ** 5 * (d - 1.0))
    return np.column_stack([x, y])


class InsideCurve:
    """A ``stable(point)`` oracle: inside a closed polyline (the model-free validation of the algorithm)."""

    def __init__(self, curve: np.ndarray):
        self.path = _closed_path(curve)

    def __call__(self, point: np.ndarray) -> bool:
        return bool(self.path.contains_point(tuple(point)))


class TongueCurve:
    """A test basin with tongues: x = -cos(phi + c) r(phi), y = sin(phi) r(phi), 0 <= phi <= 2 pi, round the origin.

    r = 1 + the tongues: ``(phi_k, width_k, sign_k)``, an outward spike (sign +1) or an inward notch (-1) of
    depth ``depth`` with the flat-topped profile exp(-ln 2 (2 d / w)^4), so ``width_k`` is its width at half depth
    (measured across the tongue in the x, y plane). The curve is the image of a star-shaped curve (r > 0) under
    the shear x = u cos c + v sin c, y = v, hence closed and simple for |c| < pi/2; the oracle is exact and cheap:
    inside <=> the sheared point's radius is below r(phi).
    """

    def __init__(self, c: float, tongues: Sequence[tuple[float, float, int]], depth: float = 0.3):
        if not abs(c) < 0.5 * math.pi or not 0.0 < depth < 1.0:
            raise ValueError(f"need |c| < pi/2 and 0 < depth < 1, got c={c}, depth={depth}")
        self.c, self.depth = float(c), float(depth)
        self.shear = np.array([[math.cos(c), math.sin(c)], [0.0, 1.0]])
        self.unshear = np.linalg.inv(self.shear)
        self.phi_k = np.array([float(t[0]) for t in tongues])
        self.width_k = np.array([float(t[1]) for t in tongues])
        self.sign_k = np.array([float(np.sign(t[2])) for t in tongues])
        # a tongue along direction e (star plane) is stretched |S e| long and det S / |S e| wide by the shear; its
        # angular width at the half-depth radius follows
        e = np.column_stack([-np.cos(self.phi_k), np.sin(self.phi_k)])
        stretch = np.hypot(*(e @ self.shear.T).T) if len(e) else np.zeros(0)
        self._angular_width = self.width_k * stretch / math.cos(c) / (1.0 + 0.5 * self.sign_k * depth)

    @classmethod
    def spikes_and_notches(cls, arm: float, c: float) -> "TongueCurve":
        """The tests' curve: 4 spikes on the upper half and 4 notches on the lower, alternately ``arm`` and
        ``arm / 2`` wide (tongues 0, 2, 4, 6 are the ``arm``-wide ones), depth 0.3."""
        spikes = [(0.45, arm, 1), (1.15, arm / 2, 1), (1.9, arm, 1), (2.6, arm / 2, 1)]
        notches = [(3.5, arm, -1), (4.2, arm / 2, -1), (4.95, arm, -1), (5.7, arm / 2, -1)]
        return cls(c, spikes + notches)

    def radius(self, phi: np.ndarray | float) -> np.ndarray:
        phi = np.asarray(phi, dtype=float)
        flat = phi.reshape(-1)
        if flat.size <= 64:        # the oracle's single points: all tongues at once
            d = (flat[:, None] - self.phi_k + math.pi) % (2.0 * math.pi) - math.pi
            bumps = self.sign_k * self.depth * np.exp(-math.log(2.0) * (2.0 * d / self._angular_width) ** 4)
            return (1.0 + bumps.sum(axis=1)).reshape(phi.shape)
        r = np.ones_like(flat)
        order = np.argsort(flat, kind="stable")
        sorted_phi = flat[order]
        for phi_k, w, sign in zip(self.phi_k, self._angular_width, self.sign_k):
            # only the points within 2 widths (the profile is < 1e-77 beyond), wrapped
            idx = np.concatenate([order[np.searchsorted(sorted_phi, centre - 2 * w):
                                        np.searchsorted(sorted_phi, centre + 2 * w)]
                                  for centre in (phi_k - 2 * math.pi, phi_k, phi_k + 2 * math.pi)])
            d = (flat[idx] - phi_k + math.pi) % (2.0 * math.pi) - math.pi
            r[idx] += sign * self.depth * np.exp(-math.log(2.0) * (2.0 * d / w) ** 4)
        return r.reshape(phi.shape)

    def points(self, phi: np.ndarray) -> np.ndarray:
        r = self.radius(phi)
        return np.column_stack([-np.cos(phi) * r, np.sin(phi) * r]) @ self.shear.T

    def __call__(self, point: np.ndarray) -> bool:
        u, v = self.unshear @ np.asarray(point, dtype=float)
        return bool(math.hypot(u, v) < self.radius(math.atan2(v, -u)))

    def curve(self, n: int = 100001) -> np.ndarray:
        """The curve as an (n, 2) polyline of nearly equal segments (dense in the tongues too)."""
        phi = np.linspace(0.0, 2.0 * math.pi, 10 * n)
        pts = self.points(phi)
        s = np.concatenate(([0.0], np.cumsum(np.hypot(*np.diff(pts, axis=0).T))))
        return self.points(np.interp(np.linspace(0.0, s[-1], n), s, phi))

    def tongue_points(self, k: int, n: int = 1001) -> np.ndarray:
        """Points of tongue k's curve where it is off the base curve by more than 2 % of its depth."""
        w = self._angular_width[k]
        phi = self.phi_k[k] + np.linspace(-w, w, n)
        r = self.radius(phi)
        return self.points(phi[np.abs(r - 1.0) > 0.02 * self.depth])


def curve_distance(points: np.ndarray, curve: np.ndarray) -> np.ndarray:
    """Distance of each point to a densely sampled curve (a polyline, same units): to the segments next to the
    nearest vertex."""
    from scipy.spatial import cKDTree
    curve = np.asarray(curve, dtype=float)
    q = np.atleast_2d(points)
    _, i = cKDTree(curve).query(q)
    best = np.full(len(q), np.inf)
    for j in (i - 1, i):
        a = curve[np.clip(j, 0, len(curve) - 1)]
        b = curve[np.clip(j + 1, 0, len(curve) - 1)]
        ab = b - a
        t = np.clip(np.einsum("ij,ij->i", q - a, ab) / np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-300), 0.0, 1.0)
        best = np.minimum(best, np.hypot(*(q - a - t[:, None] * ab).T))
    return best


def trace_gap(points: np.ndarray, edge: np.ndarray) -> float:
    """The largest distance of ``points`` (e.g. a true curve) to the closed polygon ``edge``: how far the
    trace cuts across the part of the curve farthest from it (a skipped tongue shows as a gap ~ its length)."""
    q = np.atleast_2d(np.asarray(points, dtype=float))
    a = np.asarray(edge, dtype=float)
    ab = np.roll(a, -1, axis=0) - a
    length2 = np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-300)
    gap = 0.0
    for k in range(0, len(q), 256):
        d = q[k:k + 256, None, :] - a
        t = np.clip(np.einsum("kij,ij->ki", d, ab) / length2, 0.0, 1.0)
        gap = max(gap, float(np.sqrt(((d - t[..., None] * ab) ** 2).sum(axis=2)).min(axis=1).max()))
    return gap


class ThinBand:
    """A test basin with a band much thinner than the arm (issue 14, twelfth round): the unit disc and a band
    along a clockwise circular arc of radius ``bend_radius`` from (``start``, 0), heading +axis 1 (inside the
    disc), ``length`` long and ending square. Its width at arc length s is ``width x (1 + wobble sin(2 pi s /
    period)) + flare x exp(-s / decay)``: like the stance-leg bands of the walker at b/l 16 %, it narrows from
    the core (where the arm follows it in) to a sliver thinner than the finest arm. The oracle is exact;
    :meth:`area` integrates the union's area in polar coordinates about the bend's centre."""

    def __init__(self, width: float = 0.004, length: float = 25.0, bend_radius: float = 30.0, start: float = 0.5,
                 wobble: float = 0.5, period: float = 10.0, flare: float = 1.0, decay: float = 1.5):
        self.width, self.length, self.bend_radius = float(width), float(length), float(bend_radius)
        self.start, self.wobble, self.period = float(start), float(wobble), float(period)
        self.flare, self.decay = float(flare), float(decay)
        self.bend_centre = np.array([self.start, -self.bend_radius])

    def band_width(self, s: np.ndarray | float) -> np.ndarray:
        s = np.asarray(s, dtype=float)
        return (self.width * (1.0 + self.wobble * np.sin(2.0 * math.pi * s / self.period))
                + self.flare * np.exp(-s / self.decay))

    def _arc(self, point: np.ndarray) -> tuple[float, float]:
        """(arc length s along the band, distance from the bend centre) of a point."""
        dx, dy = (np.asarray(point, dtype=float) - self.bend_centre).tolist()
        return self.bend_radius * (0.5 * math.pi - math.atan2(dy, dx)), math.hypot(dx, dy)

    def __call__(self, point: np.ndarray) -> bool:
        if math.hypot(*point) < 1.0:
            return True
        s, r = self._arc(point)
        return bool(0.0 <= s <= self.length and abs(r - self.bend_radius) < 0.5 * float(self.band_width(s)))

    def area(self, n: int = 400001) -> float:
        """The union's area: the disc's plus, along the band, the radial interval about the bend centre less the
        part inside the disc (trapezoidal in the angle, n points)."""
        s = np.linspace(0.0, self.length, n)
        phi = 0.5 * math.pi - s / self.bend_radius
        half = 0.5 * self.band_width(s)
        lo, hi = self.bend_radius - half, self.bend_radius + half
        cu = self.bend_centre[0] * np.cos(phi) + self.bend_centre[1] * np.sin(phi)
        disc = cu ** 2 - (self.bend_centre @ self.bend_centre - 1.0)
        root = np.sqrt(np.maximum(disc, 0.0))
        r_in, r_out = np.where(disc > 0, -cu - root, 0.0), np.where(disc > 0, -cu + root, 0.0)
        o_lo, o_hi = np.maximum(lo, r_in), np.minimum(hi, r_out)
        overlap = np.where(o_hi > o_lo, 0.5 * (o_hi ** 2 - o_lo ** 2), 0.0)
        f = 0.5 * (hi ** 2 - lo ** 2) - overlap
        return float(math.pi + np.sum(0.5 * (f[1:] + f[:-1]) * np.abs(np.diff(phi))))

    def edge_distance(self, points: np.ndarray) -> np.ndarray:
        """Distance of edge points from the nearest of the disc's edge and the band's sides (a lower bound of
        the distance to the union's edge; exact away from where they meet)."""
        out = []
        for q in np.atleast_2d(points):
            d = abs(math.hypot(*q) - 1.0)
            s, r = self._arc(q)
            half = 0.5 * float(self.band_width(min(max(s, 0.0), self.length)))
            if 0.0 <= s <= self.length:
                d = min(d, abs(abs(r - self.bend_radius) - half))
            if abs(r - self.bend_radius) <= half:          # the square end
                d = min(d, abs(s - self.length))
            out.append(d)
        return np.array(out)
