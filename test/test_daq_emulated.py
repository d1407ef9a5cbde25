"""The emulated Q8 (walker_daq.rig: emulated_rig, emulated_hil, scenario, clocks): HIL API semantics and error codes, the sensor physics it
produces for a simulated gait, fault injection, and the full raw -> published-sample path through the
acquisition engine (walker_daq.rig.acquisition) with its fault policy and the calibration procedure -- all
without ROS, on a virtual clock (fast and deterministic) unless a test is about real-time pacing."""

import copy
import math
import subprocess
import sys
import threading
import time
import types

import numpy as np
import pytest

from walker_daq.rig import conversions as cv
from walker_daq.rig import hil_api as q
from walker_daq.rig.acquisition import ConfigurationRefused, DaqEngine
from walker_daq.rig.calibration import Calibration, CalibrationError
from walker_daq.rig.clocks import RealClock, VirtualClock
from walker_daq.rig.config import config_from_dict, load_config, load_config_dict
from walker_daq.rig.emulated_hil import make_api
from walker_daq.rig.emulated_rig import EmulatedRig, EmulatorSettings, first_order_lowpass
from walker_daq.rig.health import ERROR, OK
from walker_daq.rig.q8 import BufferOverflowMode, HILError
from walker_daq.rig.scenario import parse_faults, parse_scenario

CFG = load_config()
RAW = load_config_dict()
FS = CFG.board.sample_rate
D = CFG.board.decimation
COUNT = 2 * math.pi / CFG.encoders.counts_per_rev
A_CH = np.array(CFG.accelerometer.channels, dtype=np.uint32)
E_CH = np.array(CFG.encoders.channels, dtype=np.uint32)
D_CH = np.array([CFG.inclinometer.channel], dtype=np.uint32)


def config(**changes):
    """The bundled config with ``section__key=value`` changes."""
    data = copy.deepcopy(RAW)
    for name, value in changes.items():
        section, key = name.split("__")
        data[section][key] = value
    return config_from_dict(data)


def rig_and_api(scenario="walk", faults=(), cfg=CFG, clock=None, **settings):
    clock = clock or VirtualClock()
    rig = EmulatedRig(
        cfg, EmulatorSettings(scenario=scenario, faults=parse_faults(list(faults)), **settings), clock=clock
    )
    return rig, make_api(rig), clock


def start_task(board, api, buffer=None, rate=FS):
    task = board.task_create_reader(buffer or CFG.board.samples_in_buffer, A_CH, 3, E_CH, 2, D_CH, 1, None, 0)
    board.task_start(task, api.Clock.HARDWARE_CLOCK_0, rate, q.TASK_RUN_UNTIL_STOPPED)
    return task


def buffers(n):
    return np.zeros(3 * n), np.zeros(2 * n, dtype=np.int32), np.zeros(n, dtype=np.int8)


def code(exc_info):
    return exc_info.value.error_code


# =========================================================================== HIL API semantics


def test_open_errors_and_close():
    rig, api, _ = rig_and_api()
    with pytest.raises(HILError) as e:
        api.HIL("q9", "0")
    assert code(e) == -q.QERR_UNRECOGNIZED_BOARD_TYPE
    with pytest.raises(HILError) as e:
        api.HIL("q8", "1")
    assert code(e) == -q.QERR_BOARD_NOT_FOUND and "could not be found" in e.value.get_error_message()
    board = api.HIL("q8", "0")
    assert board.is_valid()
    with pytest.raises(HILError) as e:
        api.HIL("q8_usb", "0")
    assert code(e) == -q.QERR_BOARD_IN_USE
    board.close()
    assert not board.is_valid()
    with pytest.raises(HILError) as e:
        board.read_encoder(E_CH, 2, np.zeros(2, dtype=np.int32))
    assert code(e) == -q.QERR_INVALID_BOARD_HANDLE
    api.HIL("q8_usb", "0").close()  # free again
    _, absent, _ = rig_and_api(faults=["absent"])
    with pytest.raises(HILError) as e:
        absent.HIL("q8", "0")
    assert code(e) == -q.QERR_BOARD_NOT_FOUND


@pytest.mark.parametrize(
    "which,channels,error",
    [
        ("analog", [0, 8], q.QERR_INVALID_ANALOG_INPUT_CHANNEL),
        ("encoder", [0, 8], q.QERR_INVALID_ENCODER_INPUT_CHANNEL),
        ("digital", [32], q.QERR_INVALID_DIGITAL_INPUT_CHANNEL),
        ("other", [14000], q.QERR_OTHER_INPUT_CHANNELS_NOT_SUPPORTED),
    ],
)
def test_bad_channels_are_refused_with_their_code(which, channels, error):
    _, api, _ = rig_and_api()
    board = api.HIL("q8", "0")
    ch = {"analog": (A_CH, 3), "encoder": (E_CH, 2), "digital": (D_CH, 1), "other": (None, 0)}
    ch[which] = (np.array(channels, dtype=np.uint32), len(channels))
    with pytest.raises(HILError) as e:
        board.task_create_reader(1000, *ch["analog"], *ch["encoder"], *ch["digital"], *ch["other"])
    assert code(e) == -error
    with pytest.raises(HILError) as e:
        board.read_encoder(np.array([9], dtype=np.uint32), 1, np.zeros(1, dtype=np.int32))
    assert code(e) == -q.QERR_INVALID_ENCODER_INPUT_CHANNEL


def test_task_start_and_read_argument_errors():
    _, api, _ = rig_and_api()
    board = api.HIL("q8", "0")
    task = board.task_create_reader(1000, A_CH, 3, E_CH, 2, D_CH, 1, None, 0)
    for clock, freq, err in (
        (api.Clock.HARDWARE_CLOCK_0, 0.0, q.QERR_CLOCK_FREQUENCY_NOT_POSITIVE),
        (api.Clock.HARDWARE_CLOCK_0, 1e6, q.QERR_CLOCK_FREQUENCY_TOO_HIGH),
        (-1, 1000.0, q.QERR_CLOCK_NOT_SUPPORTED),
    ):
        with pytest.raises(HILError) as e:
            board.task_start(task, clock, freq, q.TASK_RUN_UNTIL_STOPPED)
        assert code(e) == -err
    board.task_start(task, api.Clock.HARDWARE_CLOCK_0, 1000.0, q.TASK_RUN_UNTIL_STOPPED)
    other = board.task_create_reader(1000, A_CH, 3, None, 0, None, 0, None, 0)
    with pytest.raises(HILError) as e:
        board.task_start(other, api.Clock.HARDWARE_CLOCK_1, 1000.0, q.TASK_RUN_UNTIL_STOPPED)
    assert code(e) == -q.QERR_HARDWARE_CLOCK_IN_USE
    a, enc, dig = buffers(10)
    with pytest.raises(HILError) as e:
        board.task_read(task, 2000, a, enc, dig, None)
    assert code(e) == -q.QERR_TOO_MANY_SAMPLES_FOR_BUFFER
    with pytest.raises(HILError) as e:
        board.task_read(task, 10, None, enc, dig, None)
    assert code(e) == -q.QERR_MISSING_ANALOG_INPUT_BUFFER
    with pytest.raises(TypeError):
        board.task_read(task, 10, a, enc.astype(np.int64), dig, None)  # encoder buffers are int32
    with pytest.raises(ValueError):
        board.task_read(task, 10, a[:5], enc, dig, None)
    board.task_delete(task)
    with pytest.raises(HILError) as e:
        board.task_read(task, 10, a, enc, dig, None)
    assert code(e) == -q.QERR_INVALID_TASK_HANDLE


def test_task_read_fills_interleaved_buffers_in_channel_order():
    """Same seed and clock, channels asked in another order: the buffer columns follow the channel list."""
    reads = []
    for order, enc_order in (([0, 1, 2], [0, 1]), ([2, 0, 1], [1, 0])):
        _, api, _ = rig_and_api(seed=7)
        board = api.HIL("q8", "0")
        ch = np.array(order, dtype=np.uint32)
        task = board.task_create_reader(4000, ch, 3, np.array(enc_order, dtype=np.uint32), 2, D_CH, 1, None, 0)
        board.task_start(task, api.Clock.HARDWARE_CLOCK_0, FS, q.TASK_RUN_UNTIL_STOPPED)
        a, enc, dig = buffers(800)
        assert board.task_read(task, 800, a, enc, dig, None) == 800
        reads.append((cv.deinterleave(a, 800, 3), cv.deinterleave(enc, 800, 2), dig.copy()))
    (a0, e0, d0), (a1, e1, d1) = reads
    assert np.array_equal(a1, a0[:, [2, 0, 1]])
    assert np.array_equal(e1, e0[:, ::-1])
    assert np.array_equal(d0, d1)
    assert a0.std(axis=0).min() > 0  # real signals, not a constant fill


def test_task_read_blocks_until_the_samples_exist():
    rig, api, clock = rig_and_api(clock=RealClock())
    board = api.HIL("q8", "0")
    task = start_task(board, api)
    started = clock.now()
    a, enc, dig = buffers(4000)
    read = 0
    for n in (4000, 400, 400, 400, 400, 400):  # 0.1 s, then 5 x 10 ms of samples at 40 kHz
        board.task_read(task, n, a, enc, dig, None)
        read += n
        # a read returns only once its last sample has been acquired by the hardware clock
        assert clock.now() - started >= (read - 1) / FS - 1e-6
    assert clock.now() - started < 2.0


def test_buffer_overflow_error_count_and_restart():
    _, api, clock = rig_and_api()
    board = api.HIL("q8", "0")
    task = start_task(board, api, buffer=8000)
    a, enc, dig = buffers(400)
    board.task_read(task, 400, a, enc, dig, None)
    clock.advance(0.5)  # 20000 samples arrive unread: the buffer holds 8000
    for _ in range(2):  # every read fails until the task is restarted
        with pytest.raises(HILError) as e:
            board.task_read(task, 400, a, enc, dig, None)
        assert code(e) == -q.QERR_BUFFER_OVERFLOW
    assert board.task_get_buffer_overflows(task) == 1
    board.task_stop(task)
    board.task_delete(task)
    task = start_task(board, api, buffer=8000)
    assert board.task_read(task, 400, a, enc, dig, None) == 400
    assert board.task_get_buffer_overflows(task) == 0


def test_overwrite_mode_discards_old_samples_without_an_error():
    _, api, clock = rig_and_api()
    board = api.HIL("q8", "0")
    task = board.task_create_reader(8000, A_CH, 3, E_CH, 2, D_CH, 1, None, 0)
    board.task_set_buffer_overflow_mode(task, BufferOverflowMode.OVERWRITE_ON_OVERFLOW)
    board.task_start(task, api.Clock.HARDWARE_CLOCK_0, FS, q.TASK_RUN_UNTIL_STOPPED)
    clock.advance(0.5)
    a, enc, dig = buffers(400)
    assert board.task_read(task, 400, a, enc, dig, None) == 400
    assert board.task_get_buffer_overflows(task) >= 1


def test_finite_task_reads_zero_when_done():
    _, api, _ = rig_and_api()
    board = api.HIL("q8", "0")
    task = board.task_create_reader(1000, A_CH, 3, E_CH, 2, D_CH, 1, None, 0)
    board.task_start(task, api.Clock.HARDWARE_CLOCK_0, 1000.0, 600)
    a, enc, dig = buffers(400)
    assert board.task_read(task, 400, a, enc, dig, None) == 400
    assert board.task_read(task, 400, a, enc, dig, None) == 200
    assert board.task_read(task, 400, a, enc, dig, None) == 0


def test_encoder_counter_settings():
    rig, api, clock = rig_and_api(scenario="stand", stand_alpha=math.radians(20.0))
    board = api.HIL("q8", "0")
    counts = np.zeros(2, dtype=np.int32)
    board.read_encoder(E_CH, 2, counts)
    assert counts.tolist() == [0, 0]  # powered up standing: the counters read 0 here
    board.set_encoder_counts(E_CH, 2, np.array([100, -50], dtype=np.int32))
    board.read_encoder(E_CH, 2, counts)
    assert counts.tolist() == [100, -50]
    # the legs of a standing walker at +-10 deg: from 'zero at the locked pose' the counts are +-200
    rig2, api2, _ = rig_and_api(scenario="locked:1,stand", stand_alpha=math.radians(20.0))
    b2 = api2.HIL("q8", "0")
    b2.set_encoder_counts(E_CH, 2, np.zeros(2, dtype=np.int32))
    rig2.clock.advance(1.5)
    b2.read_encoder(E_CH, 2, counts)
    assert abs(counts[0] - 200) <= 1 and abs(counts[1] + 200) <= 1
    b2.set_encoder_quadrature_mode(E_CH, 2, np.array([api2.EncoderQuadratureMode.X1] * 2, dtype=np.int32))
    b2.read_encoder(E_CH, 2, counts)
    assert abs(counts[0] - 200) <= 1  # the value does not jump ...
    b2.set_encoder_counts(E_CH, 2, np.zeros(2, dtype=np.int32))
    rig2.clock.advance(1.0)
    with pytest.raises(HILError) as e:
        b2.set_encoder_quadrature_mode(E_CH, 2, np.array([3, 3], dtype=np.int32))
    assert code(e) == -q.QERR_INVALID_ENCODER_QUADRATURE_MODE


def test_analog_input_ranges_and_rails():
    _, api, _ = rig_and_api(faults=["stuck_analog:1=7.5@0"])
    board = api.HIL("q8", "0")
    with pytest.raises(HILError) as e:
        board.set_analog_input_ranges(A_CH, 3, np.full(3, -3.0), np.full(3, 3.0))
    assert code(e) == -q.QERR_INVALID_ANALOG_INPUT_RANGE
    v = np.zeros(3)
    board.read_analog(A_CH, 3, v)
    assert v[1] == pytest.approx(7.5, abs=0.002)
    board.set_analog_input_ranges(A_CH, 3, np.full(3, -5.0), np.full(3, 5.0))
    board.read_analog(A_CH, 3, v)
    lsb = cv.adc_lsb(-5.0, 5.0, 14)
    assert v[1] == pytest.approx(5.0 - lsb)  # beyond the range: at the rail


def test_fault_and_scenario_syntax():
    f = parse_faults(
        [
            "absent+1.5",
            "unplug@2.0+0.5",
            "overflow@1.0",
            "overflow@3e0",
            "stuck_encoder:1@1.0",
            "stuck_analog:2@0.5",
            "stuck_digital:0=1@.25",
        ]
    )
    assert f.absent_until == 1.5 and (f.unplug_at, f.unplug_for) == (2.0, 0.5) and f.overflow_at == [1.0, 3.0]
    assert f.stuck_encoder == {1: 1.0} and f.stuck_analog == {2: (0.5, 10.0)} and f.stuck_digital == {0: (0.25, 1)}
    assert parse_faults(["unplug@2"]).unplug_for == math.inf and parse_faults(["absent"]).absent_until == math.inf
    for bad in ("unplug", "stuck_encoder@1", "overflow@x", "stuck_digital:0=2@1", "melt@1", "absent@1"):
        with pytest.raises(ValueError, match="fault"):
            parse_faults([bad])
    assert [p.kind for p in parse_scenario("locked:1,stand:2,walk")] == ["locked", "stand", "walk"]
    assert parse_scenario("walk")[0].duration == math.inf
    for bad in ("", "run", "walk,stand", "stand:-1"):
        with pytest.raises(ValueError):
            parse_scenario(bad)


# =========================================================================== sensor physics


def test_raw_signals_are_what_the_sensors_would_give_for_the_gait():
    rig, api, _ = rig_and_api(scenario="walk", record_truth=True)
    board = api.HIL("q8", "0")
    board.set_encoder_counts(E_CH, 2, np.zeros(2, dtype=np.int32))
    theta0 = rig.pose(rig.now())[3:5].copy()
    task = start_task(board, api)
    n = 40000
    a, enc, dig = buffers(n)
    board.task_read(task, n, a, enc, dig, None)
    truth = rig.truth_arrays()
    volts, counts = cv.deinterleave(a, n, 3), cv.deinterleave(enc, n, 2)
    # encoders: within one count of the leg angles (relative to where they were zeroed)
    ang = cv.counts_to_angle(counts, 0, CFG.encoders.counts_per_rev, np.array(CFG.encoders.signs))
    assert np.abs(ang - (truth["theta"][:n] - theta0)).max() <= COUNT + 1e-12
    # accelerometer: a straight line in the true specific force (in g) per axis, with the sensor sheet's slope,
    # 0.1 V/g, and offset, 0 V (config/hm2l_q8.yaml), plus white noise and the ADC's quantisation
    force_g = truth["force"][:n] / 9.80665
    sigma_v = 0.1 * rig.accel_noise / 9.80665  # V of noise per board sample
    lsb = 20.0 / 2**14  # V, a 14-bit ADC over +-10 V
    over = np.abs(force_g) >= 50.0  # beyond the +-50 g full scale (the start transient)
    assert over.any(axis=1).sum() < 10
    assert np.abs(np.abs(volts[over]) - 5.0).max() < 5 * sigma_v + lsb  # there the sensor reads 0.1 V/g x 50 g
    inside = ~over.any(axis=1)
    force_g, v_in = force_g[inside], volts[inside]
    m = force_g.shape[0]
    assert np.ptp(force_g[:, 0]) > 1.0 and np.ptp(force_g[:, 1]) > 1.0 and not force_g[:, 2].any()  # planar model
    for axis in range(3):
        if axis < 2:
            slope, offset = np.polyfit(force_g[:, axis], v_in[:, axis], 1)
            assert slope == pytest.approx(0.1, abs=10 * sigma_v / (np.std(force_g[:, axis]) * math.sqrt(m)) + 1e-4)
        else:  # z: the offset and noise only
            slope, offset = 0.0, float(v_in[:, axis].mean())
        assert abs(offset) < 10 * sigma_v / math.sqrt(m) + lsb
        resid = v_in[:, axis] - (slope * force_g[:, axis] + offset)
        assert resid.std() == pytest.approx(math.hypot(sigma_v, lsb / math.sqrt(12)), rel=0.05)
    # PWM line: each complete period's high time is the latched duty cycle, to one sample
    rising = np.nonzero(np.diff(dig.astype(int)) == 1)[0] + 1
    falling = np.nonzero(np.diff(dig.astype(int)) == -1)[0] + 1
    t0 = truth["task_start"][0]
    for r0, r1 in zip(rising[:-1], rising[1:]):
        f = falling[(falling > r0) & (falling < r1)][0]
        k = int(np.floor((t0 + r0 / FS - rig.x3m_origin) / rig.x3m_period + 1e-9))
        duty = truth["period_duty"][truth["period_index"] == k][0]
        assert abs((f - r0) - duty * rig.x3m_period * FS) <= 1.0 + 1e-6
        assert abs((r1 - r0) - rig.x3m_period * FS) <= 1.0 + 1e-6


def test_x3m_output_filter_is_the_first_order_recursion():
    x = np.random.default_rng(2).normal(size=3000)
    a, y = 0.0025, 0.4
    expected = []
    for v in x:
        y += a * (v - y)
        expected.append(y)
    assert first_order_lowpass(x, a, 0.4) == pytest.approx(np.array(expected), abs=1e-12)


def test_stuck_channels_on_the_raw_signals():
    rig, api, _ = rig_and_api(faults=["stuck_encoder:0@0.2", "stuck_analog:2@0.2", "stuck_digital:0=1@0.2"])
    board = api.HIL("q8", "0")
    task = start_task(board, api)
    n = 20000
    a, enc, dig = buffers(n)
    board.task_read(task, n, a, enc, dig, None)
    after = slice(int(0.2 * FS) + 1, n)
    counts = cv.deinterleave(enc, n, 2)
    assert len(np.unique(counts[after, 0])) == 1 and len(np.unique(counts[after, 1])) > 20
    assert np.all(cv.deinterleave(a, n, 3)[after, 2] > 9.99)
    assert np.all(dig[after] == 1) and len(np.unique(dig[: int(0.2 * FS)])) == 2


def test_unplug_and_replug():
    rig, api, clock = rig_and_api(scenario="walk", faults=["unplug@0.5+0.5"])
    board = api.HIL("q8", "0")
    board.set_analog_input_ranges(A_CH, 3, np.full(3, -5.0), np.full(3, 5.0))
    task = start_task(board, api)
    a, enc, dig = buffers(400)
    for _ in range(int(0.5 * FS / 400)):
        assert board.task_read(task, 400, a, enc, dig, None) == 400
    with pytest.raises(HILError) as e:  # the samples after 0.5 s never come
        board.task_read(task, 400, a, enc, dig, None)
    assert code(e) == -q.QERR_NO_SUCH_DEVICE and not board.is_valid()
    with pytest.raises(HILError) as e:
        api.HIL("q8", "0")
    assert code(e) == -q.QERR_BOARD_NOT_FOUND
    clock.advance(0.6)  # back at 1.0 s; now 1.1 s
    board.close()
    again = api.HIL("q8", "0")
    assert rig.analog_ranges[A_CH[0]] == (-10.0, 10.0)  # a re-plugged board has its default settings
    counts = np.zeros(2, dtype=np.int32)
    again.read_encoder(E_CH, 2, counts)
    # the counters restarted from 0 where the legs were at the re-plug (1.0 s): the same walker, re-run
    twin, _, _ = rig_and_api(scenario="walk")
    at_replug, now = twin.pose(1.0)[3:5], twin.pose(clock.now())[3:5]
    cpr = CFG.encoders.counts_per_rev
    expected = cv.angle_to_counts(now, cpr) - cv.angle_to_counts(at_replug, cpr)
    assert np.abs(counts - expected).max() <= 1
    assert np.abs(now - at_replug).max() > 20 * COUNT  # (the legs did move since)
    task = start_task(again, api)
    assert again.task_read(task, 400, a, enc, dig, None) == 400


# =========================================================================== engine: raw -> samples


class Recorder:
    """An acquisition Listener that keeps what would be published."""

    def __init__(self):
        self.rows = []  # (task, board index, stamp, angles(2), accel(3), incl, incl_raw): columns 0..9
        self.events = []
        self.faults = 0
        self.task = 0
        self.lock = threading.Lock()

    def on_samples(self, samples, base, mask):
        with self.lock:
            idx = np.nonzero(mask)[0]
            for i in idx:
                self.rows.append(
                    (
                        self.task,
                        int(round(samples.offsets[i] * FS)),
                        base + samples.offsets[i],
                        *samples.angles[i],
                        *samples.accel[i],
                        samples.incl[i],
                        samples.incl_raw[i],
                    )
                )

    def on_event(self, name, detail, stamp):
        with self.lock:
            if name in ("started", "resumed"):
                self.task += 1
            self.events.append((name, detail, stamp))

    def on_fault(self):
        self.faults += 1

    def table(self):
        with self.lock:
            return np.array(self.rows, dtype=float).reshape(-1, 10)

    def names(self):
        return [e[0] for e in self.events]


def run_engine(
    scenario="locked:0.3,walk",
    faults=(),
    until=3.0,
    cfg=CFG,
    policy="recover",
    action=None,
    calibration=None,
    hold=math.inf,
    **settings,
):
    """Run the engine against an emulated rig on a virtual clock until rig time ``until`` (or it stops);
    ``action(engine, rig, clock)`` runs in the test thread while it acquires (the clock holds at ``hold``
    until the action raises the limit: see VirtualClock.hold_at)."""
    rig, api, clock = rig_and_api(
        scenario=scenario, faults=faults, cfg=cfg, record_truth=True, clock=VirtualClock(hold=hold), **settings
    )
    rec = Recorder()
    engine = DaqEngine(
        api,
        cfg,
        calibration or Calibration(inclinometer_offset=cfg.inclinometer.zero_offset),
        rec,
        policy=policy,
        now=clock.now,
        sleep=clock.advance,
        source="emulated",
    )
    errors = []

    def work():
        try:
            engine.run()
        except Exception as exc:  # noqa: BLE001
            errors.append(exc)

    worker = threading.Thread(target=work, daemon=True)
    worker.start()
    result = None
    try:
        if action is not None:
            result = action(engine, rig, clock)
        deadline = time.monotonic() + 60
        while clock.now() < until and worker.is_alive() and time.monotonic() < deadline:
            time.sleep(0.005)
    finally:
        engine.stop()
        clock.release()
        worker.join(10)
    assert not worker.is_alive()
    return engine, rig, rec, errors, result


def wait_for(predicate, clock, timeout=30.0):
    deadline = time.monotonic() + timeout
    while not predicate():
        assert time.monotonic() < deadline, "timed out"
        time.sleep(0.002)


def truth_window_mean(truth, q_index, task_ident, window):
    """Mean X3M angle of the complete PWM periods inside the window (q - window, q] of board samples."""
    t0 = truth["task_start"][truth["task_ident"] == task_ident][0]
    first = np.ceil((truth["period_start"] - t0) * FS - 1e-9).astype(int)
    order = np.argsort(first)
    first, angle = first[order], truth["period_angle"][order]
    nxt = np.append(first[1:], 10**12)
    sel = (first >= max(1, q_index - window + 1)) & (nxt <= q_index)
    return angle[sel].mean() if sel.any() else math.nan


@pytest.mark.slow
def test_published_samples_match_the_emulated_truth():
    """Encoders within one count, accelerometer within its noise, inclinometer decode within 0.1 deg, heel-
    strike spikes exactly where the model has heel strikes; 1 kHz stamps without a gap."""
    engine, rig, rec, errors, _ = run_engine(until=4.0)
    assert not errors and engine.state == "running"
    rows = rec.table()
    assert rows.shape[0] > 3500
    stamps = rows[:, 2]
    assert np.diff(stamps) == pytest.approx(np.full(rows.shape[0] - 1, 1e-3), abs=1e-9)
    truth = rig.truth_arrays(D)
    key = {(int(t), int(i)): k for k, (t, i) in enumerate(zip(truth["task"], truth["index"]))}
    k = np.array([key[(int(t), int(i))] for t, i in rows[:, :2]])
    walking = rows[:, 2] - rows[0, 2] > 0.35  # after the launch from the locked pose
    # encoders (zeroed at the first open, feet locked at theta = 0)
    err = np.abs(rows[:, 3:5] - truth["theta"][k])
    assert err.max() <= COUNT + 1e-12
    # accelerometer: block means, noise 0.05 m/s^2 per published sample (config), ADC 0.12 m/s^2 LSB dithered
    resid = (rows[:, 5:8] - truth["force"][k])[walking]
    sigma = CFG.accelerometer.noise_std
    assert resid.std(axis=0) == pytest.approx(np.full(3, sigma), rel=0.15)
    assert np.abs(resid).max() < 6 * sigma
    assert np.abs(resid.mean(axis=0)).max() < 0.01
    # inclinometer: the decode of the window vs the X3M's own readings in it
    incl = rows[:, 8]
    # published from the first complete decode window on: never NaN, and not before the window could be full
    assert np.isfinite(incl).all()
    assert CFG.window_samples - 2 * CFG.pwm_period_samples() <= rows[0, 1] <= CFG.window_samples
    valid = np.isfinite(incl)
    want = np.array([truth_window_mean(truth, int(i), int(t), CFG.window_samples) for t, i in rows[valid, :2]])
    decode_err = np.degrees(np.abs(incl[valid] - want))
    assert decode_err.max() < 0.1
    # heel strikes: a spike > 2.5 g within 15 ms after each of the model's strikes, none elsewhere
    mag = np.linalg.norm(rows[:, 5:8], axis=1)
    rig_t = truth["t"][k]
    strikes = truth["heel_strike_time"]
    assert strikes.size >= 5
    near = np.zeros(rows.shape[0], dtype=bool)
    for t_h in strikes:
        win = (rig_t >= t_h) & (rig_t <= t_h + 0.015)
        assert mag[win].max() > 2.5 * 9.80665, f"no spike at the heel strike at {t_h:.3f} s"
        near |= (rig_t >= t_h - 0.005) & (rig_t <= t_h + 0.05)
    assert mag[walking & ~near].max() < 2.5 * 9.80665
    # the DAQ's own heel-strike detector (diagnostics) finds exactly the model's strikes
    found = [k_ for task_, k_ in engine.health.strikes if task_ == 1]
    found_t = np.array([rig_t[np.searchsorted(rows[:, 1], (j + 1) * D - 1)] for j in found])
    found_t = found_t[found_t > 0.35]
    assert found_t.size >= 5 and np.all(np.diff(found_t) > 0.2)  # one per strike
    for t in found_t:  # each one 0..15 ms after one of the model's strikes
        lag = t - strikes[strikes <= t + 1e-9]
        assert lag.size and 0 <= lag.min() <= 0.015
    for t_h in strikes[strikes < rig_t[-1] - 0.03]:  # and each of the model's strikes found
        assert np.any((found_t >= t_h) & (found_t <= t_h + 0.015))
    # and the diagnostics see the X3M's heel-strike noise (thesis 5.3)
    incl_item = [i for i in engine.items() if i.name == "walker_daq: inclinometer"][0]
    assert float(dict(incl_item.values)["noise_mean_deg"]) > 0.5


def test_samples_are_stamped_when_they_were_taken_even_if_the_thread_is_preempted(monkeypatch):
    """Sample 0 is taken inside task_start; a reader thread preempted for 0.3 s right after the call (a loaded
    machine) used to read the clock then and stamp every sample 0.3 s in the future. Each stamp is the rig's
    own time of the sample."""
    from walker_daq.rig.emulated_hil import EmulatedHIL

    original = EmulatedHIL.task_start

    def preempted(self, *args):
        original(self, *args)
        self._rig.clock.advance(0.3)

    monkeypatch.setattr(EmulatedHIL, "task_start", preempted)
    engine, rig, rec, errors, _ = run_engine(until=1.5)
    assert not errors and engine.state == "running"
    rows = rec.table()
    assert rows.shape[0] > 500
    truth = rig.truth_arrays(D)
    key = {(int(t), int(i)): k for k, (t, i) in enumerate(zip(truth["task"], truth["index"]))}
    k = np.array([key[(int(t), int(i))] for t, i in rows[:, :2]])
    assert np.abs(rows[:, 2] - truth["t"][k]).max() < 1e-9


def test_standing_walker_inclinometer_decodes_within_a_tenth_degree():
    engine, rig, rec, errors, _ = run_engine(scenario="stand", until=2.0, seed=11)
    rows = rec.table()
    truth = rig.truth_arrays(D)
    valid = np.isfinite(rows[:, 8])
    assert valid.sum() > 1500
    want = np.array([truth_window_mean(truth, int(i), int(t), CFG.window_samples) for t, i in rows[valid, :2]])
    assert np.degrees(np.abs(rows[valid, 8] - want)).max() < 0.1
    # the raw reading is the X3M's: leg angle from the vertical plus its mounting offset
    expected = 0.5 * rig.settings.stand_alpha - rig.params.ramp_angle + rig.settings.x3m_mount_offset
    assert np.degrees(abs(np.mean(rows[valid, 9]) - expected)) < 0.05


# =========================================================================== engine: faults


def test_board_never_found_stops_after_the_attempts():
    cfg = config(reconnect__max_attempts=3)
    engine, _, rec, errors, _ = run_engine(faults=["absent"], cfg=cfg, until=100.0)
    assert engine.exit_code == 1 and engine.state == "stopped" and engine.open_failures == 3
    assert rec.names() == ["fault", "fault", "fault", "stopped"] and "not found after 3 attempts" in rec.events[-1][1]
    assert rec.table().shape[0] == 0
    board = engine.board_item()
    assert board.level == ERROR and "not found" in board.message


def test_board_found_late_is_opened_with_back_off():
    engine, _, rec, errors, _ = run_engine(faults=["absent+0.6"], until=1.5)
    # tries at 0 and 0.25 s fail, the one at 0.75 s (after 0.25 + 0.5 s of back-off) opens it
    assert engine.exit_code == 0 and engine.state == "running" and engine.open_failures == 2
    assert rec.names()[:4] == ["fault", "fault", "recovered", "started"]
    assert rec.events[3][2] == pytest.approx(0.75)
    stamps = rec.table()[:, 2]
    assert stamps[0] >= 0.6 and stamps.size > 500


def test_overflow_restarts_the_task_and_reports_the_gap():
    engine, rig, rec, errors, _ = run_engine(faults=["overflow@1.0"], until=2.0)
    assert not errors and engine.state == "running" and engine.overflows == 1 and engine.gaps == 1
    names = rec.names()
    assert names.count("fault") == 1 and names.count("resumed") == 1 and names.count("data_gap") == 1
    stamps = rec.table()[:, 2]
    steps = np.diff(stamps)
    jumps = np.nonzero(steps > 1.5e-3)[0]
    assert jumps.size == 1 and np.all(np.abs(np.delete(steps, jumps) - 1e-3) < 1e-9)  # intact before and after
    gap = [e for e in rec.events if e[0] == "data_gap"][0]
    lost = int(round(steps[jumps[0]] / 1e-3)) - 1
    # lost: the overflow's own samples and the restarted task's first decode window (published from its end)
    assert f"({lost} samples lost)" in gap[1] and engine.samples_lost == lost
    assert 0 < lost < 40 + CFG.window_samples / D
    assert stamps[jumps[0]] < 1.0 <= stamps[jumps[0] + 1]
    assert engine.board_item().level == ERROR  # held for fault_hold_s


def test_reader_that_falls_behind_overflows_and_recovers():
    """A real overflow: the reader stalls for longer than the task buffer (2 s)."""
    stalled = []

    def action(engine, rig, clock):
        assert clock.wait_held()  # the reader waits at 0.5 s
        stall = engine.listener.on_samples

        def slow(samples, base, mask):
            if not stalled:
                stalled.append(clock.now())
                clock.advance(2.5)  # longer than the 2 s task buffer
            stall(samples, base, mask)

        engine.listener.on_samples = slow
        clock.release()

    engine, _, rec, errors, _ = run_engine(until=4.0, action=action, hold=0.5)
    assert stalled and engine.overflows >= 1 and engine.state == "running"
    assert "data_gap" in rec.names()


def test_unplugged_board_is_reopened_and_waits_for_the_encoder_zero():
    def action(engine, rig, clock):
        assert clock.wait_held() and engine.state == "waiting_for_zero"  # 1.85 s: re-opened (1.75), not zeroed
        clock.hold_at(2.5)
        with pytest.raises(CalibrationError, match="legs moved"):
            engine.calibrate_encoders()  # still walking (to 2.0 s): refused
        clock.release()
        wait_for(lambda: clock.now() > 2.2, clock)
        zero = engine.calibrate_encoders()  # the feet are locked again (scenario)
        t_zero = clock.now()
        wait_for(lambda: clock.now() > t_zero + 1.0, clock)
        return zero, t_zero

    engine, rig, rec, errors, (zero, t_zero) = run_engine(
        scenario="walk:2.0,locked", faults=["unplug@1.0+0.5"], until=0.0, action=action, hold=1.85
    )
    assert not errors and engine.board_losses == 1 and engine.opens == 2
    names = rec.names()
    assert names.index("fault") < names.index("recovered") < names.index("resumed") < names.index("data_gap")
    rows = rec.table()
    stamps = rows[:, 2]
    before = stamps < 1.0
    # everything from the first complete decode window up to the unplug
    assert before.sum() == pytest.approx(1000 - rows[0, 1] / D, abs=2)
    assert np.all(np.abs(np.diff(stamps[before]) - 1e-3) < 1e-9)
    assert not np.any((stamps > 1.0) & (stamps < 2.2))  # not referenced: nothing published
    after = rows[stamps > 2.2]
    assert after.shape[0] > 500 and rows[stamps > t_zero].shape[0] > 500
    assert np.abs(after[:, 3:5]).max() <= COUNT + 1e-12  # legs locked at 0
    assert zero.spread_counts == (0, 0) and engine.state == "running"


def test_unplugged_board_with_stop_policy_stops_cleanly():
    engine, _, rec, errors, _ = run_engine(faults=["unplug@1.0"], policy="stop", until=100.0)
    assert engine.exit_code == 1 and engine.state == "stopped" and engine.board is None
    assert rec.names()[-2:] == ["fault", "stopped"] and "fault_policy is 'stop'" in rec.events[-1][1]
    stamps = rec.table()[:, 2]
    assert stamps.max() < 1.0 and np.all(np.abs(np.diff(stamps) - 1e-3) < 1e-9)
    assert engine.board_item().level == ERROR


@pytest.mark.slow
@pytest.mark.parametrize(
    "fault,item,words",
    [
        ("stuck_encoder:1@0.5", "walker_daq: encoders", "encoder leg2 stuck"),
        ("stuck_analog:2@0.5", "walker_daq: accelerometer", "axis z stuck at a rail"),
        ("stuck_digital:0=0@0.5", "walker_daq: inclinometer", "PWM line stuck low"),
    ],
)
def test_stuck_channels_are_reported_and_samples_keep_flowing(fault, item, words):
    engine, _, rec, errors, _ = run_engine(faults=[fault], until=3.0)
    items = {i.name: i for i in engine.items()}
    assert items[item].level == ERROR and words in items[item].message
    others = [i for name, i in items.items() if name not in (item, "walker_daq: inclinometer", "walker_daq: board")]
    assert all(i.level == OK for i in others)
    rows = rec.table()
    assert rows[-1, 2] > 2.9  # still publishing
    if "digital" in fault:
        assert (
            np.isnan(rows[rows[:, 2] > 1.0, 8]).all()
            and np.isfinite(rows[(rows[:, 2] > 0.3) & (rows[:, 2] < 0.5), 8]).all()
        )


@pytest.mark.parametrize(
    "section_key,value,named",
    [
        ("encoders__channels", [0, 9], "encoders.channels"),
        ("accelerometer__channels", [0, 1, 8], "accelerometer.channels"),
        ("inclinometer__digital_channel", 40, "inclinometer.digital_channel"),
        ("board__type", "q9", "board.type"),
        ("board__sample_rate_hz", 200000.0, "board.sample_rate_hz"),
        ("accelerometer__input_range_v", [-2.5, 2.5], "accelerometer.input_range_v"),
    ],
)
def test_values_the_board_refuses_name_the_config_key(section_key, value, named):
    cfg = (
        config(**{section_key: value})
        if section_key != "board__sample_rate_hz"
        else config(board__sample_rate_hz=value, board__samples_in_buffer=200000, board__read_chunk_samples=2000)
    )
    engine, _, rec, errors, _ = run_engine(cfg=cfg, until=100.0)
    assert engine.exit_code == 2 and len(errors) == 1 and isinstance(errors[0], ConfigurationRefused)
    assert errors[0].key == named and str(errors[0]).startswith(named + ":")
    assert rec.names()[-1] == "stopped" and rec.table().shape[0] == 0


# =========================================================================== engine: calibration (thesis 3.5)


@pytest.mark.slow
def test_encoder_calibration_with_the_feet_locked():
    cfg = config(encoders__zero_at_start=False)

    def action(engine, rig, clock):
        assert clock.wait_held()  # at 0.2 s, feet locked
        assert not engine.calibration.encoders_referenced and not engine.listener.rows  # nothing published yet
        clock.hold_at(2.0)
        zero = engine.calibrate_encoders()
        clock.hold_at(3.5)
        assert clock.wait_held()  # walking now
        clock.hold_at(5.0)
        with pytest.raises(CalibrationError, match="legs moved"):
            engine.calibrate_encoders()
        return zero

    engine, rig, rec, errors, zero = run_engine(
        scenario="locked:3.0,walk", cfg=cfg, until=0.0, action=action, lock_angle=math.radians(3.0), hold=0.2
    )
    assert not errors and zero.spread_counts == (0, 0) and zero.samples >= 500
    rows = rec.table()
    locked = rows[rows[:, 2] < 2.9]
    assert locked.shape[0] > 500 and np.abs(locked[:, 3:5]).max() <= COUNT  # alpha = 0 and each leg reads 0
    assert engine.calibration.encoder_record["zero_counts"] == list(zero.zero_counts)


@pytest.mark.slow
def test_inclinometer_calibration_on_a_standing_walker_reads_half_alpha():
    cfg = config(calibration__stand_duration_s=1.0)
    alpha = math.radians(16.0)

    def action(engine, rig, clock):
        wait_for(lambda: clock.now() > 0.7, clock)  # the walker was put down at 0.3 s
        zero = engine.calibrate_inclinometer()
        end = clock.now()
        wait_for(lambda: clock.now() > end + 0.6, clock)
        return zero, end

    engine, rig, rec, errors, (zero, end) = run_engine(
        scenario="locked:0.3,stand", cfg=cfg, until=0.0, action=action, stand_alpha=alpha
    )
    assert not errors
    truth_offset = rig.settings.x3m_mount_offset - rig.params.ramp_angle
    # 1 s of standing averages ~41 X3M readings with 0.1 deg noise each: sigma 0.016 deg
    assert math.degrees(abs(zero.offset - truth_offset)) < 0.07
    assert math.degrees(zero.mean_alpha) == pytest.approx(16.0, abs=0.06)
    assert zero.std_raw < math.radians(0.1) and zero.samples >= 990
    rows = rec.table()
    after = rows[rows[:, 2] > end + 0.3]
    assert after.shape[0] > 200
    assert np.degrees(np.mean(after[:, 8]) - alpha / 2) == pytest.approx(0.0, abs=0.07)  # alpha/2 = 8 deg
    assert np.degrees(np.abs(after[:, 8] - alpha / 2)).max() < 0.25  # (plus the X3M's own noise)
    record = engine.calibration.inclinometer_record
    assert record["expected_deg"] == pytest.approx(8.0, abs=0.06) and record["stand_duration_s"] == 1.0


def test_inclinometer_calibration_refuses_a_walking_walker_and_unreferenced_encoders():
    cfg = config(calibration__stand_duration_s=0.5)

    def action(engine, rig, clock):
        wait_for(lambda: clock.now() > 0.5, clock)
        with pytest.raises(CalibrationError, match="did not stand still"):
            engine.calibrate_inclinometer()

    run_engine(scenario="walk", cfg=cfg, until=0.0, action=action)
    cfg2 = config(calibration__stand_duration_s=0.5, encoders__zero_at_start=False)

    def action2(engine, rig, clock):
        with pytest.raises(CalibrationError, match="not referenced"):
            engine.calibrate_inclinometer()

    run_engine(scenario="stand", cfg=cfg2, until=0.0, action=action2)


# =========================================================================== the hardware path's plumbing


@pytest.mark.slow
def test_quanser_api_is_imported_lazily_and_its_absence_says_what_to_install():
    code = (
        "import sys, walker_daq.nodes.daq_node, walker_daq.rig.acquisition, walker_daq.rig.emulated_hil; "
        "print('quanser' in sys.modules)"
    )
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0 and out.stdout.strip() == 'False', out.stderr
    with pytest.raises(q.QuanserApiMissing, match="Quanser HIL SDK or QUARC"):
        q.load_quanser_api()


def test_hardware_source_drives_whatever_quanser_hardware_provides(monkeypatch):
    """The hardware path unchanged, against a stand-in ``quanser.hardware`` module (the emulated board under
    Quanser's names): lazy import, HIL(card_type, card_identifier), Clock, EncoderQuadratureMode, HIL.INFINITE."""
    rig, emulated, clock = rig_and_api(scenario="locked:0.3,walk")
    fake = types.ModuleType("quanser.hardware")
    fake.HIL, fake.HILError = emulated.HIL, emulated.HILError
    fake.Clock, fake.EncoderQuadratureMode = emulated.Clock, emulated.EncoderQuadratureMode
    package = types.ModuleType("quanser")
    package.hardware = fake
    monkeypatch.setitem(sys.modules, "quanser", package)
    monkeypatch.setitem(sys.modules, "quanser.hardware", fake)
    api = q.load_quanser_api()
    assert api.name == "quanser.hardware" and api.HIL is emulated.HIL
    rec = Recorder()
    engine = DaqEngine(api, CFG, Calibration(), rec, now=clock.now, sleep=clock.advance, source="hardware")
    worker = threading.Thread(target=engine.run, daemon=True)
    worker.start()
    wait_for(lambda: clock.now() > 1.0, clock)
    engine.stop()
    worker.join(10)
    assert engine.state == "running" and rec.table().shape[0] > 500 and rec.names()[0] == "started"
    assert "source hardware" in rec.events[0][1]
