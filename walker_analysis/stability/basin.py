"""The BoA edge algorithm of thesis 4.3.1, a grid search to check it, and the basin's area (5.5.2).

Everything here is a pure function of a ``stable(point) -> bool`` oracle on a plane (axis 1, axis 2) with
the attractor at ``centre``: nothing is model-specific, so the test curve (4.21)-(4.22) checks it exactly.
The walker's oracle (a leg-angle / leg-velocity offset on a Poincare section) is in :mod:`.poi`.

How the text of 4.3.1 was read (see docs/stability_basins.md):

* Algorithm 1 (binary search for an edge point): from a known stable point, the offset doubles while the
  guesses are stable and halves while they are unstable; once a stable and an unstable guess bracket the
  edge, the next guess is half way between the closest stable and unstable ones, until the step is below
  ``step_min``. :func:`binary_edge_search` implements it for any 1-D parameter.
* Step 1: the first edge point along the positive direction of axis 2 from the centre.
* Step 2: a search arm of set radius from the last edge point; its angle is found by the same binary
  search, rotating clockwise after an unstable point and counterclockwise after a stable one, so the edge
  is traced clockwise with the basin on the right of the path.
* Reverse protocol: if no edge is found while the arm stays within an obtuse angle (``max_turn``) of the
  previous line, search again with a finer resolution (half the arm radius, repeatedly), so that a sharp
  part of the basin is not skipped (figure 4.7). The radius grows back once the edge is followed again.
* Backtracking protocol: if a new segment crosses the path already traced, drop the last points and halve
  the arm radius; every further crossing in a row drops more points and halves again.
* Next-angle guess: a curve through the last 2..20 edge points (a straight line with two points, then a
  quadratic, then cubic in arc length) extrapolated by one arm radius; if its direction turns more than 90 degrees
  from the previous line it is not a reasonable guess and the previous line's angle is used.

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
    resolution: float = 1e-2          # relative angular error of the arm search (the thesis's 1e-2, 1e-4)
    arm_radius: float = 0.1           # search arm radius, in units of the first edge distances
    first_step: float = 0.1           # Algorithm 1's first offset for step 1, in units of `scale`
    max_turn_deg: float = 135.0       # "an obtuse angle": the widest turn from the previous line searched
    min_arm_fraction: float = 1.0 / 64.0   # finest arm radius of the backtracking protocol
    reverse_levels: int = 3           # reverse protocol: sweeps at pi/32, pi/64, ... with arm, arm/2, ...
    fit_points: int = 20              # at most this many previous points in the next-angle curve fit
    max_evaluations: int = 20000
    max_points: int = 5000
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
    reverse_events: int = 0
    backtrack_events: int = 0
    message: str = ""

    def area(self, max_axis1_offset: float | None = None) -> float:
        """Area inside the edge (units axis1 x axis2); optionally only where |axis 1 - centre| < max_axis1_offset."""
        return polygon_area(self.edge, self.centre, max_axis1_offset)

    def contains(self, points: np.ndarray) -> np.ndarray:
        return _closed_path(self.edge).contains_points(np.atleast_2d(points))

    def to_dict(self) -> dict:
        return {"centre": self.centre.tolist(), "edge": self.edge.tolist(), "scale": self.scale.tolist(),
                "evaluations": self.evaluations, "closed": self.closed, "reverse_events": self.reverse_events,
                "backtrack_events": self.backtrack_events, "message": self.message,
                "stable_points": self.stable_points, "unstable_points": self.unstable_points}


def _closed_path(vertices: np.ndarray) -> MplPath:
    # a closed matplotlib Path ignores its last vertex (CLOSEPOLY): repeat the first one there
    v = np.asarray(vertices, dtype=float)
    return MplPath(np.vstack([v, v[:1]]), closed=True)


class _CountingOracle:
    """Wraps the oracle: counts evaluations, keeps the points tried, maps the scaled plane to the oracle's."""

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
    def orient(p, q, r):
        return (q[0] - p[0]) * (r[1] - p[1]) - (q[1] - p[1]) * (r[0] - p[0])
    o1, o2, o3, o4 = orient(a, b, c), orient(a, b, d), orient(c, d, a), orient(c, d, b)
    return (o1 * o2 < 0) and (o3 * o4 < 0)


def _wrap(angle: float) -> float:
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


def next_angle_guess(points: Sequence[np.ndarray], arm: float, previous_angle: float, max_points: int = 20) -> float:
    """The thesis's next-angle guess: extrapolate a curve fit of the last 2..``max_points`` edge points.

    A straight line through two points, then a quadratic, a cubic in arc length from four on; the guess is the direction
    from the last point to the curve one arm radius further. An unreasonable guess (turning > 90 degrees
    from ``previous_angle``, or not finite) falls back to ``previous_angle``.
    """
    pts = np.asarray(points[-max_points:], dtype=float)
    if len(pts) < 2:
        return previous_angle
    s = np.concatenate(([0.0], np.cumsum(np.hypot(*np.diff(pts, axis=0).T))))
    if s[-1] <= 0:
        return previous_angle
    degree = min(3, len(pts) - 1)
    try:
        fx = np.polynomial.Polynomial.fit(s, pts[:, 0], degree)
        fy = np.polynomial.Polynomial.fit(s, pts[:, 1], degree)
    except (np.linalg.LinAlgError, ValueError):
        return previous_angle
    target = np.array([fx(s[-1] + arm), fy(s[-1] + arm)])
    step = target - pts[-1]
    if not np.all(np.isfinite(step)) or np.hypot(*step) == 0:
        return previous_angle
    guess = math.atan2(step[1], step[0])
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
    # Algorithm 1 along a ray from the centre, to a relative error `resolution` of the edge distance
    def at(r: float) -> bool:
        return oracle(r * direction)
    bracket = binary_edge_search(at, settings.first_step, settings.first_step * settings.resolution, max_step=1e6,
                                 max_evaluations=60)
    if bracket is None:
        raise BasinSearchError(f"no basin edge along {direction.tolist()} from the centre")
    s, u = bracket.stable, bracket.unstable
    while 0.5 * abs(u - s) > settings.resolution * max(s, 0.5 * u):
        mid = 0.5 * (s + u)
        if at(mid):
            s = mid
        else:
            u = mid
    return 0.5 * (s + u)


def _sweep_clockwise(stable_at: Callable[[float], bool], previous: float, step: float,
                     tol: float) -> EdgeBracket | None:
    """The reverse protocol's sweep: from previous + (pi - step) clockwise to previous - (pi - step) in
    ``step`` increments; the first unstable -> stable change is refined by bisection to ``tol``."""
    n = int(math.floor(2.0 * (math.pi - step) / step)) + 1
    last_unstable = None
    count = 0
    for j in range(n):
        a = previous + math.pi - step - j * step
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


def _trace(oracle: _CountingOracle, settings: EdgeSettings, scale: Sequence[float] | None,
           result: EdgeResult) -> None:
    points: list[np.ndarray] = []
    try:
        _trace_points(oracle, settings, scale, result, points)
    finally:
        if points:
            result.edge = oracle.centre + oracle.scale * np.array(points)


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
    tol = settings.resolution * 2.0 * math.pi      # relative angular error -> radians
    max_turn = math.radians(settings.max_turn_deg)
    previous = 0.0                                   # clockwise along the top of the basin: towards +axis 1
    winding = 0.0                                    # clockwise angle swept about the centre
    backtrack_level = 0
    good_since_trouble = 0
    while len(points) < settings.max_points:
        p = points[-1]
        guess = next_angle_guess(points, arm, previous, settings.fit_points)

        def stable_at(angle: float, p=p, arm=arm) -> bool:
            return oracle(p + arm * np.array([math.cos(angle), math.sin(angle)]))

        # the binary search in angle: unstable -> turn clockwise (towards the basin), stable -> counterclockwise
        guess_stable = stable_at(guess)
        bracket = binary_edge_search(stable_at, (1.0 if guess_stable else -1.0) * math.pi / 16.0, 0.5 * tol,
                                     start=guess, start_is_stable=guess_stable,
                                     max_step=max_turn + abs(_wrap(guess - previous)),
                                     max_evaluations=200)
        if bracket is not None and abs(_wrap(bracket.edge - previous)) > max_turn:
            bracket = None
        if bracket is None:
            # reverse protocol: no edge within the obtuse angle -> sweep the arm with a finer angular
            # resolution over every direction but straight back, from the counterclockwise-most one, so the
            # first edge met is the outermost (a thin part of the basin is followed, not skipped, fig. 4.7);
            # then with half the arm, and so on
            result.reverse_events += 1
            for level in range(settings.reverse_levels):
                arm_l = max(arm_min, arm * 0.5 ** level)
                bracket = _sweep_clockwise(
                    lambda a, arm_l=arm_l: oracle(p + arm_l * np.array([math.cos(a), math.sin(a)])),
                    previous, math.pi / (32.0 * 2 ** level), 0.5 * tol)
                if bracket is not None:
                    arm = arm_l
                    break
            else:
                raise BasinSearchError(f"edge lost at point {len(points)}: no edge in any direction "
                                       f"down to arm radius {arm * 0.5 ** (settings.reverse_levels - 1):.3g}")
            good_since_trouble = 0
        angle = bracket.edge
        new = p + arm * np.array([math.cos(angle), math.sin(angle)])
        # closing: the path has gone round the centre and reaches the first point again
        step_winding = _wrap(math.atan2(p[1], p[0]) - math.atan2(new[1], new[0]))
        if winding + step_winding > 1.5 * math.pi and np.hypot(*(new - first)) <= arm * 1.5:
            points.append(new)
            result.closed = True
            break
        # backtracking protocol: the new segment crosses the path traced so far
        if any(_segments_cross(p, new, points[i], points[i + 1]) for i in range(len(points) - 2)):
            result.backtrack_events += 1
            backtrack_level += 1
            drop = min(len(points) - 1, 2 ** backtrack_level)
            for _ in range(drop):
                q = points.pop()
                winding -= _wrap(math.atan2(points[-1][1], points[-1][0]) - math.atan2(q[1], q[0]))
            arm = max(arm_min, arm * 0.5 ** backtrack_level)
            previous = (math.atan2(*(points[-1] - points[-2])[::-1]) if len(points) > 1 else 0.0)
            good_since_trouble = 0
            continue
        winding += step_winding
        points.append(new)
        previous = angle
        good_since_trouble += 1
        if good_since_trouble >= 4 and arm < arm0:      # the edge is followed again: coarser steps back
            arm = min(arm0, arm * 2.0)
            good_since_trouble = 0
        if good_since_trouble >= 8:
            backtrack_level = 0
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


def curve_distance(points: np.ndarray, curve: np.ndarray) -> np.ndarray:
    """Distance of each point to the nearest vertex of a densely sampled curve (same units)."""
    from scipy.spatial import cKDTree
    return cKDTree(np.asarray(curve)).query(np.atleast_2d(points))[0]
