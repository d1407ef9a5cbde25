"""walker-bag: info, export (CSV / npz / MATLAB), import of legacy logs (CSV / MATLAB), repair, errors, progress."""

import csv
import io
import json
import math
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))

import bag_helpers as S  # noqa: E402

from walker_daq.bag_cli import main as cli  # noqa: E402
from walker_daq.bags.metadata import TrialMetadata  # noqa: E402
from walker_daq.bags.progress import Progress  # noqa: E402
from walker_daq.bags.reader import open_bag  # noqa: E402
from walker_ros import contract as C  # noqa: E402

T0 = 1_700_000_000 * 10**9


@pytest.fixture(scope='module')
def trial(tmp_path_factory):
    path = tmp_path_factory.mktemp('cli') / 'trial'
    meta = TrialMetadata(trial_label='L#4', source='rig', operator_notes='cli test', calibration={'enc1_offset': 0.002})
    meta.set_params('trial_L4')
    S.write_bag(path, S.sensor_stream(500, t0_ns=T0), metadata=meta)
    return path


def run(capsys, *args):
    rc = cli([str(a) for a in args])
    out = capsys.readouterr()
    return rc, out.out, out.err


def test_info_shows_topics_rates_duration_and_trial(trial, capsys):
    rc, out, err = run(capsys, 'info', trial)
    assert rc == 0, err
    assert 'duration:  0.499 s' in out and 'messages:  2000' in out
    assert 'label:         L#4' in out and 'parameters:    trial_L4' in out and 'notes:         cli test' in out
    assert 'ramp angle:    0.0357792 rad (2.05 deg)' in out
    line = next(x for x in out.splitlines() if x.strip().startswith(C.ENCODERS.bag_name))
    assert 'sensor_msgs/msg/JointState' in line and '500 msgs' in line and '1000.0 Hz' in line
    rc, out, _ = run(capsys, 'info', trial, '--json')
    info = json.loads(out)
    assert info['topics'][C.INCLINOMETER.bag_name]['count'] == 500
    assert info['topics'][C.INCLINOMETER.bag_name]['rate_hz'] == pytest.approx(1000.0)
    assert info['topics'][C.ENCODERS.bag_name]['type_hash'].startswith('RIHS01_')
    assert info['trial_metadata']['calibration'] == {'enc1_offset': 0.002}
    assert not info['damaged']


def test_export_csv(trial, tmp_path, capsys):
    rc, out, err = run(
        capsys, 'export', trial, '-o', tmp_path / 'csv', '--topics', C.ENCODERS.name, C.ACCELEROMETER.name
    )
    assert rc == 0, err
    with open(tmp_path / 'csv' / 'walker_encoders.csv') as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 500
    assert int(rows[7]['timestamp_ns']) == T0 + 7 * 10**6 and float(rows[7]['t']) == pytest.approx(0.007)
    assert float(rows[7]['position[0]']) == pytest.approx(math.sin(0.07)) and rows[7]['name'] == 'leg1;leg2'
    assert float(rows[7]['header.stamp']) == pytest.approx(1_700_000_000.007)
    assert rows[7]['header.frame_id'] == 'hip'
    with open(tmp_path / 'csv' / 'walker_accelerometer.csv') as f:
        acc = list(csv.DictReader(f))
    assert float(acc[3]['linear_acceleration.y']) == 9.81
    meta = json.loads((tmp_path / 'csv' / 'trial_metadata.json').read_text())
    assert meta['trial_label'] == 'L#4'
    assert not (tmp_path / 'csv' / 'walker_inclinometer.csv').exists()


@pytest.mark.slow
def test_export_npz_and_mat(trial, tmp_path, capsys):
    from scipy.io import loadmat

    assert run(capsys, 'export', trial, '-o', tmp_path / 'x.npz', '-f', 'npz')[0] == 0
    z = np.load(tmp_path / 'x.npz', allow_pickle=False)
    assert z['walker_encoders.position'].shape == (500, 2)
    assert z['walker_encoders.position'][10, 1] == pytest.approx(-math.sin(0.1))
    assert z['walker_ground_truth_state.normal_force'].shape == (500, 2)
    assert z['walker_inclinometer.timestamp_ns'][0] == T0
    assert json.loads(str(z['trial_metadata']))['params_name'] == 'trial_L4'
    assert run(capsys, 'export', trial, '-o', tmp_path / 'x.mat', '-f', 'mat')[0] == 0
    m = loadmat(str(tmp_path / 'x.mat'), squeeze_me=True, struct_as_record=False)
    enc = m['walker_encoders']
    assert enc.position.shape == (500, 2) and enc.position[10, 0] == pytest.approx(math.sin(0.1))
    assert enc.t[0] == 0.0 and enc.t[-1] == pytest.approx(0.499)
    assert m['walker_ground_truth_state'].model[0] == 'hunt_crossley'
    assert json.loads(m['trial_metadata'])['trial_label'] == 'L#4'


LEGACY_CSV = """# HM2L trial log, exported by the lab's MATLAB tools
time_ms,enc1_deg,enc2_deg,ax_g,ay_g,az_g,incl_deg,motor_temp
0,10.0,-10.0,0.0,1.0,0.0,10.5,31.0
1,10.1,-10.1,0.01,1.0,0.0,10.6,31.0
2,10.2,-10.2,0.02,1.0,0.0,,31.1
3,10.3,-10.3,0.03,1.0,0.0,10.8,31.1
"""


def test_import_legacy_csv_with_unit_suffixes(tmp_path, capsys):
    (tmp_path / 'L4.csv').write_text(LEGACY_CSV)
    rc, out, err = run(
        capsys,
        'import',
        tmp_path / 'L4.csv',
        '-o',
        tmp_path / 'bag',
        '--label',
        'L#4',
        '--params',
        'trial_L4',
        '--start-time',
        '1600000000',
        '--notes',
        'from the 2009 logs',
    )
    assert rc == 0, err
    assert 'ignored columns: motor_temp' in out
    with open_bag(tmp_path / 'bag') as bag:
        assert {t: i.count for t, i in bag.topics.items()} == {
            C.ENCODERS.bag_name: 4,
            C.ACCELEROMETER.bag_name: 4,
            C.INCLINOMETER.bag_name: 3,
            C.TRIAL_METADATA.bag_name: 1,
        }
        enc = [(m.timestamp, bag.decode(m)) for m in bag.messages([C.ENCODERS.name])]
        acc = [bag.decode(m) for m in bag.messages([C.ACCELEROMETER.name])]
        incl = [bag.decode(m) for m in bag.messages([C.INCLINOMETER.name])]
        meta = bag.trial_metadata()
    assert enc[2][0] == 1_600_000_000_002_000_000
    assert enc[2][1].header.stamp.sec == 1_600_000_000 and enc[2][1].header.stamp.nanosec == 2_000_000
    assert list(enc[1][1].position) == pytest.approx([math.radians(10.1), math.radians(-10.1)])
    assert acc[3].linear_acceleration.x == pytest.approx(0.03 * 9.80665)
    assert acc[3].linear_acceleration.y == pytest.approx(9.80665)
    assert [i.angle for i in incl] == pytest.approx([math.radians(a) for a in (10.5, 10.6, 10.8)])
    assert meta.source == 'import' and meta.trial_label == 'L#4' and meta.params_name == 'trial_L4'
    assert meta.imported_from.endswith('L4.csv') and meta.operator_notes == 'from the 2009 logs'
    assert meta.extra['import']['columns']['encoder1'] == 'enc1_deg'


@pytest.mark.slow
def test_import_legacy_mat_both_layouts(tmp_path, capsys):
    from scipy.io import savemat

    t = np.arange(0, 0.05, 0.001)
    savemat(str(tmp_path / 'vectors.mat'), {'t': t, 'theta1': np.sin(t), 'theta2': -np.sin(t), 'Inclination': t * 0.1})
    savemat(
        str(tmp_path / 'matrix.mat'),
        {
            'data': np.column_stack([t * 1000, np.sin(t), -np.sin(t)]),
            'names': np.array(['Time', 'Hip A', 'Hip B'], dtype=object),
        },
    )
    assert run(capsys, 'import', tmp_path / 'vectors.mat', '-o', tmp_path / 'v')[0] == 0
    rc, out, err = run(
        capsys,
        'import',
        tmp_path / 'matrix.mat',
        '-o',
        tmp_path / 'm',
        '--map',
        'Time=time:ms',
        '--map',
        'Hip A=encoder1',
        '--map',
        'Hip B=encoder2',
    )
    assert rc == 0, err
    for name in ('v', 'm'):
        with open_bag(tmp_path / name) as bag:
            enc = [bag.decode(m) for m in bag.messages([C.ENCODERS.name])]
            assert len(enc) == 50
            assert list(enc[20].position) == pytest.approx([math.sin(0.02), -math.sin(0.02)])
            assert enc[20].header.stamp.nanosec == 20_000_000
    with open_bag(tmp_path / 'v') as bag:
        assert bag.topics[C.INCLINOMETER.bag_name].count == 50


@pytest.mark.parametrize(
    'content, problem',
    [
        (
            't,theta1,theta2\n0,1,2\n0.002,1,2\n0.001,1,2\n',
            'timestamps out of order: time column \'t\' does not increase at data row 3',
        ),
        ('theta1,theta2\n1,2\n', 'no time column'),
        ('t,pressure\n0,1\n', 'no sensor columns recognised'),
        ('t,theta1\n0,1\n0.001,abc\n', "line 3, column 'theta1': not a number: 'abc'"),
        ('0,1,2\n3,4,5\n', 'no header row with column names'),
        ('t,theta1\n0,1,2\n', 'line 2: 3 values, but 2 column names'),
    ],
)
def test_import_errors_name_the_file_and_the_problem(tmp_path, capsys, content, problem):
    (tmp_path / 'bad.csv').write_text(content)
    rc, out, err = run(capsys, 'import', tmp_path / 'bad.csv', '-o', tmp_path / 'bag')
    assert rc == 1
    assert str(tmp_path / 'bad.csv') in err and problem in err
    assert not (tmp_path / 'bag').exists()


def test_import_rejects_non_mat_and_v73(tmp_path, capsys):
    (tmp_path / 'x.mat').write_bytes(b'MATLAB 7.3 MAT-file, Platform: GLNXA64, HDF5 schema' + b'\0' * 200)
    rc, _, err = run(capsys, 'import', tmp_path / 'x.mat', '-o', tmp_path / 'bag')
    assert rc == 1 and str(tmp_path / 'x.mat') in err and ('v7.3' in err or 'not a readable MATLAB' in err)


def test_repair_cli_and_errors(trial, tmp_path, capsys):
    shutil.copytree(trial, tmp_path / 'b')
    os.remove(tmp_path / 'b' / 'metadata.yaml')
    f = tmp_path / 'b' / 'trial.mcap'
    os.truncate(f, f.stat().st_size - 100)
    rc, out, err = run(capsys, 'repair', tmp_path / 'b', '--dry-run')
    assert rc == 0 and '(dry run)' in out and not (tmp_path / 'b' / 'metadata.yaml').exists()
    rc, out, _ = run(capsys, 'info', tmp_path / 'b')
    assert rc == 0 and 'DAMAGED' in out and 'warning:' in out
    rc, out, _ = run(capsys, 'repair', tmp_path / 'b')
    assert rc == 0 and 'repaired' in out and 'rebuilt metadata.yaml' in out
    rc, out, _ = run(capsys, 'repair', tmp_path / 'b')
    assert 'nothing to repair' in out
    rc, out, _ = run(capsys, 'info', tmp_path / 'b')
    assert 'DAMAGED' not in out and 'label:         L#4' in out
    rc, out, err = run(capsys, 'info', tmp_path / 'nothing_here')
    assert rc == 1 and 'walker-bag info: error: %s: does not exist' % (tmp_path / 'nothing_here') in err
    (tmp_path / 'notes.txt').write_text('hello')
    rc, out, err = run(capsys, 'export', tmp_path / 'notes.txt', '-o', tmp_path / 'o')
    assert rc == 1 and 'not a rosbag2 bag' in err


def test_progress_bar_only_after_a_second():
    stream = io.StringIO()
    p = Progress('export', 100, force=True, stream=stream, delay=1.0)
    for i in range(100):
        p.update(i)
    p.close()
    assert stream.getvalue() == ''  # a quick task: no bar
    stream = io.StringIO()
    p = Progress('export', 100, force=True, stream=stream, delay=0.0)
    p._last = -10
    p.update(50)
    p.close()
    text = stream.getvalue()
    assert text.startswith('export [###############---------------]  50.0%') and 'eta' in text


@pytest.mark.slow
def test_console_scripts_and_ros2_run_executables_are_declared():
    sys.path.insert(0, str(S.ROOT / 'tools'))
    from install_ament_files import setup_kwargs

    kwargs = setup_kwargs(S.ROOT)
    scripts = kwargs['entry_points']['console_scripts']
    for entry in (
        'walker-record = walker_daq.nodes.recorder_params:main',
        'walker-replay = walker_daq.nodes.replay_params:main',
        'walker-bag = walker_daq.bag_cli:main',
    ):
        assert entry in scripts
    lib = dict(kwargs['data_files'])
    for name in ('record', 'replay', 'bag'):  # under walker_daq, which holds the code; walker_analysis' names warn
        assert f'scripts/{name}' in lib['lib/walker_daq'] and os.access(S.ROOT / 'scripts' / name, os.X_OK)
        alias = f'scripts/walker_analysis/{name}'
        assert alias in lib['lib/walker_analysis'] and os.access(S.ROOT / alias, os.X_OK)
    out = subprocess.run(
        [sys.executable, str(S.ROOT / 'scripts' / 'bag'), '--help'], capture_output=True, text=True, timeout=60
    )
    assert out.returncode == 0 and 'info' in out.stdout and 'repair' in out.stdout
