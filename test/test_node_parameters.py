"""Every node's parameters fail cleanly and round-trip.

* ``--ros-args --params-file /missing.yaml``: one line "refusing to start", exit 2 (was an RCLError traceback);
* an unknown parameter (``-p walker.legmass:=-1.0``) is refused at start and at run time, naming it and the
  closest declared name (at run time rclpy said ``Invalid access to undeclared parameter(s): []``);
* ``ros2 param dump`` -> ``--params-file`` reproduces the node's configuration, through rclpy's parameter
  services (ListParameters, GetParameters; a dump was ``ros__parameters: {}`` while any parameter was declared
  without a value).
"""

import math
import subprocess
import sys
import time

import pytest
import yaml
from ros_helpers import node_env

NODES = {  # module, node name, arguments that make it start without hardware or data
    "sim": ("walker_sim.nodes.sim_node", "walker_sim", ["-p", "walker.com_distance:=0.2", "-p", "duration:=1000.0"]),
    "daq": ("walker_daq.nodes.daq_node", "walker_daq", ["-p", "source:=emulated"]),
    "analysis": (
        "walker_analysis.nodes.analysis_node",
        "walker_analysis",
        ["-r", "__node:=walker_analysis", "-p", "params:=table5_1", "-p", "max_gap:=0.2"],
    ),
    "monitor": ("walker_analysis.nodes.console_monitor", "walker_monitor", ["-p", "data_timeout:=1000.0"]),
    "record": ("walker_daq.nodes.recorder_node", "walker_record", []),
    "foxglove": ("walker_analysis.nodes.foxglove_node", "walker_foxglove", ["-p", "port:=0"]),
}


def _run(module, *args, timeout=60):
    return subprocess.run(
        [sys.executable, "-m", module, *args], env=node_env(), capture_output=True, text=True, timeout=timeout
    )


@pytest.mark.parametrize("which", sorted(NODES) + ["replay"])
def test_a_missing_params_file_is_a_one_line_refusal(which, ros_domain_id):
    module = NODES[which][0] if which in NODES else "walker_daq.nodes.replay_node"
    r = _run(module, "--ros-args", "--params-file", "/missing.yaml")
    assert r.returncode == 2, r.stderr
    lines = [ln for ln in (r.stdout + r.stderr).splitlines() if ln.strip()]
    assert len(lines) == 1 and "refusing to start" in lines[0] and "/missing.yaml: no such file" in lines[0]
    assert "Traceback" not in r.stderr


def test_a_params_file_that_is_not_one_is_refused(tmp_path, ros_domain_id):
    bad = tmp_path / "bad.yaml"
    bad.write_text("walker_sim:\n  ros__parameters: {duration: [1.0,\n")
    r = _run("walker_sim.nodes.sim_node", "--ros-args", "--params-file", str(bad))
    assert r.returncode == 2 and "refusing to start" in r.stderr and "not valid YAML" in r.stderr
    assert "Traceback" not in r.stderr


@pytest.mark.parametrize("which", sorted(NODES))
def test_an_unknown_parameter_is_refused_at_start(which, ros_domain_id, tmp_path):
    module, _, _ = NODES[which]
    r = _run(
        module,
        "--ros-args",
        "-p",
        "walker.legmass:=-1.0",
        "-p",
        f"output:={tmp_path / 'bag'}" if which == "record" else "use_sim_time:=false",
    )
    assert r.returncode == 2, r.stderr
    assert "refusing to start" in r.stderr and "has no parameter 'walker.legmass'" in r.stderr
    if which == "sim":
        assert "did you mean 'walker.leg_mass'?" in r.stderr
    assert "Traceback" not in r.stderr


def _client(context):
    import rclpy.node

    return rclpy.node.Node("params_probe", context=context)


def _call(node, context, srv_type, name, request, timeout=20.0):
    import rclpy

    client = node.create_client(srv_type, name)
    deadline = time.monotonic() + timeout
    while not client.wait_for_service(timeout_sec=0.2):
        assert time.monotonic() < deadline, f"service {name} not available"
    executor = rclpy.executors.SingleThreadedExecutor(context=context)
    executor.add_node(node)
    try:
        # a request sent just after discovery can be lost while the service's reply writer is still matching
        # (seen once in CI: no answer in 20 s); the parameter services are idempotent, so ask again every 3 s
        while True:
            future = client.call_async(request)
            executor.spin_until_future_complete(future, timeout_sec=3.0)
            if future.done() or time.monotonic() > deadline:
                break
            client.remove_pending_request(future)
    finally:
        executor.remove_node(node)
    assert future.done(), f"no answer from {name}"
    return future.result()


def _parameters(node, context, target):
    """name -> python value of every parameter of node ``target``, via ListParameters + GetParameters."""
    from rcl_interfaces.srv import GetParameters, ListParameters
    from rclpy.parameter import parameter_value_to_python

    names = list(
        _call(node, context, ListParameters, f"/{target}/list_parameters", ListParameters.Request()).result.names
    )
    values = _call(node, context, GetParameters, f"/{target}/get_parameters", GetParameters.Request(names=names)).values
    assert len(values) == len(names), f"GetParameters answered {len(values)} of {len(names)} parameters"
    return {n: parameter_value_to_python(v) for n, v in zip(names, values)}


def _dump(target, params):
    """The YAML `ros2 param dump` writes: nested mappings by the dots of the names."""
    tree = {}
    for name, value in sorted(params.items()):
        *parents, leaf = name.split(".")
        d = tree
        for p in parents:
            d = d.setdefault(p, {})
        d[leaf] = list(value) if isinstance(value, (list, tuple)) or hasattr(value, "tolist") else value
    return yaml.safe_dump({f"/{target}": {"ros__parameters": tree}}, default_flow_style=False)


def _same(a, b):
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    return a == b


def _replay_bag(tmp_path):
    from bag_helpers import sensor_stream, write_bag

    path = tmp_path / "replayed"
    write_bag(path, sensor_stream(300))
    return path


@pytest.mark.parametrize("which", sorted(NODES) + ["replay"])
def test_parameters_dump_and_load_round_trip(which, ros_node, rclpy_context, tmp_path):
    if which == "replay":
        module, target, args = (
            "walker_daq.nodes.replay_node",
            "walker_replay",
            ["-p", f"bag:={_replay_bag(tmp_path)}", "-p", "loop:=true", "-p", "rate_factor:=0.5"],
        )
    else:
        module, target, args = NODES[which]
    extra = ["-p", f"output:={tmp_path / 'bag1'}"] if which == "record" else []
    first = ros_node([sys.executable, "-m", module, "--ros-args", *args, *extra], name=which + "_1")
    probe = _client(rclpy_context)
    try:
        before = _parameters(probe, rclpy_context, target)
        first.stop()
        given = dict(a.split(":=", 1) for a in args[1::2] if ":=" in a and not a.startswith("__"))
        for name, text in given.items():  # the configuration given is what is dumped
            assert before[name] == yaml.safe_load(text), (name, before[name], text)
        dump = tmp_path / "dump.yaml"
        dump.write_text(_dump(target, {n: v for n, v in before.items() if n != "output"}))
        extra = ["-p", f"output:={tmp_path / 'bag2'}"] if which == "record" else []
        rename = ["-r", f"__node:={target}"]
        second = ros_node(
            [sys.executable, "-m", module, "--ros-args", *rename, "--params-file", str(dump), *extra], name=which + "_2"
        )
        after = _parameters(probe, rclpy_context, target)
        second.stop()
    finally:
        probe.destroy_node()
    assert sorted(after) == sorted(before)
    differ = {n: (before[n], after[n]) for n in before if n != "output" and not _same(before[n], after[n])}
    assert not differ


def test_an_unknown_parameter_is_refused_at_run_time(ros_node, rclpy_context):
    from rcl_interfaces.srv import SetParameters
    from rclpy.parameter import Parameter

    module, target, args = NODES["sim"]
    ros_node([sys.executable, "-m", module, "--ros-args", *args], name="sim")
    probe = _client(rclpy_context)
    try:
        request = SetParameters.Request(parameters=[Parameter("walker.legmass", value=-1.0).to_parameter_msg()])
        result = _call(probe, rclpy_context, SetParameters, f"/{target}/set_parameters", request).results[0]
        request = SetParameters.Request(parameters=[Parameter("walker.leg_mass", value=5.0).to_parameter_msg()])
        known = _call(probe, rclpy_context, SetParameters, f"/{target}/set_parameters", request).results[0]
    finally:
        probe.destroy_node()
    assert not result.successful
    assert "walker.legmass" in result.reason and "did you mean 'walker.leg_mass'?" in result.reason
    assert known.successful, known.reason
