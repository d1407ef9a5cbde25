"""Angular momentum and ground-reaction torque about the CoM (thesis 5.6): invariants, Table 5.7's 0.13, the CLI."""

import json
import math

import numpy as np
import pytest

from walker_analysis.stability import cli
from walker_analysis.stability.momentum.angular import (
    angular_momentum_about_com,
    angular_momentum_rate_about_com,
    centre_of_mass,
    contact_forces_of,
    evaluate_momentum,
    ground_reaction_torque_about_com,
    step_momentum,
    walk_onto_gait,
)
from walker_sim.params import load_params

pytestmark = pytest.mark.slow  # a numerical study or CLI runs of several seconds each


@pytest.fixture(scope="module")
def table5_5_gait():
    return walk_onto_gait(load_params("table5_5"), settle_steps=15)


@pytest.fixture(scope="module")
def table5_5_step(table5_5_gait):
    return step_momentum(table5_5_gait, sample_rate=20000.0)


@pytest.fixture(scope="module")
def human():
    return evaluate_momentum({"params": "table5_7", "sample_rate": 20000.0, "settle_steps": 20})


def test_dH_dt_equals_ground_reaction_torque_exactly(table5_5_gait, table5_5_step):
    # gravity has no moment about the CoM: dH_com/dt from the equations of motion = torque of the contact forces
    from walker_sim.simulation import Simulator

    gait, step = table5_5_gait, table5_5_step
    sim = Simulator(gait.params, "hunt_crossley", gait.state, initial_support=gait.support)
    times = np.concatenate((np.linspace(1e-4, 4e-3, 5), np.linspace(0.01, 0.98 * step.period, 20)))
    rows = sim.advance(step.period * 0.99, times).samples
    assert rows.shape[0] == 25 and (rows[:, 12] > 0.5).any() and (rows[:, 12] < 0.5).any()  # both support modes
    torque = ground_reaction_torque_about_com(rows, gait.params)
    rate = np.array(
        [angular_momentum_rate_about_com(r[1:11], gait.params, int(r[11]), bool(r[12] > 0.5)) for r in rows]
    )
    scale = np.max(np.abs(torque))
    assert scale > 1.0
    np.testing.assert_allclose(rate, torque, atol=1e-9 * scale)


def test_momentum_change_over_a_step_is_the_torque_impulse(table5_5_step):
    step = table5_5_step
    t, H, tau = step.time, step.angular_momentum, step.torque
    impulse = np.concatenate(([0.0], np.cumsum(0.5 * (tau[1:] + tau[:-1]) * np.diff(t))))
    scale = np.trapezoid(np.abs(tau), t)
    assert np.max(np.abs((H - H[0]) - impulse)) < 2e-3 * scale
    # a periodic gait: H comes back to its value at the heel strike
    assert abs(H[-1] - H[0]) < 1e-2 * np.max(np.abs(H))


def test_free_flight_has_no_torque_and_constant_momentum():
    p = load_params("table5_5")
    Q = np.array([0.0, 1.0, 0.2, -0.1, 0.3, -0.2, 1.5, -0.7, 0.0, 0.0])  # feet 0.5 m above the ramp
    rows = np.concatenate(([0.0], Q, [0, 0]))[None, :]
    assert np.all(contact_forces_of(rows, p) == 0.0)
    assert ground_reaction_torque_about_com(rows, p)[0] == 0.0
    assert abs(angular_momentum_rate_about_com(Q, p, 0, False)) < 1e-12
    # a pure translation has no angular momentum about the CoM; a spin of both legs has m (b'^2 + r_g^2) w per leg
    still = Q.copy()
    still[6:8] = 0.0
    assert abs(angular_momentum_about_com(still, p)[0]) < 1e-12
    rc, vc = centre_of_mass(still, p)
    np.testing.assert_allclose(vc[0], Q[4:6])


def test_human_like_walker_max_normalised_momentum_is_thesis_0_13(human):
    assert human["outcome"] == "ok"
    # thesis 5.6.2: "the absolute maximum normalized angular momentum ... was 0.13"
    assert human["max_abs_angular_momentum_norm"] == pytest.approx(0.13, abs=0.01)
    p = load_params("table5_7")
    assert human["max_abs_angular_momentum_norm"] == pytest.approx(
        human["max_abs_angular_momentum"] / (p.leg_length * p.total_mass * human["hip_velocity_m_s"])
    )
    assert human["max_abs_torque_norm"] == pytest.approx(
        human["max_abs_torque"] / (p.leg_length * p.total_mass * p.gravity)
    )
    assert 0 < human["mean_abs_angular_momentum"] < human["max_abs_angular_momentum"]
    assert len(human["trace"]["t"]) >= 400


def test_fallen_walker_is_a_typed_result():
    result = evaluate_momentum(
        {
            "params": "table5_5",
            "overrides": {"ramp_angle": math.radians(12.0)},
            "settle_steps": 10,
            "wall_time_limit": 3.0,  # the continuation gives up at this limit: the same typed result, sooner
        }
    )
    assert result["outcome"] == "fell" and "table5_5" in result["error"]
    assert evaluate_momentum({"params": "no_such_set"})["outcome"] == "bad_input"


def test_cli_sweep_writes_results_and_figures_and_resumes(tmp_path, capsys):
    out = tmp_path / "mom"
    argv = [
        "momentum",
        "--com",
        "0.0813",
        "0.1422",
        "0.2032",
        "--human",
        "none",
        "--out",
        str(out),
        "--workers",
        "1",
        "--no-progress",
        "--settle-steps",
        "15",
        "--sample-rate",
        "10000",
    ]
    assert cli.main(argv) == 0
    doc = json.loads((out / "momentum.json").read_text())
    rows = [doc["results"][f"com/b{b}"] for b in ("0.0813", "0.1422", "0.2032")]
    assert all(r["outcome"] == "ok" for r in rows)
    # thesis 5.6.1: no minimum or maximum of the angular momentum between the CoM positions
    mean_h = [r["mean_abs_angular_momentum_norm"] for r in rows]
    assert mean_h[0] < mean_h[1] < mean_h[2]
    for stem in ("fig5_20_momentum_vs_com", "fig5_21_momentum_vs_com_normalised"):
        assert (out / f"{stem}.png").stat().st_size > 1000 and (out / f"{stem}.pdf").exists()
    assert (out / "momentum.csv").read_text().count("\n") == 4
    store_lines = (out / "momentum_store.jsonl").read_text().count("\n")
    assert cli.main(argv) == 0  # resumed: nothing new evaluated
    assert (out / "momentum_store.jsonl").read_text().count("\n") == store_lines
    # a store from another version of the study: a clear message and exit code 2, never a silent mix
    store = out / "momentum_store.jsonl"
    lines = store.read_text().splitlines()
    header = json.loads(lines[0])
    header["version"] = 0
    store.write_text("\n".join([json.dumps(header)] + lines[1:]) + "\n")
    capsys.readouterr()
    assert cli.main(argv) == 2
    assert "older version" in capsys.readouterr().err
