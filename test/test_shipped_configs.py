"""Every simulator params file the project ships (share/walker_sim/config/*.yaml) walks: from its own gait, for
at least 10 steps that settle (step period step to step within 1 %), in the physics alone and in the node; and
the emulated rig's walker starts on the same gait."""

import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from walker_sim.gait_start import trial_start
from walker_sim.params import load_params
from walker_sim.simulation import Simulator

CONFIG_DIR = Path(__file__).resolve().parents[1] / "walker_sim" / "config"
CONFIGS = sorted(CONFIG_DIR.glob("sim_*.yaml"))


def ros_parameters(path):
    data = yaml.safe_load(path.read_text())
    (section,) = data.values()
    return section["ros__parameters"]


def test_every_config_is_tested():
    assert len(CONFIGS) >= 10
    names = {ros_parameters(c)["params"] for c in CONFIGS}
    assert {"table5_1", "table5_5", "table5_7", "hm2l"} | {f"trial_L{i}" for i in range(1, 7)} <= names


@pytest.mark.parametrize("config", CONFIGS, ids=lambda c: c.stem)
def test_the_config_walks_from_its_own_gait(config):
    p = ros_parameters(config)
    params = load_params(p["params"])
    start = trial_start(params, p["model"])
    if params.initial_state_from or params.initial_state_hunt_crossley is None:
        assert "continuation" in start.source and start.support is not None
    sim = Simulator(params, p["model"], start.state, impact_variant=p["impact_variant"], initial_support=start.support)
    sim.advance(12.0)
    assert sim.fell is None, f"{config.stem}: {sim.fell}"
    periods = np.array([s.step_period for s in sim.steps])
    assert periods.size >= 10
    assert np.abs(np.diff(periods[-10:])).max() / periods[-1] < 0.01  # settled from the first steps on


def test_trial_l6_starts_on_its_gait_where_table_5_1_s_state_falls():
    params = load_params("trial_L6")
    borrowed = Simulator(params, "hunt_crossley", params.initial_state_hunt_crossley)
    borrowed.advance(10.0)
    assert borrowed.fell is not None  # (5.1) is not L#6's state
    assert "continuation from table5_1" in trial_start(params).source


@pytest.mark.slow
@pytest.mark.parametrize("config", CONFIGS, ids=lambda c: c.stem)
def test_the_node_walks_with_the_config(config, ros_domain_id):
    env = dict(os.environ, ROS_DOMAIN_ID=str(ros_domain_id), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "walker_sim.nodes.sim_node",
            "--ros-args",
            "--params-file",
            str(config),
            "-p",
            "real_time:=false",
            "-p",
            "duration:=12.0",
        ],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    lines = []
    try:
        for line in proc.stdout:
            lines.append(line)
            if "finished:" in line or "fell:" in line:
                break
    finally:
        proc.terminate()
        proc.wait(timeout=20)
    text = "".join(lines)
    assert "fell:" not in text, text[-2000:]
    steps = re.search(r"finished: (\d+) steps in", text)
    assert steps and int(steps.group(1)) >= 10, text[-2000:]
    params = load_params(ros_parameters(config)["params"])
    if params.initial_state_from or params.initial_state_hunt_crossley is None:
        assert "reached by continuation" in text  # the node says where it started


@pytest.mark.slow
@pytest.mark.parametrize("name", ["hm2l", "table5_5", "table5_7", "trial_L6"])
def test_the_emulated_rig_walks_every_parameter_set_from_its_gait(name, tmp_path):
    """trial.launch.xml source:=rig daq_source:=emulated params:=<set>: the emulated Q8's walker starts where the
    simulator starts the set (walker_sim.gait_start.trial_start), so the sets without a thesis initial state
    walk there too, and L#6 does not fall from Table 5.1's state."""
    from walker_analysis.testing.rig_synthetic import write_rig_trial

    truth = write_rig_trial(tmp_path / name, scenario="locked:0.5,walk:10", params=name)
    (walk,) = truth.walks
    assert not walk.fell and len(walk.steps) >= 10, (name, len(walk.steps))
    periods = np.array([s.step_period for s in walk.steps])
    assert np.abs(np.diff(periods[-8:])).max() / periods[-1] < 0.01  # on its gait from the first steps
