"""Basins of attraction (thesis 4.3, 5.5.2): the edge algorithm on the test curve, the stance-leg state
adjustment (4.15)-(4.19), the stability oracle on the Poincare section and the basin/sweep commands."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest

from walker_analysis.stability import basin as B
from walker_analysis.stability.basin import poi as P
from walker_analysis.stability.basin.geometry import segments_cross
from walker_analysis.testing import basin_shapes as S
from walker_sim import hunt_crossley as hc
from walker_sim.params import load_params

# ---------------------------------------------------------------------------------------------------------
# Algorithm 1 and the edge algorithm, model-free


@pytest.mark.parametrize("edge_at, first", [(0.37, 0.1), (0.37, 1.0), (5.0, 0.1)])
def test_binary_edge_search_brackets_the_edge(edge_at, first):
    calls = []

    def stable_at(r):
        calls.append(r)
        return r < edge_at

    br = B.binary_edge_search(stable_at, first, 1e-4)
    assert br.stable < edge_at <= br.unstable
    assert 0.5 * (br.unstable - br.stable) <= 1e-4
    assert br.evaluations == len(calls)
    # before the crossover the offsets double (stable) or halve (unstable): Algorithm 1
    if first < edge_at:
        assert calls[1] == pytest.approx(2 * calls[0])
    else:
        assert calls[1] == pytest.approx(0.5 * calls[0])


def test_binary_edge_search_without_an_edge_returns_none():
    assert B.binary_edge_search(lambda r: True, 0.1, 1e-3, max_step=10.0) is None


@pytest.fixture(scope="module")
def test_curve_edge():
    curve = S.test_curve(0.77, 15.0)
    return curve, B.find_edge(S.InsideCurve(curve), (0.0, 0.0), B.EdgeSettings(resolution=1e-2))


@pytest.mark.slow
def test_edge_algorithm_traces_the_thesis_test_curve(test_curve_edge):
    curve, edge = test_curve_edge
    assert edge.closed, edge.message
    # every edge point on the curve: within 1 % of the curve's size (x spans 2, y spans ~25)
    scaled = (edge.edge - 0) / np.array([2.0, 25.0])
    assert np.max(S.curve_distance(scaled, curve / np.array([2.0, 25.0]))) < 1e-2
    assert edge.area() == pytest.approx(B.polygon_area(curve), rel=2e-3)
    # the curve's acute tip needs the reverse protocol (the reason the test curve was made, 4.3.1)
    assert edge.reverse_events >= 1
    # same order of effort as the thesis's 872 evaluations at 1e-2 (measured here: 664 with the default arm)
    assert abs(edge.evaluations - 872) < 0.5 * 872


@pytest.mark.slow
def test_edge_agrees_with_a_900_cell_map(test_curve_edge):
    curve, edge = test_curve_edge
    grid = B.grid_search(S.InsideCurve(curve), np.linspace(-1.05, 1.05, 30), np.linspace(-17.0, 10.0, 30))
    assert grid.evaluations == 900
    assert B.grid_agreement(edge, grid) >= 0.995


# The tongue curves: closed, simple curves round the origin, x = -cos(phi + c) r, y = sin(phi) r,
# with narrow outward spikes along the upper half and inward notches along the lower half, of width ~ arm and
# ~ arm / 2 at half depth (depth 0.3), at several angles, sheared differently by c.
WIDE = (0, 2, 4, 6)  # the tongues as wide as the arm


@pytest.mark.slow
@pytest.mark.parametrize("resolution", [1e-2, 1e-4])
@pytest.mark.parametrize("arm", [0.08, 0.04])
@pytest.mark.parametrize("c", [0.0, 0.5, 0.77])
def test_edge_keeps_every_tongue_as_wide_as_the_arm(resolution, arm, c):
    shape = S.TongueCurve.spikes_and_notches(arm, c)
    edge = B.find_edge(shape, (0.0, 0.0), B.EdgeSettings(resolution=resolution, arm_radius=arm), scale=(1.0, 1.0))
    assert edge.closed, edge.message
    # every edge point within 2 x resolution x arm of the true edge (the arm angle is bisected to +-resolution)
    curve = shape.curve()
    assert np.max(S.curve_distance(edge.edge, curve)) <= 2 * resolution * arm
    # no tongue as wide as the arm is skipped: all of it lies within one arm of the trace (a tracer without the
    # reverse protocol on sharp turns leaves parts of them up to 1.8 arms away); the narrower ones may be cut at
    # their base
    for k in WIDE:
        assert S.trace_gap(shape.tongue_points(k), edge.edge) < arm, (k, shape.phi_k[k])
    # the tips and the notches' bottoms turn more than a right angle: the reverse protocol's finer arm
    assert edge.reverse_events >= 4
    # next to the grid baseline: a grid just fine enough to see each tongue once (spacing arm / 2 over the
    # curve's bounding box, edge located to +-arm / 4) needs more evaluations than the edge at 1e-4
    lo, hi = curve.min(axis=0), curve.max(axis=0)
    grid_points = np.prod(np.ceil((hi - lo) / (0.5 * arm)) + 1)
    assert edge.evaluations < 0.7 * grid_points
    assert edge.area() == pytest.approx(B.polygon_area(curve), rel=2e-2)


@pytest.mark.slow
@pytest.mark.parametrize("arm", [0.08, 0.04])
@pytest.mark.parametrize("c", [0.0, 0.77])
def test_edge_keeps_tongues_wider_than_the_arm(arm, c):
    # an independent test curve: spikes and notches 0.1-0.3 wide at half depth (1.25-7.5 arms); a tracer without
    # the reverse protocol on sharp turns leaves the 0.1-wide notch 1.09 arms from its trace at c = 0, arm 0.08
    shape = S.TongueCurve(
        c, [(0.5, 0.1, 1), (1.5, 0.2, 1), (2.5, 0.3, 1), (3.6, 0.1, -1), (4.6, 0.2, -1), (5.6, 0.3, -1)]
    )
    edge = B.find_edge(shape, (0.0, 0.0), B.EdgeSettings(resolution=1e-2, arm_radius=arm), scale=(1.0, 1.0))
    assert edge.closed, edge.message
    assert np.max(S.curve_distance(edge.edge, shape.curve())) <= 2 * 1e-2 * arm
    for k in range(6):
        assert S.trace_gap(shape.tongue_points(k), edge.edge) < arm, k


class TaperedTongue:
    """The unit disc with one tongue along ``angle``, half-width 0.03 (1 - (r - 1))^3 out to r = 2: its tip
    tapers below any sweep's angular steps (like the filaments of the walker's 20 % basins)."""

    def __init__(self, angle: float):
        self.angle = angle

    def __call__(self, q) -> bool:
        r = float(np.hypot(*q))
        if r < 1.0:
            return True
        if r >= 2.0:
            return False
        off = abs((math.atan2(q[1], q[0]) - self.angle + math.pi) % (2.0 * math.pi) - math.pi) * r
        return off < 0.03 * (2.0 - r) ** 3


def test_a_lost_edge_is_recovered_or_typed_within_a_bounded_effort():
    settings = B.EdgeSettings(resolution=1e-2, arm_radius=0.1)
    without = dataclasses.replace(settings, max_recoveries=0, protocols=B.protocol_names(without=("filament_cut",)))
    # along 1 rad the trace loses the edge on the tongue's tip; stepping back over the lost points closes it
    assert not B.find_edge(TaperedTongue(1.0), (0.0, 0.0), without, scale=(1.0, 1.0)).closed
    edge = B.find_edge(TaperedTongue(1.0), (0.0, 0.0), settings, scale=(1.0, 1.0))
    assert edge.closed and 1 <= edge.recovery_events <= settings.max_recoveries
    assert edge.area() == pytest.approx(math.pi + 0.015, abs=5e-3)  # the disc + the tongue's 0.06 / 4
    # along 0.3 rad it is lost again each time: without the filament cut, a typed "edge lost" after max_recoveries,
    # not the whole budget
    uncut = dataclasses.replace(settings, protocols=B.protocol_names(without=("filament_cut",)))
    lost = B.find_edge(TaperedTongue(0.3), (0.0, 0.0), uncut, scale=(1.0, 1.0))
    assert not lost.closed and lost.message.startswith("edge lost")
    assert lost.recovery_events == settings.max_recoveries and lost.evaluations < 0.25 * settings.max_evaluations
    assert lost.cuts == []


def test_a_filament_thinner_than_the_sweep_is_cut_and_the_edge_closes():
    settings = B.EdgeSettings(resolution=1e-2, arm_radius=0.1)
    edge = B.find_edge(TaperedTongue(0.3), (0.0, 0.0), settings, scale=(1.0, 1.0))
    assert edge.closed and edge.message == "closed", edge.message
    assert edge.recovery_events == settings.max_recoveries and 1 <= len(edge.cuts) <= 2
    assert edge.evaluations < 0.3 * settings.max_evaluations
    # the cut is on the tongue (angle 0.3 rad, between the disc and the tip at r = 2), and the area lies between
    # the disc's without the cut-off part of the tongue and the whole shape's plus the cut's bound
    for start, end, arm in edge.cuts:
        assert abs(math.atan2(start[1], start[0]) - 0.3) < 0.05 and 1.0 <= np.hypot(*start) < 2.0
        assert np.hypot(end[0] - start[0], end[1] - start[1]) <= arm * (1 + 1e-9)
    assert math.pi - 0.02 < edge.area() < math.pi + 0.015 + edge.cut_area_bound()
    # every edge point lies on the shape's edge or on a cut's chord
    ok = [TaperedTongue(0.3)(q * (1 - 0.02)) and not TaperedTongue(0.3)(q * 1.02) for q in edge.edge]
    assert np.mean(ok) > 0.9


@pytest.mark.slow
def test_backtracking_protocol_on_a_comb_of_notches():
    # a comb of notches 1/8 arm wide, 1/2 arm apart all round: the arm jumps between the teeth and its path
    # crosses itself; the backtracking protocol drops points and shortens the arm, and the edge still closes
    # with every point on the true edge
    arm = 0.08
    shape = S.TongueCurve(0.5, [(p, arm / 8, -1) for p in np.arange(0.0, 2 * math.pi - 1e-9, 0.5 * arm)], depth=0.2)
    edge = B.find_edge(shape, (0.0, 0.0), B.EdgeSettings(resolution=1e-2, arm_radius=arm), scale=(1.0, 1.0))
    assert edge.backtrack_events >= 1
    assert edge.closed, edge.message
    assert np.max(S.curve_distance(edge.edge, shape.curve())) <= 2 * 1e-2 * arm
    # the comb's teeth are narrower than the arm: the trace may cut across them, but not deeper than the comb
    base = (
        np.column_stack([-np.cos(np.linspace(0, 2 * math.pi, 2000)), np.sin(np.linspace(0, 2 * math.pi, 2000))])
        @ shape.shear.T
    )
    assert S.trace_gap(base, edge.edge) < 0.2


def test_tongue_curve_is_what_it_says():
    arm = 0.08
    shape = S.TongueCurve.spikes_and_notches(arm, 0.77)
    assert shape(np.zeros(2)) and not shape(np.array([2.0, 0.0]))
    for k, (phi, width, sign) in enumerate(zip(shape.phi_k, shape.width_k, shape.sign_k)):
        # the width across the tongue at half depth is the stated one, after the shear
        w = shape._angular_width[k]
        grid = phi + np.linspace(-w, w, 20001)
        half = np.flatnonzero(np.diff(np.sign(np.abs(shape.radius(grid) - 1.0) - 0.15)))
        p1, p2 = shape.points(grid[half[[0, -1]]])
        tip, base = shape.points(np.array([phi]))[0], np.array([-math.cos(phi), math.sin(phi)]) @ shape.shear.T
        axis = (tip - base) / np.hypot(*(tip - base))
        assert abs(np.dot(p2 - p1, [-axis[1], axis[0]])) == pytest.approx(width, rel=5e-3)
        assert np.hypot(*(tip - base)) == pytest.approx(0.3 * np.hypot(*(base - 0)), rel=1e-6)
        assert shape(base + 0.5 * (tip - base)) == (sign > 0)  # half way up: inside a spike, not a notch
    with pytest.raises(ValueError, match="c="):
        S.TongueCurve(2.0, [])


def test_edge_is_clockwise_from_the_positive_axis_2():
    edge = B.find_edge(
        lambda p: math.hypot(p[0] - 1.0, (p[1] - 2.0) / 3.0) < 0.5, (1.0, 2.0), B.EdgeSettings(resolution=1e-3)
    )
    assert edge.closed
    first = edge.edge[0]
    assert first[0] == pytest.approx(1.0, abs=1e-9) and first[1] == pytest.approx(3.5, rel=2e-3)
    x, y = edge.edge[:, 0] - 1.0, edge.edge[:, 1] - 2.0
    signed = 0.5 * (np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))
    assert signed < 0  # clockwise
    assert abs(signed) == pytest.approx(math.pi * 0.5 * 1.5, rel=2e-3)


def test_unstable_centre_and_budget_are_typed_results():
    no_basin = B.find_edge(lambda p: False, (0.0, 0.0))
    assert not no_basin.closed and "centre" in no_basin.message and no_basin.evaluations == 1
    small = B.find_edge(lambda p: math.hypot(*p) < 1.0, (0.0, 0.0), B.EdgeSettings(max_evaluations=50))
    assert not small.closed and "budget" in small.message and small.evaluations == 50


def test_next_angle_guess_extrapolates_a_circle():
    arm = 0.08
    a = math.pi / 2 - arm * np.arange(10)  # clockwise on the unit circle, one arm apart
    pts = [np.array([math.cos(t), math.sin(t)]) for t in a]
    exact = a[-1] - 0.5 * math.pi - 0.5 * arm  # the chord to the next point one arm further
    previous = math.atan2(*(pts[-1] - pts[-2])[::-1])
    for n in (3, 4, 10):  # a circle arc through the last points: exact
        assert B.next_angle_guess(pts[-n:], arm, previous) == pytest.approx(exact, abs=1e-4)
    assert B.next_angle_guess(pts[-2:], arm, previous) == pytest.approx(previous)  # two points: a line
    assert B.next_angle_guess(pts[:1], arm, 0.3) == 0.3
    # a corner among the last points (turns of both signs): the straight line, not the corner's turn again
    corner = [np.array([0.0, 0.0]), np.array([arm, 0.0]), np.array([arm, -arm]), np.array([2 * arm, -arm])]
    assert B.next_angle_guess(corner, arm, 0.0) == pytest.approx(0.0)


def test_segments_cross():
    o = np.zeros(2)
    assert segments_cross(o, np.array([1.0, 1.0]), np.array([0.0, 1.0]), np.array([1.0, 0.0]))
    assert not segments_cross(o, np.array([1.0, 0.0]), np.array([0.0, 1.0]), np.array([1.0, 1.0]))


def test_area_only_within_half_pi_of_the_centre():
    square = np.array([[-2.0, -1.0], [2.0, -1.0], [2.0, 1.0], [-2.0, 1.0]])
    assert B.polygon_area(square) == pytest.approx(8.0)
    assert B.polygon_area(square, (0.0, 0.0), 0.5 * math.pi) == pytest.approx(2 * math.pi)
    assert B.polygon_area(square, (1.0, 0.0), 0.5 * math.pi) == pytest.approx(2 * (1.0 + 0.5 * math.pi))


# ---------------------------------------------------------------------------------------------------------
# the walker: state adjustment, cycle on the section, the oracle


@pytest.fixture(scope="module")
def walker():
    return load_params("table5_5")


@pytest.fixture(scope="module")
def gait(walker):
    return P.gait_state(walker)


@pytest.fixture(scope="module")
def cycles(walker, gait):
    return {k: P.cycle_at_poi(walker, P.point_of_interest(k), *gait) for k in (1, 3, 5)}


def test_points_of_interest():
    assert [P.point_of_interest(k).perturbed_leg for k in range(1, 9)] == ["swing"] * 4 + ["stance"] * 4
    assert P.point_of_interest(6).event == 2
    with pytest.raises(P.POIError, match="1..8"):
        P.point_of_interest(9)


def test_section_crossings_are_interpolated():
    t = np.arange(0.01, 1.6, 5e-3)
    samples = np.zeros((t.size, 13))
    samples[:, 0] = t
    samples[:, 3] = np.sin(2 * np.pi * t)  # theta1: the swing leg (stance column = 1)
    samples[:, 7] = 2 * np.pi * np.cos(2 * np.pi * t)  # theta1_dot
    samples[:, 11] = 1.0
    rising = P.find_crossings(samples, 2)  # E2: theta_sw = 0 rising
    assert [round(c.time, 9) for c in rising] == [1.0]
    assert rising[0].row[7] == pytest.approx(2 * np.pi, rel=1e-5) and rising[0].stance == 1
    foremost = P.find_crossings(samples, 4)  # E4: theta_dot_sw = 0 falling, at t = 0.25, 1.25
    assert [c.time for c in foremost] == pytest.approx([0.25, 1.25], abs=1e-7)
    assert P.find_crossings(samples, 3) == []  # no stance-leg motion: the section is not crossed
    samples[:, 11] = 0.0  # now leg 1 is the stance leg: its angle falls at 0.5, 1.5
    assert [c.time for c in P.find_crossings(samples, 3)] == pytest.approx([0.5, 1.5], abs=1e-7)


@pytest.mark.slow
def test_stance_adjustment_keeps_the_contact_forces(walker, cycles):
    cyc = cycles[5]
    p = walker.as_array()
    q0 = cyc.state
    for d_angle, d_rate in ((0.05, 0.0), (0.0, 0.4), (-0.2, -1.0), (0.3, 2.0)):
        q = P.stance_adjusted_state(q0, walker, cyc.stance, d_angle, d_rate)
        st = cyc.stance
        assert q[2 + st] == pytest.approx(q0[2 + st] + d_angle)  # (4.15)
        assert q[6 + st] == pytest.approx(q0[6 + st] + d_rate)  # (4.16)
        for f in (hc.contact_height, hc.contact_height_rate, hc.slip_velocity):
            assert f(q, p, st) == pytest.approx(f(q0, p, st), abs=1e-12)
        assert hc.contact_forces(q, p, st, cyc.double_support, False) == pytest.approx(
            hc.contact_forces(q0, p, st, cyc.double_support, False), abs=1e-9
        )
        # (4.17)-(4.19) change only y, x_dot, y_dot besides the leg; the other leg and z are untouched
        untouched = [0, 2 + (1 - st), 6 + (1 - st), 8, 9]
        assert np.array_equal(q[untouched], q0[untouched])


@pytest.mark.slow
def test_cycle_on_the_section(cycles):
    for k, cyc in cycles.items():
        q, role, direction = P.EVENTS[cyc.poi.event]
        leg = cyc.stance if role == "stance" else 1 - cyc.stance
        value = cyc.state[(2 if q == "angle" else 6) + leg]
        assert abs(value) < 1e-6, (k, value)
        assert cyc.drift < 1e-5  # on the gait
        # the gait is leg-symmetric: the section state is the same whichever leg swings
        assert np.max(np.abs(cyc.section_states[0] - cyc.section_states[1])) < 1e-5
        assert cyc.step_period == pytest.approx(0.4927, abs=2e-3)


@pytest.mark.slow
def test_oracle_outcomes(cycles):
    cyc = cycles[1]
    on_cycle = P.evaluate_offset(cyc, 0.0, 0.0)
    assert on_cycle.outcome == "stable" and on_cycle.step == 1 and on_cycle.distance < 1e-6
    small = P.evaluate_offset(cyc, 0.02, 0.1, P.EvaluationLimits(early_decision=False))  # full length
    assert small.stable and small.step > 1 and small.distance <= 1e-3
    fell = P.evaluate_offset(cyc, 0.3, 2.0)
    assert fell.outcome == "fell" and fell.message.startswith(f"fell at step {fell.step}")
    assert P.evaluate_offset(cyc, 0.02, 0.1, P.EvaluationLimits(sim_time=0.3)).outcome == "sim_time"
    assert P.evaluate_offset(cyc, 0.02, 0.1, P.EvaluationLimits(wall_time=0.0)).outcome == "wall_time"
    assert P.evaluate_offset(cyc, 0.02, 0.1, P.EvaluationLimits(max_steps=1)).outcome == "not_converged"
    never = dataclasses.replace(cyc, step_period=0.01)  # a section "never crossed" for 3 periods
    out = P.evaluate_offset(never, 0.0, 0.0)
    assert out.outcome == "no_crossing" and "not crossed" in out.message


@pytest.mark.slow
def test_first_edge_point_on_the_model(cycles):
    # step 1 of the edge algorithm on the walker: just inside stable, just outside unstable
    oracle = P.SectionOracle(cycles[3])
    c = oracle.centre
    br = B.binary_edge_search(lambda r: oracle(c + np.array([0.0, r])), 0.2, 5e-3)
    assert br is not None and 0.05 < br.stable < 20.0
    assert oracle(c + np.array([0.0, br.stable])) and not oracle(c + np.array([0.0, br.unstable]))
    assert set(oracle.outcomes) <= {"stable", "fell", "not_converged", "no_crossing"}


def test_no_gait_is_a_clear_error(walker):
    with pytest.raises(P.POIError, match="heel strike|fell"):
        P.gait_state(walker.replace(ramp_angle=0.0), settle_steps=5)


# ---------------------------------------------------------------------------------------------------------
# commands


def test_cli_registers_basin_and_sweep(tmp_path, capsys):
    from walker_analysis.stability.cli import build_parser, main

    parser = build_parser()
    args = parser.parse_args(["basin", "--poi", "3", "--resolution", "1e-4", "--grid", "20", "--out", str(tmp_path)])
    assert args.poi == 3 and args.grid == 20 and args.func.__name__ == "run_basin"
    args = parser.parse_args(
        ["sweep", "--poi", "1", "5", "--com", "0.12", "--scheduler", "tcp://h:8786", "--out", str(tmp_path)]
    )
    assert args.poi == [1, 5] and args.scheduler == "tcp://h:8786"
    assert main(["basin", "--poi", "9", "--out", str(tmp_path)]) == 2
    assert "1..8" in capsys.readouterr().err


@pytest.mark.slow
def test_sweep_figures_from_results(tmp_path):
    from walker_analysis.stability.cli.basin import write_sweep_figures

    t = np.linspace(0, 2 * np.pi, 50, endpoint=False)
    results = {}
    for k in (1, 5):
        for frac in (0.3, 0.4):
            edge = np.column_stack([frac * np.cos(-t), np.sin(-t)])
            results[f"poi{k}/b{frac}"] = {
                "poi": k,
                "com_fraction": frac,
                "outcome": "ok",
                "edge": edge.tolist(),
                "centre": [0.0, 0.0],
                "area_half_pi": B.polygon_area(edge),
            }
    results["poi1/b0.16"] = {"poi": 1, "com_fraction": 0.16, "outcome": "no_gait", "error": "fell"}
    files = {p.name for p in write_sweep_figures(results, tmp_path)}
    assert {
        "fig5_9_boa_poi1.png",
        "fig5_13_boa_poi5.pdf",
        "fig5_18_boa_area_swing.png",
        "fig5_19_boa_area_stance.png",
    } <= files


def test_evaluate_basin_reports_no_gait_as_a_typed_result():
    from walker_analysis.stability.basin.study import basin_payload, evaluate_basin

    spec = {k: v for k, v in load_params("table5_5").to_dict().items() if k not in ("provenance", "name")}
    spec["ramp_angle"] = 0.0
    out = evaluate_basin(basin_payload(spec, 0.1422, 1))
    assert out["outcome"] == "no_gait" and out["poi"] == 1 and out["error"]
    json.dumps(out)


@pytest.mark.slow
def test_sweep_runs_through_the_runner_and_resumes(tmp_path, capsys):
    from walker_analysis.stability.cli import main

    argv = [
        "sweep",
        "--poi",
        "2",
        "--com",
        "0.0813",
        "--resolution",
        "1e-2",
        "--arm-radius",
        "0.3",
        "--workers",
        "1",
        "-q",
        "--out",
        str(tmp_path),
    ]
    assert main(argv) == 0
    store = tmp_path / "basin_store.jsonl"
    lines = store.read_text().splitlines()
    assert len(lines) == 2 and json.loads(lines[0])["study"] == "basin"
    result = json.loads(lines[1])["result"]
    assert result["outcome"] == "ok" and result["poi"] == 2 and result["area_half_pi"] > 0
    assert (tmp_path / "fig5_10_boa_poi2.png").exists() and (tmp_path / "fig5_18_boa_area_swing.pdf").exists()
    assert "poi2/b0.0813: ok" in capsys.readouterr().out
    assert main(argv) == 0  # resumes: nothing recomputed
    assert store.read_text().splitlines() == lines
    changed = argv[:5] + ["--resolution", "1e-3"] + argv[7:]
    assert main(changed) == 2  # same key, other settings: a clear error
    assert "payload" in capsys.readouterr().err


def test_a_store_of_an_older_version_is_refused_in_one_line(tmp_path, capsys):
    from walker_analysis.stability.basin.study import STUDY, VERSION
    from walker_analysis.stability.cli import main

    (tmp_path / "basin_store.jsonl").write_text(
        json.dumps({"format": "walker_study/1", "study": STUDY, "version": VERSION - 1}) + "\n"
    )
    argv = ["sweep", "--poi", "2", "--com", "0.0813", "--workers", "1", "-q", "--out", str(tmp_path)]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"version {VERSION - 1}" in err and "Traceback" not in err


@pytest.mark.slow
def test_grid_comparison_of_the_basin_command(cycles):
    from walker_analysis.stability.basin.study import basin_payload, run_grid

    c = P.SectionOracle(cycles[1]).centre
    square = c + np.array([[-0.01, 0.05], [0.01, 0.05], [0.01, -0.05], [-0.01, -0.05]])
    grid = run_grid(basin_payload("table5_5", 0.1422, 1), square, 4)
    assert grid["evaluations"] == 16 and np.all(np.array(grid["stable"]) == 1)  # small offsets all converge
    assert grid["axis1"][0] == pytest.approx(c[0] - 0.012) and grid["axis2"][-1] == pytest.approx(c[1] + 0.06)
    assert grid["agreement"] == pytest.approx(4 / 16)  # only the 4 inner grid points lie inside


@pytest.mark.slow
def test_a_basin_does_not_depend_on_the_basins_before_it():
    # the sweep's workers run basins one after another: the gait of one must not be seeded by a neighbour the
    # worker found before (POI 5 at b/l 30 %, 1e-2, closes after 2709 evaluations alone and runs out of 20000
    # after the 25 % basin when seeded from it, a seed 3e-12 different)
    from walker_analysis.stability.basin.study import basin_payload, evaluate_basin

    payload = basin_payload("table5_5", 0.1219, 5, resolution=1e-2, max_evaluations=60)
    alone = evaluate_basin(payload)
    evaluate_basin(basin_payload("table5_5", 0.1016, 1, resolution=1e-2, max_evaluations=10))
    again = evaluate_basin(payload)
    for key in ("cycle", "scale", "edge", "evaluations", "outcomes", "contraction", "saddle"):
        assert again[key] == alone[key], key


class RecordedVerdicts:
    """A basin's oracle replayed: the verdicts the walker's evaluation gave at the points a trace asked for
    (POI 6, b/l = 35 %, resolution 1e-4, the default oracle; recorded by tools/record_basin_verdicts.py). A point
    it was not asked for raises LookupError (nearest match within 1e-9). The tracer avoids numpy's CPU-dispatched
    functions, so the replay should not depend on the machine; the walker's verdicts do,
    hence the recording."""

    def __init__(self, path):
        from scipy.spatial import cKDTree

        data = np.load(path)
        self.stable, self.centre = data["stable"], data["centre"]
        self.tree = cKDTree(data["points"])

    def __call__(self, point) -> bool:
        distance, i = self.tree.query(point)
        if distance > 1e-9:
            raise LookupError(f"no recorded verdict at {point} (nearest {distance:.1e} away)")
        return bool(self.stable[i])


def test_a_band_narrower_than_the_arm_is_followed_out_and_back():
    # POI 6 at 35 % has a stable band ~19 first-edge distances long and narrower than the arm. Without band
    # following and the loop break its trace spends the 20000-evaluation budget: on the way back the finest
    # arm's sweeps step over the band (lost edges, recoveries) and steps crossing the outgoing side are
    # backtracked over and over
    recorded = RecordedVerdicts(Path(__file__).parent / "data" / "basin_poi6_b0.1422_1e-4_verdicts.npz")
    settings = B.EdgeSettings(resolution=1e-4, arm_radius=0.15, max_evaluations=20000)
    edge = B.find_edge(recorded, recorded.centre, settings)
    assert edge.closed and edge.message == "closed", edge.message
    assert edge.guided_events >= 1 and edge.evaluations < 0.25 * settings.max_evaluations
    # the area: the 1e-2 sweep's trace of the same basin (docs/stability_basins.md, 0.197 rad^2/s) within 2 %
    assert edge.area() == pytest.approx(0.197, rel=0.02)
    arm_min = settings.arm_radius * settings.min_arm_fraction
    for start, end in edge.band_crossings:  # taken only at the finest arm
        assert np.hypot(*((np.asarray(end) - start) / edge.scale)) == pytest.approx(arm_min, rel=1e-9)
    assert edge.band_area_bound() < 0.01 * edge.area()
    # without it the trace goes elsewhere (the sweeps): it leaves the verdicts recorded for this one
    with pytest.raises(LookupError):
        B.find_edge(
            recorded,
            recorded.centre,
            dataclasses.replace(settings, protocols=B.protocol_names(without=("band_following",))),
        )


def test_a_step_met_again_after_its_backtracking_is_searched_with_half_the_arm():
    # the same basin traced without the search next to the path: on the way back a step crossed the outgoing
    # side, was backtracked (2, 4, 8, 16 points dropped, the arm halved and grown back on the way) and crossed
    # again from the same point; without the loop break that cycle goes on until the budget is spent
    recorded = RecordedVerdicts(Path(__file__).parent / "data" / "basin_poi6_b0.1422_1e-4_verdicts_loop.npz")
    settings = B.EdgeSettings(
        resolution=1e-4, arm_radius=0.15, max_evaluations=20000, protocols=B.protocol_names(without=("band_following",))
    )
    edge = B.find_edge(recorded, recorded.centre, settings)
    assert edge.closed and edge.message == "closed", edge.message
    assert edge.loop_breaks >= 1 and edge.guided_events == 0
    assert edge.area() == pytest.approx(0.197, rel=0.02)
    assert edge.band_area_bound() < 0.01 * edge.area()
    with pytest.raises(LookupError):
        B.find_edge(
            recorded,
            recorded.centre,
            dataclasses.replace(settings, protocols=B.protocol_names(without=("band_following", "loop_break"))),
        )
