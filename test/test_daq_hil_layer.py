"""The DAQ against the rules of Quanser's real HIL Python layer: its C argument types, its task semantics
(a finite task runs out, a read returns short), calls that fail outside the HIL error contract, "not
supported" errors, a layer that cannot be imported, a read that hangs, a publisher that falls behind, and
stamps against the board clock. The board is the emulated Q8 (walker_daq.rig.emulated_hil)."""

import math
import os
import subprocess
import sys
import textwrap
import threading
import time

import numpy as np
import pytest
from test_daq_emulated import CFG, FS, D, Recorder, config, rig_and_api, run_engine

from walker_daq.rig import acquisition
from walker_daq.rig import hil_api as q
from walker_daq.rig.acquisition import EXIT_HIL_CALL, EXIT_REFUSED, ConfigurationRefused, DaqEngine
from walker_daq.rig.calibration import Calibration
from walker_daq.rig.clocks import RealClock
from walker_daq.rig.emulated_hil import EmulatedHIL
from walker_daq.rig.health import ERROR, OK, WARN
from walker_daq.rig.hil_types import to_c
from walker_daq.rig.q8 import HILError


def _accounted(engine, rec):
    """published + lost = the samples of an unbroken 1 kHz stream from the first to the last stamp."""
    stamps = rec.table()[:, 2]
    expected = acquisition.unbroken_sample_counts(stamps[-1] - stamps[0], 1.0 / CFG.board.publish_rate)
    return stamps.size == engine.published and engine.published + engine.samples_lost in expected


# =========================================================================== the C types at the boundary


def test_unsigned_counts_reject_what_cffi_rejects():
    """The real layer passes num_samples as t_uint32 through cffi: -1 is an OverflowError, not a HILError."""
    assert to_c("task_start", 0, 40000, q.TASK_RUN_UNTIL_STOPPED) == (0, 40000.0, 0xFFFFFFFF)
    with pytest.raises(OverflowError):
        to_c("task_start", 0, 40000.0, -1)
    with pytest.raises(OverflowError):
        to_c("task_read", 2**32)
    with pytest.raises(TypeError):
        to_c("task_read", 1.5)
    rig, api, _ = rig_and_api()
    board = api.HIL("q8", "0")
    task = board.task_create_reader(CFG.board.samples_in_buffer, *start_args())
    with pytest.raises(OverflowError):
        board.task_start(task, api.Clock.HARDWARE_CLOCK_0, FS, -1)
    with pytest.raises(OverflowError):
        board.task_create_reader(-1, *start_args())


def start_args():
    a = np.array(CFG.accelerometer.channels, dtype=np.uint32)
    e = np.array(CFG.encoders.channels, dtype=np.uint32)
    d = np.array([CFG.inclinometer.channel], dtype=np.uint32)
    return a, 3, e, 2, d, 1, None, 0


def test_a_finite_task_runs_out_with_short_reads():
    rig, api, clock = rig_and_api()
    board = api.HIL("q8", "0")
    task = board.task_create_reader(CFG.board.samples_in_buffer, *start_args())
    board.task_start(task, api.Clock.HARDWARE_CLOCK_0, FS, 1000)  # a finite count: 1000 samples
    a, e, d = np.zeros(3 * 400), np.zeros(2 * 400, dtype=np.int32), np.zeros(400, dtype=np.int8)
    assert [board.task_read(task, 400, a, e, d, None) for _ in range(4)] == [400, 400, 200, 0]
    board.close()


def test_the_engine_starts_every_task_to_run_until_stopped(monkeypatch):
    counts = []
    original = EmulatedHIL.task_start

    def spy(self, task, clock, frequency, num_samples):
        counts.append(num_samples)
        original(self, task, clock, frequency, num_samples)

    monkeypatch.setattr(EmulatedHIL, "task_start", spy)
    engine, _, rec, errors, _ = run_engine(faults=["overflow@0.8"], until=1.5)
    assert not errors and len(counts) == 2 and set(counts) == {0xFFFFFFFF}
    assert engine.tasks == 2 and _accounted(engine, rec)


def test_a_task_that_runs_out_is_restarted_and_the_gap_counted(monkeypatch):
    """On a layer or driver that takes the run-until-stopped count as finite, the task ends: the engine reads
    short, restarts the task and counts the gap -- over the wrap, with nothing lost uncounted."""
    monkeypatch.setattr(q, "TASK_RUN_UNTIL_STOPPED", int(0.6 * FS) + 150)  # ends mid-read
    engine, _, rec, errors, _ = run_engine(until=2.2)
    assert not errors and engine.state == "running" and engine.exit_code == 0
    assert engine.tasks >= 3 and engine.board_losses == 0
    names = rec.names()
    assert names.count("fault") == engine.tasks - 1 and names.count("data_gap") == engine.tasks - 1
    assert (
        "reader task ended (task_read returned 150 of 400 samples)"
        in [e for e in rec.events if e[0] == "data_gap"][0][1]
    )
    assert _accounted(engine, rec)


def test_a_short_read_from_a_board_that_is_gone_is_a_lost_board(monkeypatch):
    original = EmulatedHIL.task_read
    state = {"reads": 0}

    def short(self, *args):
        state["reads"] += 1
        if state["reads"] == 80:
            self._rig.faults.unplug_at = self._rig.now()  # gone: is_valid() is False from now
            self._rig.faults.unplug_for = 0.3
            return 0
        return original(self, *args)

    monkeypatch.setattr(EmulatedHIL, "task_read", short)
    engine, _, rec, errors, _ = run_engine(until=2.5)
    assert not errors and engine.board_losses == 1 and engine.opens == 2
    assert any("task_read returned 0 of 400 samples: the board is no longer valid" in e[1] for e in rec.events)


# =========================================================================== calls outside the contract


@pytest.mark.parametrize("call", ["task_start", "task_read", "set_analog_input_ranges"])
def test_any_exception_from_a_hil_call_stops_cleanly(monkeypatch, call):
    original = getattr(EmulatedHIL, call)
    state = {"n": 0}

    def broken(self, *args):
        state["n"] += 1
        if call != "task_read" or state["n"] == 50:
            raise OverflowError("can't convert negative number to unsigned")
        return original(self, *args)

    monkeypatch.setattr(EmulatedHIL, call, broken)
    engine, rig, rec, errors, _ = run_engine(until=2.0)
    assert not errors and engine.exit_code == EXIT_HIL_CALL and engine.state == "stopped"
    assert engine.board is None and engine.task is None
    assert rig.handles_open == 0 and rig.task is None  # task stopped and deleted, board closed
    stopped = [e for e in rec.events if e[0] == "stopped"]
    assert len(stopped) == 1 and f"{call}: OverflowError" in stopped[0][1]
    assert engine.board_item().level == ERROR


def test_not_supported_is_refused_at_once_with_the_config_key(monkeypatch):
    def unsupported(self, *args):
        raise HILError(-q.QERR_HIL_SET_ANALOG_INPUT_RANGES_NOT_SUPPORTED)

    monkeypatch.setattr(EmulatedHIL, "set_analog_input_ranges", unsupported)
    started = time.monotonic()
    engine, rig, rec, errors, _ = run_engine(until=100.0)
    assert time.monotonic() - started < 5.0
    assert len(errors) == 1 and isinstance(errors[0], ConfigurationRefused)
    assert errors[0].key == "accelerometer.input_range_v" and "not supported" in str(errors[0])
    assert engine.exit_code == EXIT_REFUSED and engine.open_failures == 0 and rig.handles_open == 0


# =========================================================================== a layer that cannot load


def _fake_layer(tmp_path, body):
    pkg = tmp_path / "quanser" / "hardware"
    pkg.mkdir(parents=True)
    (tmp_path / "quanser" / "__init__.py").write_text("")
    (pkg / "__init__.py").write_text(textwrap.dedent(body))
    return tmp_path


@pytest.mark.parametrize(
    "body,words",
    [
        (
            "raise OSError('cannot load library \"libhil.so\": libhil.so: cannot open shared object file')",
            "a shared library could not be loaded",
        ),
        ("import cffi_missing_module_for_the_test", "import failed"),
        (
            "class HIL: pass\nclass HILError(Exception): pass\nclass Clock: pass\nclass EncoderQuadratureMode: pass\n",
            "lacks HIL.close",
        ),
    ],
)
def test_a_layer_that_cannot_load_is_refused_with_an_install_hint(tmp_path, monkeypatch, body, words):
    root = _fake_layer(tmp_path, body)
    monkeypatch.syspath_prepend(str(root))
    for name in [m for m in sys.modules if m == "quanser" or m.startswith("quanser.")]:
        monkeypatch.delitem(sys.modules, name)
    with pytest.raises(q.QuanserApiMissing) as exc:
        q.load_quanser_api()
    text = str(exc.value)
    assert words in text
    for needed in ("QUARC", "cffi", "libhil.so", "libquanser_runtime.so", "LD_LIBRARY_PATH"):
        assert needed in text


@pytest.mark.slow
def test_the_node_refuses_a_layer_without_its_libraries_with_exit_2(tmp_path):
    root = _fake_layer(tmp_path, "raise OSError('cannot load library \"hil\"')")
    env = dict(
        os.environ,
        PYTHONPATH=f"{root}{os.pathsep}{os.environ.get('PYTHONPATH', '')}",
        ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
        ROS_DOMAIN_ID="201",
    )
    out = subprocess.run(
        [
            sys.executable,
            "-m",
            "walker_daq.nodes.daq_node",
            "--ros-args",
            "-p",
            "source:=hardware",
            "-p",
            "duration:=1.0",
        ],
        env=env,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert out.returncode == 2, out.stderr
    text = out.stdout + out.stderr
    assert "Traceback" not in text and "a shared library could not be loaded" in text and "cffi" in text


# =========================================================================== diagnostics tell the truth


def test_a_read_that_does_not_return_is_warned_then_an_error():
    cfg = config(board__read_timeout_s=0.3)
    levels = {}

    def action(engine, rig, clock):
        assert clock.wait_held()  # the reader is blocked in task_read at 1.0 s
        time.sleep(0.05)
        levels["warn"] = engine.board_item()
        time.sleep(0.3)
        levels["error"] = engine.board_item()
        clock.release()
        time.sleep(0.05)
        levels["after"] = engine.board_item().level

    engine, _, _, errors, _ = run_engine(until=1.5, action=action, hold=1.0, cfg=cfg)
    assert not errors
    assert levels["warn"].level == WARN and "task_read has not returned" in levels["warn"].message
    assert levels["error"].level == ERROR and "board not responding" in levels["error"].message
    assert levels["after"] in (OK, ERROR)  # (a fault may still be held: never WARN for the hang)


def test_a_rate_of_zero_is_never_ok():
    engine = DaqEngine(rig_and_api()[1], CFG, Calibration(), Recorder())
    engine.state, engine.first_task_wall = "running", time.monotonic() - 10.0
    item = engine.board_item()
    assert item.level == ERROR and "publishing 0.0 samples/s" in item.message


# =========================================================================== the board never waits for DDS


def test_a_publisher_slower_than_the_board_loses_only_what_it_counts():
    cfg = config(board__publish_queue_s=0.05)  # 5 reads
    rec = Recorder()
    publish = rec.on_samples

    def slow(samples, base, mask):
        time.sleep(0.004)
        publish(samples, base, mask)

    rec.on_samples = slow
    rig, api, clock = rig_and_api(scenario="locked:0.3,walk", cfg=cfg)
    engine = DaqEngine(
        api, cfg, Calibration(), rec, now=clock.now, sleep=clock.advance, source="emulated", duration=0.0
    )
    worker = threading.Thread(target=engine.run, daemon=True)
    worker.start()
    deadline = time.monotonic() + 30
    while clock.now() < 3.0 and time.monotonic() < deadline:
        time.sleep(0.01)
    engine.stop()
    worker.join(10)
    assert engine.overflows == 0 and engine.stats.dropped_chunks > 0 and engine.samples_lost > 0
    gaps = [e for e in rec.events if e[0] == "data_gap"]
    assert gaps and all("publish queue full" in e[1] for e in gaps)
    assert _accounted(engine, rec)


@pytest.mark.slow
def test_a_stalled_publisher_never_overflows_the_board():
    """Real time: the publisher stalls for 3 s, longer than the 2 s board buffer; the reader keeps reading."""
    rec = Recorder()
    publish, stalled = rec.on_samples, []

    def stalling(samples, base, mask):
        if not stalled and len(rec.rows) > 500:
            stalled.append(time.monotonic())
            time.sleep(3.0)
        publish(samples, base, mask)

    rec.on_samples = stalling
    rig, api, _ = rig_and_api(scenario="locked:0.3,walk", clock=RealClock())
    engine = DaqEngine(api, CFG, Calibration(), rec, source="emulated", duration=5.0)
    worker = threading.Thread(target=engine.run, daemon=True)
    worker.start()
    worker.join(20)
    assert not worker.is_alive() and stalled and engine.state == "finished"
    assert engine.overflows == 0 and engine.samples_lost == 0 and engine.gaps == 0
    assert engine.stats.max_queued > 250  # the queue held the stall
    assert _accounted(engine, rec) and rec.names()[-1] == "finished"


# =========================================================================== stamps and the first sample


def test_stamps_are_the_board_clock_time_of_each_sample_despite_a_slow_start():
    """The driver takes 200 us from the task_start call to sample 0 (the clock before the call would stamp
    every sample that early): stamps within 10 us of each sample's board-clock time."""
    engine, rig, rec, errors, _ = run_engine(until=1.5, task_start_latency=200e-6)
    assert not errors and engine.state == "running"
    rows = rec.table()
    truth = rig.truth_arrays(D)
    key = {(int(t), int(i)): k for k, (t, i) in enumerate(zip(truth["task"], truth["index"]))}
    k = np.array([key[(int(t), int(i))] for t, i in rows[:, :2]])
    assert rows.shape[0] > 1000 and np.abs(rows[:, 2] - truth["t"][k]).max() < 10e-6
    started = [e for e in rec.events if e[0] == "started"][0]
    task_start = truth["task_start"][0]
    assert abs(started[2] - task_start) < 10e-6


def test_no_nan_inclination_after_any_start():
    engine, _, rec, errors, _ = run_engine(faults=["overflow@1.0"], until=2.0)
    assert not errors and engine.tasks == 2
    rows = rec.table()
    assert np.isfinite(rows[:, 8]).all()
    for task in (1, 2):
        first = rows[rows[:, 0] == task][0, 1]  # board index of the task's first sample
        assert CFG.window_samples - 2 * CFG.pwm_period_samples() <= first <= CFG.window_samples
    assert math.isfinite(rows[-1, 8])
