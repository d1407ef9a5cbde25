"""Limit cycle by Newton shooting + Floquet multipliers from the variational equations,
continuation of the gait (item 2) and the study CLIs."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from walker_analysis.stability import variational as var
from walker_analysis.stability.cycle import limit_cycle as lc
from walker_ros import contract as C
from walker_sim import hunt_crossley as hc
from walker_sim.params import load_params
from walker_sim.simulation import Simulator

pytestmark = pytest.mark.slow  # a numerical study or CLI runs of several seconds each


@pytest.fixture(scope="module")
def params():
    return load_params("table5_1")


@pytest.fixture(scope="module")
def cycle(params):
    outcome = lc.find_limit_cycle(params, np.array(params.initial_state_hunt_crossley))
    assert outcome.status == "converged", outcome.message
    return outcome.cycle


def test_cycle_is_the_simulated_table_5_1_gait(cycle):
    # docs/physics.md: the simulator settles from (5.1) into period 0.49075 s, 0.16613 m, 0.42915 m/s
    assert cycle.period == pytest.approx(0.49075, abs=2e-5)
    assert cycle.step_length == pytest.approx(0.16613, abs=2e-5)
    assert cycle.hip_velocity == pytest.approx(0.42915, abs=2e-5)
    assert cycle.newton[-1].residual < 1e-7
    assert len(cycle.newton) <= 8


def test_fixed_point_maps_onto_itself_and_lies_on_the_section(params, cycle):
    m = lc.step_map(params, cycle.fixed_point, with_variational=False)
    assert np.max(np.abs((m.end - cycle.fixed_point) / lc.STATE_SCALE)) < 1e-6
    # leg 2's foot at the ramp, leg 1 (old stance) still penetrating
    p = params.as_array()
    assert abs(hc.contact_height(cycle.fixed_point, p, 1)) < 1e-12
    assert hc.contact_height(cycle.fixed_point, p, 0) < 0.0


def test_one_step_map_jacobian_matches_finite_differences(params, cycle):
    settings = lc.CycleSettings(rtol=1e-11)
    m = lc.step_map(params, cycle.fixed_point, settings)
    fd = np.zeros((10, 10))
    for j in range(1, 10):
        e = np.zeros(10)
        e[j] = 1e-4 * lc.STATE_SCALE[j]
        plus = lc.step_map(params, cycle.fixed_point + e, settings, with_variational=False).end
        minus = lc.step_map(params, cycle.fixed_point - e, settings, with_variational=False).end
        fd[:, j] = (plus - minus) / (2 * e[j])
    scale = lc.STATE_SCALE
    scaled_fd = fd[1:, 1:] / scale[1:, None] * scale[None, 1:]
    scaled_var = m.dG[1:, 1:] / scale[1:, None] * scale[None, 1:]
    assert np.max(np.abs(scaled_fd - scaled_var)) < 1e-3 * np.max(np.abs(scaled_var))


def test_monodromy_keeps_the_flow_direction_and_x(params, cycle):
    f0 = hc.rhs(cycle.fixed_point, params.as_array(), 0, True, True)
    assert np.max(np.abs(cycle.monodromy @ f0 - f0)) < 1e-3 * np.max(np.abs(f0))
    e_x = np.eye(10)[0]
    assert np.allclose(cycle.monodromy @ e_x, e_x, atol=1e-12)


def test_floquet_exponents(cycle):
    lam = cycle.floquet_exponents
    assert np.all(np.diff(lam) <= 1e-9)
    # two neutral exponents (the flow direction and the translation in x)
    assert np.sum(np.abs(lam) < 0.01) == 2
    # stable: every other multiplier inside the unit circle, also those of the Poincare map
    assert np.all(lam[2:] < -0.1)
    assert cycle.stable
    assert np.max(np.abs(lc.nontrivial_multipliers(cycle.poincare_multipliers))) < 0.5
    # the dense eigen-solve loses the bristle modes (multipliers ~e^-27000 and e^-140000); the product QR has them
    assert np.sum(np.isnan(cycle.floquet_multipliers)) >= 2
    assert lam[-1] < -1e5 and lam[-2] < -1e4
    # where both resolve a real multiplier, dense and product QR agree
    assert cycle.exponents_qr[5] == pytest.approx(lam[5], rel=1e-4)


def test_exponent_sum_is_the_mean_trace_of_the_jacobian(params, cycle):
    # independent of the variational integrator: tr J averaged over samples of the simulated step (Liouville)
    sim = Simulator(params, "hunt_crossley", cycle.fixed_point, smooth=True, rtol=1e-10, initial_support=(0, True))
    times = np.linspace(0.0, cycle.period, 40001)
    rows = sim.advance(cycle.period + 1e-9, times).samples
    p = params.as_array()
    trace = [np.trace(hc.jacobian(r[1:11], p, int(r[11]), bool(r[12] > 0.5), True)) for r in rows]
    mean_trace = np.trapezoid(trace, rows[:, 0]) / (rows[-1, 0] - rows[0, 0])
    assert np.sum(cycle.floquet_exponents) == pytest.approx(mean_trace, rel=2e-3)
    assert np.sum(cycle.floquet_exponents) == pytest.approx(cycle.trace_mean, rel=1e-6)


def test_seed_at_a_hand_off_state_finds_the_same_gait(params, cycle):
    sim = Simulator(params, "hunt_crossley", params.initial_state_hunt_crossley, smooth=True)
    sim.advance(3.0)
    state, support = sim.handoff()
    outcome = lc.find_limit_cycle(params, state, support, lc.CycleSettings(settle_steps=1))
    assert outcome.found
    assert outcome.cycle.period == pytest.approx(cycle.period, abs=1e-8)


def test_a_state_that_falls_gives_a_typed_result(params):
    falling = np.array(params.initial_state_hunt_crossley)
    falling[6] = 12.0  # swing leg thrown forward far too fast
    outcome = lc.find_limit_cycle(params, falling)
    assert not outcome.found
    assert outcome.status == "fell"
    assert "no gait found near this state" in outcome.message and "fell at step" in outcome.message


def test_a_section_never_crossed_is_reported(params):
    standing = np.array(params.initial_state_hunt_crossley)
    standing[2:4] = [0.3, -0.3]  # wide stance at rest: it never takes a step
    standing[4:8] = 0.0
    standing[1] = params.leg_length * np.cos(0.3) - 0.0005
    outcome = lc.find_limit_cycle(params, standing, settings=lc.CycleSettings(step_time_limit=0.5))
    assert not outcome.found
    assert outcome.status in ("no_crossing", "fell")


def test_newton_limits_give_typed_results(params):
    few = lc.find_limit_cycle(
        params,
        np.array(params.initial_state_hunt_crossley),
        settings=lc.CycleSettings(max_iterations=1, settle_steps=1),
    )
    assert few.status == "diverged" and "no gait found near this state" in few.message
    late = lc.find_limit_cycle(
        params,
        np.array(params.initial_state_hunt_crossley),
        settings=lc.CycleSettings(wall_time_limit=0.0, settle_steps=1),
    )
    assert late.status == "timeout"


def test_product_qr_resolves_a_known_spectrum():
    # constant diagonal J: the exponents are the diagonal, even 1e5 apart (no dense eigen-solve can)
    rates = np.array([0.0, -1.0, -2.0, -3.0, -5.0, -50.0, -100.0, -300.0, -6e4, -3e5])
    omegas = np.array([np.diag(rates) * 0.01 for _ in range(10)])
    lam = lc.product_qr_exponents(omegas, 0.1, cycles=6, average=2, permutation=np.arange(10))
    assert np.allclose(lam, rates, rtol=1e-9, atol=1e-9)
    # with the legs relabelled each step, swapped pairs have the geometric mean (a +-sqrt pair)
    swapped = lc.product_qr_exponents(omegas, 0.1, cycles=6, average=2)
    assert np.allclose(swapped[[2, 3]], -2.5) and np.allclose(swapped[[8, 9]], -1.8e5)


def test_expm_matches_scipy():
    from scipy.linalg import expm

    rng = np.random.default_rng(3)
    A = rng.normal(size=(10, 10)) * 3.0
    out = np.empty((10, 10))
    var.expm_into(A, out, var.expm_workspace())
    assert np.allclose(out, expm(A), rtol=1e-10, atol=1e-10 * np.abs(expm(A)).max())


def test_l6_is_near_period_doubling(cycle):
    # docs/physics.md: L#6 (b = 0.2313 m, r_g = 0.1146 m) reached by continuation alternates, multiplier ~ -0.98;
    # Newton shooting gets there straight from the L#4 (Table 5.1) cycle, where a simulation from (5.1) falls
    l6 = load_params("trial_L6")
    outcome = lc.find_limit_cycle(l6, cycle.fixed_point, (0, True), on_section=True)
    assert outcome.found, outcome.message
    mu = lc.nontrivial_multipliers(outcome.cycle.poincare_multipliers)
    critical = mu[np.argmax(np.abs(mu))]
    assert abs(critical.imag) < 1e-9 and critical.real == pytest.approx(-0.98, abs=0.01)
    assert outcome.cycle.period == pytest.approx(0.5290, abs=2e-4)
    assert outcome.cycle.stable


def test_continuation_finds_the_period_doubling_in_b(params, cycle):
    from walker_analysis.stability.continuation.follow import continue_cycle

    near = dataclasses.replace(params, com_distance=0.233)
    res = continue_cycle(
        near,
        "b",
        0.25,
        cycle.fixed_point,
        (0, True),
        step=0.005,
        on_section=True,
        settings=lc.CycleSettings(rtol=1e-8, rtol_monodromy=1e-9),
    )
    values = [p.value for p in res.points]
    assert values == pytest.approx([0.233, 0.238, 0.243])
    assert res.points[1].stable and not res.points[2].stable
    assert res.stability_lost_at == pytest.approx(0.243)
    assert res.points[2].critical_multiplier.real < -1.0
    assert "period doubling" in res.summary and res.stable_range() == pytest.approx((0.233, 0.238))


def test_continuation_reports_a_lost_gait(params):
    falling = np.array(params.initial_state_hunt_crossley)
    falling[6] = 12.0
    from walker_analysis.stability.continuation.follow import continue_cycle

    res = continue_cycle(params, "b", 0.25, falling, step=0.01)
    assert res.gait_lost_at == pytest.approx(params.com_distance) and "gait lost" in res.summary


def test_cycle_cli_writes_results_and_types_failures(tmp_path):
    from walker_analysis.stability.cli import main

    assert main(["cycle", "--params", "table5_1", "--rtol", "1e-8", "--out", str(tmp_path / "ok")]) == 0
    data = json.loads((tmp_path / "ok" / "cycle.json").read_text())
    assert data["status"] == "converged" and data["stable"]
    assert data["step_period_s"] == pytest.approx(0.49075, abs=2e-5)
    assert (tmp_path / "ok" / "cycle_multipliers.csv").read_text().count("\n") == 11
    assert (tmp_path / "ok" / "cycle_multipliers.png").stat().st_size > 0
    state = list(load_params("table5_1").initial_state_hunt_crossley)
    state[6] = 12.0
    assert (
        main(
            [
                "cycle",
                "--params",
                "table5_1",
                "--initial-state",
                ",".join(map(str, state)),
                "--out",
                str(tmp_path / "fall"),
            ]
        )
        == 1
    )
    assert json.loads((tmp_path / "fall" / "cycle.json").read_text())["status"] == "fell"
    assert main(["cycle", "--params", "no_such_set", "--out", str(tmp_path / "bad")]) == 2
    assert main(["cycle", "--params", "table5_1", "--initial-state", "1,2,3", "--out", str(tmp_path / "bad")]) == 2


def test_cycle_from_a_recorded_trial_bag(tmp_path):
    # "I recorded this trial" -> "how stable is this gait" in one command
    from walker_analysis.stability.cli import main
    from walker_daq.bags.metadata import CUSTOM_DATA_KEY, TrialMetadata
    from walker_daq.bags.writer import BagWriter

    meta = TrialMetadata(trial_label="L#4", source="simulation")
    meta.set_params("trial_L4")
    meta.simulation = {
        "model": "hunt_crossley",
        "initial_state": list(load_params("trial_L4").initial_state_hunt_crossley),
    }
    with BagWriter(tmp_path / "trial") as writer:
        writer.add_topic(C.ENCODERS.bag_name, "sensor_msgs/msg/JointState")
        writer.set_custom_data(CUSTOM_DATA_KEY, meta.to_json())
    assert main(["cycle", "--bag", str(tmp_path / "trial"), "--rtol", "1e-8", "--out", str(tmp_path / "out")]) == 0
    data = json.loads((tmp_path / "out" / "cycle.json").read_text())
    assert "L#4" in data["seed"] and data["stable"]
    assert data["step_period_s"] == pytest.approx(0.49075, abs=2e-5)  # L#4 is the Table 5.1 walker


def test_a_point_of_interest_section_gives_the_same_cycle(params, cycle):
    # multipliers of a periodic orbit do not depend on the section: POI 2 (swing leg vertical, table 4.1)
    outcome = lc.find_limit_cycle(
        params, np.array(params.initial_state_hunt_crossley), settings=lc.CycleSettings(section="poi2")
    )
    assert outcome.found, outcome.message
    poi = outcome.cycle
    assert abs(poi.fixed_point[3]) < 1e-9 and poi.fixed_point[7] > 0  # swing leg (2) vertical, rising
    assert poi.period == pytest.approx(cycle.period, abs=1e-8)
    assert poi.step_length == pytest.approx(cycle.step_length, abs=1e-8)
    assert np.allclose(poi.floquet_exponents[2:8], cycle.floquet_exponents[2:8], rtol=1e-3)
    mu_poi = np.sort(np.abs(lc.nontrivial_multipliers(poi.poincare_multipliers)))[::-1][:3]
    mu_hs = np.sort(np.abs(lc.nontrivial_multipliers(cycle.poincare_multipliers)))[::-1][:3]
    # the POI 2 section's multipliers are good to ~3e-3 only: tightening rtol 1e-9 -> 1e-10
    # moves its pair 0.42995 -> 0.42884 and the heel strike's 0.429423 -> 0.429412; an AVX2 machine put the two
    # sections 1.23e-3 apart at the defaults (the earlier one within 1e-3). The invariant, to that accuracy:
    assert np.allclose(mu_poi, mu_hs, rtol=5e-3)
    with pytest.raises(ValueError, match="section"):
        lc.section_code("poi9")
