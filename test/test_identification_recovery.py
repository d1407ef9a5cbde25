"""walker-identify recovers known parameters from synthetic trials recorded through the emulated Q8, says
which it cannot, and never gives a parameter the kinematics cannot see a tight interval.

Short trials (8 s of walking, 6 s fitted) keep the suite fast; the 20 s recovery table of docs/identification.md
comes from bench/identification_study.py."""

from __future__ import annotations

import math

import pytest

from walker_analysis.identification.data import DataSettings, load_steps
from walker_analysis.identification.study import StudySettings, identify
from walker_analysis.postprocess.validation import model_gait
from walker_analysis.testing.identification_trials import PERTURBATIONS, perturbed, write_trial
from walker_sim.params import load_params

pytestmark = pytest.mark.slow
FIT = DataSettings(duration=6.0)


@pytest.fixture(scope="module")
def kd_x2(tmp_path_factory):
    factors, ramp = PERTURBATIONS["kd_x2"]
    truth = perturbed("trial_L4", factors, ramp)
    bag = tmp_path_factory.mktemp("recovery") / "kd_x2"
    write_trial(bag, truth, walk=8.0)
    return bag, truth


def test_recovery_of_the_perturbed_walker(kd_x2):
    bag, truth = kd_x2
    result = identify(bag, StudySettings(start="trial_L4", data=FIT, gait=True))
    assert result.converged, result.message
    by = {p.name: p for p in result.parameters}
    assert math.degrees(abs(by["ramp_angle"].estimate - truth.ramp_angle)) < 0.05
    assert abs(by["contact_damping"].estimate / truth.contact_damping - 1) < 0.10
    assert abs(by["coulomb_friction"].estimate / truth.coulomb_friction - 1) < 0.05
    for name in ("ramp_angle", "contact_damping", "coulomb_friction", "contact_stiffness"):
        assert by[name].verdict == "identified", (name, by[name].reason)
        lo, hi = by[name].ci_jacobian
        assert lo <= getattr(truth, name) <= hi or abs(by[name].estimate / getattr(truth, name) - 1) < 0.01
    mu_s = by["static_friction"]
    if abs(mu_s.estimate / truth.static_friction - 1) >= 0.05:
        # the feet stick: the data cannot determine mu_s, and the tool must say so with a wide interval
        assert mu_s.verdict == "not identifiable from these trials", mu_s.reason
        lo, hi = mu_s.ci_jacobian
        assert hi - lo > mu_s.estimate
    true_gait = model_gait(truth, "hunt_crossley")
    for key in ("step_period", "step_length", "hip_velocity"):
        assert result.fitted_gait[key] == pytest.approx(true_gait[key], rel=3e-3), key
    assert result.channels["encoders"]["rms_normalised"] < 1.2


def test_a_parameter_the_kinematics_cannot_see_is_not_identifiable(kd_x2):
    """mu_s alone (the rest at the truth): the feet stick, the kinematics cannot see it. (sigma1 alone is seen by
    the encoders, +-3 % at 95 % on this trial: docs/identification.md.)"""
    bag, truth = kd_x2
    result = identify(
        bag, StudySettings(start=str(bag) + ".truth.yaml", free=("mu_s",), data=FIT, gait=False, profile=("mu_s",))
    )
    (p,) = result.parameters
    assert p.verdict == "not identifiable from these trials", (p.reason, p.ci_jacobian, p.ci_profile)
    lo, hi = p.ci_profile if p.ci_profile is not None else p.ci_jacobian
    assert not (hi - lo < p.estimate), (lo, hi, p.estimate)  # never a tight interval


def test_the_thesis_procedure_kd_alone_on_L1_predicts_L2(tmp_path):
    """5.4: kd fitted on trial L#1 alone, then L#2's gait predicted with it."""
    true_kd = load_params("trial_L1").contact_damping * 0.6
    bags = {}
    for label in ("L1", "L2"):
        truth = perturbed(f"trial_L{label[1]}", {"contact_damping": 0.6}, name=label)
        bags[label] = (tmp_path / label, truth)
        write_trial(tmp_path / label, truth, walk=8.0)
    fit = identify(bags["L1"][0], StudySettings(start="trial_L1", free=("kd",), data=FIT, gait=False))
    (kd,) = fit.parameters
    assert kd.verdict == "identified"
    assert kd.estimate == pytest.approx(true_kd, rel=0.05)
    predicted = model_gait(load_params("trial_L2").replace(contact_damping=kd.estimate, name="L2_kd"), "hunt_crossley")
    measured = load_steps(bags["L2"][0], FIT).measured_gait  # the pipeline's steps of the L#2 trial
    for key in ("step_period", "step_length", "hip_velocity"):
        assert predicted[key] == pytest.approx(measured[key], rel=0.02), key


def test_ctrl_c_stops_the_fit_and_writes_nothing(kd_x2, tmp_path):
    import signal
    import subprocess
    import sys
    import time
    from pathlib import Path

    bag, _ = kd_x2
    exe = Path(sys.executable).with_name("walker-identify")
    out = tmp_path / "out"
    proc = subprocess.Popen(
        [str(exe), str(bag), "--out", str(out), "--params", "trial_L4", "--duration", "6"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    deadline = time.monotonic() + 120
    seen = ""
    while "segment states" not in seen and "joint fit" not in seen:
        line = proc.stderr.readline()
        assert line or proc.poll() is None, seen
        seen += line
        assert time.monotonic() < deadline, seen
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert "Traceback" not in err and "interrupted" in err
    assert not out.exists() or not any(out.rglob("*"))


def test_several_bags_fan_out_over_the_study_runner(kd_x2, tmp_path, capsys):
    from walker_analysis.identification.cli import main

    bag, _ = kd_x2
    out = tmp_path / "out"
    args = [
        str(bag),
        str(bag),
        "--out",
        str(out),
        "--params",
        str(bag) + ".truth.yaml",
        "--free",
        "kd",
        "--duration",
        "3",
        "--profile",
        "none",
        "--no-gait",
        "--no-figure",
        "--workers",
        "1",
        "-q",
    ]
    assert main(args) == 0, capsys.readouterr().err
    assert sorted(p.name for p in out.iterdir() if p.is_dir()) == ["truth", "truth_2"]
    store = (out / "identify_store.jsonl").read_text().splitlines()
    assert len(store) == 3  # the header and one line per bag
    assert main(args) == 0  # resumed from the store: nothing refitted


def test_a_fit_that_does_not_converge_says_so_and_writes_nothing(kd_x2, tmp_path, capsys):
    from walker_analysis.identification.cli import main

    bag, _ = kd_x2
    out = tmp_path / "out"
    code = main(
        [
            str(bag),
            "--out",
            str(out),
            "--params",
            "trial_L4",
            "--duration",
            "3",
            "--max-nfev",
            "2",
            "--profile",
            "none",
            "-q",
        ]
    )
    captured = capsys.readouterr()
    assert code == 1
    assert "NOT converged" in captured.out and "did not converge" in captured.err and "nothing written" in captured.err
    assert not out.exists() or not any(out.rglob("*"))
