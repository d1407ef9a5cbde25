"""The impact model in the stability studies: its 3-D post-impact Poincare map, the fixed point and
multipliers against the independent implementation's numbers, L#6, and the CLIs with bad input."""

import json
import math

import numpy as np
import pytest

from walker_analysis.stability import cli
from walker_analysis.stability.continuation.impact import continue_impact_cycle
from walker_analysis.stability.cycle.impact_cycle import (
    ImpactCycleSettings,
    find_impact_cycle,
    full_state,
    map_jacobian,
    poincare_map,
    to_section,
)
from walker_sim.continuation import interpolate_params
from walker_sim.params import load_params

pytestmark = pytest.mark.slow  # a numerical study or CLI runs of several seconds each

#: from an independent implementation of the thesis map (point-mass legs in the impact)
FIXED_POINT = (0.24136, -1.73142, -0.73271)
FIRST_IMPACT = (0.24137, -1.73123, -0.73194)


@pytest.fixture(scope="module")
def table5_1():
    return load_params("table5_1")


@pytest.fixture(scope="module")
def cycle_l4(table5_1):
    outcome = find_impact_cycle(table5_1, table5_1.initial_state_impact)
    assert outcome.found, outcome.message
    return outcome.cycle


def test_first_impact_from_5_2_returns_5_2(table5_1):
    z = to_section(table5_1, table5_1.initial_state_impact)
    s52 = np.array(table5_1.initial_state_impact)[[0, 2, 3]]
    np.testing.assert_allclose(z, s52, atol=1e-3)
    np.testing.assert_allclose(z, FIRST_IMPACT, atol=2e-5)


def test_fixed_point_multipliers_and_gait_at_l4(cycle_l4):
    c = cycle_l4
    np.testing.assert_allclose(c.fixed_point, FIXED_POINT, atol=1e-4)
    np.testing.assert_allclose(full_state(load_params("table5_1"), c.fixed_point)[1], -c.fixed_point[0])
    assert c.residual < 1e-10
    mu = c.multipliers
    assert abs(mu[0].imag) > 0.1 and mu[1] == pytest.approx(np.conj(mu[0]))  # a complex pair
    assert abs(mu[0]) == pytest.approx(0.9592, abs=2e-4)
    assert mu[2].real == pytest.approx(0.2415, abs=2e-4) and mu[2].imag == 0.0
    assert c.stable
    assert c.period == pytest.approx(0.4614, abs=1e-4)
    assert c.step_length == pytest.approx(0.1569, abs=1e-4)
    assert c.hip_velocity == pytest.approx(0.4301, abs=1e-4)
    assert c.lead_angle == pytest.approx(-c.trail_angle) == pytest.approx(FIXED_POINT[0], abs=1e-4)


def test_finite_difference_jacobian_does_not_depend_on_its_step(table5_1, cycle_l4):
    jacs = [map_jacobian(table5_1, cycle_l4.fixed_point, ImpactCycleSettings(fd_step=h)) for h in (1e-5, 1e-7)]
    np.testing.assert_allclose(jacs[0], jacs[1], atol=1e-5)
    # the map really is the post-impact return map: P(z*) = z*
    np.testing.assert_allclose(poincare_map(table5_1, cycle_l4.fixed_point).end, cycle_l4.fixed_point, atol=1e-10)


def test_l6_is_stable(cycle_l4):
    """The thesis's "impact model not stable at L#6" does not follow from the model: max |mu| ~ 0.954."""
    z, start = cycle_l4.fixed_point, load_params("trial_L4")
    for label in ("L5", "L6"):
        target = load_params(f"trial_{label}")
        for fraction in (0.5, 1.0):
            outcome = find_impact_cycle(interpolate_params(start, target, fraction), z, on_section=True)
            assert outcome.found, outcome.message
            z = outcome.cycle.fixed_point
        start = target
    c = outcome.cycle
    assert c.stable
    assert c.max_multiplier == pytest.approx(0.954, abs=2e-3)


def test_continuation_past_the_parameter_range_keeps_the_last_good_cycle(cycle_l4):
    """mu_s does not enter the impact model, but mu_s < mu_c = 0.30 is not a walker: the sweep stops there."""
    res = continue_impact_cycle(load_params("trial_L4"), "mu_s", 0.1, cycle_l4.fixed_point, step=0.05, on_section=True)
    good = [p for p in res.points if p.found]
    assert good and all(p.stable for p in good)
    assert 0.30 <= good[-1].value < 0.31
    assert res.points[-1].status == "invalid" and res.gait_lost_at is not None
    assert "last cycle found at mu_s = 0.30" in res.summary and "out of range" in res.summary
    assert "coulomb_friction" in res.summary


def _run(argv, capsys):
    code = cli.main(argv)
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def test_cycle_cli_with_the_impact_model(tmp_path, capsys):
    code, out, _ = _run(["cycle", "--model", "impact", "--params", "table5_1", "--out", str(tmp_path)], capsys)
    assert code == 0, out
    data = json.loads((tmp_path / "cycle.json").read_text())
    assert data["model"] == "impact" and data["impact_variant"] == "thesis"
    np.testing.assert_allclose(data["fixed_point"], FIXED_POINT, atol=1e-4)
    assert data["max_abs_multiplier"] == pytest.approx(0.9592, abs=2e-4)
    assert data["step_period_s"] == pytest.approx(0.4614, abs=1e-4)
    assert (tmp_path / "cycle_multipliers.csv").read_text().count("\n") == 4
    assert (tmp_path / "cycle_multipliers.png").exists()


@pytest.mark.parametrize(
    "state, words",
    [
        ("0,0.3871,-0.3287,0.3457,0.8049,-0.2150,-2.0694,-1.9460,-2.4e-06,2.6e-06", "got 10"),
        ("0.1,-0.1,3.0,0.0", "never reaches a heel strike"),
    ],
)
def test_cycle_cli_bad_impact_state(tmp_path, capsys, state, words):
    code, _, err = _run(
        ["cycle", "--model", "impact", "--params", "table5_1", "--initial-state", state, "--out", str(tmp_path)], capsys
    )
    assert code == 2
    line = err.strip().splitlines()[-1]
    assert line.startswith("walker-stability cycle: --initial-state:") and words in line


def test_continuation_cli_with_the_impact_model(tmp_path, capsys):
    code, out, err = _run(
        [
            "continuation",
            "--model",
            "impact",
            "--params",
            "trial_L4",
            "--parameter",
            "b",
            "--to",
            "0.2130",
            "--step",
            "0.01",
            "--out",
            str(tmp_path),
        ],
        capsys,
    )
    assert code == 0, err
    sweep = json.loads((tmp_path / "continuation.json").read_text())["sweeps"][0]
    values = [p["value"] for p in sweep["points"]]
    assert values == pytest.approx([0.193, 0.203, 0.213])
    assert all(p["stable"] for p in sweep["points"])
    assert sweep["points"][0]["max_abs_multiplier"] == pytest.approx(0.9592, abs=2e-4)
    assert "stopped: reached the end of the sweep" in out
    code, _, err = _run(
        [
            "continuation",
            "--model",
            "impact",
            "--params",
            "trial_L4",
            "--initial-state",
            "1,2,3,4,5,6,7,8,9,10",
            "--parameter",
            "b",
            "--to",
            "0.2",
            "--step",
            "0.01",
            "--out",
            str(tmp_path),
        ],
        capsys,
    )
    assert code == 2 and "--initial-state" in err and "got 10" in err
    assert math.isfinite(sweep["points"][-1]["period_s"])


def test_continuation_in_b_loses_stability_by_period_doubling(cycle_l4):
    res = continue_impact_cycle(load_params("trial_L4"), "b", 0.36, cycle_l4.fixed_point, step=0.02, on_section=True)
    assert res.stability_lost_at is not None and 0.29 < res.stability_lost_at < 0.33
    lost = res.points[-1]
    assert not lost.stable and lost.critical_multiplier.real < -1.0 and lost.critical_multiplier.imag == 0.0
    assert "period doubling" in res.summary and all(p.stable for p in res.points[:-1])
