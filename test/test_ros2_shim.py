"""``ros2`` of the pip-only set-up (walker_ros.ros2_shim, .venv/bin/ros2): ``run`` through the ament index with
the arguments passed through, ``pkg prefix``, exit 2 with the project's equivalent for every other verb, and
no shadowing of a real ROS 2 command line."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

SHIM = [sys.executable, "-m", "walker_ros.ros2_shim"]


def ros2(*args, env=None):
    return subprocess.run(
        [*SHIM, *args], capture_output=True, text=True, timeout=60, env=dict(os.environ, **(env or {}))
    )


def test_run_execs_the_package_executable_with_its_arguments():
    out = ros2("run", "walker_daq", "daq", "--ros-args", "-p", "source:=bogus")
    assert out.returncode == 2 and "refusing to start: parameter 'source'" in out.stdout + out.stderr


def test_unknown_package_or_executable_and_pkg_prefix():
    assert ros2("run", "no_such_pkg", "x").returncode == 1
    out = ros2("run", "walker_sim", "no_such_exe")
    assert out.returncode == 1 and "has: " in out.stderr and "sim" in out.stderr
    out = ros2("pkg", "prefix", "walker_sim")
    assert out.returncode == 0 and (Path(out.stdout.strip()) / "share" / "walker_sim" / "package.xml").is_file()


@pytest.mark.parametrize(
    "verb,words",
    [("launch", "make run"), ("bag", "walker-bag"), ("topic", "walker-monitor"), ("doctor", "ros2 --help")],
)
def test_other_verbs_need_ros2_and_name_the_equivalent(verb, words):
    out = ros2(verb, "anything")
    assert out.returncode == 2 and "needs a ROS 2 install" in out.stderr and words in out.stderr


def test_a_real_ros2_on_path_or_ros2cli_takes_over(tmp_path):
    real = tmp_path / "bin" / "ros2"
    real.parent.mkdir()
    real.write_text("#!/bin/sh\necho real ros2 \"$@\"\n")
    real.chmod(0o755)
    out = ros2("launch", "x", env={"PATH": f"{real.parent}{os.pathsep}{os.environ['PATH']}"})
    assert out.returncode == 0 and out.stdout.strip() == "real ros2 launch x"
    pkg = tmp_path / "py" / "ros2cli"
    pkg.mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "cli.py").write_text("import sys\ndef main():\n    print('ros2cli', *sys.argv[1:])\n    return 0\n")
    out = ros2("topic", "list", env={"PYTHONPATH": f"{tmp_path / 'py'}{os.pathsep}{os.environ.get('PYTHONPATH', '')}"})
    assert out.returncode == 0 and out.stdout.strip() == "ros2cli topic list"


def test_a_ros2_on_path_that_cannot_run_is_named_and_passed_over(tmp_path):
    broken = tmp_path / "bin" / "ros2"  # an entry script whose interpreter is gone (a removed environment)
    broken.parent.mkdir()
    broken.write_text("#!/no/such/venv/bin/python\nprint('never')\n")
    broken.chmod(0o755)
    out = ros2("launch", "x", env={"PATH": f"{broken.parent}{os.pathsep}{os.environ['PATH']}"})
    assert out.returncode == 2 and "Traceback" not in out.stderr, out.stderr
    assert f"ros2: {broken} does not run" in out.stderr and "needs a ROS 2 install" in out.stderr


def test_ros2_run_under_the_owning_package_and_the_old_name_warns():
    new = ros2("run", "walker_daq", "record", "--help")
    assert new.returncode == 0 and "walker_record" in new.stdout and "deprecated" not in new.stderr
    old = ros2("run", "walker_analysis", "record", "--help")
    assert old.returncode == 0 and "deprecated, use ros2 run walker_daq record" in old.stderr


@pytest.mark.slow
def test_walker_calibrate_takes_ros_args():
    out = subprocess.run(
        [
            sys.executable,
            "-m",
            "walker_daq.calibrate_cli",
            "encoders",
            "--wait",
            "0.5",
            "--ros-args",
            "-r",
            "__ns:=/rig_calibrate_test",
        ],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert out.returncode == 1 and "service walker/calibrate_encoders not available" in out.stderr
    bad = subprocess.run(
        [sys.executable, "-m", "walker_daq.calibrate_cli", "encoders", "--ros-args", "--bogus"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert (
        bad.returncode == 2 and bad.stderr.startswith("walker-calibrate: --ros-args:") and "Traceback" not in bad.stderr
    )
