"""Bands thinner than the arm strode along in cross-sections: walker_analysis.stability.basin.stride and the
tracer's band stride protocol, on exact model-free shapes (walker_analysis.testing.basin_shapes.ThinBand)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from walker_analysis.stability import basin as B
from walker_analysis.stability.basin.protocols.band_stride import splice_index
from walker_analysis.stability.basin.stride import side_offset
from walker_analysis.testing import basin_shapes as S

ARM = 0.15


def _thin_part(edge: B.EdgeResult, x0: float = 6.0) -> float:
    """The traced area beyond axis 1 = x0 (the shapes below have nothing at axis 1 < -x0)."""
    return edge.area() - edge.area(x0)


def _thin_truth(shape: S.ThinBand, x0: float = 6.0, n: int = 400001) -> float:
    s = np.linspace(0.0, shape.length, n)
    phi = 0.5 * math.pi - s / shape.bend_radius
    x = shape.bend_centre[0] + shape.bend_radius * np.cos(phi)
    w = shape.band_width(s) * (x > x0)
    return float(np.sum(0.5 * (w[1:] + w[:-1]) * np.diff(s)))


def _trace(shape: S.ThinBand, resolution: float, stride: bool) -> B.EdgeResult:
    settings = B.EdgeSettings(
        resolution=resolution,
        arm_radius=ARM,
        max_evaluations=60000,
        max_points=20000,
        protocols=B.protocol_names(using=("band_stride",) if stride else ()),
    )
    return B.find_edge(shape, (0.0, 0.0), settings, scale=(1.0, 1.0))


def test_the_thin_band_shape_is_what_it_says():
    # nearly straight (a bend radius of 1e4), no wobble, no flare: the disc plus a strip w wide from x = 1 to
    # 0.5 + L (an annular strip's area is its width times its centre line's length)
    shape = S.ThinBand(width=0.01, length=20.0, bend_radius=1e4, wobble=0.0, flare=0.0)
    assert shape.area() == pytest.approx(math.pi + 0.01 * 19.5, rel=1e-6)
    # at x = 3 the centre line is 2.5^2 / 2e4 = 3.1e-4 below the axis: the band's upper side at y = 4.69e-3
    assert shape((3.0, 0.0)) and shape((3.0, 0.0046)) and not shape((3.0, 0.0048))
    assert shape((0.0, 0.9)) and not shape((20.6, 0.0)) and not shape((5.0, 0.5))


def test_side_offset_finds_the_edge_within_tol_or_says_it_is_too_far():
    def inside(q):
        return q[0] < 0.3

    for guess in (0.05, 0.29, 0.31, 0.6):
        s = side_offset(inside, np.zeros(2), np.array([1.0, 0.0]), guess, 0.01, 1e-6, 1.0)
        assert s == pytest.approx(0.3, abs=1e-6)
    assert side_offset(inside, np.zeros(2), np.array([1.0, 0.0]), 0.1, 0.01, 1e-6, 0.2) is None


@pytest.mark.slow
@pytest.mark.parametrize("resolution", [1e-3, 1e-4])
def test_a_long_band_thinner_than_the_arm_is_strode_along(resolution):
    # like the stance-leg filaments of b/l 16 %: 100 long, a bend radius of 300, narrowing from the core to 0.004
    # (1/37 arm, below the finest arm); traced out and back with the set arm it takes ~1370 points
    shape = S.ThinBand(width=0.004, wobble=0.0, bend_radius=300.0, length=100.0)
    traced, strode = _trace(shape, resolution, False), _trace(shape, resolution, True)
    assert traced.closed and strode.closed, (traced.message, strode.message)
    assert traced.band_strides == 0 and strode.band_strides >= 1
    assert strode.evaluations < 0.5 * traced.evaluations  # measured 0.41x at 1e-3, 0.40x at 1e-4
    # every station is an edge point as the arm's are (within resolution x arm) ...
    assert np.max(shape.edge_distance(strode.edge)) <= 1.05 * resolution * ARM
    # ... and the band's area is kept (measured: -0.03 % at 1e-3, +0.01 % at 1e-4; the set arm -0.09 %, -0.01 %)
    truth = _thin_truth(shape)
    assert _thin_part(strode) == pytest.approx(truth, rel=3e-3)
    assert strode.area() == pytest.approx(traced.area(), rel=1e-3)


def test_a_tight_wobbly_band_keeps_its_area_and_its_edge():
    # a bend radius of 30 (the chords' sag limits the stride) and a width varying by +-50 % every 10
    shape = S.ThinBand(width=0.004)
    strode = _trace(shape, 1e-3, True)
    assert strode.closed and strode.band_strides >= 1
    assert np.max(shape.edge_distance(strode.edge)) <= 1.05 * 1e-3 * ARM
    assert _thin_part(strode) == pytest.approx(_thin_truth(shape), rel=5e-3)  # measured +0.28 %


@pytest.mark.slow
def test_a_band_that_widens_past_the_threshold_is_traced_with_the_arm_there():
    # 0.004 ... 0.012 wide: above the finest arm (0.0094) for part of each period the stride ends ("wide") and the
    # arm traces that part (from the last station), and further on the band is strode again. Nothing is gained
    # on such a band (measured: 5335 evaluations against the set arm's 4716), but nothing is lost either
    shape = S.ThinBand(width=0.008, wobble=0.5, bend_radius=300.0, length=100.0)
    strode = _trace(shape, 1e-4, True)
    assert strode.closed and strode.band_strides >= 2
    assert np.max(shape.edge_distance(strode.edge)) <= 1.05 * 1e-4 * ARM
    assert _thin_part(strode) == pytest.approx(_thin_truth(shape), rel=2e-3)


def test_the_trace_takes_over_a_strode_side_only_when_it_walks_back_along_it():
    inner = [np.array([float(x), 0.0]) for x in range(11)]  # stations 0..10, the stride walked +axis 1
    back = math.pi  # walking -axis 1
    # within half an arm of the side, walking back: from the last station at least half an arm ahead
    assert splice_index(np.array([5.05, 0.001]), back, inner, ARM) == 4
    assert splice_index(np.array([5.2, -0.05]), back, inner, ARM) == 5
    assert splice_index(np.array([9.99, 0.0]), back + 0.5, inner, ARM) == 9
    # walking out along it (round the tip not yet), or farther than half an arm from it: not yet
    assert splice_index(np.array([5.05, 0.001]), 0.0, inner, ARM) is None
    assert splice_index(np.array([5.05, 0.08]), back, inner, ARM) is None
