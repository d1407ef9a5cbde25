"""Plane geometry of the tracer: angles, segment crossings, the path's winding about the centre, polygons.

The tracer's arithmetic uses Python floats and :mod:`math` (CPython's correctly rounded hypot, the C library's
atan2) where a last-bit difference would change the path: numpy picks SIMD kernels (and OpenBLAS its FMA
kernels) by CPU, so a trace replays identically on any machine only without them.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from matplotlib.path import Path as MplPath
from matplotlib.transforms import Bbox


def wrap(angle: float) -> float:
    """``angle`` wrapped to [-pi, pi)."""
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


def direction(angle: float) -> np.ndarray:
    """The unit vector at ``angle`` [rad]."""
    return np.array([math.cos(angle), math.sin(angle)])


def heading(points: list) -> float:
    """The direction of the path's last segment [rad]."""
    return math.atan2(*(points[-1] - points[-2])[::-1])


def crosses_path(a: np.ndarray, b: np.ndarray, path: np.ndarray) -> bool:
    """Whether segment ab properly crosses any segment of the polyline ``path`` ((n, 2); shared end points do not
    count), all segments at once (at 5000 points a Python loop over them took 27 ms a step, this 1.3 ms)."""
    if len(path) < 2:
        return False
    c, d = path[:-1], path[1:]

    def orient(p, q, r):
        return (q[..., 0] - p[..., 0]) * (r[..., 1] - p[..., 1]) - (q[..., 1] - p[..., 1]) * (r[..., 0] - p[..., 0])

    o1, o2, o3, o4 = orient(a, b, c), orient(a, b, d), orient(c, d, a), orient(c, d, b)
    return bool(np.any((o1 * o2 < 0) & (o3 * o4 < 0)))


def segments_cross(a: np.ndarray, b: np.ndarray, c: np.ndarray, d: np.ndarray) -> bool:
    """Proper intersection of segments ab and cd (shared end points do not count)."""
    return crosses_path(a, b, np.array([c, d], dtype=float))


def circle_crossings(points: list, centre: np.ndarray, radius: float, skip: int) -> list[float]:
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


def append_points(points: list, new: Sequence[np.ndarray]) -> float:
    """Append ``new`` to ``points``; returns the clockwise winding about the centre they add."""
    winding = 0.0
    for q in new:
        winding += wrap(math.atan2(points[-1][1], points[-1][0]) - math.atan2(q[1], q[0]))
        points.append(q)
    return winding


def drop_points(points: list, count: int) -> float:
    """Pop ``count`` points; returns the clockwise winding about the centre they had added."""
    winding = 0.0
    for _ in range(count):
        q = points.pop()
        winding += wrap(math.atan2(points[-1][1], points[-1][0]) - math.atan2(q[1], q[0]))
    return winding


def closed_path(vertices: np.ndarray) -> MplPath:
    """A closed matplotlib Path through ``vertices`` (it ignores its last vertex, CLOSEPOLY: the first repeated)."""
    v = np.asarray(vertices, dtype=float)
    return MplPath(np.vstack([v, v[:1]]), closed=True)


def polygon_area(
    edge: np.ndarray, centre: Sequence[float] | np.ndarray | None = None, max_axis1_offset: float | None = None
) -> float:
    """Area of a closed polygon (shoelace); optionally clipped to |axis 1 - centre[0]| < max_axis1_offset
    (5.5.2 counts only the part of the BoA with an angular offset below pi/2)."""
    pts = np.asarray(edge, dtype=float)
    if len(pts) < 3:
        return 0.0
    if max_axis1_offset is not None:
        c1 = float(centre[0]) if centre is not None else 0.0
        big = 1e12
        box = Bbox([[c1 - max_axis1_offset, -big], [c1 + max_axis1_offset, big]])
        clipped = closed_path(pts).clip_to_bbox(box, inside=True)
        pts = np.asarray(clipped.vertices)
        if len(pts) < 3:
            return 0.0
    x, y = pts[:, 0], pts[:, 1]
    return float(0.5 * abs(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))))
