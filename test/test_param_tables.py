"""The nodes' parameter tables (walker_ros/param_table.py): the shipped params files match them, the docs
are generated from them, and every console script's ``--help`` answers from them at once.

* every section of every shipped params file (walker_sim/config, walker_daq/config, walker_analysis/config)
  names a node with a table, and every value it sets is a parameter of that node, of its type and in range;
* docs/node_parameters.md is what tools/node_parameters_doc.py writes now;
* the tables agree with the code they describe (the detector's defaults, the fault policies, the walker
  parameter overrides);
* the conversion rules: an integer is taken for a double, nothing else is converted; wrong types, values out of
  range and unknown names are refused naming the key and the expected type;
* ``--help`` of every console script of setup.py and every lib/<pkg>/<exe> executable: exit 0 within 1 s,
  usage on stdout (a node's: every parameter of its table), nothing written to the working directory.
"""

import ast
import math
import os
import re
import resource
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from walker_ros.param_table import DOUBLE, INTEGER, STRING, NodeSpec, Param, section_applies
from walker_ros.params import ParameterProblem

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tools"))

import node_parameters_doc  # noqa: E402

SPECS = {spec.name: spec for spec in node_parameters_doc.SPECS}
CONFIGS = sorted(
    [
        *ROOT.glob("walker_sim/config/*.yaml"),
        *ROOT.glob("walker_analysis/config/*.yaml"),
        *ROOT.glob("walker_daq/config/*.yaml"),
    ]
)


def _params_files():
    """The shipped files that are ROS params files (``<node>: {ros__parameters: ...}``), not rig configs."""
    out = []
    for path in CONFIGS:
        data = yaml.safe_load(path.read_text())
        if (
            isinstance(data, dict)
            and data
            and all(isinstance(v, dict) and "ros__parameters" in v for v in data.values())
        ):
            out.append(path)
    return out


PARAMS_FILES = _params_files()


def test_every_shipped_params_file_is_found():
    names = {p.name for p in PARAMS_FILES}
    assert len([p for p in PARAMS_FILES if p.parent.name == "config" and p.name.startswith("sim_")]) == 10
    assert {"analysis.yaml", "foxglove.yaml", "record.yaml", "daq_hm2l_q8.yaml"} <= names
    assert "hm2l_q8.yaml" not in names  # the rig configuration, not a params file


@pytest.mark.parametrize("path", PARAMS_FILES, ids=lambda p: p.name)
def test_shipped_params_file_matches_the_table(path):
    data = yaml.safe_load(path.read_text())
    for key, section in data.items():
        specs = [
            s
            for s in SPECS.values()
            if section_applies(str(key), f"/{s.name}") or section_applies(str(key), f"/rig1/{s.name}")
        ]
        assert len(specs) == 1, f"{path.name}: section {key!r} applies to {[s.name for s in specs]}"
        values = section["ros__parameters"]
        converted = specs[0].check_values(values)  # raises ParameterProblem naming the key
        for name, value in values.items():
            p = specs[0][name]
            if p.type == DOUBLE:
                assert isinstance(converted[name], float)
            if p.default is not None and p.type == STRING and p.choices:
                assert value in p.choices


def test_the_docs_are_generated_from_the_tables():
    assert node_parameters_doc.main(["--check"]) == 0, "run python tools/node_parameters_doc.py"
    text = (ROOT / "docs" / "node_parameters.md").read_text()
    for spec in SPECS.values():
        assert f"## {spec.name} " in text
        for p in spec.params:
            assert f"| `{p.name}` | {p.type} |" in text


def test_tables_agree_with_the_code():
    from walker_analysis.gait.heel_strike import DetectorConfig
    from walker_daq.nodes import daq_params
    from walker_daq.rig.acquisition import POLICIES
    from walker_sim.params import ARRAY_FIELDS

    defaults = DetectorConfig()
    analysis = SPECS["walker_analysis"]
    for name in (
        "threshold_ratio",
        "level_time_constant",
        "refractory_fraction",
        "expected_step_period",
        "confirm_window",
        "max_gap",
    ):
        assert analysis[name].default == getattr(defaults, name), name
    assert daq_params.POLICIES == POLICIES
    sim = SPECS["walker_sim"]
    assert {p.name for p in sim.params if p.name.startswith("walker.")} == {f"walker.{n}" for n in ARRAY_FIELDS}
    for spec in SPECS.values():  # one row per parameter, each with a description
        assert all(p.description.strip() for p in spec.params)


def test_an_integer_is_taken_for_a_double_and_nothing_else_is_converted():
    spec = NodeSpec(
        "n",
        ("n",),
        "test",
        (
            Param("x", DOUBLE, 1.0, "x", unit="m", range=(0.0, 5.0)),
            Param("k", INTEGER, 1, "k", range=(0, 3)),
            Param("s", STRING, "a", "s", choices=("a", "b")),
        ),
    )
    assert spec.check_values({"x": 2}) == {"x": 2.0} and isinstance(spec.check_values({"x": 2})["x"], float)
    cases = [
        ({"x": "abc"}, "parameter 'x': expected a double (m) in 0 .. 5, got string 'abc'"),
        ({"x": True}, "parameter 'x': expected a double"),
        ({"x": 7.0}, "got 7.0 (out of range)"),
        ({"k": 1.0}, "parameter 'k': expected an integer in 0 .. 3, got double 1.0"),
        ({"s": 1}, "parameter 's': expected a string, one of a, b, got integer 1"),
        ({"s": "c"}, "'c' (not one of the choices)"),
        ({"y": 1.0}, "n has no parameter 'y'"),
    ]
    for values, words in cases:
        with pytest.raises(ParameterProblem, match=re.escape(words)):
            spec.check_values(values)
    assert spec.check_values({"use_sim_time": True, "qos_overrides./x.publisher.depth": 3})


def test_a_nan_default_means_unset_and_is_allowed():
    p = Param("ramp", DOUBLE, math.nan, "r", range=(-1.0, 1.0))
    assert p.problem(math.nan) == "" and p.problem(2.0)


@pytest.mark.parametrize(
    "key, fq, applies",
    [
        ("/**", "/walker_sim", True),
        ("/**", "/a/b/walker_sim", True),
        ("/**/walker_sim", "/walker_sim", True),
        ("/**/walker_sim", "/rig1/walker_sim", True),
        ("walker_sim", "/walker_sim", True),
        ("/walker_sim", "/rig1/walker_sim", False),
        ("/*/walker_sim", "/rig1/walker_sim", True),
        ("/*/walker_sim", "/walker_sim", False),
        ("/walker_analyis", "/walker_analysis", False),
        ("/**/walker_record", "/walker_sim", False),
        ("/rig1/*", "/rig1/walker_sim", True),
    ],
)
def test_params_file_sections_follow_rcls_wildcards(key, fq, applies):
    assert section_applies(key, fq) is applies


def _entry_points():
    tree = ast.parse((ROOT / "setup.py").read_text())
    scripts, lib = [], []
    for node in ast.walk(tree):
        if isinstance(node, ast.Dict):
            for k, v in zip(node.keys, node.values):
                if isinstance(k, ast.Constant) and k.value == "console_scripts":
                    scripts = [e.value.split("=")[0].strip() for e in v.elts]
        if isinstance(node, ast.Assign) and getattr(node.targets[0], "id", "") == "AMENT_PACKAGES":
            value = ast.literal_eval(node.value)
            lib = [(pkg, Path(exe).name) for pkg, exes in value.items() for exe in exes]
    return scripts, lib


CONSOLE_SCRIPTS, LIB_EXECUTABLES = _entry_points()
NODE_SCRIPTS = {exe: spec for spec in SPECS.values() for exe in spec.executables}


def _help(cmd, tmp_path):
    """(result, CPU seconds of the process, wall seconds). "Within 1 s" is taken as the process's own CPU time,
    which the other test workers' load does not change (on the 2-core machine beside them the wall time can
    pass 1 s where it is 0.2-0.3 s idle); the wall time only has to show that nothing waits or hangs."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.monotonic()
    r = subprocess.run(
        cmd,
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=30,
        env={**os.environ, "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"},
    )
    wall = time.monotonic() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return r, cpu, wall


def test_every_console_script_is_covered():
    assert len(CONSOLE_SCRIPTS) >= 12 and len(LIB_EXECUTABLES) >= 10
    assert {s for s in CONSOLE_SCRIPTS if s in NODE_SCRIPTS} == {s.executables[0] for s in SPECS.values()}


@pytest.mark.parametrize("script", CONSOLE_SCRIPTS)
def test_help_only_helps(script, tmp_path):
    exe = Path(sys.executable).parent / script
    assert exe.exists(), f"{script} is not installed: make setup"
    r, cpu, wall = _help([str(exe), "--help"], tmp_path)
    assert r.returncode == 0, r.stderr
    assert cpu < 1.0 and wall < 10.0, f"{script} --help took {cpu:.2f} s of CPU, {wall:.2f} s"
    assert "usage" in r.stdout.lower() and "Traceback" not in r.stderr
    assert list(tmp_path.iterdir()) == [], "--help wrote files"
    spec = NODE_SCRIPTS.get(script)
    if spec is not None:
        for p in spec.params:
            assert re.search(rf"^  {re.escape(p.name)} +{re.escape(p.type)} +default ", r.stdout, re.M), p.name


@pytest.mark.parametrize("pkg, exe", LIB_EXECUTABLES, ids=lambda v: v if isinstance(v, str) else None)
def test_ros2_run_executables_help(pkg, exe, tmp_path):
    """``ros2 run <pkg> <exe> --help`` runs lib/<pkg>/<exe> --help."""
    path = Path(sys.executable).parent.parent / "lib" / pkg / exe
    assert path.exists(), f"{path} is not installed: make setup"
    r, cpu, wall = _help([sys.executable, str(path), "--help"], tmp_path)
    assert r.returncode == 0 and "usage" in r.stdout.lower(), r.stderr
    assert cpu < 1.0 and wall < 10.0, f"lib/{pkg}/{exe} --help took {cpu:.2f} s of CPU, {wall:.2f} s"
    assert list(tmp_path.iterdir()) == []
