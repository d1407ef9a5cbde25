"""walker-identify: the parameter map, the uncertainty and verdict rules, the bad-input refusals, and the
parameter file the simulator loads (test/test_identification_recovery.py has the recoveries)."""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from walker_analysis.identification.cli import main
from walker_analysis.identification.outputs import sim_params_yaml
from walker_analysis.identification.parameters import DEFAULT_FREE, FreeParameterError, ParameterMap, resolve_names
from walker_analysis.identification.uncertainty import (
    ParameterUncertainty,
    jacobian_uncertainty,
    profile_interval,
    verdict,
)
from walker_analysis.testing.synthetic import ACCELEROMETER, INCLINOMETER, Segment, make_messy_trial
from walker_sim.params import ARRAY_FIELDS, load_params


# --- parameters ---------------------------------------------------------------------------------------------
def test_aliases_resolve_and_unknown_names_are_refused():
    assert resolve_names(["kd", "ks", "mu_s", "mu_k", "gamma"]) == DEFAULT_FREE
    assert resolve_names(["sigma1", "bristle_damping"]) == ("bristle_damping",)
    with pytest.raises(FreeParameterError, match="not a model parameter"):
        resolve_names(["kdd"])


def test_log_and_linear_scaling_round_trip_and_pack_the_derived_entries():
    p = load_params("trial_L4")
    pm = ParameterMap(p, DEFAULT_FREE)
    values = [p.contact_damping * 2, p.contact_stiffness * 1.5, 0.3, 0.24, p.ramp_angle + math.radians(0.3)]
    u = pm.to_u(values)
    assert u[0] == pytest.approx(math.log(2.0))
    assert u[4] == pytest.approx(0.3)  # degrees
    np.testing.assert_allclose(pm.values(u), values, rtol=1e-12)
    packed = pm.packed(u)
    expect = pm.params(u).as_array()  # WalkerParams' own packing (cos, sin of gamma)
    np.testing.assert_allclose(packed, expect, rtol=1e-14)
    lo, hi = pm.bounds()
    assert np.all(lo < 0) and np.all(hi > 0)
    assert hi[2] == pytest.approx(math.log(10.0))  # mu_s: a factor of 10 inside walker_sim's range


# --- uncertainty and verdicts --------------------------------------------------------------------------------
def test_a_direction_the_data_do_not_see_gets_an_infinite_interval():
    # two parameters seen only through their sum, a third seen alone
    J = np.array([[1.0, 1.0, 0.0], [2.0, 2.0, 0.0], [0.0, 0.0, 3.0], [0.5, 0.5, 1.0]])
    sigma, cov, corr, directions = jacobian_uncertainty(J.T @ J, 1.0)
    assert not math.isfinite(sigma[0]) and not math.isfinite(sigma[1])
    assert math.isfinite(sigma[2]) and sigma[2] > 0
    assert len(directions) == 1


def test_profile_interval_and_flat_profiles():
    pts = [(-2.0, 16.0), (-1.0, 4.0), (1.0, 4.0), (2.0, 16.0)]  # delta chi2 = (u / 0.5)^2
    lo, hi = profile_interval(pts, 0.0)
    assert -1.05 < lo < -0.9 and 0.9 < hi < 1.05
    flat = profile_interval([(-2.0, 0.1), (-1.0, 0.01), (1.0, 0.02), (2.0, 0.3)], 0.0)
    assert flat == (-math.inf, math.inf)


def test_verdicts_name_their_reason():
    ok = ParameterUncertainty("contact_damping", 1e7, 1e7, 0.0, 0.01, (0.98e7, 1.02e7))
    assert verdict(ok, None)[0] == "identified"
    wide = ParameterUncertainty("bristle_damping", 600.0, 632.0, 0.0, 2.0, (10.0, 3e4))
    v, why = verdict(wide, None)
    assert v == "not identifiable from these trials" and "wider than the value" in why
    assert "near-singular" in verdict(ok, "a near-singular Jacobian direction")[1]
    flat = ParameterUncertainty("bristle_damping", 600.0, 632.0, 0.0, 0.01, (590.0, 610.0), ci_profile=(0.0, math.inf))
    v, why = verdict(flat, None)
    assert v != "identified"


# --- outputs ---------------------------------------------------------------------------------------------------
def _record(fitted) -> dict:
    return {
        "trial": "T",
        "bag": "/x",
        "start_params": "trial_L4",
        "fitted_params": {k: v for k, v in fitted.to_dict().items() if k != "provenance"},
        "parameters": [
            {
                "name": "contact_damping",
                "symbol": "kd",
                "estimate": fitted.contact_damping,
                "start": 1.6879e7,
                "unit": "N s/m^2.5",
                "ci95_profile": None,
                "ci95_jacobian": [1.0, 2.0],
                "verdict": "identified",
            },
            {
                "name": "static_friction",
                "symbol": "mu_s",
                "estimate": 0.41,
                "start": 0.38,
                "unit": "-",
                "ci95_profile": None,
                "ci95_jacobian": [0.01, 20.0],
                "verdict": "not identifiable from these trials",
            },
        ],
    }


def test_sim_parameter_file_holds_every_walker_parameter():
    fitted = load_params("trial_L4").replace(contact_damping=1.234e7, static_friction=0.41, name="identified")
    data = yaml.safe_load(sim_params_yaml(_record(fitted)))
    params = data["/**/walker_sim"]["ros__parameters"]
    assert params["params"] == "trial_L4"
    for name in ARRAY_FIELDS:
        expected = 0.38 if name == "static_friction" else getattr(fitted, name)  # not identifiable: the start
        assert params[f"walker.{name}"] == pytest.approx(expected, rel=1e-15)


def test_the_simulator_node_loads_the_parameter_file(tmp_path, rclpy_context, ros_domain_id):
    """``walker-sim --ros-args --params-file identified_params.yaml``: the node reports the fitted values."""
    import time

    import rclpy
    import ros_helpers
    from rcl_interfaces.srv import GetParameters
    from rclpy.parameter import parameter_value_to_python

    fitted = load_params("trial_L4").replace(contact_damping=1.234e7, static_friction=0.41, name="identified")
    path = tmp_path / "identified_params.yaml"
    path.write_text(sim_params_yaml(_record(fitted)))
    exe = Path(sys.executable).with_name("walker-sim")
    proc = ros_helpers.start_node(
        [str(exe), "--ros-args", "--params-file", str(path), "-p", "wait_for_subscribers:=1"],
        name="sim_identified",
        extra_env={"ROS_DOMAIN_ID": str(ros_domain_id)},
        cwd=tmp_path,
    )
    probe = rclpy.create_node("identify_probe", context=rclpy_context)
    executor = ros_helpers.make_executor(rclpy_context)
    executor.add_node(probe)
    try:
        getter = probe.create_client(GetParameters, "/walker_sim/get_parameters")
        deadline = time.monotonic() + 60.0
        while not getter.service_is_ready():
            assert proc.running(), proc.describe()
            assert time.monotonic() < deadline, proc.describe()
            executor.spin_once(timeout_sec=0.1)
        names = ["params", "walker.contact_damping", "walker.static_friction", "walker.ramp_angle"]
        future = getter.call_async(GetParameters.Request(names=names))
        while not future.done():
            assert time.monotonic() < deadline, proc.describe()
            executor.spin_once(timeout_sec=0.1)
        values = [parameter_value_to_python(v) for v in future.result().values]
    finally:
        executor.shutdown()
        probe.destroy_node()
        proc.stop()
    assert values[0] == "trial_L4"
    assert values[1] == pytest.approx(1.234e7, rel=1e-15)
    assert values[2] == pytest.approx(0.38, rel=1e-15)  # not identifiable: kept at its start value
    assert values[3] == pytest.approx(fitted.ramp_angle, rel=1e-15)
    assert "refusing" not in proc.describe()


# --- bad input -------------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def bad_bags(tmp_path_factory):
    root = tmp_path_factory.mktemp("bad")
    return {
        "no_encoders": make_messy_trial(
            root / "no_encoders",
            segments=[Segment("stand", 1.0), Segment("walk", 4.0)],
            topics=(ACCELEROMETER, INCLINOMETER),
        ).path,
        "falls": make_messy_trial(
            root / "falls", segments=[Segment("stand", 1.0), Segment("walk", 6.0, trip_at=4.0)]
        ).path,
        "standing": make_messy_trial(root / "standing", segments=[Segment("stand", 4.0)]).path,
        "short": make_messy_trial(root / "short", segments=[Segment("stand", 1.0), Segment("walk", 3.0)]).path,
    }


@pytest.mark.slow
@pytest.mark.parametrize(
    "which, args, expected",
    [
        ("no_encoders", [], "missing topic(s) walker/encoders"),
        ("falls", [], "the walker falls"),
        ("standing", [], "not a walking trial"),
        ("short", ["--duration", "1.0"], "step(s) detected in its walking run, need at >= 3"),
    ],
)
def test_bad_input_is_refused_with_exit_2(bad_bags, tmp_path, capsys, which, args, expected):
    code = main([str(bad_bags[which]), "--out", str(tmp_path / "out"), "-q"] + args)
    err = capsys.readouterr().err
    assert code == 2
    assert expected in err
    assert "Traceback" not in err
    assert not (tmp_path / "out").exists() or not any((tmp_path / "out").rglob("*.yaml"))


def test_unknown_free_parameter_exits_2(tmp_path, capsys):
    code = main([str(tmp_path), "--out", str(tmp_path / "o"), "--free", "kd,nonsense"])
    assert code == 2
    assert "not a model parameter" in capsys.readouterr().err


def test_the_trial_report_section_of_a_fit(tmp_path):
    from walker_analysis.postprocess.report import fit_section, read_fit

    record = {
        "format": "walker_identification/1",
        "trial": "L#4",
        "bag": "/x",
        "segments": 39,
        "converged": True,
        "message": "ftol",
        "start_params": "trial_L4",
        "reduced_chi2": 0.6,
        "parameters": [
            {
                "symbol": "kd",
                "unit": "N s/m^2.5",
                "estimate": 8.4e6,
                "start": 1.69e7,
                "ci95_profile": [8.3e6, 8.5e6],
                "ci95_jacobian": [8.2e6, 8.6e6],
                "verdict": "identified",
                "reason": "",
            },
            {
                "symbol": "mu_s",
                "unit": "-",
                "estimate": 0.38,
                "start": 0.38,
                "ci95_profile": None,
                "ci95_jacobian": [0.1, 1.4],
                "verdict": "not identifiable from these trials",
                "reason": "the 95 % interval (Jacobian) [0.1, 1.4] is wider than the value 0.38",
            },
        ],
        "measured_gait": {"step_period": 0.5, "step_length": 0.18, "hip_velocity": 0.45},
        "fitted_gait": {"step_period": 0.5005, "step_length": 0.18, "hip_velocity": 0.45},
        "channels": {
            "encoders": {"unit": "rad", "rms": 2.5e-4, "noise": 2.5e-4, "rms_normalised": 1.0, "max_abs": 5e-4}
        },
    }
    (tmp_path / "identification.json").write_text(__import__("json").dumps(record))
    html = fit_section(read_fit(tmp_path))
    assert "Model identification" in html and "not identifiable from these trials" in html
    assert "[8.3e+06, 8.5e+06] (profile)" in html and "+0.10 %" in html
    (tmp_path / "other.json").write_text("{}")
    with pytest.raises(ValueError, match="not a walker-identify record"):
        read_fit(tmp_path / "other.json")


@pytest.mark.slow
def test_console_script_and_ros2_run_executable_are_declared():
    import os
    import subprocess

    root = Path(__file__).resolve().parents[1]
    sys.path.insert(0, str(root / "tools"))
    from install_ament_files import setup_kwargs

    kwargs = setup_kwargs(root)
    assert "walker-identify = walker_analysis.identification.cli:main" in kwargs["entry_points"]["console_scripts"]
    assert "scripts/identify" in dict(kwargs["data_files"])["lib/walker_analysis"]
    assert os.access(root / "scripts" / "identify", os.X_OK)
    out = subprocess.run(
        [sys.executable, str(root / "scripts" / "identify"), "--help"], capture_output=True, text=True, timeout=60
    )
    assert out.returncode == 0 and "--params-file" in out.stdout
