"""The period-2 saddle's early verdict (issue 14, sixth round): on a map whose basin is bounded by a flip's
2-cycle, known in closed form, and on the walker at b/l = 16 %, against the full-length verdicts."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from walker_analysis.stability import poi as P
from walker_analysis.stability import saddle as S

MU, BETA, C = 0.834, 20.0, 0.2     # x -> -MU x - BETA x^3 + y^2, y -> C y + x^2: a subcritical flip
X_STAR = math.sqrt((1.0 - MU) / BETA)  # the 2-cycle on y = 0 would be at +-X_STAR (shifted a little by y)


def _step(d: np.ndarray) -> np.ndarray:
    x, y = d
    return np.array([-MU * x - BETA * x ** 3 + y * y, C * y + x * x])


def section_map(d: np.ndarray, steps: int, rtol: float | None = None) -> list[np.ndarray]:
    out = []
    for _ in range(steps):
        d = _step(d)
        if abs(d[0]) > 1.0:
            break                           # "fell"
        out.append(d)
    return out


def fate(d: np.ndarray) -> tuple[bool, int]:
    for k in range(1, 2000):
        d = _step(d)
        if abs(d[0]) > 1.0:
            return False, k
        if np.max(np.abs(d)) < 1e-3:
            return True, k
    return False, 2000


@pytest.fixture(scope="module")
def region() -> S.SaddleRegion:
    found = S.saddle_region(section_map, fate, np.array([1.0, 0.0]))
    assert found is not None
    return found


def test_the_flip_two_cycle_is_found_with_its_multiplier(region):
    p0, p1 = (sp.point for sp in region.points)
    # a 2-cycle: F(P0) = P1, F(P1) = P0, on either side of the cycle along the flip mode
    assert np.allclose(_step(p0), p1, atol=1e-7) and np.allclose(_step(p1), p0, atol=1e-7)
    assert p0[0] * p1[0] < 0.0 and abs(p0[0]) == pytest.approx(X_STAR, rel=0.05)
    # lambda_u = dF^2/dx along the unstable mode, from the Jacobians written out
    def jac(d):
        x, y = d
        return np.array([[-MU - 3.0 * BETA * x * x, 2.0 * y], [2.0 * x, C]])
    exact = float(np.max(np.abs(np.linalg.eigvals(jac(p1) @ jac(p0)))))
    assert region.multiplier == pytest.approx(exact, rel=1e-4)
    assert region.multiplier > 1.0 and region.radius > 0.0 and region.cone >= 1.0


def test_its_verdicts_are_the_fates(region):
    # every decided point of a grid round both saddle points has the fate the map gives it, and the points
    # off the stable manifold by more than the floor and the cone are decided
    decided = 0
    for sp in region.points:
        for dx in np.linspace(-region.radius, region.radius, 41):
            for dy in np.linspace(-region.radius, region.radius, 21):
                d = sp.point + np.array([dx, dy])
                verdict = region.verdict(d)
                if verdict is None:
                    continue
                decided += 1
                assert verdict == fate(d)[0], (d, verdict)
    assert decided > 500


def test_no_saddle_where_the_basin_has_no_such_edge():
    def linear(d, steps, rtol=None):
        return [d * (-0.8) ** (k + 1) for k in range(steps)]       # a contraction everywhere: no 2-cycle
    assert S.saddle_region(linear, lambda d: (True, 1), np.array([1.0, 0.0])) is None


@pytest.fixture(scope="module")
def cycle_16():
    from walker_sim.params import load_params
    base = load_params("table5_5")
    target = base.replace(com_distance=0.065)             # b/l = 16 %
    return P.cycle_at_poi(target, P.point_of_interest(2), *P.gait_state(target, start=base))


def test_the_16_percent_edge_is_decided_by_the_saddle_with_the_full_length_verdicts(cycle_16):
    limits = P.EvaluationLimits()
    oracle = P.SectionOracle(cycle_16, limits)
    saddle = cycle_16.saddle
    assert saddle is not None and saddle.multiplier > 1.0 and saddle.branch_steps > 0
    full = dataclasses.replace(limits, early_decision=False)
    # the edge on a ray from the cycle (full-length verdicts), then points across it
    direction = np.array([0.3, 1.0])
    lo, hi = 0.0, 1.0
    assert not P.evaluate_offset(cycle_16, *(hi * direction), full).stable
    for _ in range(14):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if P.evaluate_offset(cycle_16, *(mid * direction), full).stable else (lo, mid)
    by_saddle = early_steps = full_steps = 0
    for f in (0.97, 0.99, 0.997, 0.999, 1.001, 1.003, 1.01, 1.03):
        r = (lo if f < 1.0 else hi) * f
        early, reference = (P.evaluate_offset(cycle_16, *(r * direction), lim) for lim in (limits, full))
        assert early.stable == reference.stable, (f, early, reference)
        by_saddle += "period-2 saddle" in early.message
        early_steps, full_steps = early_steps + early.step, full_steps + reference.step
    assert by_saddle >= 4 and early_steps < 0.5 * full_steps
    assert oracle.cycle.saddle is saddle


def test_no_saddle_search_for_a_short_step_limit_or_a_cycle_without_a_flip(cycle_16):
    assert P.saddle_at_cycle(cycle_16, P.EvaluationLimits(max_steps=40)) is None
    from walker_sim.params import load_params
    walker = load_params("table5_5")                       # b/l = 35 %: complex slowest multipliers
    cycle = P.cycle_at_poi(walker, P.point_of_interest(1), *P.gait_state(walker))
    cycle.contraction = P.contraction_region(cycle)
    assert P.saddle_at_cycle(cycle) is None
