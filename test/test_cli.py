"""`walker simulate` as a user runs it (the console script installed by the set-up)."""

import json
import shutil
import subprocess
import sys

import pytest

pytestmark = pytest.mark.slow  # a numerical study or CLI runs of several seconds each

WALKER = shutil.which("walker")


def run(*args):
    cmd = [WALKER, *args] if WALKER else [sys.executable, "-m", "walker_sim.cli", *args]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=120)


def test_console_script_is_installed():
    assert WALKER is not None, "the set-up must install the `walker` console script"


@pytest.mark.parametrize("model", ["hunt_crossley", "impact"])
def test_simulate_json(model):
    out = run("simulate", "--params", "table5_1", "--model", model, "--duration", "30", "--json")
    assert out.returncode == 0, out.stderr
    data = json.loads(out.stdout)
    assert data["model"] == model and data["params"] == "table5_1" and data["fell"] is None
    assert len(data["steps"]) >= 50
    keys = {"heel_strike_time", "stance_leg", "step_period", "step_length", "hip_velocity", "lead_angle", "trail_angle"}
    for step in data["steps"]:
        assert keys <= step.keys()
        assert step["stance_leg"] in (1, 2) and step["step_period"] > 0 and step["step_length"] > 0


def test_params_by_path_and_initial_state(tmp_path):
    from walker_sim.params import load_params

    src = load_params("table5_1")
    path = tmp_path / "mine.yaml"
    import yaml

    data = {k: v for k, v in src.to_dict().items() if k not in ("name", "provenance", "label")}
    path.write_text(yaml.safe_dump(data))
    out = run(
        "simulate",
        "--params",
        str(path),
        "--duration",
        "3",
        "--json",
        "--initial-state",
        ",".join(str(v) for v in src.initial_state_hunt_crossley),
    )
    assert out.returncode == 0, out.stderr
    assert json.loads(out.stdout)["params"] == "mine"


def test_table_output_and_errors():
    out = run("simulate", "--duration", "2")
    assert out.returncode == 0 and "step" in out.stdout and "walking at the end" in out.stdout
    bad = run("simulate", "--initial-state", "1,2,3")
    assert bad.returncode == 2 and "initial_state: must have 10 elements" in bad.stderr
    bad = run("simulate", "--params", "nope")
    assert bad.returncode == 2 and "unknown parameter set 'nope'" in bad.stderr
    fell = run("simulate", "--json", "--duration", "5", "--initial-state", "0,0.4114,-0.1399,0.0512,0,0,0,0,0,0")
    assert fell.returncode == 0 and json.loads(fell.stdout)["fell"].startswith("fell")
