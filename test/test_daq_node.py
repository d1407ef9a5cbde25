"""The DAQ node (walker_daq.nodes.daq_node) over real DDS against the emulated board (``source:=emulated``).

* the same topic names, types, QoS, frames, units and rates as the simulation node (both are run);
* accuracy against the emulated board's ground truth (``emulated.truth_log``): encoders within one count,
  accelerometer within its noise, inclinometer decode within 0.1 deg, heel-strike spikes at the model's
  heel strikes;
* the calibration services and ``walker-calibrate``;
* faults -> /diagnostics ERROR, events, and recovery (board found late, task overflow) or a clean stop
  (board unplugged with ``fault_policy:=stop``); stuck channels; parameters refused at start (non-zero
  exit naming the parameter) and at run time (the node keeps running);
* the bag source (walker_analysis' replay engine) playing a recorded trial as if live.

Every node runs on the test's own ROS_DOMAIN_ID (conftest fixtures) with localhost-only discovery.
"""

import copy
import math
import os
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import ros_helpers
import yaml

from walker_daq.rig.acquisition import unbroken_sample_counts
from walker_daq.rig.config import load_config, load_config_dict
from walker_ros import contract as C

CFG = load_config()
FS = CFG.board.sample_rate
D = CFG.board.decimation
COUNT = 2 * math.pi / CFG.encoders.counts_per_rev
SENSOR_TOPICS = {
    C.ENCODERS.bag_name: 'sensor_msgs/msg/JointState',
    C.ACCELEROMETER.bag_name: 'sensor_msgs/msg/Imu',
    C.INCLINOMETER.bag_name: 'walker_msgs/msg/Inclination',
}
START_TIMEOUT = 60.0  # s: node start-up (imports, numba cache) on a loaded 2-core machine


# --------------------------------------------------------------------------- helpers


def _qos(events=False):
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    if events:
        return QoSProfile(
            history=HistoryPolicy.KEEP_LAST,
            depth=100,
            reliability=ReliabilityPolicy.RELIABLE,
            durability=DurabilityPolicy.TRANSIENT_LOCAL,
        )
    # as deep as the recorder's queue: a watch starved of CPU for a second (the other test worker) keeps every sample
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=C.RECORDER_QUEUE_DEPTH, reliability=ReliabilityPolicy.RELIABLE
    )


def _t(stamp):
    return stamp.sec + stamp.nanosec * 1e-9


def _ns(stamp):
    return stamp.sec * 1_000_000_000 + stamp.nanosec


class Watch:
    """This process's view of the rig topics: every message with its arrival time."""

    def __init__(self, context, name, ns='', topics=('enc', 'imu', 'incl')):
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from sensor_msgs.msg import Imu, JointState

        from walker_msgs.msg import Inclination, TrialEvent

        self.node = rclpy.create_node(name, context=context)
        try:
            from rclpy.experimental import EventsExecutor

            self.executor = EventsExecutor(context=context)
        except ImportError:  # pragma: no cover
            from rclpy.executors import SingleThreadedExecutor

            self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)
        self.got = {k: [] for k in ('enc', 'imu', 'incl', 'events', 'diag')}
        prefix = '/' + ns + '/' if ns else ''
        for key, cls, topic, qos in (
            ('enc', JointState, prefix + C.ENCODERS.name, _qos()),
            ('imu', Imu, prefix + C.ACCELEROMETER.name, _qos()),
            ('incl', Inclination, prefix + C.INCLINOMETER.name, _qos()),
            ('events', TrialEvent, prefix + C.EVENTS.name, _qos(events=True)),
            ('diag', DiagnosticArray, (prefix + C.DIAGNOSTICS.name.lstrip('/')) if ns else C.DIAGNOSTICS.name, 50),
        ):
            if key not in topics and key not in ('events', 'diag'):
                continue  # (fewer 1 kHz topics: this process keeps up on a loaded machine)
            self.node.create_subscription(cls, topic, lambda m, k=key: self.got[k].append((time.monotonic(), m)), qos)

    def msgs(self, key):
        return [m for _, m in self.got[key]]

    def spin_until(self, predicate, timeout, process=None, what='condition'):
        deadline = time.monotonic() + timeout
        while not predicate():
            if time.monotonic() > deadline:
                raise AssertionError(
                    'timed out after %.0f s waiting for %s\n%s' % (timeout, what, process.describe() if process else '')
                )
            if process is not None and not process.running():
                raise AssertionError(
                    '%s exited (rc=%s) while waiting for %s\n%s'
                    % (process.name, process.proc.returncode, what, process.describe())
                )
            self.executor.spin_once(timeout_sec=0.02)

    def spin_for(self, seconds):
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.02)

    def events(self):
        return [(m.event, m.detail, _t(m.header.stamp)) for m in self.msgs('events')]

    def statuses(self, name):
        """(level, message, values) of every /diagnostics status called ``name``."""
        out = []
        for m in self.msgs('diag'):
            for s in m.status:
                if s.name == name:
                    out.append(
                        (
                            s.level[0] if isinstance(s.level, bytes) else int(s.level),
                            s.message,
                            {kv.key: kv.value for kv in s.values},
                        )
                    )
        return out

    def publishers(self, node_name, ns='/'):
        return dict(self.node.get_publisher_names_and_types_by_node(node_name, ns))

    def qos_of(self, topic, node_name):
        infos = [i for i in self.node.get_publishers_info_by_topic(topic) if i.node_name == node_name]
        assert infos, 'no publisher of %s by %s' % (topic, node_name)
        q = infos[0].qos_profile
        return q.reliability, q.durability

    def close(self):
        self.executor.shutdown()
        self.node.destroy_node()


def daq(ros_node, *params, console=False, name='walker_daq', ns=''):
    """The DAQ node, in namespace /ns with its /diagnostics remapped to /ns/diagnostics (so that another node
    on the same domain id cannot mix in)."""
    cmd = (['walker-daq'] if console else [sys.executable, '-m', 'walker_daq.nodes.daq_node']) + ['--ros-args']
    if ns:
        cmd += ['-r', '__ns:=/' + ns, '-r', '%s:=/%s%s' % (C.DIAGNOSTICS.name, ns, C.DIAGNOSTICS.name)]
    for p in params:
        cmd += ['-p', p]
    return ros_node(cmd, name=name)


def write_config(tmp_path, name='rig.yaml', **changes):
    """The bundled configuration with ``section__key=value`` changes, as a file."""
    data = copy.deepcopy(load_config_dict())
    for key, value in changes.items():
        section, field = key.split('__')
        data[section][field] = value
    path = tmp_path / name
    path.write_text(yaml.safe_dump(data))
    return path


def stop(process, timeout=20.0):
    rc = process.stop(timeout=timeout)
    assert not process.killed, 'did not stop on SIGINT\n' + process.describe()
    return rc


ACCOUNT = re.compile(r'(\d+) samples published from ([\d.]+) s to ([\d.]+) s, (\d+) lost in (\d+) reported gaps')


def source_accounting(events, name):
    """The node's own account of what it published (in its ``finished``/``stopped`` event): published and lost
    samples together cover first..last at 1 kHz, i.e. no sample went missing at the source without a report."""
    [detail] = [d for e, d, _ in events if e == name][-1:]
    n, first, last, lost, gaps = ACCOUNT.search(detail).groups()
    n, first, last, lost, gaps = int(n), float(first), float(last), int(lost), int(gaps)
    assert n + lost in unbroken_sample_counts(last - first, 1e-3), detail
    assert gaps == len([e for e, _, _ in events if e == 'data_gap']), detail
    return n, first, last, lost, gaps


def started_stamp(watch):
    return [s for e, _, s in watch.events() if e == 'started'][0]


# --------------------------------------------------------------------------- installation


def test_console_scripts_and_ros2_run_executable_are_installed():
    from ament_index_python.packages import get_package_prefix

    assert shutil.which('walker-daq') and shutil.which('walker-calibrate')
    exe = Path(get_package_prefix('walker_daq')) / 'lib' / 'walker_daq' / 'daq'
    assert exe.is_file() and os.access(exe, os.X_OK)
    out = subprocess.run(['walker-calibrate', '--help'], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0 and 'inclinometer' in out.stdout


# --------------------------------------------------------------------------- one simulated and one emulated trial

_TRIAL = {}
RELATIVE = [t.lstrip('/') for t in SENSOR_TOPICS] + [C.EVENTS.name]


def _collect(watch, process, node_name, ns):
    """Graph information about a node in namespace /ns: publishers' types and QoS of the contract topics."""
    pubs = watch.publishers(node_name, '/' + ns)
    types = {t: pubs.get('/%s/%s' % (ns, t)) for t in RELATIVE}
    types[C.DIAGNOSTICS.name] = pubs.get('/%s%s' % (ns, C.DIAGNOSTICS.name))
    qos = {t: watch.qos_of('/%s/%s' % (ns, t), node_name) for t in RELATIVE}
    return {'types': types, 'qos': qos, 'from': len(watch.got['enc']), 'process': process}


@pytest.fixture
def trial(ros_node, rclpy_context, tmp_path, unique_name):
    """A walker-sim trial, then a walker-daq (emulated) trial, each in a namespace of its own on this test's
    domain (one at a time: this process keeps up with one 1 kHz node at a time on a small machine); cached
    per worker process so that several tests look at the same two trials."""
    if 'sim' not in _TRIAL:
        truth_path = tmp_path / 'truth.npz'
        runs = (
            (
                'sim',
                'walker_sim',
                lambda ns: ros_node(
                    [
                        sys.executable,
                        '-m',
                        'walker_sim.nodes.sim_node',
                        '--ros-args',
                        '-r',
                        '__ns:=/' + ns,
                        '-r',
                        '%s:=/%s%s' % (C.DIAGNOSTICS.name, ns, C.DIAGNOSTICS.name),
                        '-p',
                        'publish_ground_truth:=false',
                    ],
                    name='walker_sim',
                ),
                1.5,
            ),
            (
                'daq',
                'walker_daq',
                lambda ns: daq(
                    ros_node,
                    'source:=emulated',
                    f'emulated.truth_log:={truth_path}',
                    f'calibration_file:={tmp_path / "cal.yaml"}',
                    'duration:=5.0',  # the watch joins up to ~2 s late on a loaded machine; > 1.5 s of it is checked
                    'exit_on_end:=false',
                    console=True,
                    ns=ns,
                ),
                3.0,
            ),
        )
        result = {}
        for key, name, start, seconds in runs:
            ns = '%s_%s' % (unique_name, key)
            w = Watch(rclpy_context, 'watch_' + key, ns)
            process = start(ns)
            w.spin_until(
                lambda: len(w.got['enc']) > 50 and name in w.node.get_node_names(),
                START_TIMEOUT,
                process,
                key + ' data',
            )
            w.spin_until(
                lambda: '/%s/%s' % (ns, C.INCLINOMETER.name) in w.publishers(name, '/' + ns),
                30,
                process,
                key + ' publishers',
            )
            info = _collect(w, process, name, ns)
            w.spin_for(seconds)
            if key == 'daq':
                w.spin_until(
                    lambda: (
                        any(e == 'finished' for e, _, _ in w.events())
                        and any(v.get('state') == 'finished' for _, _, v in w.statuses('walker_daq: board'))
                    ),
                    30,
                    process,
                    'daq finished',
                )
            assert process.running(), process.describe()
            info['rc'] = stop(process)
            w.spin_for(0.1)
            info['watch'] = {k: list(v) for k, v in w.got.items()}
            info['events'] = w.events()
            del info['process']
            w.close()
            result[key] = info
        result['daq']['truth'] = dict(np.load(truth_path))
        _TRIAL.update(result)
    return _TRIAL


def _sensor(info, key):
    return [m for _, m in info['watch'][key][info['from'] :]]


def test_same_topics_types_qos_frames_and_units_as_the_simulator(trial):
    sim, dq = trial['sim'], trial['daq']
    assert dq['rc'] == 0
    for topic, type_name in SENSOR_TOPICS.items():
        rel = topic.lstrip('/')  # both publish relative names
        assert sim['types'][rel] == [type_name] == dq['types'][rel], topic
        assert sim['qos'][rel] == dq['qos'][rel], topic  # reliable, volatile
    assert sim['types'][C.EVENTS.name] == dq['types'][C.EVENTS.name] == ['walker_msgs/msg/TrialEvent']
    assert sim['qos'][C.EVENTS.name] == dq['qos'][C.EVENTS.name]  # reliable, transient local
    assert (
        sim['types'][C.DIAGNOSTICS.name] == dq['types'][C.DIAGNOSTICS.name] == ['diagnostic_msgs/msg/DiagnosticArray']
    )
    for info in (sim, dq):
        enc, imu, incl = _sensor(info, 'enc'), _sensor(info, 'imu'), _sensor(info, 'incl')
        assert {tuple(m.name) for m in enc} == {('leg1', 'leg2')}
        assert {m.header.frame_id for m in enc} == {'hip'} and {m.header.frame_id for m in imu} == {'accelerometer'}
        assert {m.header.frame_id for m in incl} == {'inclinometer'}
        assert all(m.orientation_covariance[0] == -1.0 and m.angular_velocity_covariance[0] == -1.0 for m in imu)
        assert {tuple(np.round(m.linear_acceleration_covariance, 12)) for m in imu} == {
            (0.0025, 0, 0, 0, 0.0025, 0, 0, 0, 0.0025)
        }
        assert {round(m.angle_variance, 15) for m in incl if math.isfinite(m.angle)} == {
            round(math.radians(0.1) ** 2, 15)
        }
        # units: rad and m/s^2 of a walking walker
        theta = np.array([m.position for m in enc])
        assert 0.15 < np.abs(theta).max() < 0.7
        g = np.median([math.hypot(m.linear_acceleration.x, m.linear_acceleration.y) for m in imu])
        assert 7.0 < g < 12.0
        angle = np.array([m.angle for m in incl if math.isfinite(m.angle)])
        assert angle.size and np.abs(angle).max() < 1.0


def _reported_gaps(info):
    return [s for e, _, s in info['events'] if e == 'data_gap']


def test_same_rate_and_stamps_as_the_simulator(trial):
    for info in (trial['sim'], trial['daq']):
        for key in ('enc', 'imu', 'incl'):
            records = info['watch'][key][info['from'] :]
            stamps = np.array([_t(m.header.stamp) for _, m in records])
            steps = np.diff(stamps)
            assert np.median(steps) == pytest.approx(1e-3, abs=1e-6) and steps.min() > 0.9e-3
            wall = records[-1][0] - records[0][0]
            if info is trial['daq']:
                # hardware-clocked: 1 ms apart in integer ns; what this process got is what was published (a
                # loaded machine may drop a few on the way here)
                ns = np.array([_ns(m.header.stamp) for _, m in records], dtype=np.int64)
                assert np.all(np.diff(ns) % 1_000_000 == 0) and np.all(np.diff(ns) > 0)
                assert (ns[-1] - ns[0]) / 1e6 + 1 < 1.1 * len(records)
                assert 0.5e3 < (len(records) - 1) / wall < 2e3  # live, about 1 kHz
            else:  # (the sim paces itself in software: it lags under load)
                assert (len(records) - 1) / wall > 100
        enc = [_t(m.header.stamp) for _, m in info['watch']['enc'][info['from'] :]]
        incl = [_t(m.header.stamp) for _, m in info['watch']['incl'][info['from'] :]]
        common = set(enc) & set(incl)
        assert len(common) > 0.9 * len(enc)  # one stamp per sample on every topic
    # the DAQ's own account: every sample from the first to the last published, or reported lost
    n, first, last, lost, gaps = source_accounting(trial['daq']['events'], 'finished')
    assert n > 3000


def test_daq_matches_the_emulated_truth(trial):
    """Encoders within one count, accelerometer within its noise, inclinometer decode within 0.1 deg, spikes at
    the model's heel strikes -- through the whole raw -> topic path of the node."""
    dq = trial['daq']
    truth = dq['truth']
    bases = [s for e, _, s in dq['events'] if e in ('started', 'resumed')]  # one per reader task
    key = {(int(task), int(i)): k for k, (task, i) in enumerate(zip(truth['task'], truth['index']))}
    enc = [m for _, m in dq['watch']['enc']]
    imu = {_t(m.header.stamp): m for _, m in dq['watch']['imu']}
    incl = {_t(m.header.stamp): m for _, m in dq['watch']['incl']}
    rows = []
    for m in enc:
        st = _t(m.header.stamp)
        task = int(np.searchsorted(bases, st + 1e-6))  # the task that took this sample
        index = int(round((st - bases[task - 1]) * FS))
        assert (index + 1) % D == 0
        if st not in imu or st not in incl:  # (the last sample: still on its way)
            continue
        a, i = imu[st], incl[st]
        rows.append(
            (
                key[(task, index)],
                index,
                st,
                *m.position,
                a.linear_acceleration.x,
                a.linear_acceleration.y,
                a.linear_acceleration.z,
                i.angle,
            )
        )
    rows = np.array(rows)
    k = rows[:, 0].astype(int)
    assert rows.shape[0] > 1500
    assert np.abs(rows[:, 3:5] - truth['theta'][k]).max() <= COUNT + 1e-9
    rig_t = truth['t'][k]
    walking = rig_t > 0.55  # the emulated walker is released 0.5 s after the open
    resid = (rows[:, 5:8] - truth['force'][k])[walking]
    sigma = CFG.accelerometer.noise_std
    assert resid.std(axis=0) == pytest.approx(np.full(3, sigma), rel=0.2)
    assert np.abs(resid).max() < 6 * sigma
    # inclinometer: the decode vs the mean of the X3M's own readings over the window (periods of its task)
    W = CFG.window_samples
    errs = []
    tasks = truth['task'][k]
    for task in np.unique(tasks):
        t0 = truth['task_start'][truth['task_ident'] == task][0]
        first = np.ceil((truth['period_start'] - t0) * FS - 1e-9).astype(int)
        order = np.argsort(first)
        first, p_angle = first[order], truth['period_angle'][order]
        nxt = np.append(first[1:], 10**12)
        for idx, angle in zip(rows[tasks == task, 1].astype(int), rows[tasks == task, 8]):
            if math.isfinite(angle):
                sel = (first >= max(1, idx - W + 1)) & (nxt <= idx)
                errs.append(angle - p_angle[sel].mean())
    assert len(errs) > 0.8 * rows.shape[0]
    assert np.degrees(np.abs(errs)).max() < 0.1
    # heel strikes: a spike where the model has one, none elsewhere
    mag = np.linalg.norm(rows[:, 5:8], axis=1)
    near = np.zeros(rows.shape[0], dtype=bool)
    for t_h in truth['heel_strike_time']:
        near |= (rig_t >= t_h - 0.005) & (rig_t <= t_h + 0.05)
    inside = [t_h for t_h in truth['heel_strike_time'] if rig_t[0] < t_h < rig_t[-1] - 0.03]
    assert len(inside) >= 3
    for t_h in inside:
        win = (rig_t >= t_h) & (rig_t <= t_h + 0.015)
        assert win.sum() >= 10 and mag[win].max() > 2.5 * 9.80665
    assert mag[walking & ~near].max() < 2.5 * 9.80665


def test_daq_diagnostics_of_a_healthy_run(trial):
    diags = [m for _, m in trial['daq']['watch']['diag'] if any(s.name.startswith('walker_daq') for s in m.status)]
    last = {s.name: s for s in diags[-1].status}  # published when the acquisition finished
    assert {
        'walker_daq: board',
        'walker_daq: encoders',
        'walker_daq: accelerometer',
        'walker_daq: inclinometer',
        'walker_daq: calibration',
    } <= set(last)
    board = {kv.key: kv.value for kv in last['walker_daq: board'].values}
    assert board['state'] == 'finished' and last['walker_daq: board'].level == b'\x00'
    assert float(board['sample_rate_hz']) == 40000 and int(board['gaps']) == len(_reported_gaps(trial['daq']))
    running = [
        {kv.key: kv.value for kv in s.values}
        for m in diags
        for s in m.status
        if s.name == 'walker_daq: board' and any(kv.key == 'state' and kv.value == 'running' for kv in s.values)
    ]
    assert running, 'no diagnostics while acquiring'
    assert 500 < float(running[-1]['published_per_s']) < 2000
    assert 20000 < float(running[-1]['board_samples_per_s']) < 80000
    incl = {kv.key: kv.value for kv in last['walker_daq: inclinometer'].values}
    assert float(incl['decode_resolution_deg']) == pytest.approx(0.02)
    assert float(incl['pwm_period_s']) == pytest.approx(CFG.inclinometer.pwm_period, rel=1e-3)
    # the thesis (5.3): under heel-strike vibration the X3M's noise per step is far above its standing noise
    incl_status = last['walker_daq: inclinometer']
    assert incl_status.level == b'\x01' and 'heel-strike' in incl_status.message
    assert float(incl['noise_mean_deg']) > 0.5 and int(incl['noise_steps']) >= 3
    for name in ('walker_daq: encoders', 'walker_daq: accelerometer'):
        assert last[name].level == b'\x00', (name, last[name].message)
    assert [e for e, _, _ in trial['daq']['events']][0] == 'started'


# --------------------------------------------------------------------------- calibration


def test_calibration_services_and_cli(ros_node, rclpy_context, tmp_path, unique_name):
    """Thesis 3.5 on the emulated rig: feet locked (zero the encoders), walker standing (inclinometer = alpha/2)."""
    from std_srvs.srv import Trigger

    cfg = write_config(
        tmp_path,
        encoders__zero_at_start=False,
        calibration__stand_duration_s=1.0,
        calibration__encoder_zero_duration_s=0.2,
    )
    cal_file = tmp_path / 'trial' / 'calibration.yaml'
    watch = Watch(rclpy_context, 'watch_cal', unique_name, topics=('enc', 'incl'))
    node = daq(
        ros_node,
        'source:=emulated',
        f'config:={cfg}',
        f'calibration_file:={cal_file}',
        'emulated.scenario:=locked:4.0,stand',
        'emulated.stand_alpha_deg:=16.0',
        ns=unique_name,
    )
    client = watch.node.create_client(Trigger, '/%s/walker/calibrate_encoders' % unique_name)
    watch.spin_until(lambda: client.service_is_ready() and watch.events(), START_TIMEOUT, node, 'the services')
    watch.spin_for(0.3)
    assert not watch.got['enc']  # not referenced: nothing published yet
    future = client.call_async(Trigger.Request())
    watch.spin_until(future.done, 30, node, 'calibrate_encoders')
    result = future.result()
    assert result.success, result.message
    assert 'zero counts [0, 0]' in result.message and cal_file.is_file()
    watch.spin_until(lambda: len(watch.got['enc']) > 100, 30, node, 'encoders after the zero')
    base = started_stamp(watch)
    positions = np.array([m.position for m in watch.msgs('enc') if _t(m.header.stamp) < base + 3.9])
    assert positions.shape[0] > 50  # while the feet are still locked
    assert np.isfinite(positions).all() and np.abs(positions).max() <= COUNT
    # the walker is put down 4 s after the board was opened; then the CLI: 1 s standing
    watch.spin_until(
        lambda: watch.got['enc'] and _t(watch.msgs('enc')[-1].header.stamp) > base + 4.4,
        60,
        node,
        'the walker standing',
    )
    cli = subprocess.Popen(
        ['walker-calibrate', 'inclinometer', '--namespace', '/' + unique_name, '--timeout', '60'],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=ros_helpers.node_env(),
    )
    watch.spin_until(lambda: cli.poll() is not None, 90, node, 'walker-calibrate')
    out, err = cli.communicate()
    assert cli.returncode == 0, err
    assert 'offset' in out and 'mean +- std' in out and 'alpha/2 = 8.0' in out
    data = yaml.safe_load(cal_file.read_text())
    offset = data['inclinometer']['offset_deg']
    # X3M mounting offset - ramp angle; 1 s of standing averages ~41 X3M readings of 0.1 deg noise: 4.5 sigma
    assert offset == pytest.approx(1.5 - 2.05, abs=0.07)
    assert data['inclinometer']['std_raw_deg'] < 0.1 and data['encoders']['zero_counts'] == [0, 0]
    watch.spin_until(lambda: [e for e, _, _ in watch.events()].count('calibrated') == 2, 30, node, 'the event')
    applied = [s for e, _, s in watch.events() if e == 'calibrated'][-1]
    later = lambda: [m for m in watch.msgs('incl') if _t(m.header.stamp) > applied]  # noqa: E731
    # 2 s of calibrated readings (~82 X3M readings of 0.1 deg noise): with the offset's own error (1 s, 0.016 deg)
    # the mean is within 0.07 deg at 3.6 sigma. (With 0.3 s, ~12 X3M readings, it was 2.1 sigma: two fresh-clone
    # CI runs read 7.923 deg, every reading within 0.2 deg of 8.0, i.e. noise, not a wrong offset.)
    watch.spin_until(
        lambda: watch.got['incl'] and _t(watch.got['incl'][-1][1].header.stamp) > applied + 2.05,
        30,
        node,
        'calibrated inclinometer',
    )
    readings = [(_t(m.header.stamp) - applied, math.degrees(m.angle)) for m in later()]
    angles = np.array([a for _, a in readings])
    angles = angles[np.isfinite(angles)]  # (NaN only after a reader restart)
    assert angles.size > 1500
    off = [(round(dt, 3), round(a, 3)) for dt, a in readings if abs(a - 8.0) > 0.25]
    assert np.mean(angles) == pytest.approx(8.0, abs=0.07), f"readings off alpha/2 (s after the event, deg): {off[:30]}"
    assert np.abs(angles - 8.0).max() < 0.25  # (the X3M's own noise, 0.03 deg per window)
    assert [e for e, _, _ in watch.events()].count('calibrated') == 2
    show = subprocess.run(['walker-calibrate', 'show', str(cal_file)], capture_output=True, text=True, timeout=60)
    assert show.returncode == 0 and 'offset_deg' in show.stdout
    assert stop(node) == 0
    watch.close()


# --------------------------------------------------------------------------- faults


def test_faults_are_reported_and_recovered(ros_node, rclpy_context, tmp_path, unique_name):
    """Board found late (back-off), a task overflow (restart, one reported gap), a stuck accelerometer axis
    and inclinometer line: ERROR diagnostics each, publishing goes on; bad parameter changes are refused."""
    from rcl_interfaces.msg import Parameter as ParameterMsg
    from rcl_interfaces.msg import ParameterType, ParameterValue
    from rcl_interfaces.srv import SetParameters

    cfg = write_config(
        tmp_path, reconnect__initial_backoff_s=0.1, reconnect__max_backoff_s=0.2, reconnect__max_attempts=0
    )
    watch = Watch(rclpy_context, 'watch_faults', unique_name, topics=('enc', 'incl'))
    node = daq(
        ros_node,
        'source:=emulated',
        f'config:={cfg}',
        f'calibration_file:={tmp_path / "c.yaml"}',
        'emulated.scenario:=walk',
        'duration:=60.0',
        'exit_on_end:=false',
        'emulated.faults:=["absent+1.0","overflow@2.0","stuck_analog:2@2.5","stuck_digital:0=1@2.5"]',
        ns=unique_name,
    )
    watch.spin_until(lambda: any(e == 'data_gap' for e, _, _ in watch.events()), START_TIMEOUT, node, 'the gap')
    watch.spin_until(
        lambda: (
            any(s[0] == 2 and 'at a rail' in s[1] for s in watch.statuses('walker_daq: accelerometer'))
            and any(s[0] == 2 and 'stuck high' in s[1] for s in watch.statuses('walker_daq: inclinometer'))
        ),
        30,
        node,
        'stuck-channel diagnostics',
    )
    events = watch.events()
    names = [e for e, _, _ in events]
    assert names[0] == 'fault' and 'board_not_found' in events[0][1]  # not there for the first 1 s
    assert names.index('recovered') < names.index('started') < names.index('resumed') < names.index('data_gap')
    assert set(names[: names.index('recovered')]) == {'fault'}
    assert any(e == 'fault' and 'overflow' in d for e, d, _ in events)
    board = watch.statuses('walker_daq: board')
    assert board[0][0] == 2 and 'cannot open board' in board[0][1]
    assert any(s[0] == 2 and 'overflow' in s[1] for s in board)
    assert int(board[-1][2]['buffer_overflows']) >= 1 and int(board[-1][2]['gaps']) >= 1
    # every gap announced by a data_gap event (stamped with the first sample after it, saying how many were
    # lost); the overflow's is one of them (a loaded machine may add one of its own); the node's own account
    # at the end shows that nothing else went missing
    ns = np.array([_ns(m.header.stamp) for m in watch.msgs('enc')], dtype=np.int64)
    gaps = [(s, d) for e, d, s in events if e == 'data_gap']
    assert any('task buffer overflow' in d for _, d in gaps)
    for s, detail in gaps:  # where this process got both sides: the jump is what was lost
        after = np.nonzero(np.abs(ns * 1e-9 - s) < 1e-5)[0]
        if after.size and after[0] > 0:
            seen = round((ns[after[0]] - ns[after[0] - 1]) / 1e6) - 1
            assert seen >= int(re.search(r'\((\d+) samples lost\)', detail)[1]) > 0  # (more if some got dropped here)
    n = len(ns)
    watch.spin_for(0.5)
    assert len(watch.got['enc']) > n + 20 and node.running()
    assert math.isnan(watch.msgs('incl')[-1].angle) and math.isinf(watch.msgs('incl')[-1].angle_variance)
    # run-time parameter changes: a bad one is refused, the node keeps running
    client = watch.node.create_client(SetParameters, '/%s/walker_daq/set_parameters' % unique_name)
    watch.spin_until(client.service_is_ready, 30, node, 'set_parameters')

    def set_param(name, value, kind):
        field = {ParameterType.PARAMETER_DOUBLE: 'double_value', ParameterType.PARAMETER_STRING: 'string_value'}[kind]
        request = SetParameters.Request(
            parameters=[ParameterMsg(name=name, value=ParameterValue(type=kind, **{field: value}))]
        )
        future = client.call_async(request)
        watch.spin_until(future.done, 30, node, 'set_parameters')
        return future.result().results[0]

    bad = set_param('duration', -5.0, ParameterType.PARAMETER_DOUBLE)
    assert not bad.successful and 'duration' in bad.reason
    bad = set_param('source', 'hardware', ParameterType.PARAMETER_STRING)
    assert not bad.successful and 'read at start only' in bad.reason
    assert set_param('duration', 1.0, ParameterType.PARAMETER_DOUBLE).successful  # a good one is taken:
    watch.spin_until(lambda: any(e == 'finished' for e, _, _ in watch.events()), 30, node, 'finished')  # (done)
    assert '(duration 1 s)' in [d for e, d, _ in watch.events() if e == 'finished'][0]
    n_pub, first, last, lost, n_gaps = source_accounting(watch.events(), 'finished')
    assert lost > 0 and n_gaps >= 1 and node.running()  # finished, idle, still there (exit_on_end)
    assert stop(node) == 0
    watch.close()


def test_board_unplugged_with_stop_policy_stops_cleanly(ros_node, rclpy_context, tmp_path, unique_name):
    watch = Watch(rclpy_context, 'watch_unplug', unique_name, topics=('enc',))
    node = daq(
        ros_node,
        'source:=emulated',
        'fault_policy:=stop',
        f'calibration_file:={tmp_path / "c.yaml"}',
        'emulated.faults:=["unplug@2.0"]',
        ns=unique_name,
    )
    watch.spin_until(lambda: node.proc.poll() is not None, START_TIMEOUT, None, 'the node to stop')
    watch.spin_for(0.3)
    assert node.proc.returncode == 1, node.describe()
    events = watch.events()
    assert [e for e, _, _ in events][-2:] == ['fault', 'stopped'] and "fault_policy is 'stop'" in events[-1][1]
    assert any(s[0] == 2 and 'board lost' in s[1] for s in watch.statuses('walker_daq: board'))
    n, first, last, lost, gaps = source_accounting(events, 'stopped')  # intact up to the end
    assert last < started_stamp(watch) + 2.0 and n > 1000
    stamps = np.array([_t(m.header.stamp) for m in watch.msgs('enc')])
    assert stamps.size > 100 and stamps[-1] == pytest.approx(last, abs=1e-6)  # it got the last one too
    assert 'board q8 0 lost' in node.stderr_text() + node.stdout_text()


def test_a_late_subscriber_gets_the_trial_from_its_first_sample(ros_node, rclpy_context, tmp_path, unique_name):
    """wait_for_subscribers:=1: the acquisition waits for a subscriber that comes 3 s after the node; it gets every
    sample from the first one published (the node's own account), none missing at the start."""
    node = daq(
        ros_node,
        'source:=emulated',
        'duration:=1.0',
        'wait_for_subscribers:=1',
        'wait_timeout:=120.0',
        f'calibration_file:={tmp_path / "c.yaml"}',
        ns=unique_name,
    )
    node.wait_for_output('acquiring', timeout=START_TIMEOUT, stream='stderr')
    time.sleep(3.0)  # no subscriber yet: nothing is acquired
    assert node.running(), node.describe()
    watch = Watch(rclpy_context, 'watch_late', unique_name)
    try:
        watch.spin_until(lambda: node.proc.poll() is not None, START_TIMEOUT, None, 'the node to finish')
        watch.spin_for(0.3)
        assert node.proc.returncode == 0, node.describe()
        n, first, last, lost, gaps = source_accounting(watch.events(), 'finished')
        # its stream starts at its first_sample event (the started event is stamped with the board's sample 0)
        [started] = [m for m in watch.msgs('events') if m.event == 'started']
        assert C.parse_event_detail(started.detail)['first_sample_event'] is True
        assert [s for e, _, s in watch.events() if e == 'first_sample'] == [pytest.approx(first, abs=1e-6)]
        for key in ('enc', 'imu', 'incl'):
            stamps = np.array([_t(m.header.stamp) for m in watch.msgs(key)])
            assert stamps.size == n and stamps[0] == pytest.approx(first, abs=1e-6), (key, stamps.size, n)
        assert 'acquiring without' not in node.stderr_text()
    finally:
        watch.close()


# --------------------------------------------------------------------------- refused at start


def test_bad_parameters_are_refused_at_start(ros_node, tmp_path):
    missing = copy.deepcopy(load_config_dict())
    del missing['inclinometer']['pwm_period_s']
    (tmp_path / 'missing.yaml').write_text(yaml.safe_dump(missing))
    bad_channel = write_config(tmp_path, 'channel.yaml', encoders__channels=[0, 9])
    few = write_config(tmp_path, 'few.yaml', reconnect__max_attempts=2, reconnect__initial_backoff_s=0.1)
    cases = [
        # not a parameter but the board: never found -> exit 1 after the configured attempts
        ([f'config:={few}', 'source:=emulated', 'emulated.faults:=["absent"]'], 'not found after 2 attempts', 1),
        (['source:=bogus'], "parameter 'source'"),
        (['source:=emulated', 'duration:=-1.0'], "parameter 'duration'"),
        (['source:=emulated', 'fault_policy:=ignore'], "parameter 'fault_policy'"),
        (['source:=emulated', f'config:={tmp_path / "missing.yaml"}'], 'inclinometer.pwm_period_s: missing key'),
        (['source:=emulated', f'config:={bad_channel}'], 'encoders.channels: refused by the board'),
        (['source:=emulated', 'emulated.faults:=["melt@1"]'], "parameter 'emulated.faults'"),
        (['source:=hardware'], 'install the Quanser HIL SDK or QUARC'),
        (['source:=bag'], "parameter 'bag'"),
    ]
    cases = [c if len(c) == 3 else (*c, 2) for c in cases]
    # three at a time: nine DDS participants starting at once on a loaded 2-core CI machine once left
    # one of them stuck before its first log line (CI run of 2026-12-13)
    for first in range(0, len(cases), 3):
        nodes = [
            (daq(ros_node, f'calibration_file:={tmp_path / "c.yaml"}', *params, name='daq%d' % i), words, code)
            for i, (params, words, code) in enumerate(cases[first : first + 3], start=first)
        ]
        for node, words, code in nodes:
            rc = node.wait(timeout=START_TIMEOUT * 2)
            text = node.stderr_text() + node.stdout_text()
            assert rc == code and words in text, node.describe()
            assert ('refusing to start' in text) == (code == 2), node.describe()


# --------------------------------------------------------------------------- bag source


def test_bag_source_plays_a_recorded_trial_as_if_live(ros_node, rclpy_context, tmp_path, unique_name):
    """``-p source:=bag -p bag:=<path>``: the bag's sensor topics, every message, restamped to now with the
    recorded spacing (the pacing is the replay engine's, tested in virtual time in test_bag_replay.py)."""
    pytest.importorskip('walker_daq.bags.replay', reason='the bag issue has not built its replay engine')
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import Imu, JointState

    from walker_daq.bags.writer import BagWriter
    from walker_msgs.msg import Inclination

    bag = tmp_path / 'trial_bag'
    recorded0 = 1_700_000_000.0
    n = 1500
    with BagWriter(bag, storage='mcap') as writer:
        for topic, cls in (
            (C.ENCODERS.bag_name, JointState),
            (C.ACCELEROMETER.bag_name, Imu),
            (C.INCLINOMETER.bag_name, Inclination),
        ):
            writer.add_topic(topic, cls.__module__.split('.')[0] + '/msg/' + cls.__name__)
        for k in range(n):
            t = recorded0 + k * 1e-3
            sec, nsec = int(t), int(round((t - int(t)) * 1e9))
            enc = JointState(name=['leg1', 'leg2'], position=[0.001 * k, -0.001 * k])
            imu = Imu()
            imu.linear_acceleration.y = 9.81 + k
            incl = Inclination(angle=0.0001 * k, angle_variance=1e-6)
            for msg in (enc, imu, incl):
                msg.header.stamp.sec, msg.header.stamp.nanosec = sec, nsec
            stamp_ns = int(round(t * 1e9))
            writer.write(C.ENCODERS.bag_name, stamp_ns, serialize_message(enc))
            writer.write(C.ACCELEROMETER.bag_name, stamp_ns, serialize_message(imu))
            writer.write(C.INCLINOMETER.bag_name, stamp_ns, serialize_message(incl))
    watch = Watch(rclpy_context, 'watch_bag', unique_name)
    node = daq(
        ros_node,
        'source:=bag',
        f'bag:={bag}',
        f'calibration_file:={tmp_path / "c.yaml"}',
        'bag_wait_for_subscribers:=30.0',
        ns=unique_name,
    )
    watch.spin_until(lambda: any(e == 'finished' for e, _, _ in watch.events()), START_TIMEOUT, node, 'the bag')
    watch.spin_until(lambda: len(watch.got['enc']) >= n, 20, node, 'every encoder message')
    enc = watch.msgs('enc')
    got = {round(m.position[0] * 1000) for m in enc}
    assert got == set(range(n))  # all of it: playback waited for this process
    k = np.array([round(m.position[0] * 1000) for m in enc])
    stamps = np.array([_t(m.header.stamp) for m in enc])
    assert np.diff(stamps) / np.diff(k) == pytest.approx(np.full(len(k) - 1, 1e-3), abs=1e-6)  # recorded spacing
    assert abs(stamps[0] - time.time()) < 60.0  # restamped: "as if live"
    imu = watch.msgs('imu')
    assert {round(m.linear_acceleration.y - 9.81) for m in imu} <= set(range(n))
    assert watch.msgs('incl')[-1].angle == pytest.approx(0.0001 * round(watch.msgs('incl')[-1].angle / 0.0001))
    assert stop(node) == 0
    watch.close()
