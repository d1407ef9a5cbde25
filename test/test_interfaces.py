"""walker_msgs interfaces, DDS round trips between processes, and the packaging
that makes `ros2 run walker_sim sim` work.

The installation checks (ament index, lib/<pkg>/ executables) hold both in the
pip set-up (tools/setup_env.sh installs the setup.py data_files into .venv) and
in a colcon install (setup.py data_files); `ros2 run` itself exists only where
ros2cli is installed (real ROS 2 install), so its executable lookup is
reproduced here with ament_index_python.
"""

import ast
import json
import os
import re
import stat
import sys
import time
from pathlib import Path

import pytest
import ros_helpers

REPO = ros_helpers.REPO_ROOT
MSG_PKG = REPO / 'msg_defs' / 'walker_msgs'
AMENT_PACKAGES = ('walker_testbed', 'walker_sim', 'walker_daq', 'walker_analysis')
# the node executables start from their parameter tables' modules (--help without rclpy)
EXECUTABLES = {
    ('walker_sim', 'sim'): 'walker_sim.nodes.sim_params',
    ('walker_daq', 'daq'): 'walker_daq.nodes.daq_params',
    ('walker_analysis', 'monitor'): 'walker_analysis.nodes.monitor_params',
    ('walker_analysis', 'analysis'): 'walker_analysis.nodes.analysis_params',
    ('walker_daq', 'record'): 'walker_daq.nodes.recorder_params',
    ('walker_daq', 'replay'): 'walker_daq.nodes.replay_params',
    ('walker_daq', 'bag'): 'walker_daq.bag_cli',
    # the old names, with a deprecation warning
    ('walker_analysis', 'record'): 'walker_daq.nodes.recorder_params',
    ('walker_analysis', 'replay'): 'walker_daq.nodes.replay_params',
    ('walker_analysis', 'bag'): 'walker_daq.bag_cli',
    ('walker_analysis', 'postprocess'): 'walker_analysis.postprocess.cli',
    ('walker_analysis', 'stability'): 'walker_analysis.stability.cli',
    ('walker_analysis', 'identify'): 'walker_analysis.identification.cli',
}
CONSOLE_SCRIPTS = {
    'walker': 'walker_sim.cli:main',
    'walker-sim': 'walker_sim.nodes.sim_params:main',
    'walker-monitor': 'walker_analysis.nodes.monitor_params:main',
    'walker-daq': 'walker_daq.nodes.daq_params:main',
    'walker-calibrate': 'walker_daq.calibrate_cli:main',
    'walker-analysis': 'walker_analysis.nodes.analysis_params:main',
    'walker-record': 'walker_daq.nodes.recorder_params:main',
    'walker-replay': 'walker_daq.nodes.replay_params:main',
    'walker-bag': 'walker_daq.bag_cli:main',
    'walker-postprocess': 'walker_analysis.postprocess.cli:main',
    'walker-stability': 'walker_analysis.stability.cli:main',
    'walker-foxglove': 'walker_analysis.nodes.foxglove_params:main',
    'walker-identify': 'walker_analysis.identification.cli:main',
}

HEADER = 'std_msgs/Header'
EXPECTED_FIELDS = {
    'walker_msgs/msg/GaitStep': {
        'header': HEADER,
        'heel_strike_time': 'builtin_interfaces/Time',
        'step_index': 'uint32',
        'stance_leg': 'uint8',
        'step_period': 'double',
        'step_length': 'double',
        'hip_velocity': 'double',
        'lead_angle': 'double',
        'trail_angle': 'double',
    },
    'walker_msgs/msg/GaitSummary': {
        'header': HEADER,
        'steps_counted': 'uint32',
        'window_steps': 'uint32',
        'step_period_mean': 'double',
        'step_period_std': 'double',
        'step_length_mean': 'double',
        'step_length_std': 'double',
        'hip_velocity_mean': 'double',
        'hip_velocity_std': 'double',
        'cadence': 'double',
    },
    'walker_msgs/msg/ModelState': {
        'header': HEADER,
        'model': 'string',
        'x_hip': 'double',
        'y_hip': 'double',
        'theta1': 'double',
        'theta2': 'double',
        'x_hip_dot': 'double',
        'y_hip_dot': 'double',
        'theta1_dot': 'double',
        'theta2_dot': 'double',
        'z1': 'double',
        'z2': 'double',
        'normal_force': 'double[2]',
        'friction_force': 'double[2]',
        'stance_leg': 'uint8',
        'double_support': 'boolean',
    },
    'walker_msgs/msg/Inclination': {'header': HEADER, 'angle': 'double', 'angle_variance': 'double'},
    'walker_msgs/msg/TrialEvent': {'header': HEADER, 'event': 'string', 'detail': 'string', 'step_index': 'uint32'},
    'walker_msgs/srv/ResetSimulation_Request': {'initial_state': 'sequence<double>', 'model': 'string'},
    'walker_msgs/srv/ResetSimulation_Response': {'success': 'boolean', 'message': 'string'},
}


def interface_class(type_name):
    import importlib

    package, kind, name = type_name.split('/')
    module = importlib.import_module('%s.%s' % (package, kind))
    if kind == 'srv' and '_' in name:
        service, part = name.rsplit('_', 1)
        return getattr(getattr(module, service), part)
    return getattr(module, name)


# --------------------------------------------------------------------------- types


@pytest.mark.parametrize('type_name', sorted(EXPECTED_FIELDS))
def test_interface_fields_and_types(type_name):
    cls = interface_class(type_name)
    assert cls.get_fields_and_field_types() == EXPECTED_FIELDS[type_name]


def test_model_state_support_constants_and_defaults():
    from walker_msgs.msg import ModelState

    assert (ModelState.SUPPORT_SINGLE, ModelState.SUPPORT_DOUBLE) == (0, 1)
    m = ModelState()
    assert list(m.normal_force) == [0.0, 0.0] and list(m.friction_force) == [0.0, 0.0]
    assert m.double_support is False and m.model == '' and m.stance_leg == 0


def _interface_files():
    return sorted(MSG_PKG.glob('msg/*.msg')) + sorted(MSG_PKG.glob('srv/*.srv'))


def test_interface_files_listed_in_cmakelists():
    cmake = (MSG_PKG / 'CMakeLists.txt').read_text()
    files = [p.relative_to(MSG_PKG).as_posix() for p in _interface_files()]
    assert files, 'no interface files found'
    for rel in files:
        assert '"%s"' % rel in cmake, '%s is not listed in CMakeLists.txt' % rel
    listed = re.findall(r'"((?:msg|srv)/[A-Za-z0-9]+\.(?:msg|srv))"', cmake)
    assert sorted(listed) == sorted(files)


@pytest.mark.parametrize('path', _interface_files(), ids=lambda p: p.name)
def test_every_field_is_commented(path):
    """Each field (and constant) line carries a comment, which gives its unit."""
    for number, line in enumerate(path.read_text().splitlines(), 1):
        code = line.split('#', 1)[0].strip()
        if not code or code == '---':
            continue
        assert '#' in line and line.split('#', 1)[1].strip(), '%s:%d: field without comment: %r' % (
            path.name,
            number,
            line,
        )


@pytest.mark.parametrize('path', _interface_files(), ids=lambda p: p.name)
def test_installed_interface_matches_source(path):
    """The built walker_msgs is up to date with msg_defs/ (else rerun `make setup`)."""
    from ament_index_python.packages import get_package_share_directory

    installed = Path(get_package_share_directory('walker_msgs')) / path.parent.name / path.name
    assert installed.is_file(), 'missing %s' % installed
    assert installed.read_text() == path.read_text(), (
        '%s differs from the source: rebuild walker_msgs (make setup)' % installed
    )


# --------------------------------------------------------------------------- DDS


def _qos(depth):
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    return QoSProfile(
        depth=depth,
        history=HistoryPolicy.KEEP_LAST,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL,
    )


def _spin_until(executor, predicate, timeout, process=None, what='condition'):
    deadline = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > deadline:
            raise AssertionError('timed out after %.0f s waiting for %s' % (timeout, what))
        if process is not None and not process.running():
            raise AssertionError(
                '%s exited (rc=%s) while waiting for %s' % (process.name, process.proc.returncode, what)
            )
        executor.spin_once(timeout_sec=0.05)


def _receive_from_subprocess(ros_node, context, unique_name, type_name, messages, raw=False):
    """Publish ``messages`` from a subprocess; return what this process received."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    cls = interface_class(type_name)
    topic = '/%s/%s' % (unique_name, type_name.rsplit('/', 1)[1].lower())
    received = []
    node = rclpy.create_node('sub_' + unique_name, context=context)
    try:
        node.create_subscription(cls, topic, received.append, _qos(len(messages) + 5), raw=raw)
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        pub = ros_node(
            [
                sys.executable,
                ros_helpers.NODES_DIR / 'publish_messages.py',
                '--type',
                type_name,
                '--topic',
                topic,
                '--messages',
                json.dumps(messages),
            ],
            name='publish_messages',
        )
        _spin_until(
            executor, lambda: len(received) >= len(messages), 30.0, pub, '%d %s messages' % (len(messages), type_name)
        )
        # Nothing more may arrive: the publisher sent exactly len(messages).
        pub.wait_for_output('PUBLISHED %d' % len(messages), timeout=10.0)
        end = time.monotonic() + 0.5
        while time.monotonic() < end:
            executor.spin_once(timeout_sec=0.05)
        rc = pub.stop()
        assert rc == 0, 'publisher did not exit cleanly on SIGINT\n' + pub.describe()
        executor.shutdown()
    finally:
        node.destroy_node()
    return received


def _gait_steps(n):
    steps = []
    for i in range(n):
        steps.append(
            {
                'header': {'stamp': {'sec': 1000 + i, 'nanosec': 250_000_000}, 'frame_id': 'ramp'},
                'heel_strike_time': {'sec': 999 + i, 'nanosec': 123_456_789},
                'step_index': i if i < n - 1 else 2**32 - 1,
                'stance_leg': 1 + i % 2,
                'step_period': 0.5 + 0.01 * i,
                'step_length': 0.31 + 0.001 * i,
                'hip_velocity': 0.62 - 0.002 * i,
                'lead_angle': 0.2 + 1e-3 * i,
                'trail_angle': -0.2 - 1e-3 * i,
            }
        )
    return steps


def _check_gait_step(msg, expected):
    assert msg.header.frame_id == expected['header']['frame_id']
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (
        expected['header']['stamp']['sec'],
        expected['header']['stamp']['nanosec'],
    )
    assert (msg.heel_strike_time.sec, msg.heel_strike_time.nanosec) == (
        expected['heel_strike_time']['sec'],
        expected['heel_strike_time']['nanosec'],
    )
    for key in ('step_index', 'stance_leg', 'step_period', 'step_length', 'hip_velocity', 'lead_angle', 'trail_angle'):
        assert getattr(msg, key) == expected[key], key  # exact: doubles travel bit for bit


@pytest.mark.timeout(120)
def test_gait_step_round_trip_between_processes(ros_node, rclpy_context, unique_name, ros_domain_id):
    expected = _gait_steps(7)
    received = _receive_from_subprocess(ros_node, rclpy_context, unique_name, 'walker_msgs/msg/GaitStep', expected)
    assert len(received) == len(expected)
    for msg, exp in zip(received, expected):
        _check_gait_step(msg, exp)
    assert os.environ['ROS_DOMAIN_ID'] == str(ros_domain_id)


@pytest.mark.timeout(120)
def test_model_state_round_trip_between_processes(ros_node, rclpy_context, unique_name):
    expected = [
        {
            'header': {'stamp': {'sec': 12, 'nanosec': 5}, 'frame_id': 'ramp'},
            'model': model,
            'x_hip': 0.125 * k,
            'y_hip': 0.8,
            'theta1': 0.15,
            'theta2': -0.15,
            'x_hip_dot': 0.6,
            'y_hip_dot': -0.01,
            'theta1_dot': -1.1,
            'theta2_dot': 2.3,
            'z1': 1.5e-6,
            'z2': -2.5e-7,
            'normal_force': [35.25, 0.0 + k],
            'friction_force': [-3.5, 0.25],
            'stance_leg': 1 + k % 2,
            'double_support': bool(k % 2),
        }
        for k, model in enumerate(['hunt_crossley', 'impact', 'hunt_crossley'])
    ]
    received = _receive_from_subprocess(ros_node, rclpy_context, unique_name, 'walker_msgs/msg/ModelState', expected)
    assert len(received) == len(expected)
    for msg, exp in zip(received, expected):
        for key, value in exp.items():
            if key == 'header':
                assert msg.header.frame_id == 'ramp' and msg.header.stamp.nanosec == 5
            elif key in ('normal_force', 'friction_force'):
                assert list(getattr(msg, key)) == value, key
            else:
                assert getattr(msg, key) == value, key


@pytest.mark.timeout(120)
def test_raw_gait_step_bytes_decode_with_rosbags(ros_node, rclpy_context, unique_name):
    """Serialized GaitStep from another process decodes with rclpy and with rosbags
    (typestore built from the .msg file), as the bag tooling will do."""
    from rclpy.serialization import deserialize_message
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    from walker_msgs.msg import GaitStep

    expected = _gait_steps(3)
    raw = _receive_from_subprocess(ros_node, rclpy_context, unique_name, 'walker_msgs/msg/GaitStep', expected, raw=True)
    assert len(raw) == len(expected) and all(isinstance(r, bytes) for r in raw)
    typestore = get_typestore(Stores.ROS2_KILTED)
    typestore.register(get_types_from_msg((MSG_PKG / 'msg' / 'GaitStep.msg').read_text(), 'walker_msgs/msg/GaitStep'))
    for data, exp in zip(raw, expected):
        _check_gait_step(deserialize_message(data, GaitStep), exp)
        bag_msg = typestore.deserialize_cdr(data, 'walker_msgs/msg/GaitStep')
        assert bag_msg.step_index == exp['step_index']
        assert bag_msg.step_period == exp['step_period']
        assert bag_msg.heel_strike_time.nanosec == exp['heel_strike_time']['nanosec']
        assert bag_msg.header.frame_id == 'ramp'


@pytest.mark.timeout(120)
def test_reset_simulation_service_between_processes(ros_node, rclpy_context, unique_name):
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    from walker_msgs.srv import ResetSimulation

    name = '/%s/reset_simulation' % unique_name
    server = ros_node(
        [sys.executable, ros_helpers.NODES_DIR / 'reset_service.py', '--service', name], name='reset_service'
    )
    node = rclpy.create_node('client_' + unique_name, context=rclpy_context)
    try:
        executor = SingleThreadedExecutor(context=rclpy_context)
        executor.add_node(node)
        client = node.create_client(ResetSimulation, name)
        _spin_until(executor, client.service_is_ready, 30.0, server, 'the reset service')
        results = []
        for state, model in (([0.0, 0.1, -0.2, 1.5], 'impact'), ([], ''), ([1.0], 'bogus')):
            future = client.call_async(ResetSimulation.Request(initial_state=state, model=model))
            _spin_until(executor, future.done, 15.0, server, 'the reset response')
            results.append(future.result())
        assert [r.success for r in results] == [True, True, False]
        assert results[0].message == 'n=4 sum=1.4 model=impact'
        assert results[1].message == 'n=0 sum=0 model=keep'
        executor.shutdown()
    finally:
        node.destroy_node()
    assert server.stop() == 0, server.describe()


def test_ros_domain_ids_distinct_and_in_range():
    import conftest

    ids = conftest.worker_domain_ids()
    assert len(set(ids)) == len(ids) >= 2 and all(0 <= d <= 101 for d in ids)
    assert 0 not in ids and 17 not in ids
    # tests without the ros_domain_id fixture run on the first id of the slice
    assert os.environ['ROS_DOMAIN_ID'] == str(ids[0]) == str(conftest.SESSION_DOMAIN_ID)
    assert os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'LOCALHOST'


@pytest.mark.parametrize('count', [1, 2, 3, 4, 7, 16, 50])
def test_ros_domain_slices_disjoint_across_xdist_workers(count):
    import conftest

    for offset in (0, 1, 57, 99):
        slices = [conftest.domain_slice(i, count, offset) for i in range(count)]
        flat = [d for s in slices for d in s]
        assert len(flat) == len(set(flat)), (count, offset)
        assert all(0 <= d <= 101 and d not in (0, 17) for d in flat)
    with pytest.raises(pytest.UsageError):
        conftest.domain_slice(0, 51)


# --------------------------------------------------------------------------- packaging


def _setup_kwargs():
    sys.path.insert(0, str(REPO / 'tools'))
    try:
        import install_ament_files
    finally:
        sys.path.pop(0)
    return install_ament_files.setup_kwargs(REPO)


def _package_xml(path):
    from catkin_pkg.package import parse_package

    return parse_package(str(path))


def test_package_manifests():
    top = _package_xml(REPO / 'package.xml')
    assert top.name == 'walker_testbed' and top.package_format == 3
    assert top.get_build_type() == 'ament_python'
    deps = {d.name for d in top.exec_depends}
    for dep in (
        'rclpy',
        'std_msgs',
        'sensor_msgs',
        'geometry_msgs',
        'diagnostic_msgs',
        'rosgraph_msgs',
        'std_srvs',
        'builtin_interfaces',
        'walker_msgs',
        'python3-numpy',
        'python3-scipy',
        'python3-matplotlib',
        'python3-yaml',
    ):
        assert dep in deps, dep
    msgs = _package_xml(MSG_PKG / 'package.xml')
    assert msgs.name == 'walker_msgs' and msgs.package_format == 3
    assert msgs.get_build_type() == 'ament_cmake'
    assert 'rosidl_interface_packages' in [g.name for g in msgs.member_of_groups]
    for pkg in AMENT_PACKAGES[1:]:
        assert _package_xml(REPO / 'resource' / 'manifests' / pkg / 'package.xml').name == pkg
    # colcon must not pick the per-package manifests up as packages of their own
    assert (REPO / 'resource' / 'manifests' / 'COLCON_IGNORE').is_file()


def test_setup_py_declares_packages_entry_points_and_data_files():
    kwargs = _setup_kwargs()
    assert kwargs['name'] == 'walker_testbed'
    for pkg in ('walker_sim', 'walker_daq', 'walker_analysis'):
        assert pkg in kwargs['packages']
    assert not any(p == 'test' or p.startswith('test.') for p in kwargs['packages'])
    assert 'params/*.yaml' in kwargs['package_data']['walker_sim']
    scripts = dict(s.replace(' ', '').split('=', 1) for s in kwargs['entry_points']['console_scripts'])
    assert scripts == {k: v.replace(' ', '') for k, v in CONSOLE_SCRIPTS.items()}

    files = {}
    for dest, sources in kwargs['data_files']:
        for src in sources:
            files.setdefault(dest, []).append(src)
            assert (REPO / src).is_file(), 'data file %s does not exist' % src
    for pkg in AMENT_PACKAGES:
        assert 'resource/' + pkg in files['share/ament_index/resource_index/packages']
        assert (REPO / 'resource' / pkg).stat().st_size == 0
        [manifest] = files['share/' + pkg]
        assert Path(manifest).name == 'package.xml'
        assert _package_xml(REPO / manifest).name == pkg
    for (pkg, exe), module in EXECUTABLES.items():
        [src] = [s for s in files['lib/' + pkg] if Path(s).name == exe]
        path = REPO / src
        assert path.stat().st_mode & stat.S_IXUSR, '%s is not executable' % src
        text = path.read_text()
        assert text.startswith('#!/usr/bin/env python3\n')
        tree = ast.parse(text)
        imports = [(n.module, [a.name for a in n.names]) for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)]
        assert (module, ['main']) in imports, '%s must call %s.main' % (src, module)


@pytest.mark.parametrize('pkg', AMENT_PACKAGES)
def test_ament_index_knows_package(pkg):
    """Holds in the pip set-up (.venv) and in a colcon install (`ros2 pkg prefix <pkg>`)."""
    from ament_index_python.packages import get_package_prefix, get_package_share_directory

    prefix = Path(get_package_prefix(pkg))
    assert (prefix / 'share' / 'ament_index' / 'resource_index' / 'packages' / pkg).is_file()
    assert _package_xml(Path(get_package_share_directory(pkg)) / 'package.xml').name == pkg


@pytest.mark.parametrize('pkg,exe', sorted(EXECUTABLES))
def test_ros2_run_executable_lookup(pkg, exe):
    """What `ros2 run <pkg> <exe>` does: <prefix of pkg>/lib/<pkg>/<exe>, executable."""
    from ament_index_python.packages import get_package_prefix

    path = Path(get_package_prefix(pkg)) / 'lib' / pkg / exe
    assert path.is_file(), path
    assert os.access(path, os.X_OK), '%s is not executable' % path
    first_line = path.read_text().splitlines()[0]
    assert first_line.startswith('#!') and 'python' in first_line
    assert 'from %s import main' % EXECUTABLES[(pkg, exe)] in path.read_text()


@pytest.mark.parametrize('script', sorted(CONSOLE_SCRIPTS))
def test_console_scripts_on_path(script):
    import shutil

    assert shutil.which(script), '%s is not on PATH (run make setup / source the env file)' % script
