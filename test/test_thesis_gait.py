"""Thesis section 5.2 and the validation trials of 5.4: the gaits the initial conditions (5.1)/(5.2) lead to,
the fast path against the reference path, and trials L#1-L#6."""

import numpy as np
import pytest

from walker_sim.continuation import continue_gait
from walker_sim.gait import relative_step_change
from walker_sim.params import load_params
from walker_sim.simulation import simulate

pytestmark = pytest.mark.slow  # a numerical study or CLI runs of several seconds each


def _settled(steps, by_step=15, tol=1e-4):
    change = relative_step_change(steps)
    # change[k] compares step k+2 with step k+1 (1-based): the change "at step 15" is change[13]
    return change[by_step - 2 :].max() < tol


@pytest.fixture(scope="module")
def table5_1():
    return load_params("table5_1")


def test_proposed_model_from_5_1_settles_into_a_period_one_gait(table5_1):
    result = simulate(table5_1, "hunt_crossley", 30.0)
    assert result.fell is None
    assert len(result.steps) >= 50
    assert _settled(result.steps)
    legs = [s.stance_leg for s in result.steps]
    assert all(a != b for a, b in zip(legs, legs[1:]))  # the legs alternate
    last = result.steps[-1]
    assert 0.3 < last.step_period < 1.0 and 0.1 < last.step_length < 0.3 and last.hip_velocity > 0.2


def test_initial_condition_5_1_lies_on_the_cycle_except_theta1(table5_1):
    """On the cycle, at the stance angle of (5.1), every state but theta1 agrees with (5.1) to 1 %: this pins
    the exponents read for k_s, k_d, sigma_0 and the decimal points of gamma and M. theta1 (printed '01399')
    is -0.060 rad on the cycle, not -0.1399: the swing leg of (5.1) lags the cycle's by 0.08 rad."""
    result = simulate(table5_1, "hunt_crossley", 10.0, sample_rate=10000)
    strikes = result.heel_strikes
    t0, t1, leg = strikes[-3].time, strikes[-2].time, strikes[-3].leg
    s = result.samples[(result.samples[:, 0] > t0) & (result.samples[:, 0] < t1)]
    theta_stance = s[:, 3 + leg]
    k = np.nonzero((theta_stance[:-1] >= 0.0512) & (theta_stance[1:] < 0.0512))[0][0] + 1
    q = s[k, 1:11].copy()
    if leg == 0:  # relabel: (5.1) has leg 2 in stance
        q = q[[0, 1, 3, 2, 4, 5, 7, 6, 9, 8]]
    ic = np.array(table5_1.initial_state_hunt_crossley)
    for i in (1, 3, 4, 6, 7, 8, 9):
        assert q[i] == pytest.approx(ic[i], rel=0.01), f"state {i}"
    assert q[5] == pytest.approx(ic[5], abs=2e-4)  # ydot = 0.0048 m/s
    assert q[2] == pytest.approx(-0.0598, abs=2e-3)  # theta1: the one state (5.1) does not share


def test_fast_path_matches_the_reference_path(table5_1):
    fast = simulate(table5_1, "hunt_crossley", 2.5)
    ref = simulate(table5_1, "hunt_crossley", 2.5, integrator="reference")
    assert len(fast.steps) == len(ref.steps) >= 3
    for a, b in zip(fast.steps, ref.steps):
        assert a.heel_strike_time == pytest.approx(b.heel_strike_time, abs=1e-5)
        for name in ("step_period", "step_length", "hip_velocity"):
            assert getattr(a, name) == pytest.approx(getattr(b, name), rel=1e-4)


@pytest.mark.parametrize("variant", ["thesis", "derived", "printed"])
def test_impact_model_from_5_2_settles(table5_1, variant):
    result = simulate(table5_1, "impact", 30.0, impact_variant=variant)
    assert result.fell is None and len(result.steps) >= 50
    # the first swing from (5.2) ends at the strike angle it started from: the angles of (5.2) are on the gait
    first = result.heel_strikes[0]
    assert abs(first.sample[3]) == pytest.approx(0.2414, abs=2e-4)
    change = relative_step_change(result.steps)
    if variant == "derived":
        assert _settled(result.steps)
    elif variant == "thesis":
        # (5.2) is on this gait to its 4 printed digits: the steps agree to ~1e-4 from the first one, and the
        # rest decays slowly (multipliers |0.959|, a complex pair)
        assert change.max() < 2e-4 and change[-10:].max() < 2e-5
    else:
        # the printed-as-read map converges more slowly: 1.9e-4 at step 15, below 1e-6 by step 30
        assert change[13] < 1e-3 and change[28:].max() < 1e-6


def test_impact_variants_settle_on_different_gaits(table5_1):
    """Only the thesis map (point-mass legs in the impact) has (5.2) on its gait: T 0.4614 s, L 0.1569 m,
    v 0.4301 m/s (an independent implementation's numbers)."""
    last = {v: simulate(table5_1, "impact", 40.0, impact_variant=v).steps[-1] for v in ("thesis", "derived", "printed")}
    assert last["thesis"].lead_angle == pytest.approx(0.2414, abs=1e-4)
    assert last["thesis"].step_period == pytest.approx(0.4614, abs=1e-4)
    assert last["thesis"].step_length == pytest.approx(0.1569, abs=1e-4)
    assert last["thesis"].hip_velocity == pytest.approx(0.4301, abs=1e-4)
    assert last["derived"].lead_angle == pytest.approx(0.2668, abs=1e-3)
    assert last["printed"].lead_angle == pytest.approx(0.1867, abs=1e-3)


@pytest.fixture(scope="module")
def trial_gaits():
    """Each trial's proposed-model gait, reached by continuation from L#4 (= Table 5.1 with IC 5.1)."""
    gaits = {}
    for chain in (("L4", "L5", "L6"), ("L4", "L3", "L2", "L1")):
        start, state, support = load_params("trial_L4"), None, None
        for label in chain[1:]:
            target = load_params(f"trial_{label}")
            r = continue_gait(
                start,
                target,
                "hunt_crossley",
                initial_state=state,
                initial_support=support,
                stages=4 if label != "L6" else 8,
                steps_per_stage=20,
            )
            gaits[label] = r
            start, state, support = target, r.state, r.support
    gaits["L4"] = simulate(load_params("trial_L4"), "hunt_crossley", 20.0)
    return gaits


def test_proposed_model_walks_at_all_six_trials(trial_gaits):
    lengths = {}
    for label in ("L1", "L2", "L3", "L4", "L5", "L6"):
        r = trial_gaits[label]
        assert r.fell is None, f"{label}: {r.fell}"
        steps = r.simulator.steps if hasattr(r, "simulator") else r.steps
        assert len(steps) >= 20
        lengths[label] = np.mean([s.step_length for s in steps[-4:]])
    # the step length shrinks as the centre of mass moves down the leg (b/l 33 % -> 56 %, figure 5.4a)
    values = [lengths[f"L{i}"] for i in range(1, 7)]
    assert all(a > b for a, b in zip(values, values[1:]))


def test_direct_start_at_l6_falls_but_continuation_walks():
    direct = simulate(load_params("trial_L6"), "hunt_crossley", 10.0)
    assert direct.fell is not None and len(direct.steps) < 5
