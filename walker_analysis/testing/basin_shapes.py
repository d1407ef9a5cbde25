"""Exact test basins for the BoA edge algorithm (:mod:`walker_analysis.stability.basin`), for tests and benches.

Each shape is a ``stable(point) -> bool`` oracle whose edge is known: the thesis's test curve (4.20)-(4.22)
(:func:`test_curve`, :class:`InsideCurve`), curves with tongues as wide as the arm and narrower
(:class:`TongueCurve`), a band much thinner than the arm (:class:`ThinBand`); and the distances that measure a
trace against them (:func:`curve_distance`, :func:`trace_gap`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from walker_analysis.stability.basin.geometry import closed_path


def test_curve(c: float = 0.77, d: float = 15.0, n: int = 20001) -> np.ndarray:
    """The thesis's test curve (4.20)-(4.22), 0 <= phi <= 2 pi, as an (n, 2) polyline.

    Read from the OCR as x = -cos(phi + c), y = -sin(phi) sin(phi/2) (d + sgn(sin phi) sin^5(phi/2) (d - 1)):
    a closed, simple curve round the origin with an acute tip and a corner, as the text says it was made.
    """
    phi = np.linspace(0.0, 2.0 * math.pi, n)
    s = np.sin(0.5 * phi)
    x = -np.cos(phi + c)
    y = -np.sin(phi) * s * (d + np.sign(np.sin(phi)) * s**5 * (d - 1.0))
    return np.column_stack([x, y])


class InsideCurve:
    """A ``stable(point)`` oracle: inside a closed polyline (the model-free validation of the algorithm)."""

    def __init__(self, curve: np.ndarray):
        self.path = closed_path(curve)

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
    def spikes_and_notches(cls, arm: float, c: float) -> TongueCurve:
        """The tests' curve: 4 spikes on the upper half and 4 notches on the lower, alternately ``arm`` and
        ``arm / 2`` wide (tongues 0, 2, 4, 6 are the ``arm``-wide ones), depth 0.3."""
        spikes = [(0.45, arm, 1), (1.15, arm / 2, 1), (1.9, arm, 1), (2.6, arm / 2, 1)]
        notches = [(3.5, arm, -1), (4.2, arm / 2, -1), (4.95, arm, -1), (5.7, arm / 2, -1)]
        return cls(c, spikes + notches)

    def radius(self, phi: np.ndarray | float) -> np.ndarray:
        phi = np.asarray(phi, dtype=float)
        flat = phi.reshape(-1)
        if flat.size <= 64:  # the oracle's single points: all tongues at once
            d = (flat[:, None] - self.phi_k + math.pi) % (2.0 * math.pi) - math.pi
            bumps = self.sign_k * self.depth * np.exp(-math.log(2.0) * (2.0 * d / self._angular_width) ** 4)
            return (1.0 + bumps.sum(axis=1)).reshape(phi.shape)
        r = np.ones_like(flat)
        order = np.argsort(flat, kind="stable")
        sorted_phi = flat[order]
        for phi_k, w, sign in zip(self.phi_k, self._angular_width, self.sign_k):
            # only the points within 2 widths (the profile is < 1e-77 beyond), wrapped
            idx = np.concatenate(
                [
                    order[np.searchsorted(sorted_phi, centre - 2 * w) : np.searchsorted(sorted_phi, centre + 2 * w)]
                    for centre in (phi_k - 2 * math.pi, phi_k, phi_k + 2 * math.pi)
                ]
            )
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
        d = q[k : k + 256, None, :] - a
        t = np.clip(np.einsum("kij,ij->ki", d, ab) / length2, 0.0, 1.0)
        gap = max(gap, float(np.sqrt(((d - t[..., None] * ab) ** 2).sum(axis=2)).min(axis=1).max()))
    return gap


class ThinBand:
    """A test basin with a band much thinner than the arm: the unit disc and a band
    along a clockwise circular arc of radius ``bend_radius`` from (``start``, 0), heading +axis 1 (inside the
    disc), ``length`` long and ending square. Its width at arc length s is ``width x (1 + wobble sin(2 pi s /
    period)) + flare x exp(-s / decay)``: like the stance-leg bands of the walker at b/l 16 %, it narrows from
    the core (where the arm follows it in) to a sliver thinner than the finest arm. The oracle is exact;
    :meth:`area` integrates the union's area in polar coordinates about the bend's centre."""

    def __init__(
        self,
        width: float = 0.004,
        length: float = 25.0,
        bend_radius: float = 30.0,
        start: float = 0.5,
        wobble: float = 0.5,
        period: float = 10.0,
        flare: float = 1.0,
        decay: float = 1.5,
    ):
        self.width, self.length, self.bend_radius = float(width), float(length), float(bend_radius)
        self.start, self.wobble, self.period = float(start), float(wobble), float(period)
        self.flare, self.decay = float(flare), float(decay)
        self.bend_centre = np.array([self.start, -self.bend_radius])

    def band_width(self, s: np.ndarray | float) -> np.ndarray:
        s = np.asarray(s, dtype=float)
        return self.width * (1.0 + self.wobble * np.sin(2.0 * math.pi * s / self.period)) + self.flare * np.exp(
            -s / self.decay
        )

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
        disc = cu**2 - (self.bend_centre @ self.bend_centre - 1.0)
        root = np.sqrt(np.maximum(disc, 0.0))
        r_in, r_out = np.where(disc > 0, -cu - root, 0.0), np.where(disc > 0, -cu + root, 0.0)
        o_lo, o_hi = np.maximum(lo, r_in), np.minimum(hi, r_out)
        overlap = np.where(o_hi > o_lo, 0.5 * (o_hi**2 - o_lo**2), 0.0)
        f = 0.5 * (hi**2 - lo**2) - overlap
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
            if abs(r - self.bend_radius) <= half:  # the square end
                d = min(d, abs(s - self.length))
            out.append(d)
        return np.array(out)
