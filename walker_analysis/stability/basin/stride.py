"""Bands thinner than the arm strode along, both sides at once (not in the thesis).

The stance-leg basins at b/l = 16 % end in filaments 0.0001-0.003 first edge distances wide and ~300 long
(POI 5 and 8). The edge algorithm of :mod:`.basin` walked out along one side and back along the other with its
set arm (0.15): ~2800 of POI 5's 5000 points for a sliver of ~7e-5 rad^2/s, and neither edge closed within the
limits. Here such a band is measured in cross-sections instead: a station every ``stride`` along the band,
each with the band's two sides located to ``tol`` on a line across the band, the stride doubling while the next
station is where its predecessors say it is and halving when it is not.

The stations' side points are edge points (within ``tol`` of the edge, like the arm's), and between stations
the edge is their chord, as between the arm's points. What a stride can miss is a feature shorter than the
stride on a side of the band: a station is only taken where the band is found where the previous stations put
it (each side within a twentieth of the band's width, at least 8 ``tol``), the band stays thinner than
``thin``, has no neighbour within ``isolation`` and the chords cross nothing traced; the stride is at most
``max_stride``. Pure geometry over a ``stable(point) -> bool`` oracle on the tracer's scaled plane; no walker.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

PlaneOracle = Callable[[np.ndarray], bool]


@dataclass
class BandStride:
    """The stations of one stride along a band, in the tracer's scaled plane."""

    outer: list[np.ndarray] = field(default_factory=list)  # the traced side, stations 1.. in walking order
    inner: list[np.ndarray] = field(default_factory=list)  # the other side, stations 0.. in walking order
    widths: list[float] = field(default_factory=list)  # band width at stations 0..
    ended: str = ""  # why the stride stopped: "tip" (no band ahead), "wide", "bend", "crossing", "layer"
    evaluations: int = 0  # oracle calls of the stride
    rejected: dict[str, int] = field(default_factory=dict)  # stations tried and not taken, by reason

    def __len__(self) -> int:
        return len(self.outer)


def side_offset(
    stable: PlaneOracle, centre: np.ndarray, direction: np.ndarray, guess: float, step: float, tol: float, limit: float
) -> float | None:
    """The distance from ``centre`` (stable) along the unit ``direction`` to the edge, within ``tol``: first at
    ``guess``, then outwards or inwards by ``step`` doubling until the kind changes, then bisection. None when
    the edge is farther than ``limit`` (the band is not thin there).

    Not :func:`.search.binary_edge_search` (Algorithm 1 from ``guess``): that one's offsets from the start double
    and may pass the centre; here each step goes on from the last point of the same kind, never below the stable
    centre, and stops at ``limit`` (the validation sweeps were measured with this sequence)."""
    inside, outside = 0.0, None
    s = min(guess, limit)
    if stable(centre + s * direction):
        inside = s
        while outside is None:
            s = inside + step
            if s > limit:
                return None
            if stable(centre + s * direction):
                inside = s
                step *= 2.0
            else:
                outside = s
    else:
        outside = s
        while True:
            s = outside - step
            if s <= inside:
                break
            if stable(centre + s * direction):
                inside = s
                break
            outside = s
            step *= 2.0
    while outside - inside > 2.0 * tol:
        mid = 0.5 * (inside + outside)
        if stable(centre + mid * direction):
            inside = mid
        else:
            outside = mid
    return 0.5 * (inside + outside)


def _heading(v: np.ndarray) -> float:
    return math.atan2(float(v[1]), float(v[0]))


def right_normal(heading: float) -> np.ndarray:
    """The unit normal to the right of ``heading`` (the basin's side of a clockwise trace)."""
    return np.array([math.sin(heading), -math.cos(heading)])


def stride_band(
    stable: PlaneOracle,
    outer0: np.ndarray,
    inner0: np.ndarray,
    heading: float,
    *,
    thin: float,
    tol: float,
    first_stride: float,
    min_stride: float,
    max_stride: float,
    crosses: Callable[[np.ndarray, np.ndarray], bool],
    curvature: float = 0.0,
    isolation: float = 0.0,
    max_stations: int = 100000,
) -> BandStride:
    """Stride along a band from its cross-section ``outer0`` (on the traced edge) -> ``inner0`` (its other
    side, to the right of ``heading``, the direction the trace walks).

    Station k + 1 is predicted from the last ones: its centre one stride on along the centre line's heading,
    turned by the curvature of the last two centre segments (as :func:`.basin.next_angle_guess` does), and its
    width extrapolated linearly. It is taken when its centre is stable, each side is found (``side_offset``, on
    the line across the predicted heading) within a twentieth of the predicted width (at least 8 ``tol``) of the
    prediction, the width stays below ``thin`` and neither side's chord ``crosses`` the path; then the stride
    doubles when both were within half that, up to ``max_stride`` and to the stride whose chords sag (stride^2
    curvature / 8) by a quarter of the width; the middle of the chord between the two stations' centres must be
    stable too (the band is where the chords say, not only at the stations), and the points ``isolation`` outside
    each side unstable (no second band alongside: there the stride ends, "layer"). Otherwise the stride halves,
    and below ``min_stride`` the stride ends (``BandStride.ended``); a band that widens past ``thin`` ends it at
    once."""
    band = BandStride(
        inner=[np.asarray(inner0, dtype=float)], widths=[float(np.hypot(*(np.asarray(inner0) - np.asarray(outer0))))]
    )
    oracle = stable

    def counted(point: np.ndarray) -> bool:
        band.evaluations += 1
        return oracle(point)

    stable = counted

    outer0 = np.asarray(outer0, dtype=float)
    centres = [0.5 * (outer0 + band.inner[0])]
    headings = [heading]
    lengths = [first_stride]
    stride = first_stride
    errors = [0.05 * band.widths[0], 0.05 * band.widths[0]]  # last discrepancy per side (outer, inner)
    while len(band) < max_stations:
        if stride < min_stride:
            break
        k = len(centres) - 1
        # predicted heading: the last segment's, turned by its curvature over half this and half that segment
        kappa = curvature  # the traced side's until two segments of the centre line give their own
        if k >= 2:
            kappa = math.remainder(headings[-1] - headings[-2], 2.0 * math.pi) / (0.5 * (lengths[-1] + lengths[-2]))
        width = band.widths[-1]
        if kappa != 0.0:
            # the chords' sag (stride^2 |kappa| / 8) within a quarter of the band's width: the chords of one
            # side never reach the other side (where the trace comes back along it; with a sag of 1e-3 arm on a
            # band 3e-4 wide the way back crossed them and was backtracked over the stations, POI 7 at 16 %)
            stride = min(stride, math.sqrt(2.0 * width / abs(kappa)))
            if stride < min_stride:
                band.ended = "bend"
                break
        head = headings[-1] + kappa * 0.5 * ((lengths[-1] if k >= 1 else 0.0) + stride)
        if k >= 1:
            width += (band.widths[-1] - band.widths[-2]) * stride / lengths[-1]
        width = max(width, 4.0 * tol)
        centre = centres[-1] + stride * np.array([math.cos(head), math.sin(head)])
        normal = right_normal(head)
        bound = max(0.05 * width, 8.0 * tol)
        reason = ""
        if not stable(centre):
            reason = "tip"
        else:
            found = []
            for sign, error in zip((-1.0, 1.0), errors):
                step = max(2.0 * tol, min(0.05 * width, 2.0 * error))
                offset = side_offset(stable, centre, sign * normal, 0.5 * width, step, tol, thin)
                if offset is None:
                    reason = "wide"
                    break
                found.append(offset)
            if not reason:
                misses = [abs(s - 0.5 * width) for s in found]
                outer = centre - found[0] * normal
                inner = centre + found[1] * normal
                if max(misses) > bound:
                    reason = "bend"
                elif found[0] + found[1] > thin:
                    reason = "wide"
                elif crosses(band.outer[-1] if band.outer else outer0, outer) or crosses(band.inner[-1], inner):
                    reason = "crossing"
                elif not stable(0.5 * (centres[-1] + 0.5 * (outer + inner))):
                    reason = "bend"
                elif isolation > 0.0 and (stable(outer - isolation * normal) or stable(inner + isolation * normal)):
                    reason = "layer"
        if reason:
            band.ended = reason
            band.rejected[reason] = band.rejected.get(reason, 0) + 1
            if reason in ("wide", "layer"):  # the band widens here, or has a neighbour: the arm traces it
                break
            stride *= 0.5
            continue
        new_centre = 0.5 * (outer + inner)
        band.outer.append(outer)
        band.inner.append(inner)
        band.widths.append(float(found[0] + found[1]))
        headings.append(_heading(new_centre - centres[-1]))
        lengths.append(float(np.hypot(*(new_centre - centres[-1]))))
        centres.append(new_centre)
        errors = [max(m, tol) for m in misses]
        band.ended = ""
        if max(misses) <= bound / 2.0:
            stride = min(max_stride, 2.0 * stride)
    if not band.ended:
        band.ended = "stations"
    return band
