"""The stability oracle's cheaper evaluation (issue 14): crossings interpolated with one set of Lagrange weights,
and the early decision inside the cycle's contraction region (same verdicts as the full-length evaluation)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from walker_analysis.stability import poi as P
from walker_sim.params import load_params


def _synthetic_samples(dt: float = 0.01, t_end: float = 13.0) -> np.ndarray:
    # stance leg 0 throughout, the swing leg's (leg 2's) velocity = sin t: event E1 (theta_dot_sw = 0, rising)
    # at t = 2 pi k; every other column a known smooth function of t
    t = np.arange(0.0, t_end, dt)
    s = np.zeros((len(t), 13))
    s[:, 0] = t
    s[:, 8] = np.sin(t)                 # _OM2
    s[:, 2] = np.cos(t)                 # y
    s[:, 3] = t ** 2                    # theta_1
    return s


def test_crossings_are_located_and_interpolated_on_a_known_function():
    crossings = P.find_crossings(_synthetic_samples(), 1)
    assert [round(c.time / (2.0 * math.pi), 9) for c in crossings] == [1.0, 2.0]
    for c in crossings:
        assert c.time == pytest.approx(2.0 * math.pi * round(c.time / (2.0 * math.pi)), abs=1e-8)
        assert c.row[2] == pytest.approx(math.cos(c.time), abs=1e-8)        # cubic interpolation error ~ dt^4
        assert c.row[3] == pytest.approx(c.time ** 2, abs=1e-9)             # exact for a polynomial of degree <= 3
        assert c.stance == 0
    assert P.find_crossings(_synthetic_samples(), 1, after=7.0)[0].time == pytest.approx(4.0 * math.pi, abs=1e-8)


@pytest.fixture(scope="module")
def cycle():
    walker = load_params("table5_5")
    return P.cycle_at_poi(walker, P.point_of_interest(1), *P.gait_state(walker))


def test_contraction_region_of_the_table_5_5_cycle(cycle):
    region = P.contraction_region(cycle)
    assert region is not None
    # the cycle is stable: every multiplier of the linearised one-step map inside the unit circle
    assert np.max(np.abs(region.multipliers)) < 1.0
    assert region.radius > 0.0 and np.all(region.rates < 1.0) and np.all(np.diff(region.rates) >= 0.0)
    assert region.steps_to_tolerance(np.zeros(9), 1e-3) == 0
    far = np.zeros(9)
    far[1] = 10.0 * region.radius * region.mode_norm
    assert region.steps_to_tolerance(far, 1e-3, limit=40) > 40         # outside the region: no decision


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


def test_full_length_payload_is_the_one_stored_before_the_early_decision():
    from walker_analysis.stability.basin_cli import basin_payload, limits_of
    full = basin_payload("table5_5", 0.1422, 1, limits=P.EvaluationLimits(early_decision=False))
    # the pre-issue-14 payload had exactly these limit keys: its stores keep their payload hashes
    assert set(full["limits"]) == {"tolerance", "max_steps", "sim_time", "wall_time", "sample_dt", "no_crossing_steps"}
    assert limits_of(full).early_decision is False
    early = basin_payload("table5_5", 0.1422, 1)
    assert early["limits"]["early_decision"] is True and limits_of(early).early_decision is True
