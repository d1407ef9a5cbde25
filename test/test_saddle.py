"""The period-2 saddle's early verdict: on a map whose basin is bounded by a flip's
2-cycle, known in closed form, and on the walker at b/l = 16 %, against the full-length verdicts."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from walker_analysis.stability.basin import poi as P
from walker_analysis.stability.basin import saddle as S

MU, BETA, C = 0.834, 20.0, 0.2  # x -> -MU x - BETA x^3 + y^2, y -> C y + x^2: a subcritical flip
X_STAR = math.sqrt((1.0 - MU) / BETA)  # the 2-cycle on y = 0 would be at +-X_STAR (shifted a little by y)


def _step(d: np.ndarray) -> np.ndarray:
    x, y = d
    return np.array([-MU * x - BETA * x**3 + y * y, C * y + x * x])


def section_map(d: np.ndarray, steps: int, rtol: float | None = None, support=None) -> list:
    out = []
    for _ in range(steps):
        d = _step(d)
        if abs(d[0]) > 1.0:
            break  # "fell"
        out.append((d, None))
    return out


def fate(d: np.ndarray, support=None) -> tuple[bool, int]:
    for k in range(1, 2000):
        d = _step(d)
        if abs(d[0]) > 1.0:
            return False, k
        if np.max(np.abs(d)) < 1e-3:
            return True, k
    return False, 2000


@pytest.fixture(scope="module")
def region() -> S.SaddleRegion:
    found = S.saddle_region(section_map, fate, S.seeds_along_mode(section_map, np.array([1.0, 0.0])))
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


def _noisy(sigma: float, rng: np.random.Generator):
    """The map with uniform noise of +-sigma added to x at every step (as integration error would be): its section
    map and its fate."""

    def noisy_step(d):
        return _step(d) + np.array([rng.uniform(-sigma, sigma), 0.0])

    def noisy_map(d, steps, rtol=None, support=None):
        out = []
        for _ in range(steps):
            d = noisy_step(d)
            if abs(d[0]) > 1.0:
                break
            out.append((d, None))
        return out

    def noisy_fate(d):
        for _ in range(2000):
            d = noisy_step(d)
            if abs(d[0]) > 1.0:
                return False
            if np.max(np.abs(d)) < 1e-3:
                return True
        return False

    return noisy_map, noisy_fate


def test_the_floor_is_measured_from_the_maps_noise(region):
    # the two-step residual in c_u of a map with noise sigma per step: at least sigma, at most the noise of two
    # steps (the first one's carried through the map); the floor is 5 x residual / (lambda_u - 1)
    sigma = 2e-6
    rng = np.random.default_rng(5)
    noisy_map, noisy_fate = _noisy(sigma, rng)
    quiet = S.two_step_residual(section_map, region.points, region.multiplier, np.random.default_rng(1))
    loud = S.two_step_residual(noisy_map, region.points, region.multiplier, np.random.default_rng(1))
    assert quiet < 0.1 * sigma and region.noise == pytest.approx(quiet, rel=1.0)
    assert sigma < loud < 3.0 * sigma + quiet
    floor = S.measured_floor(loud, region.multiplier)
    assert floor == pytest.approx(5.0 * loud / (region.multiplier - 1.0))
    # off the saddle along v_u by the floor or more, the noisy map leaves on the side the sign says, every time;
    # by a thirtieth of it the noise decides some of the fates: the floor is needed
    loud_region = dataclasses.replace(region, floor=floor)
    for sp in region.points:
        for c in (1.01, 1.5, 3.0):
            for sign in (1.0, -1.0):
                d = sp.point + sign * c * floor * sp.unstable
                verdict = loud_region.verdict(d)
                assert verdict is not None and all(noisy_fate(d) == verdict for _ in range(40)), (c, sign)
    # no returns within reach of the linearisation: nothing measured, and the floor falls back to the fixed one
    away = S.two_step_residual(
        lambda d, steps, rtol=None, support=None: [(d + 1.0, None)] * steps,
        region.points,
        region.multiplier,
        np.random.default_rng(1),
    )
    assert math.isnan(away)
    sp = region.points[0]
    d = sp.point + floor / 30.0 * sp.unstable
    assert loud_region.verdict(d) is None
    fates = [noisy_fate(d) for _ in range(100)]
    assert 0 < sum(fates) < 100


def test_no_saddle_where_the_basin_has_no_such_edge():
    def linear(d, steps, rtol=None, support=None):
        return [(d * (-0.8) ** (k + 1), None) for k in range(steps)]  # a contraction everywhere: no 2-cycle

    seeds = S.seeds_along_mode(linear, np.array([1.0, 0.0]))
    assert seeds == [] and S.saddle_region(linear, lambda d, s: (True, 1), seeds) is None
    # nor a trajectory that waits at one
    assert S.seed_from_crossings(linear(np.array([0.5, 0.1]), 60)) is None


def _edge_on_the_x_axis() -> float:
    lo, hi = 0.0, 0.9
    for _ in range(50):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if fate(np.array([mid, 0.0]))[0] else (lo, mid)
    return lo


def test_a_trajectory_waiting_next_to_the_edge_seeds_the_same_two_cycle(region):
    # from just inside the edge the orbit sits at the 2-cycle for many steps; the crossing closest to repeating
    # every second step seeds Newton's method, which ends on the 2-cycle found from the flip mode
    crossings = section_map(np.array([_edge_on_the_x_axis(), 0.0]), 60)
    seed = S.seed_from_crossings(crossings)
    assert seed is not None
    d, label = seed
    assert label is None and min(np.max(np.abs(d - sp.point)) for sp in region.points) < 0.05
    from_trajectory = S.saddle_region(section_map, fate, [seed])
    assert from_trajectory is not None
    assert from_trajectory.multiplier == pytest.approx(region.multiplier, rel=1e-6)
    assert {round(float(sp.point[0]), 6) for sp in from_trajectory.points} == {
        round(float(sp.point[0]), 6) for sp in region.points
    }


def test_a_point_is_decided_only_at_crossings_with_its_support_label():
    # the same map, each state labelled by the sign of x (the walker's double-support flag differs so between the
    # two points of its limping 2-cycle): the 2-cycle's points carry their labels, a verdict needs the label
    def labelled(d, steps, rtol=None, support=None):
        return [(image, bool(image[0] > 0.0)) for image, _ in section_map(d, steps)]

    crossings = labelled(np.array([_edge_on_the_x_axis(), 0.0]), 60)
    found = S.saddle_region(labelled, fate, [S.seed_from_crossings(crossings)])
    assert found is not None
    assert {sp.support for sp in found.points} == {True, False}
    for sp in found.points:
        d = sp.point + 0.5 * found.radius * sp.unstable
        assert found.verdict(d, sp.support) == fate(d)[0]
        assert found.verdict(d, not sp.support) is None
    assert found.to_dict()["supports"] == ["False", "True"] or found.to_dict()["supports"] == ["True", "False"]


@pytest.fixture(scope="module")
def cycle_16():
    from walker_sim.params import load_params

    base = load_params("table5_5")
    target = base.replace(com_distance=0.065)  # b/l = 16 %
    return P.cycle_at_poi(target, P.point_of_interest(2), *P.gait_state(target, start=base))


def _across_the_edge(
    cycle: P.CycleAtPOI, limits: P.EvaluationLimits, direction: np.ndarray, fractions: tuple[float, ...]
) -> tuple[int, int, int]:
    """The edge on a ray of offsets from the cycle, bisected with full-length verdicts; then points at
    ``fractions`` of it judged with ``limits`` and at full length, which must agree: (verdicts from the saddle,
    steps with ``limits``, steps at full length)."""
    full = dataclasses.replace(limits, early_decision=False)
    lo, hi = 0.0, 1.0
    assert not P.evaluate_offset(cycle, *(hi * direction), full).stable
    for _ in range(14):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if P.evaluate_offset(cycle, *(mid * direction), full).stable else (lo, mid)
    by_saddle = early_steps = full_steps = 0
    for f in fractions:
        r = (lo if f < 1.0 else hi) * f
        early, reference = (P.evaluate_offset(cycle, *(r * direction), lim) for lim in (limits, full))
        assert early.stable == reference.stable, (f, early, reference)
        by_saddle += "period-2 saddle" in early.message
        early_steps, full_steps = early_steps + early.step, full_steps + reference.step
    return by_saddle, early_steps, full_steps


@pytest.mark.slow
def test_the_16_percent_edge_is_decided_by_the_saddle_with_the_full_length_verdicts(cycle_16):
    limits = P.EvaluationLimits()
    oracle = P.SectionOracle(cycle_16, limits)
    saddle = cycle_16.saddle
    assert saddle is not None and saddle.multiplier > 1.0 and saddle.branch_steps > 0
    by_saddle, early_steps, full_steps = _across_the_edge(
        cycle_16, limits, np.array([0.3, 1.0]), (0.97, 0.99, 0.997, 0.999, 1.001, 1.003, 1.01, 1.03)
    )
    assert by_saddle >= 4 and early_steps < 0.5 * full_steps
    assert oracle.cycle.saddle is saddle


@pytest.mark.slow
def test_no_saddle_for_a_short_step_limit_or_a_basin_whose_falls_do_not_wait(cycle_16):
    assert P.saddle_at_cycle(cycle_16, P.EvaluationLimits(max_steps=40)) is None
    from walker_sim.params import load_params

    walker = load_params("table5_5")  # b/l = 35 %: complex slowest multipliers, and the
    cycle = P.cycle_at_poi(walker, P.point_of_interest(1), *P.gait_state(walker))  # falls come within 2-3 steps
    cycle.contraction = P.contraction_region(cycle)
    assert P.saddle_at_cycle(cycle) is None


def _cycle_with_saddle(poi: int, com_distance: float) -> tuple[P.CycleAtPOI, P.EvaluationLimits]:
    """Table 5.5's walker with CoM distance ``com_distance`` [m] at POI ``poi``, its contraction region and saddle
    built (by the default oracle), and the default limits."""
    from walker_sim.params import load_params

    base = load_params("table5_5")
    target = base.replace(com_distance=com_distance)
    cycle = P.cycle_at_poi(target, P.point_of_interest(poi), *P.gait_state(target, start=base))
    limits = P.EvaluationLimits()
    P.SectionOracle(cycle, limits)
    return cycle, limits


@pytest.mark.slow
def test_the_50_percent_edge_is_decided_by_the_limping_saddle_with_the_full_length_verdicts():
    # b/l = 50 %, POI 3: the cycle's slowest mode is not a flip (0.47); trajectories next to the edge wait at a
    # period-2 limping gait ~1.1 from the cycle whose two crossings have different double-support flags
    cycle, limits = _cycle_with_saddle(3, 0.2032)
    saddle = cycle.saddle
    assert saddle is not None and saddle.multiplier > 1.0
    assert {sp.support for sp in saddle.points} == {True, False}
    assert min(np.linalg.norm(sp.point) for sp in saddle.points) > 0.5
    by_saddle, early_steps, full_steps = _across_the_edge(
        cycle, limits, np.array([0.2, 1.0]), (0.99, 0.997, 0.999, 0.9997, 1.0003, 1.001, 1.003, 1.01)
    )
    assert by_saddle >= 4 and early_steps < 0.7 * full_steps


@pytest.mark.slow
def test_the_verdict_stays_within_half_the_two_cycles_distance_from_the_cycle():
    # POI 1 at b/l = 16 %: the 2-cycle is 0.0099 from the cycle. With the radius 0.04 the probes allowed, the rule
    # called these offsets stable at step 2-3 (as it did 66 of 300 trace points at 1e-4, and the basin's area came
    # out 0.2209 against 0.1685); they fall at step 9-14. Within half that distance the verdicts are full length's.
    cycle, limits = _cycle_with_saddle(1, 0.065)
    saddle = cycle.saddle
    assert saddle is not None
    assert saddle.radius <= 0.5 * min(float(np.linalg.norm(sp.point)) for sp in saddle.points)
    full = dataclasses.replace(limits, early_decision=False)
    too_far = dataclasses.replace(saddle, radius=0.04)
    wrong_at_the_old_radius = 0
    for offset in ((0.0, 1.35), (0.0126953125, 0.0), (0.0095034586, 1.5738504063), (0.0363053779, 1.9731175250)):
        reference = P.evaluate_offset(cycle, *offset, full)
        assert not reference.stable and reference.outcome == "fell", (offset, reference)
        assert not P.evaluate_offset(cycle, *offset, limits).stable, offset
        cycle.saddle = too_far
        wrong_at_the_old_radius += P.evaluate_offset(cycle, *offset, limits).stable
        cycle.saddle = saddle
    # what the bound prevents (how many of the four depends on the saddle's last bits: 4 alone, 3 after the other
    # tests of this file in the same process)
    assert wrong_at_the_old_radius >= 2
