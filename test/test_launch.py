"""Launch files, parameter files and node names.

launch_ros does not install from PyPI here, so the launch files are checked statically
(test/launch_check.py) against the ament index (installed ``lib/<pkg>/<exec>``) and against the parameters the
nodes really declare: every node the launch files name is started once (``lib/<pkg>/<exec> --ros-args
--params-file share/<pkg>/config/...``) and asked over the parameter services for its parameters. The same
runs show that each ``ros__parameters`` file is loaded as written, in the root namespace and in another one.
"""

from __future__ import annotations

import filecmp
import sys
import time
from pathlib import Path

import pytest
import yaml

sys.path.insert(0, str(Path(__file__).resolve().parent))

import bag_helpers  # noqa: E402
import conftest  # noqa: E402
import ros_helpers  # noqa: E402
from launch_check import check_launch_file, node_name_rule, params_file_entries  # noqa: E402

pytestmark = [pytest.mark.slow, pytest.mark.dds]
REPO = Path(__file__).resolve().parents[1]
LAUNCH_FILES = sorted((REPO / "walker_analysis" / "launch").glob("*.launch.xml"))
CONFIG_SOURCES = {
    "walker_sim": REPO / "walker_sim" / "config",
    "walker_daq": REPO / "walker_daq" / "config",
    "walker_analysis": REPO / "walker_analysis" / "config",
}


def share_dir(pkg):
    from ament_index_python.packages import PackageNotFoundError, get_package_share_directory

    try:
        return Path(get_package_share_directory(pkg))
    except PackageNotFoundError:
        return None


def lib_dir(pkg):
    from ament_index_python.packages import PackageNotFoundError, get_package_prefix

    try:
        return Path(get_package_prefix(pkg)) / "lib" / pkg
    except PackageNotFoundError:
        return None


def config(pkg, name):
    return share_dir(pkg) / "config" / name


# (pkg, exec, namespace) -> (params file or None, extra --ros-args, parameters those override)
def _nodes(tmp):
    bag = tmp / "replay_bag"
    bag_helpers.write_bag(bag, bag_helpers.sensor_stream(50))
    hold = ["-p", "wait_for_subscribers:=50", "-p", "wait_timeout:=120.0"]  # the trial never starts
    return {
        ("walker_sim", "sim", "/"): (
            config("walker_sim", "sim_table5_1.yaml"),
            hold,
            {"wait_for_subscribers", "wait_timeout"},
        ),
        ("walker_sim", "sim", "/second"): (
            config("walker_sim", "sim_trial_L4.yaml"),
            hold,
            {"wait_for_subscribers", "wait_timeout"},
        ),
        ("walker_daq", "daq", "/"): (
            config("walker_daq", "daq_hm2l_q8.yaml"),
            ["-p", "source:=emulated", "-p", f"calibration_file:={tmp / 'cal.yaml'}"],
            {"source", "calibration_file"},
        ),
        ("walker_analysis", "analysis", "/"): (config("walker_analysis", "analysis.yaml"), [], set()),
        ("walker_daq", "record", "/"): (
            config("walker_analysis", "record.yaml"),
            ["-p", f"output:={tmp / 'bag'}"],
            {"output"},
        ),
        ("walker_analysis", "foxglove", "/"): (config("walker_analysis", "foxglove.yaml"), ["-p", "port:=0"], {"port"}),
        ("walker_analysis", "monitor", "/"): (None, ["-p", "startup_timeout:=120.0"], set()),
        ("walker_daq", "replay", "/"): (
            None,
            ["-p", f"bag:={bag}", "-p", "paused:=true", "-p", "exit_on_end:=false"],
            set(),
        ),
    }


@pytest.fixture(scope="module")
def running(tmp_path_factory):
    """Every node once, with its parameter file: {(pkg, exec, ns): {parameter: value}} as the node reports."""
    import rclpy
    from rcl_interfaces.srv import GetParameters, ListParameters
    from rclpy.parameter import parameter_value_to_python
    from rclpy.signals import SignalHandlerOptions

    tmp = tmp_path_factory.mktemp("launch")
    domain = next(conftest._domain_cycle)
    nodes = _nodes(tmp)
    procs = {}
    for (pkg, exe, ns), (file, extra, _) in nodes.items():
        cmd = [str(lib_dir(pkg) / exe), "--ros-args"] + (["--params-file", str(file)] if file else []) + extra
        if ns != "/":
            cmd += ["-r", f"__ns:={ns}"]
        procs[(pkg, exe, ns)] = ros_helpers.start_node(
            cmd, name=f"{exe}{ns.replace('/', '_')}", extra_env={"ROS_DOMAIN_ID": domain}, cwd=tmp
        )
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain, signal_handler_options=SignalHandlerOptions.NO)
    probe = rclpy.create_node("launch_probe", context=context)
    executor = ros_helpers.make_executor(context)
    executor.add_node(probe)
    found = {}
    try:
        for key, proc in procs.items():
            pkg, exe, ns = key
            fqn = ns.rstrip("/") + "/" + node_name_rule(exe)
            lister = probe.create_client(ListParameters, f"{fqn}/list_parameters")
            getter = probe.create_client(GetParameters, f"{fqn}/get_parameters")
            deadline = time.monotonic() + 60.0
            while not lister.service_is_ready():
                assert proc.running(), f"{fqn} exited\n{proc.describe()}"
                assert time.monotonic() < deadline, f"no {fqn}/list_parameters (node name rule?)\n{proc.describe()}"
                executor.spin_once(timeout_sec=0.1)
            names = _call(executor, lister, ListParameters.Request(), proc).result.names
            values = _call(executor, getter, GetParameters.Request(names=list(names)), proc).values
            found[key] = {n: parameter_value_to_python(v) for n, v in zip(names, values)}
    finally:
        executor.shutdown()
        probe.destroy_node()
        context.try_shutdown()
        for proc in procs.values():
            proc.stop()
    return found, nodes


def _call(executor, client, request, proc):
    future = client.call_async(request)
    deadline = time.monotonic() + 20.0
    while not future.done():
        assert time.monotonic() < deadline, proc.describe()
        executor.spin_once(timeout_sec=0.1)
    return future.result()


def _declared(found):
    table = {}
    for (pkg, exe, _), params in found.items():
        table.setdefault((pkg, exe), set()).update(params)
    return lambda pkg, exe: table.get((pkg, exe))


def test_launch_files_name_installed_nodes_and_declared_parameters(running):
    found, _ = running
    assert {p.name for p in LAUNCH_FILES} == {"trial.launch.xml", "record.launch.xml", "replay_analysis.launch.xml"}
    for path in LAUNCH_FILES:
        assert check_launch_file(path, _declared(found), share_dir, lib_dir) == [], path


@pytest.mark.parametrize(
    "typo, expected, token",
    [
        ('<param name="duration"', '<param name="duraton"', "duraton"),
        ('exec="analysis"', 'exec="analysys"', "analysys"),
        ('$(var source) sim', '$(var sourc) sim', "sourc"),
        ('name="walker_record"', 'name="gait_record"', "gait_record"),
        (
            'pkg="walker_daq" exec="daq" name="walker_daq" if="$(equals $(var source) rig)"',
            'pkg="walker_dac" exec="daq" name="walker_daq" if="$(equals $(var source) rig)"',
            "walker_dac",
        ),
        ('config/analysis.yaml', 'config/analysis_typo.yaml', "analysis_typo.yaml"),
        ('$(var monitor)\' == \'true\')', '$(var monitr)\' == \'true\')', "monitr"),
    ],
)
def test_a_typo_in_a_launch_file_fails(running, tmp_path, typo, expected, token):
    found, _ = running
    text = (REPO / "walker_analysis" / "launch" / "trial.launch.xml").read_text(encoding="utf-8")
    assert typo in text
    bad = tmp_path / "trial.launch.xml"
    bad.write_text(text.replace(typo, expected, 1), encoding="utf-8")
    problems = check_launch_file(bad, _declared(found), share_dir, lib_dir)
    assert any(token in p for p in problems), f"{typo!r} -> {expected!r} not caught: {problems}"


def test_a_typo_in_a_parameter_file_fails(running, tmp_path):
    found, _ = running
    text = config("walker_analysis", "analysis.yaml").read_text(encoding="utf-8")
    (tmp_path / "config").mkdir()
    (tmp_path / "config" / "analysis.yaml").write_text(text.replace("threshold_ratio:", "treshold_ratio:"))
    launch = (REPO / "walker_analysis" / "launch" / "replay_analysis.launch.xml").read_text(encoding="utf-8")
    bad = tmp_path / "replay.launch.xml"
    bad.write_text(
        launch.replace(
            "$(find-pkg-share walker_analysis)/config/analysis.yaml", str(tmp_path / "config" / "analysis.yaml")
        ),
        encoding="utf-8",
    )
    problems = check_launch_file(bad, _declared(found), share_dir, lib_dir)
    assert any("treshold_ratio" in p for p in problems), problems


def test_parameter_files_are_loaded_as_written(running):
    """``--params-file`` with each node's file: the node reports every value of the file (but the overrides)."""
    found, nodes = running
    for key, (file, _, overridden) in nodes.items():
        if file is None:
            continue
        entries, problems = params_file_entries(file, node_name_rule(key[1]))
        assert not problems and entries, file
        for name, value in entries.items():
            if name in overridden:
                continue
            assert name in found[key], f"{file.name}: {name} not declared by {key}"
            assert found[key][name] == value, f"{file.name}: {name} = {found[key][name]!r}, file says {value!r}"
    assert found[("walker_sim", "sim", "/second")]["params"] == "trial_L4"  # in a namespace too


def test_one_simulator_file_per_bundled_parameter_set(running):
    from walker_sim.params import bundled_names, load_params

    found, _ = running
    declared = set(found[("walker_sim", "sim", "/")])
    files = sorted(config("walker_sim", "x").parent.glob("sim_*.yaml"))
    assert {f.stem[len("sim_") :] for f in files} == set(bundled_names())
    for f in files:
        entries, problems = params_file_entries(f, "walker_sim")
        assert not problems and set(entries) <= declared, f
        assert entries["params"] == f.stem[len("sim_") :]
        load_params(entries["params"])


def test_installed_share_files_are_the_repository_ones():
    """``make setup`` installs launch and parameter files; a stale install would test old files."""
    for pkg, folder in CONFIG_SOURCES.items():
        for src in folder.glob("*.yaml"):
            dest = share_dir(pkg) / "config" / src.name
            if src.name == "hm2l_q8.yaml":  # the rig description is package data, not a ROS parameter file
                continue
            assert dest.is_file() and filecmp.cmp(src, dest, shallow=False), f"{dest}: run make setup"
            assert "ros__parameters" in yaml.safe_load(src.read_text()).popitem()[1]
    for src in LAUNCH_FILES:
        assert filecmp.cmp(src, share_dir("walker_analysis") / "launch" / src.name, shallow=False)


def test_node_names_follow_the_rule(running):
    """walker_<executable> for every node (the fixture found each under that name)."""
    found, _ = running
    assert {node_name_rule(exe) for _, exe, _ in found} == {
        "walker_sim",
        "walker_daq",
        "walker_analysis",
        "walker_record",
        "walker_foxglove",
        "walker_monitor",
        "walker_replay",
    }
