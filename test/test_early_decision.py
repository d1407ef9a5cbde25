"""The stability oracle's cheaper evaluation: section crossings located inside the compiled integrator
loop (and, for the reference method, interpolated from samples with one set of Lagrange weights), and the early
decision inside the cycle's contraction region (same verdicts as the full-length evaluation)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from walker_analysis.stability.basin import poi as P
from walker_sim.params import load_params
from walker_sim.simulation import Simulator


def _synthetic_samples(dt: float = 0.01, t_end: float = 13.0) -> np.ndarray:
    # stance leg 0 throughout, the swing leg's (leg 2's) velocity = sin t: event E1 (theta_dot_sw = 0, rising)
    # at t = 2 pi k; every other column a known smooth function of t
    t = np.arange(0.0, t_end, dt)
    s = np.zeros((len(t), 13))
    s[:, 0] = t
    s[:, 8] = np.sin(t)  # _OM2
    s[:, 2] = np.cos(t)  # y
    s[:, 3] = t**2  # theta_1
    return s


def test_crossings_are_located_and_interpolated_on_a_known_function():
    crossings = P.find_crossings(_synthetic_samples(), 1)
    assert [round(c.time / (2.0 * math.pi), 9) for c in crossings] == [1.0, 2.0]
    for c in crossings:
        assert c.time == pytest.approx(2.0 * math.pi * round(c.time / (2.0 * math.pi)), abs=1e-8)
        assert c.row[2] == pytest.approx(math.cos(c.time), abs=1e-8)  # cubic interpolation error ~ dt^4
        assert c.row[3] == pytest.approx(c.time**2, abs=1e-9)  # exact for a polynomial of degree <= 3
        assert c.stance == 0
    assert P.find_crossings(_synthetic_samples(), 1, after=7.0)[0].time == pytest.approx(4.0 * math.pi, abs=1e-8)


@pytest.fixture(scope="module")
def cycle():
    walker = load_params("table5_5")
    return P.cycle_at_poi(walker, P.point_of_interest(1), *P.gait_state(walker))


@pytest.mark.slow
def test_contraction_region_of_the_table_5_5_cycle(cycle):
    region = P.contraction_region(cycle)
    assert region is not None
    # the cycle is stable: every multiplier of the linearised one-step map inside the unit circle
    assert np.max(np.abs(region.multipliers)) < 1.0
    assert region.radius > 0.0 and np.all(region.rates < 1.0) and np.all(np.diff(region.rates) >= 0.0)
    assert region.steps_to_tolerance(np.zeros(9), 1e-3) == 0
    far = np.zeros(9)
    far[1] = 10.0 * region.radius * region.mode_norm
    assert region.steps_to_tolerance(far, 1e-3, limit=40) > 40  # outside the region: no decision


@pytest.mark.slow
def test_early_decision_gives_the_full_length_verdicts(cycle):
    # offsets from deep inside the basin to beyond its edge (POI 1: about +-0.3 rad, +-1.5 rad/s)
    early_limits, full_limits = P.EvaluationLimits(), P.EvaluationLimits(early_decision=False)
    oracle = P.SectionOracle(cycle, early_limits)
    assert cycle.contraction is not None
    early_steps = full_steps = decided_early = 0
    for d_angle in (-0.25, -0.05, 0.03, 0.15):
        for d_rate in (-1.2, -0.2, 0.4, 1.5):
            early = P.evaluate_offset(cycle, d_angle, d_rate, early_limits)
            full = P.evaluate_offset(cycle, d_angle, d_rate, full_limits)
            assert early.stable == full.stable, (d_angle, d_rate, early, full)
            if full.stable:
                assert early.step <= full.step
                early_steps, full_steps = early_steps + early.step, full_steps + full.step
                decided_early += early.message.startswith("inside the contraction region")
    assert decided_early > 0 and early_steps < full_steps
    assert oracle.limits.early_decision


def test_the_payload_holds_every_limit_and_the_reference_is_the_sampled_full_length_one():
    from walker_analysis.stability.basin.study import basin_payload, edge_settings, limits_of

    full = basin_payload("table5_5", 0.1422, 1, limits=P.REFERENCE_LIMITS)
    assert set(full["limits"]) == {f.name for f in dataclasses.fields(P.EvaluationLimits)}
    assert limits_of(full) == P.REFERENCE_LIMITS
    assert (P.REFERENCE_LIMITS.early_decision, P.REFERENCE_LIMITS.method, P.REFERENCE_LIMITS.rtol) == (
        False,
        "sampled",
        1e-6,
    )
    # the default: early decision on compiled crossings, and every protocol of the edge tracer
    early = basin_payload("table5_5", 0.1422, 1)
    assert early["limits"]["early_decision"] is True and early["limits"]["method"] == "section"
    assert limits_of(early) == P.EvaluationLimits()
    from walker_analysis.stability import basin as B

    assert edge_settings(early, 60.0).protocols == tuple(B.PROTOCOLS)


def test_compiled_section_crossings_are_the_sampled_ones(cycle):
    # the same trajectory (an offset start) through both: every crossing of E1 found by the compiled loop is a
    # crossing of the densely sampled trajectory, at the same time and state, with the event quantity ~0
    start = P.perturbed_state(cycle.state, cycle.params, cycle.stance, cycle.poi, 0.05, 0.3)
    sampled = Simulator(
        cycle.params, "hunt_crossley", start, initial_support=(cycle.stance, cycle.double_support), rtol=1e-10
    )
    reference = P.find_crossings(sampled.advance(4.0, np.arange(0.0, 4.0, 2e-4) + 2e-4).samples, 1)
    sim = Simulator(
        cycle.params, "hunt_crossley", start, initial_support=(cycle.stance, cycle.double_support), rtol=1e-10
    )
    rows = []
    while (row := sim.next_section_crossing(1, 4.0)) is not None:
        rows.append(row)
    assert sim.fell is None and sim.time == pytest.approx(4.0)
    assert len(rows) == len(reference) >= 7
    for row, ref in zip(rows, reference):
        stance = int(row[11])
        assert stance == ref.stance and row[12] == ref.row[12]
        assert row[7 + (1 - stance)] == pytest.approx(0.0, abs=1e-9)  # theta_dot_sw = 0 on the section
        assert row[0] == pytest.approx(ref.time, abs=1e-7)
        assert np.max(np.abs(row[1:11] - ref.row[1:11])) < 1e-6
    # a fall ends the search with the reason set, as Simulator.advance does
    falling = Simulator(
        cycle.params,
        "hunt_crossley",
        P.perturbed_state(cycle.state, cycle.params, cycle.stance, cycle.poi, 0.3, 2.0),
        initial_support=(cycle.stance, cycle.double_support),
    )
    while falling.next_section_crossing(1, 10.0) is not None:
        pass
    assert falling.fell is not None and falling.time < 10.0


def test_section_and_sampled_evaluations_agree_away_from_the_edge(cycle):
    for d_angle, d_rate in ((-0.05, -0.2), (0.03, 0.4), (0.15, -1.2), (0.3, 2.0), (-0.6, 3.0)):
        section = P.evaluate_offset(cycle, d_angle, d_rate, P.EvaluationLimits(early_decision=False))
        sampled = P.evaluate_offset(cycle, d_angle, d_rate, P.REFERENCE_LIMITS)
        assert (section.outcome, section.step) == (sampled.outcome, sampled.step), (d_angle, d_rate)
        if section.stable:
            assert section.distance == pytest.approx(sampled.distance, abs=1e-5)


@pytest.mark.slow
def test_no_falling_trajectory_enters_the_contraction_region(cycle):
    # the region is a measured margin: trajectories started beyond the basin's edge (they fall) must never have a
    # section state inside it, or the early decision would call them stable
    region = cycle.contraction or P.contraction_region(cycle)
    assert region is not None
    # the measured region reaches beyond the old cap of 10 tolerances (|d|_inf <= 1e-2)
    assert region.radius * region.mode_norm > 1e-2
    fell = 0
    for k in range(24):
        phi = 2.0 * math.pi * k / 24.0
        start = P.perturbed_state(
            cycle.state, cycle.params, cycle.stance, cycle.poi, 0.45 * math.cos(phi), 3.0 * math.sin(phi)
        )
        sim = Simulator(cycle.params, "hunt_crossley", start, initial_support=(cycle.stance, cycle.double_support))
        norms = []
        while (row := sim.next_section_crossing(1, 6.0)) is not None:
            if row[0] > 0.25 * cycle.step_period:
                norms.append(region.modal_norm(P.section_deviation(cycle, row, int(row[11]))))
        if sim.fell is not None:
            fell += 1
            assert min(norms, default=math.inf) > region.radius, (k, min(norms))
    assert fell >= 8


@pytest.mark.slow
def test_the_scaled_modal_norm_holds_more_of_the_slow_subspace(cycle):
    # the scale of each mode's coordinate is free; the region's norm scales the
    # non-dominant slow mode (Table 5.5's cycle: a complex dominant pair |mu| 0.43 and a real mode 0.32)
    region = cycle.contraction or P.contraction_region(cycle)
    plain = P.contraction_region(cycle, mode_scales=(1.0,))
    mu = np.abs(region.multipliers)
    slow, dominant = mu >= 0.05, mu >= 0.999 * mu.max()
    weights = region.mode_weights
    assert np.all(weights[dominant | ~slow] == 1.0) and np.all(weights[slow & ~dominant] < 1.0)
    assert np.all(plain.mode_weights == 1.0) and plain.also is None
    # used together with the plain region, which is the one measured without the scaling, unchanged
    assert region.also is not None and region.also.radius == plain.radius
    assert np.array_equal(region.also.inverse_modes, plain.inverse_modes)
    # the dominant modes are not scaled, so the slow-mode bound of "not converged" is the plain one's
    assert region.dominant == plain.dominant and region.dominant_bound == pytest.approx(plain.dominant_bound)

    def volume(r: P.ContractionRegion) -> float:
        return r.radius ** int(np.sum(slow)) / float(np.prod(r.mode_weights[slow]))

    assert volume(region) > 2.0 * volume(plain)
    # states on the scaled region's edge in the slow subspace (95 % of its radius), where it reaches beyond the
    # plain region: the full-length evaluation finds every one stable
    scaled_modes = np.linalg.inv(region.inverse_modes)  # V W^-1: unit scaled coordinates
    j_real = int(np.nonzero(slow & ~dominant)[0][0])
    j_pair = int(np.nonzero(dominant & (region.multipliers.imag > 0))[0][0])
    beyond = 0
    for angle in np.linspace(0.0, 2.0 * np.pi, 8, endpoint=False):
        for tilt in (0.0, 0.5, 1.0):
            along_real = math.cos(0.5 * math.pi * tilt) * (1.0 if angle < np.pi else -1.0)
            along_pair = 0.5 * math.sin(0.5 * math.pi * tilt) * np.exp(1j * angle)  # and its conjugate
            d_free = np.real(scaled_modes[:, j_real] * along_real + 2.0 * scaled_modes[:, j_pair] * along_pair)
            d = P._role_from_free(region.free, d_free)
            d *= 0.95 * region.radius / region.modal_norm(d)
            beyond += plain.modal_norm(d) > plain.radius
            assert region.steps_to_tolerance(d, 1e-3) <= 200  # inside the union: a bound
            out = P.evaluate_state(cycle, P._state_from_role(cycle, d), P.EvaluationLimits(early_decision=False))
            assert out.stable, (angle, tilt, out)
    assert beyond >= 8


def _diagonal_region(rho: float = 0.9, remainder: float = 0.0) -> P.ContractionRegion:
    # a linear map with modes e1 (mu = rho, the dominant one) and e2..e8 (mu = 0.1): V = I, |d|_V = |d|_2
    mu = np.array([rho] + [0.1] * 7, dtype=complex)
    levels = np.array([1e-3, 1e-2, 0.1])
    return P.ContractionRegion(
        free=(0, 1, 2, 3, 4, 6, 7, 8),
        inverse_modes=np.eye(8, dtype=complex),
        mode_norm=1.0,
        multipliers=mu,
        levels=levels,
        rates=np.full(3, rho + 0.01),
        samples=3,
        dominant=(0,),
        dominant_bound=1.0,
        remainders=np.full(3, remainder),
    )


def test_the_slowest_mode_bounds_convergence_from_below():
    region = _diagonal_region()
    d = np.zeros(9)
    d[0] = 0.05  # the dominant mode only: 0.05 x 0.9^n > 1e-3 for n <= 37, not for n = 38
    assert region.cannot_converge(d, 1e-3, 37)
    assert not region.cannot_converge(d, 1e-3, 38)
    d[0] = 0.2  # outside the region: no decision
    assert not region.cannot_converge(d, 1e-3, 5)
    d = np.zeros(9)
    d[1] = 0.05  # all in a fast mode: it may reach the tolerance
    assert not region.cannot_converge(d, 1e-3, 5)
    # a measured remainder weakens the bound: 0.05 x 0.9^n - remainder terms
    d = np.zeros(9)
    d[0] = 0.05
    assert not _diagonal_region(remainder=2e-3).cannot_converge(d, 1e-3, 20)
    # and the upper bound, for the stable verdict: 0.05 x 0.91^n <= 1e-3 from n = 42
    assert region.steps_to_tolerance(d, 1e-3) == 42
