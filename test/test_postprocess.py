"""Offline post-processing (thesis 3.6) and model validation (5.4) on messy simulated trials with known truth.

The trial bags are made by walker_analysis.testing.synthetic: the proposed model through the sensor model
(encoder quantisation, accelerometer noise/ADC, X3M with a 1.5 deg mounting offset), with the walker placed
standing, good runs, a run that trips and falls, a bad push that falls after one step (a run shorter than four
steps), carried back up the ramp between runs, placed standing again.
"""

from __future__ import annotations

import csv
import math

import numpy as np
import pytest
import yaml

# live node accuracy on simulated trials with noise (heel strike s, relative period/length/hip velocity)
from gait_truth import LENGTH_TOL, PERIOD_TOL, VELOCITY_TOL, match_steps_to_truth  # noqa: E402

from walker_analysis.postprocess import cli
from walker_analysis.postprocess.fourier import fourier_derivatives
from walker_analysis.postprocess.process import process_trial
from walker_analysis.postprocess.sections import Section
from walker_analysis.postprocess.selection import SelectionError, TrialSelection, load_selection
from walker_analysis.postprocess.settling import Run, SettlingRule, settle
from walker_analysis.postprocess.tables import trial_summary
from walker_analysis.postprocess.trial import TrialError, load_trial
from walker_analysis.testing.synthetic import ENCODERS, INCLINOMETER, Segment, make_messy_trial
from walker_daq.bags.metadata import TrialMetadata
from walker_ros import contract as C
from walker_sim.gait import StepRecord
from walker_sim.params import load_params
from walker_sim.simulation import simulate

pytestmark = pytest.mark.slow  # a numerical study or CLI runs of several seconds each


@pytest.fixture(scope="module")
def bags(tmp_path_factory):
    root = tmp_path_factory.mktemp("postprocess_bags")
    l4 = make_messy_trial(root / "trial_L4", "trial_L4", seed=0)
    l5 = make_messy_trial(
        root / "trial_L5",
        "trial_L5",
        seed=5,  # shorter: only for the validation
        segments=[Segment("stand", 1.5), Segment("walk", 9.0), Segment("carry", 1.5), Segment("walk", 9.0)],
    )
    return root, l4, l5


@pytest.fixture(scope="module")
def l4_result(bags):
    return process_trial(bags[1].path)


def _read_csv(path):
    with open(path, newline="", encoding="utf-8") as f:
        return list(csv.DictReader(f))


def _walk_spans(truth):
    return [(a, b, seg) for seg, a, b in truth.segments if seg.kind == "walk"]


def test_finds_exactly_the_usable_runs_and_rejects_the_rest_with_a_reason(bags, l4_result):
    truth = bags[1]
    walks = _walk_spans(truth)
    assert truth.walk_steps[2] < 4 <= min(truth.walk_steps[0], truth.walk_steps[1], truth.walk_steps[3])
    usable = [s for s in l4_result.sections if s.usable]
    # one run per walk with >= 4 steps (the good runs and the one that trips), in order; none for the short one
    assert len(usable) == 3 == len(l4_result.used_runs)
    for sec, (a, b, _) in zip(usable, [walks[0], walks[1], walks[3]]):
        overlap = min(sec.end, b) - max(sec.start, a)
        assert overlap > 0.8 * (sec.end - sec.start)
    rejected = [s for s in l4_result.sections if not s.usable]
    assert all(s.reason for s in rejected)
    a, b, _ = walks[2]  # the bad push: one step, then it falls
    short = [s for s in rejected if s.start <= 0.5 * (a + b) <= s.end]
    assert len(short) == 1 and "< 4 steps" in short[0].reason
    stand = [s for s in rejected if s.start <= 1.0 <= s.end]  # placed standing at the start
    assert len(stand) == 1 and "still" in stand[0].reason
    carry = [s for s in rejected if "amplitude" in s.reason]
    assert carry, "the carry back up the ramp (legs swinging ~10 deg) is rejected for its amplitude"
    # the sections tile the trial without overlap
    edges = sorted((s.start, s.end) for s in l4_result.sections)
    assert all(e0[1] <= e1[0] + 1e-9 for e0, e1 in zip(edges, edges[1:]))


def test_recovers_the_simulated_gait_within_the_live_node_accuracy(bags, l4_result):
    truth = bags[1].truth_steps
    used = [s for r in l4_result.used_runs for s in r.used]
    assert len(used) >= 15
    matched = [truth[k] for k in match_steps_to_truth(used, truth)]
    # no used step spans a fall, a carry or a trip: every used step is a true step of a walk segment
    summary = trial_summary(l4_result)
    for m, tol in (("step_period", PERIOD_TOL), ("step_length", LENGTH_TOL), ("hip_velocity", VELOCITY_TOL)):
        assert summary[m] == pytest.approx(np.mean([getattr(g, m) for g in matched]), rel=tol)


def test_settling_rule_drops_two_steps_and_the_transient():
    def step(k, period, length):
        return StepRecord(k, float(k), 1 + k % 2, period, length, 0.4, 0.2, -0.2)

    periods = [0.60, 0.55, 0.52, 0.505, 0.500, 0.500, 0.501, 0.500, 0.500, 0.46, 0.40]
    run = Run(
        1, Section(0, 11, True, "", np.zeros(0), np.zeros(0)), [step(k + 1, p, 0.16) for k, p in enumerate(periods)]
    )
    settle(run, SettlingRule(min_drop=2, tolerance=0.01))
    # 0.52 -> 0.505 changes 2.9 %: step 4 not settled either; 0.505 -> 0.500 is 1.0 %: step 5 on
    assert [s.step_period for s in run.used] == [0.500, 0.500, 0.501, 0.500]
    assert run.first_used == 4 and run.last_used == 8  # the end: 2 dropped + the 8 % change before 0.46
    run2 = Run(2, run.section, run.steps[:4])
    settle(run2)
    assert not run2.usable and "no settled step" in run2.reason


def test_used_steps_follow_the_settling_rule(l4_result):
    for run in l4_result.used_runs:
        assert run.first_used >= 2 and len(run.steps) - run.last_used >= 2
        used = run.used
        for a, b in zip(used, used[1:]):
            assert abs(b.step_period / a.step_period - 1) <= 0.01
            assert abs(b.step_length / a.step_length - 1) <= 0.01


def test_summary_statistics_are_the_thesis_definitions(bags, l4_result, tmp_path):
    from walker_analysis.postprocess.tables import write_trial_tables

    files = write_trial_tables(l4_result, tmp_path / "L4")
    rows = [r for r in _read_csv(files["steps"]) if r["used"] == "1"]
    summary = _read_csv(files["summary"])[0]
    for m, col in (
        ("step_period", "step_period_s"),
        ("step_length", "step_length_m"),
        ("hip_velocity", "hip_velocity_mps"),
    ):
        values = np.array([float(r[col]) for r in rows])
        runs = sorted({r["run"] for r in rows})
        per_run = [np.mean([float(r[col]) for r in rows if r["run"] == k]) for k in runs]
        assert float(summary[m]) == pytest.approx(values.mean(), rel=1e-12)
        assert float(summary[m + "_steps_std"]) == pytest.approx(np.std(values, ddof=1), rel=1e-9)
        assert float(summary[m + "_trial_std"]) == pytest.approx(np.std(per_run, ddof=1), rel=1e-9)
    assert int(summary["runs"]) == 3 and int(summary["steps"]) == len(rows)
    assert float(summary["b_over_l"]) == pytest.approx(0.4658, abs=1e-4)  # Table 5.3, L#4: 46.58 %


def test_inclinometer_calibrated_to_the_ramp_normal(bags, l4_result):
    cal = l4_result.trial.calibration
    assert cal is not None and cal.window[0] < 0.5 and cal.window[1] > 2.0  # the first standing section
    assert math.degrees(cal.offset) == pytest.approx(math.degrees(bags[1].inclinometer_offset), abs=0.05)
    # standing with delta = 0, the calibrated inclinometer reads alpha / 2 (3.5)
    t = l4_result.trial
    sel = (t.incl_times > 0.5) & (t.incl_times < 2.0)
    assert np.median(t.inclination[sel]) == pytest.approx(math.radians(8.0), abs=math.radians(0.05))


def test_fourier_fit_is_exact_on_the_fundamental_and_close_on_the_model():
    tt = np.arange(0, 3, 1e-3)
    w = math.pi / 0.5  # alpha's fundamental for a 0.5 s step
    x = 0.3 + 0.5 * np.sin(w * tt + 0.2)
    _, a, ad, add = fourier_derivatives(tt, x, 0.5)
    ok = np.isfinite(ad)
    assert ok.sum() > 2800 and not ok[:20].any()  # NaN within half a window (T/12 = 42 ms) of the ends
    assert np.allclose(a[ok], x[ok], atol=1e-9)
    assert np.allclose(ad[ok], 0.5 * w * np.cos(w * tt[ok] + 0.2), atol=1e-8)
    assert np.allclose(add[ok], -0.5 * w * w * np.sin(w * tt[ok] + 0.2), atol=1e-6)
    # on the simulated walker through the encoders (0.05 deg counts), away from heel strikes
    from walker_sim.sensors import SensorConfig, SensorModel

    p = load_params("trial_L4")
    r = simulate(p, "hunt_crossley", 5.0, sample_rate=1000)
    s = r.samples
    enc = SensorModel(SensorConfig(seed=0), p.ramp_angle, p.gravity, 1e-3).read(s)["encoder_angles"]
    period = float(np.mean([st.step_period for st in r.steps[3:]]))
    t, a, ad, add = fourier_derivatives(s[:, 0], enc[:, 0] - enc[:, 1], period)
    true_ad = s[:, 7] - s[:, 8]
    true_add = np.gradient(true_ad, s[:, 0])
    strikes = np.array([h.time for h in r.heel_strikes])
    far = (np.min(np.abs(t[:, None] - strikes[None, :]), axis=1) > 0.03) & (t > 1.5) & np.isfinite(ad)

    def rms(v):
        return float(np.sqrt(np.mean(v**2)))

    assert rms(ad[far] - true_ad[far]) < 0.02 * rms(true_ad[far])
    assert rms(add[far] - true_add[far]) < 0.15 * rms(true_add[far])


def test_selection_file_overrides_and_round_trips(bags, l4_result, tmp_path):
    path = l4_result.trial  # the loaded trial (a TrialData is accepted in place of a bag path)
    auto = l4_result.selection.to_dict()
    assert len(auto["runs"]) == 3
    out = tmp_path / "sel.yaml"
    out.write_text(yaml.safe_dump({"L#4": {"exclude_runs": [2], "trim": {1: [4, 3]}}}), encoding="utf-8")
    sel = load_selection(out)["L#4"]
    r = process_trial(path, sel)
    assert [run.usable for run in r.runs] == [True, False, True]
    assert "selection file" in r.runs[1].reason
    assert r.runs[0].first_used == 4 and len(r.runs[0].steps) - r.runs[0].last_used == 3
    assert r.runs[2].used == l4_result.runs[2].used  # the rule still applies to run 3
    # runs given by hand replace the automatic ones; the written selection reproduces the result
    a0, b0 = auto["runs"][0]
    out.write_text(yaml.safe_dump({"L#4": {"runs": [[a0, b0]], "trim_all": [3, 2]}}), encoding="utf-8")
    r2 = process_trial(path, load_selection(out)["L#4"])
    assert len(r2.runs) == 1 and r2.runs[0].used == l4_result.runs[0].used
    with pytest.raises(TrialError, match=r"names run\(s\) 7, but the trial has 3"):
        process_trial(path, TrialSelection(exclude_runs=[7]))
    bad = tmp_path / "bad.yaml"
    bad.write_text("L#4: {trimm: [1, 2]}\n", encoding="utf-8")
    with pytest.raises(SelectionError, match="unknown key"):
        load_selection(bad)


def test_process_cli_reports_bad_trials_and_keeps_the_good_ones(bags, tmp_path, capsys):
    root, l4, _ = bags
    short = [Segment("stand", 1.5), Segment("walk", 2.0)]
    make_messy_trial(tmp_path / "no_accel", segments=short, topics=(ENCODERS, INCLINOMETER), label="NOACC")
    make_messy_trial(tmp_path / "no_meta", segments=short, metadata=False)
    wrong = TrialMetadata(trial_label="BADMETA", source="simulation")
    wrong.set_params("trial_L4")
    wrong.trial_label = "BADMETA"
    wrong.ramp_angle = 0.1  # disagrees with walker_params (2.05 deg)
    make_messy_trial(tmp_path / "bad_meta", segments=short, metadata=wrong)
    make_messy_trial(tmp_path / "standing", segments=[Segment("stand", 2.0), Segment("carry", 2.5)], label="STAND")
    out = tmp_path / "out"
    bags_in = [
        tmp_path / "no_accel",
        l4.path,
        tmp_path / "no_meta",
        tmp_path / "bad_meta",
        tmp_path / "standing",
        tmp_path / "missing_bag",
    ]
    rc = cli.main(["process", *map(str, bags_in), "--out", str(out), "--quiet"])
    text = capsys.readouterr().out
    assert rc == 1
    lines = {line.split()[0]: line for line in text.splitlines() if line.strip()}
    assert "L#4" in lines and "SKIPPED" not in lines["L#4"]
    assert C.ACCELEROMETER.name in lines["NOACC"] and "missing topic" in lines["NOACC"]
    assert "no trial metadata" in lines["no_meta"]
    assert "inconsistent" in lines["BADMETA"] and "ramp_angle" in lines["BADMETA"]
    assert "no usable section" in lines["STAND"] and "still" in lines["STAND"]
    assert "missing_bag" in lines and "SKIPPED" in lines["missing_bag"]
    for f in (
        "steps.csv",
        "sections.csv",
        "summary.csv",
        "summary.json",
        "kinematics.csv",
        "selection.png",
        "selection.pdf",
    ):
        assert (out / "L4" / f).stat().st_size > 0
    assert (out / "STAND" / "selection.png").exists()  # the figure shows why nothing was usable
    assert [r["trial"] for r in _read_csv(out / "trials.csv")] == ["L#4"]
    # re-running with the written selection file gives the same steps
    out2 = tmp_path / "out2"
    assert (
        cli.main(
            [
                "process",
                str(l4.path),
                "--out",
                str(out2),
                "--selection",
                str(out / "selection.yaml"),
                "--quiet",
                "--no-figures",
            ]
        )
        == 0
    )
    assert _read_csv(out2 / "L4" / "steps.csv") == _read_csv(out / "L4" / "steps.csv")
    capsys.readouterr()


def test_load_errors_name_the_trial_and_what_is_missing(tmp_path):
    make_messy_trial(tmp_path / "enc_only", segments=[Segment("stand", 1.0)], topics=(ENCODERS,), label="ENC")
    with pytest.raises(TrialError, match=r"trial ENC \(.*enc_only\): missing topic\(s\) " + C.ACCELEROMETER.name):
        load_trial(tmp_path / "enc_only")
    with pytest.raises(TrialError, match="trial nothing_here: cannot read the bag"):
        load_trial(tmp_path / "nothing_here")


def test_validate_cli_figures_tables_and_model_errors(bags, tmp_path, capsys):
    root, l4, l5 = bags
    out = tmp_path / "val"
    rc = cli.main(["validate", str(l5.path), str(l4.path), "--out", str(out), "--quiet"])
    text = capsys.readouterr().out
    assert rc == 0, text
    for name in ("fig5_4", "fig5_5", "fig3_5"):
        assert (out / f"{name}.png").stat().st_size > 10_000 and (out / f"{name}.pdf").stat().st_size > 0
    rows = _read_csv(out / "fig5_4.csv")
    assert [r["trial"] for r in rows] == ["L#4", "L#5"]  # sorted by b/l
    errors = _read_csv(out / "relative_errors.csv")
    assert len(errors) == 6
    for e in errors:
        # the "experiment" is the proposed model itself: it must agree to the measurement accuracy
        assert abs(float(e["proposed_relative_error"])) < 0.01
    length = [float(e["impact_relative_error"]) for e in errors if e["measure"] == "step_length"]
    # docs/physics.md: with the thesis impact map the impact model's steps are 5.5 % (L#4) and 4.6 % (L#5)
    # shorter than the proposed model's (the printed-as-read map's were 27-28 % shorter)
    assert all(-0.08 < v < -0.03 for v in length)
    assert {r["impact_variant"] for r in rows} == {"thesis"}
    k = _read_csv(out / "fig5_5.csv")
    exp = np.array([[float(r["t_s"]), float(r["alpha_rad"])] for r in k if r["source"] == "experiment"])
    mod = np.array([[float(r["t_s"]), float(r["alpha_rad"])] for r in k if r["source"] == "proposed model"])
    assert exp[0, 0] == pytest.approx(0.0, abs=2e-3) and mod[0, 0] == pytest.approx(0.0, abs=2e-3)
    common = np.linspace(0.0, min(exp[-1, 0], mod[-1, 0]), 200)
    e_i, m_i = np.interp(common, exp[:, 0], exp[:, 1]), np.interp(common, mod[:, 0], mod[:, 1])
    assert np.max(np.abs(e_i - m_i)) < math.radians(1.0)  # phase-aligned, same trial
    assert (out / "fig3_5_heel_strikes.csv").exists() and len(_read_csv(out / "fig3_5_heel_strikes.csv")) >= 4
    assert "relative error" in text and "L#5" in text
