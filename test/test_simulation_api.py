"""The simulation API: typed results for falls, ground truth per step, chunking, bad input."""

import math

import numpy as np
import pytest

from walker_sim import gait
from walker_sim.params import ParameterError, load_params
from walker_sim.simulation import SAMPLE_COLUMNS, Simulator, simulate


@pytest.fixture(scope="module")
def p():
    return load_params("table5_1")


def test_a_falling_walker_ends_with_a_typed_result(p):
    # standing still on the stance leg with the other foot in the air: it topples
    r = simulate(p, "hunt_crossley", 6.0, [0, 0.4114, -0.1399, 0.0512, 0, 0, 0, 0, 0, 0])
    assert r.fell is not None and r.fell.startswith("fell")
    assert r.duration < 6.0 and r.steps == []
    r = simulate(p, "impact", 5.0, [0.2414, -0.2414, 0.5, 0.0])  # stance leg rotating backwards
    assert r.fell is not None and "fell" in r.fell


def test_no_heel_strike_within_the_timeout_is_reported(p):
    # a walker that never reaches the next heel strike in time (timeout shorter than a step)
    r = simulate(p, "hunt_crossley", 5.0, heel_strike_timeout=0.2)
    assert r.fell == "stopped: no heel strike within 0.2 s"
    assert r.duration == pytest.approx(0.2, abs=1e-9)


def test_wall_time_limit_stops_a_run(p):
    r = simulate(p, "hunt_crossley", 1000.0, wall_time_limit=0.05)
    assert r.fell is not None and r.fell.startswith("wall-time limit")
    assert r.duration < 1000.0


def test_bad_input_names_the_field(p):
    with pytest.raises(ParameterError, match="initial_state: must have 10 elements, got 4"):
        Simulator(p, "hunt_crossley", [0.0, 0.0, 0.0, 0.0])
    with pytest.raises(ParameterError, match="initial_state: must have 4 elements"):
        Simulator(p, "impact", np.zeros(10))
    with pytest.raises(ParameterError, match="model"):
        Simulator(p, "rimless_wheel")
    with pytest.raises(ParameterError, match="impact_variant"):
        Simulator(p, "impact", impact_variant="guess")
    with pytest.raises(ParameterError, match="duration"):
        simulate(p, duration=-1.0)
    with pytest.raises(ParameterError, match="initial_state: must contain only finite"):
        Simulator(p, "impact", [0.1, math.nan, 0.0, 0.0])


def test_ground_truth_steps_are_consistent_with_the_state(p):
    r = simulate(p, "hunt_crossley", 5.0, sample_rate=1000)
    assert len(r.steps) >= 8
    for prev, step in zip(r.steps, r.steps[1:]):
        assert step.step_period == pytest.approx(step.heel_strike_time - prev.heel_strike_time, rel=1e-12)
        assert step.stance_leg != prev.stance_leg
    for step in r.steps:
        q = np.array(step.state)
        lead, trail = q[2 + step.stance_leg - 1], q[2 + (2 - step.stance_leg)]
        assert step.lead_angle == lead and step.trail_angle == trail and lead > 0 > trail
        assert step.step_length == pytest.approx(
            gait.step_length(lead, trail, p.leg_length, p.foot_radius, p.foot_offset), rel=1e-12
        )
        # at touchdown the striking foot is at the ramp and carries no load yet; the other carries the walker
        n_strike, n_other = step.normal_force[step.stance_leg - 1], step.normal_force[2 - step.stance_leg]
        assert n_strike == pytest.approx(0.0, abs=1.0) and n_other > 0.5 * p.total_mass * p.gravity
    # hip velocity from the sampled hip path over the last step
    last = r.steps[-1]
    t = r.samples[:, 0]
    x = r.samples[:, SAMPLE_COLUMNS.index("x_hip")]
    x0, x1 = np.interp([last.heel_strike_time - last.step_period, last.heel_strike_time], t, x)
    assert last.hip_velocity == pytest.approx((x1 - x0) / last.step_period, rel=1e-3)
    # and the rolling-foot estimate (3.4) from the angles agrees with it to a few per cent (sole compression, slip)
    prev = r.steps[-2]
    v34 = gait.hip_velocity_rolling(
        prev.lead_angle, last.trail_angle, last.step_period, p.leg_length, p.foot_radius, p.foot_offset
    )
    assert v34 == pytest.approx(last.hip_velocity, rel=0.03)


def test_advancing_in_small_chunks_gives_the_same_gait(p):
    whole = simulate(p, "hunt_crossley", 3.0)
    sim = Simulator(p, "hunt_crossley")
    times = np.arange(0, 3001) / 1000.0
    for k in range(0, 3000, 10):  # the node's 10 ms chunks
        sim.advance(times[k + 10], times[k + 1 : k + 11])
    assert len(sim.steps) == len(whole.steps)
    for a, b in zip(sim.steps, whole.steps):
        assert a.step_period == pytest.approx(b.step_period, rel=1e-5)
        assert a.step_length == pytest.approx(b.step_length, rel=1e-5)


def test_samples_are_on_the_requested_grid(p):
    for model in ("hunt_crossley", "impact"):
        r = simulate(p, model, 1.0, sample_rate=500)
        assert r.samples.shape == (501, len(SAMPLE_COLUMNS))
        np.testing.assert_allclose(r.samples[:, 0], np.arange(501) / 500.0, atol=1e-12)
        assert np.all(np.isfinite(r.samples))


def test_gait_functions_reduce_to_half_alpha_for_zero_offset():
    lead, trail = gait.lead_trail_angles(0.4, 0.4143, 0.086, 0.0)
    assert lead == pytest.approx(0.2) and trail == pytest.approx(-0.2)
    # with a foot offset both feet still touch the ramp at heel strike and lead - trail = alpha (3.1, 3.2)
    l, rho, d = 0.4143, 0.086, math.radians(8)
    lead, trail = gait.lead_trail_angles(0.4, l, rho, d)
    assert lead - trail == pytest.approx(0.4, abs=1e-12)
    depth = lambda th: l * math.cos(th) - rho * (math.cos(th - d) - 1)  # noqa: E731
    assert depth(lead) == pytest.approx(depth(trail), abs=1e-12)
