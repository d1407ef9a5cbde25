"""The b/l = 16 % gait of the Table 5.5 walker (b = 0.065 m) exists, and the studies find it by
continuation from a neighbouring CoM position; continuation with step-size control stops with the last good
cycle and says why.

Reference numbers are the issue's: the project's Newton from the issue's state gives period 0.60216 s, stable,
exponents -0.302, -2.76, -5.69, -46.5 1/s, max |mu| ~ 0.834; an independent implementation reached the same
gait by natural continuation in b downward from 0.1422 m: T 0.6022 s, L 0.2151 m.
"""

from __future__ import annotations

import numpy as np
import pytest

from walker_analysis.stability.continuation import follow as C
from walker_analysis.stability.cycle import limit_cycle as lc
from walker_sim.params import load_params
from walker_sim.simulation import Simulator

pytestmark = pytest.mark.slow  # a numerical study or CLI runs of several seconds each

#: the issue's state on the heel-strike section at b = 0.065 m (canonical: leg 1 stance, leg 2 striking)
STATE_16 = np.array(
    [
        0,
        0.3871603952004804,
        -0.3287240104714489,
        0.34575624078673645,
        0.8049570680689356,
        -0.21507446595710977,
        -2.069453544059197,
        -1.9460423180905129,
        -2.357409378511108e-06,
        2.6e-06,
    ]
)
FAST = lc.CycleSettings(rtol=1e-8, rtol_monodromy=1e-10)


@pytest.fixture(scope="module")
def walker():
    return load_params("table5_5")


@pytest.fixture(scope="module")
def walker16(walker):
    return walker.replace(com_distance=0.065)


def _max_mu(cycle: lc.LimitCycle) -> float:
    return float(np.max(np.abs(lc.nontrivial_multipliers(cycle.poincare_multipliers))))


def test_newton_finds_the_stable_16_percent_gait(walker16):
    out = lc.find_limit_cycle(walker16, STATE_16, (0, True), FAST, on_section=True)
    assert out.found, out.message
    c = out.cycle
    assert c.period == pytest.approx(0.60216, abs=1e-4)
    assert c.step_length == pytest.approx(0.2151, abs=2e-4)
    assert c.stable and _max_mu(c) == pytest.approx(0.834, abs=0.006)
    assert c.floquet_exponents[2:5] == pytest.approx([-0.302, -2.76, -5.69], rel=0.02)


def _walks_at(params, state, support, period, steps=8):
    sim = Simulator(params, "hunt_crossley", state, initial_support=support)
    sim.advance(steps * period + 0.5 * period)
    assert sim.fell is None and len(sim.steps) >= steps - 1
    assert sim.steps[-1].step_period == pytest.approx(period, abs=2e-4)
    return sim


def test_basin_seed_reaches_16_percent_by_continuation_from_35_percent(walker, walker16):
    # walking 8 stages from 35 % fell here (the sweeps' no_gait); Newton continuation in b does not
    from walker_analysis.stability.basin import poi as P

    cache = C.GaitCache()
    state, support = P.gait_state(walker16, start=walker, cache=cache)
    sim = _walks_at(walker16, state, support, 0.60216)
    assert sim.steps[-1].step_length == pytest.approx(0.2151, abs=2e-4)
    # the gaits on the way are kept: the next CoM position starts from its nearest neighbour
    near = cache.nearest(walker.replace(com_distance=0.066), "b")
    assert near is not None and near[0] == pytest.approx(0.065)


def test_momentum_at_16_percent_is_on_the_gait(walker):
    # was "fell while settling on the gait"
    from walker_analysis.stability.momentum.angular import evaluate_momentum

    r = evaluate_momentum(
        {"params": "table5_5", "overrides": {"com_distance": 0.065}, "settle_steps": 10, "trace_points": 20}
    )
    assert r["outcome"] == "ok", r.get("error")
    assert r["period_s"] == pytest.approx(0.60216, abs=2e-4)
    assert "Newton continuation" in r["gait_method"]
    assert r["com_fraction"] == pytest.approx(0.16, abs=0.001)


def test_nearest_gait_is_the_closest_value_of_the_same_walker(walker):
    cache = C.GaitCache()
    for b in (0.08, 0.10, 0.12):
        cache.remember(walker.replace(com_distance=b), np.full(10, b))
    cache.remember(walker.replace(com_distance=0.09, leg_mass=4.0), np.zeros(10))  # another walker
    value, fp = cache.nearest(walker.replace(com_distance=0.092), "b")
    assert value == pytest.approx(0.10) and fp[0] == pytest.approx(0.10)
    assert cache.nearest(walker.replace(ramp_angle=0.03), "b") is None
    with pytest.raises(ValueError, match="differ in"):
        C.differing_field(walker, walker.replace(com_distance=0.1, leg_mass=4.0))


def test_continuation_beyond_the_range_stops_with_the_last_good_cycle(walker16):
    # mu_c may not exceed mu_s = 0.38: 0.26 -> 0.36 -> (0.46, 0.41 rejected) stop at the last good, 0.36
    res = C.continue_cycle(
        walker16, "mu_c", 0.5, STATE_16, (0, True), step=0.1, min_step=0.05, settings=FAST, on_section=True
    )
    assert [p.status for p in res.points] == ["converged", "converged", "out_of_range"]
    assert res.last_good is not None and res.last_good.value == pytest.approx(0.36)
    assert res.last_good.period == pytest.approx(0.60216, abs=1e-3)
    assert res.points[-1].value == pytest.approx(0.41)
    assert res.gait_lost_at is None
    for text in (res.stop_reason, res.summary):
        assert "coulomb_friction" in text and "last good cycle is at mu_c = 0.36" in text
    assert res.to_dict()["last_good_value"] == pytest.approx(0.36)


def test_a_jump_off_the_branch_is_retried_with_smaller_steps_then_reported(walker16):
    tried: list[float] = []
    res = C.continue_cycle(
        walker16,
        "b",
        0.07,
        STATE_16,
        (0, True),
        step=0.002,
        min_step=0.001,
        max_jump=1e-12,
        settings=FAST,
        on_section=True,
        progress=lambda p: tried.append(p.value),
    )
    # 0.067 rejected, retried at 0.066 (the smallest step), rejected: reported with the last good cycle
    assert tried == pytest.approx([0.065, 0.066])
    assert res.points[-1].status == "branch_jump" and res.last_good.value == pytest.approx(0.065)
    assert res.gait_lost_at == pytest.approx(0.066) and "branch_jump" in res.stop_reason


def test_continuation_down_in_b_grows_its_step_and_stays_on_the_gait(walker16):
    res = C.continue_cycle(
        walker16.replace(com_distance=0.065),
        "b",
        0.075,
        STATE_16,
        (0, True),
        step=0.002,
        max_step=0.004,
        settings=FAST,
        on_section=True,
        stop_when_lost=False,
    )
    values = [p.value for p in res.points]
    assert values == pytest.approx([0.065, 0.067, 0.07, 0.074, 0.075])
    assert all(p.stable for p in res.points) and res.stop_reason == "reached b = 0.075"
    periods = [p.period for p in res.points]
    assert periods == sorted(periods, reverse=True)  # the period falls as b grows (0.602 s -> 0.594 s at 0.067)


def test_basin_sweep_task_at_16_percent_has_a_gait():
    # the sweeps reported no_gait for all 8 POIs at 16 %; a task now gets onto the gait and starts tracing
    from walker_analysis.stability.basin.study import basin_payload, evaluate_basin

    r = evaluate_basin(basin_payload("table5_5", 0.065, 2, max_evaluations=12, wall_time_limit=60.0))
    assert r["outcome"] in ("ok", "edge_open"), r.get("error")
    assert r["cycle"]["step_period"] == pytest.approx(0.60216, abs=2e-4) and r["cycle"]["drift"] < 1e-5
    assert r["com_fraction"] == pytest.approx(0.16, abs=0.001)
