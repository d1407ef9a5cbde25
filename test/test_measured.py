"""Data-driven stability from a measured trial (bag) vs the model: return maps, Rosenstein, variability."""

import json
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from walker_analysis.stability import cli
from walker_analysis.stability.measured import (
    ROSENSTEIN_RELATIVE_TOLERANCE,
    Sections,
    evaluate_measured,
    heel_strike_map,
    model_floquet_multipliers,
    multiplier_tolerance,
    return_map_multiplier,
    rosenstein_lyapunov,
)
from walker_analysis.stability.seed import seed_from_params, settle
from walker_daq.bags.reader import open_bag
from walker_ros import contract as C

pytestmark = pytest.mark.slow  # a numerical study or CLI runs of several seconds each

STEPS = 160


@pytest.fixture(scope="module")
def gait_seed():
    return settle(seed_from_params("table5_1"), steps=40)


@pytest.fixture(scope="module")
def simulated(tmp_path_factory):
    bag = tmp_path_factory.mktemp("measured") / "disturbed"
    result = evaluate_measured(
        {"params": "table5_1", "bag": str(bag), "steps": STEPS, "kick_std": 0.01, "seed": 3, "sample_rate": 1000.0}
    )
    return bag, result


def test_model_multiplier_matches_the_decay_of_a_perturbation(gait_seed):
    # independent model value: a perturbation's step-to-step deviation decays like |lambda_max|^k
    s = gait_seed
    multipliers = model_floquet_multipliers(s.params, s.state, s.support)
    lam = abs(multipliers[0])
    assert 0.3 < lam < 0.7  # a stable gait (Table 5.1 from (5.1))
    assert abs(multipliers[1]) <= lam and abs(multipliers[3]) < 0.05  # three slow modes, the rest ~0
    # deviation from the unperturbed trajectory (same integrator: the fixed point's own error cancels)
    ref, q = s.state.copy(), s.state.copy()
    q[6:8] *= 1.01
    support, deviations = s.support, []
    for _ in range(13):
        ref, q = heel_strike_map(s.params, ref, support), heel_strike_map(s.params, q, support)
        deviations.append(np.linalg.norm((q - ref)[2:8]))
        support = (1 - support[0], True)
    # the complex pair (|.| ~ 0.43) beats with the real mode: a log-linear fit over the steps, above the
    # integrator's noise floor (~1e-6)
    k = np.arange(13)
    rate = math.exp(np.polyfit(k[1:], np.log(deviations[1:]), 1)[0])
    assert rate == pytest.approx(lam, abs=0.08)


def test_return_map_recovers_known_multipliers_of_a_linear_stride_system():
    # a linear step map with eigenvalues 0.6, 0.3 +- 0.2i, kicked each step; sections alternate in direction
    rng = np.random.default_rng(0)
    V = rng.normal(size=(3, 3))
    D = np.array([[0.6, 0, 0], [0, 0.3, 0.2], [0, -0.2, 0.3]])
    A = V @ D @ np.linalg.inv(V)
    x, states = np.zeros(3), []
    for _ in range(3000):
        x = A @ x + rng.normal(size=3)
        states.append(x.copy())
    sections = Sections(np.arange(3000) * 0.5, np.array(states), np.where(np.arange(3000) % 2 == 0, 1, -1))
    result = return_map_multiplier(sections)
    assert result["max_multiplier"] == pytest.approx(0.6, abs=0.05)
    assert set(result["parities"]) == {"leg1_swing", "leg1_stance"}


def test_rosenstein_on_the_lorenz_system():
    # the largest Lyapunov exponent of Lorenz (10, 28, 8/3) is 0.906 1/s
    dt = 0.01
    t = np.arange(0, 220, dt)
    sol = solve_ivp(
        lambda _, u: [10 * (u[1] - u[0]), u[0] * (28 - u[2]) - u[1], u[0] * u[1] - 8 / 3 * u[2]],
        (0, 220),
        [1, 1, 1],
        t_eval=t,
        rtol=1e-9,
        atol=1e-9,
    )
    # after the initial transient of the neighbours' orientation (Rosenstein et al. 1993, fig. 3)
    r = rosenstein_lyapunov(sol.y[0][2000:], dt, 1.0, dimension=5, lag_s=0.1, horizon_steps=1.5, fit_start_s=0.75)
    assert r["lyapunov_per_s"] == pytest.approx(0.906, abs=0.15)


def test_simulated_trial_from_its_bag_agrees_with_the_model(simulated):
    bag, r = simulated
    assert r["outcome"] == "ok", r
    with open_bag(bag) as reader:  # the study really started from a bag
        meta = reader.trial_metadata()
        assert meta.source == "simulation" and C.ENCODERS.bag_name in reader.topics
    assert r["variability"]["n_steps"] >= STEPS - 3  # the live node's gait code found the steps
    m, a = r["model"], r["agreement"]
    lam, lam_measured = m["max_floquet_multiplier"], r["return_map"]["max_multiplier"]
    # stated tolerance: 3 standard errors of the stride-map estimate for this many pairs (~0.27 at 160 steps),
    # at least 0.15
    pairs = r["return_map"]["parities"]["leg1_stance"]["stride_pairs"]
    assert a["multiplier_tolerance"] == pytest.approx(multiplier_tolerance(pairs, lam))
    assert 0.15 <= a["multiplier_tolerance"] < 0.3
    assert multiplier_tolerance(10_000, lam) == 0.15  # the floor: the estimator's systematic error
    assert abs(lam_measured - lam) <= a["multiplier_tolerance"] and a["multiplier_ok"]
    # Rosenstein on the encoders' alpha vs on the model's exact alpha: within 10 %
    assert abs(a["rosenstein_relative_difference"]) <= ROSENSTEIN_RELATIVE_TOLERANCE and a["rosenstein_ok"]
    assert r["rosenstein"]["lyapunov_per_s"] > 0  # nearby gait states diverge within a step
    # step-period variability from the heel-strike detector vs the simulation's truth: within 5 %
    assert abs(a["period_cv_relative_difference"]) <= 0.05
    assert 0.005 < r["variability"]["step_period_cv"] < 0.1


def test_a_short_trial_is_a_typed_result_and_bad_bags_are_clear(tmp_path):
    short = evaluate_measured({"params": "table5_1", "bag": str(tmp_path / "short"), "steps": 20, "seed": 1})
    assert short["outcome"] == "too_few_steps" and "stride pairs" in short["error"]
    missing = evaluate_measured({"bag": str(tmp_path / "nope")})
    assert missing["outcome"] == "bad_input"


def test_cli_bag_mode_and_errors(simulated, tmp_path, capsys):
    bag, _ = simulated
    out = tmp_path / "out"
    assert cli.main(["measured", "--bag", str(bag), "--out", str(out), "--workers", "1", "--no-progress"]) == 0
    doc = json.loads((out / "measured.json").read_text())
    (result,) = doc["results"].values()
    assert result["outcome"] == "ok" and math.isfinite(result["return_map"]["max_multiplier"])
    assert "section_states" not in result  # bulky arrays stay in the store only
    for suffix in ("return_map", "rosenstein", "steps"):
        assert len(list(out.glob(f"disturbed*_{suffix}.png"))) == 1 and list(out.glob(f"disturbed*_{suffix}.pdf"))
    assert (out / "measured.csv").read_text().count("\n") == 2
    capsys.readouterr()
    assert cli.main(["measured", "--bag", str(tmp_path / "missing"), "--out", str(out)]) == 2
    assert "no such bag" in capsys.readouterr().err
    # the store of an older version of the study: a clear error, exit 2
    store = out / "measured_store.jsonl"
    lines = store.read_text().splitlines()
    store.write_text(
        json.dumps({"format": "walker_study/0", "study": "measured", "version": 1}) + "\n" + "\n".join(lines[1:]) + "\n"
    )
    assert cli.main(["measured", "--bag", str(bag), "--out", str(out), "--workers", "1", "--no-progress"]) == 2
    assert "another version" in capsys.readouterr().err
