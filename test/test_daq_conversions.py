"""walker_daq's pure parts: conversions, the PWM line decoder, the configuration loader, the calibration
procedure's arithmetic and the channel monitors (no board, no ROS)."""

import copy
import math

import numpy as np
import pytest
import yaml

from walker_daq.rig import conversions as cv
from walker_daq.rig.calibration import (
    Calibration,
    CalibrationError,
    encoder_zero,
    inclinometer_offset_from,
    inclinometer_zero,
    load_calibration,
    save_calibration,
)
from walker_daq.rig.config import ConfigError, config_from_dict, load_config, load_config_dict
from walker_daq.rig.health import commensurability
from walker_daq.rig.monitors import EncoderStaleMonitor, RailMonitor, StepNoiseMonitor, ThresholdPeakCounter, step_noise
from walker_daq.rig.pwm import PwmDecoder, edges, pwm_levels, window_duty

CFG = load_config()
RAW = load_config_dict()


# --------------------------------------------------------------------------- encoders


def test_counts_to_angle_sign_zero_and_resolution():
    counts = np.array([[7200 + 100, -1800], [100, 0]])
    angles = cv.counts_to_angle(counts, np.array([100, 0]), 7200, np.array([1, -1]))
    assert angles[0, 0] == pytest.approx(2 * math.pi)
    assert angles[0, 1] == pytest.approx(math.pi / 2)  # sign -1
    assert angles[1].tolist() == [0.0, 0.0]
    assert cv.counts_to_angle(1, 0, 7200) == pytest.approx(math.radians(0.05))  # thesis: 0.05 deg per count
    with pytest.raises(ValueError):
        cv.counts_to_angle(1, 0, 0)


def test_angle_to_counts_is_within_one_count_of_the_angle():
    rng = np.random.default_rng(3)
    theta = rng.uniform(-1.5, 1.5, 5000)
    for sign in (1, -1):
        back = cv.counts_to_angle(cv.angle_to_counts(theta, 7200, sign), 0, 7200, sign)
        err = np.abs(back - theta)
        assert err.max() <= 2 * math.pi / 7200 + 1e-12
        assert err.max() > 0.5 * 2 * math.pi / 7200  # it really quantises
    # an incremental counter reads the floor of the position: just below a count reads the count below
    assert cv.angle_to_counts(np.array([0.0, 1e-12, -1e-6]), 7200).tolist() == [0, 0, -1]


# --------------------------------------------------------------------------- accelerometer


def test_volts_and_specific_force_round_trip_per_axis():
    offsets, sens = np.array([0.01, -0.02, 0.0]), np.array([0.1, 0.098, 0.102])
    force = np.array([[0.0, 9.80665, 0.0], [49.0, -3.0, 1.5]])
    volts = cv.specific_force_to_volts(force, offsets, sens)
    assert volts[0].tolist() == pytest.approx([0.01, -0.02 + 0.098, 0.0])
    assert cv.volts_to_specific_force(volts, offsets, sens) == pytest.approx(force)


def test_adc_quantisation_lsb_and_rails():
    lsb = cv.adc_lsb(-10.0, 10.0, 14)
    assert lsb == pytest.approx(20.0 / 16384)
    v = np.array([0.0, 0.3 * lsb, 0.7 * lsb, 12.0, -12.0, 9.9999])
    q = cv.adc_quantize(v, -10.0, 10.0, 14)
    assert q[0] == 0.0 and q[1] == 0.0 and q[2] == pytest.approx(lsb)
    assert q[3] == pytest.approx(10.0 - lsb) and q[4] == -10.0  # clipped at the rails
    assert np.all(np.abs(q[:3] - v[:3]) <= lsb / 2 + 1e-12)


# --------------------------------------------------------------------------- inclinometer map


def test_duty_angle_map_is_linear_between_its_points_and_clamps():
    ic = CFG.inclinometer
    args = (ic.duty_min, ic.duty_max, ic.angle_min, ic.angle_max)
    assert cv.duty_to_angle(ic.duty_min, *args) == pytest.approx(ic.angle_min)
    assert cv.duty_to_angle(ic.duty_max, *args) == pytest.approx(ic.angle_max)
    assert cv.duty_to_angle(0.5, *args) == pytest.approx(0.0)
    angles = np.radians(np.linspace(-89, 89, 50))
    assert cv.duty_to_angle(cv.angle_to_duty(angles, *args), *args) == pytest.approx(angles)
    assert cv.angle_to_duty(math.radians(120), *args) == ic.duty_max
    assert cv.angle_to_duty(math.radians(-120), *args) == ic.duty_min
    with pytest.raises(ValueError):
        cv.duty_to_angle(0.5, 0.9, 0.1, -1.0, 1.0)


def test_block_reduction_and_deinterleave():
    x = np.arange(12.0).reshape(6, 2)
    assert cv.block_last(x, 3).tolist() == [[4.0, 5.0], [10.0, 11.0]]
    assert cv.block_mean(x, 3).tolist() == [[2.0, 3.0], [8.0, 9.0]]
    with pytest.raises(ValueError):
        cv.block_mean(x, 4)
    buf = np.array([1, 2, 3, 10, 20, 30, 99])  # sample 0's channels, then sample 1's
    assert cv.deinterleave(buf, 2, 3).tolist() == [[1, 2, 3], [10, 20, 30]]


# --------------------------------------------------------------------------- PWM line


def _line(duties, period_samples, phase=0.37, n=None):
    """A PWM line sampled at 1 sample per unit time: period k high for duties[k] of it."""
    n = n or int((len(duties) - 1) * period_samples)
    t = np.arange(n, dtype=float)
    return pwm_levels(t, period_samples, -phase * period_samples, np.asarray(duties), 0) if n > 0 else t


def test_pwm_levels_and_edges():
    line = pwm_levels(np.arange(20.0), 10.0, 0.0, np.array([0.3, 0.5]), 0)
    assert line.tolist() == [1, 1, 1, 0, 0, 0, 0, 0, 0, 0, 1, 1, 1, 1, 1, 0, 0, 0, 0, 0]
    rising, falling = edges(line, previous=0)
    assert rising.tolist() == [0, 10] and falling.tolist() == [3, 15]
    with pytest.raises(ValueError):
        pwm_levels(np.arange(30.0), 10.0, 0.0, np.array([0.3, 0.5]), 0)  # period 2 has no duty


def _feed_and_query(dec, line, chunk, step):
    """Feed ``line`` in chunks, querying the duty every ``step`` samples of each chunk (as the DAQ does)."""
    out = []
    for start in range(0, line.size, chunk):
        part = line[start : start + chunk]
        dec.feed(part)
        out.append(dec.duty_at(np.arange(start + step - 1, start + part.size, step)))
    return np.concatenate(out)


def test_decoder_exact_for_whole_periods_and_nan_until_the_window_is_covered():
    line = pwm_levels(np.arange(1000.0), 100.0, -50.0, np.full(12, 0.25), 0)
    dec = PwmDecoder(window=400, min_span=300)
    duty = _feed_and_query(dec, line, 100, 50)  # duty at 49, 99, 149, ...
    assert np.isnan(duty[:7]).all()  # fewer than 300 samples of complete periods yet
    assert duty[7:] == pytest.approx(0.25, abs=1e-12)  # from 399: periods 50..350
    periods = dec.pop_periods()
    assert [p.length for p in periods] == [100] * len(periods) and all(p.high == 25 for p in periods)
    assert dec.pop_periods() == []


def test_decoder_is_independent_of_how_the_line_is_chunked():
    rng = np.random.default_rng(5)
    line = _line(rng.uniform(0.1, 0.9, 60), 97.3)
    whole = PwmDecoder(1000, 800)
    whole.feed(line)
    pieces = PwmDecoder(1000, 800)
    cuts = np.sort(rng.choice(np.arange(1, line.size), 40, replace=False))
    for part in np.split(line, cuts):
        pieces.feed(part)
    q = np.arange(line.size - 1000, line.size, 37)  # windows ending in the last window fed
    a, b = whole.duty_at(q), pieces.duty_at(q)
    assert np.isfinite(a).all() and np.array_equal(a, b)
    assert [p.start for p in whole.pop_periods()] == [p.start for p in pieces.pop_periods()]


@pytest.mark.parametrize("ppm", [0.0, -80.0, 150.0])
def test_decoder_resolution_with_the_rigs_numbers_is_better_than_a_tenth_degree(ppm):
    """Board 40 kHz, X3M frame 24.414 ms (976.56 samples), window 0.25 s: a constant angle decodes to
    within 0.1 deg (the configured numbers; the period's fraction of a sample dithers the edges)."""
    ic = CFG.inclinometer
    period = CFG.pwm_period_samples() * (1 + ppm * 1e-6)
    rng = np.random.default_rng(int(abs(ppm)) + 1)
    worst = 0.0
    for angle in np.radians(rng.uniform(-60, 60, 6)):
        duty = float(cv.angle_to_duty(angle, ic.duty_min, ic.duty_max, ic.angle_min, ic.angle_max))
        line = _line(np.full(30, duty), period, phase=rng.uniform())
        dec = PwmDecoder(CFG.window_samples, int(CFG.window_samples - 1.5 * period))
        got = _feed_and_query(dec, line, CFG.board.read_chunk, CFG.board.decimation)
        got = got[CFG.window_samples // CFG.board.decimation + 5 :]
        assert got.size > 300 and np.isfinite(got).all()
        err = cv.duty_to_angle(got, ic.duty_min, ic.duty_max, ic.angle_min, ic.angle_max) - angle
        worst = max(worst, float(np.abs(err).max()))
    assert math.degrees(worst) < 0.1


def test_single_periods_would_not_resolve_a_tenth_degree():
    """Why the window: one period alone quantises to one sample in ~977 (0.2 deg at 200 deg/duty)."""
    ic = CFG.inclinometer
    per_period_step = math.degrees(ic.rad_per_duty / CFG.pwm_period_samples())
    assert per_period_step > 0.1
    assert math.degrees(CFG.decode_resolution()) < 0.05


def test_window_duty_needs_the_min_span_and_a_stuck_line_gives_nan():
    starts, highs, ends = np.array([0, 100, 200]), np.array([30, 30, 30]), np.array([100, 200, 300])
    assert window_duty(starts, highs, ends, np.array([300]), 400, 250) == pytest.approx([0.3])
    assert np.isnan(window_duty(starts, highs, ends, np.array([300]), 400, 350))
    dec = PwmDecoder(400, 300)
    dec.feed(_line(np.full(10, 0.4), 100.0))
    dec.feed(np.ones(800, dtype=np.int8))  # stuck high for 8 periods
    assert np.isnan(dec.duty_at(np.array([dec.samples - 1])))[0]
    assert dec.samples_since_edge() >= 800 and dec.level == 1


def test_commensurability():
    assert commensurability(1000.0) == 0.0
    assert commensurability(976.56) == pytest.approx(0.44)
    assert commensurability(163.92) == pytest.approx(0.08)


# --------------------------------------------------------------------------- configuration


def test_bundled_config_is_the_hm2l_rig():
    assert CFG.encoders.counts_per_rev == 7200 and CFG.accelerometer.range_g == 50.0
    assert CFG.board.type == "q8" and CFG.board.decimation == 40
    assert CFG.board.publish_rate == 1000.0
    assert CFG.calibration.stand_duration == 20.0
    assert CFG.inclinometer.decode_window >= 2 * CFG.inclinometer.pwm_period


def _with(path, value):
    data = copy.deepcopy(RAW)
    section, key = path.split(".")
    if value is KeyError:
        del data[section][key]
    else:
        data[section][key] = value
    return data


@pytest.mark.parametrize(
    "path,value,message",
    [
        ("inclinometer.pwm_period_s", KeyError, "missing key"),
        ("board.sample_rate_hz", -1000.0, "must be > 0"),
        ("board.publish_rate_hz", 3000.0, "must divide board.sample_rate_hz"),
        ("board.read_chunk_samples", 410, "multiple of sample_rate/publish_rate"),
        ("encoders.channels", [1, 1], "two different channels"),
        ("encoders.channels", [0, -1], "channel numbers must be >= 0"),
        ("encoders.quadrature", 3, "must be 1, 2 or 4"),
        ("encoders.signs", [1, 2], "must be 1 or -1"),
        ("accelerometer.sensitivity_v_per_g", [0.1, 0.0, 0.1], "non-zero"),
        ("accelerometer.input_range_v", [10.0, -10.0], "min < max"),
        ("inclinometer.duty_max", 1.2, "between duty_min"),
        ("inclinometer.decode_window_s", 0.03, "at least 2 PWM periods"),
        ("reconnect.max_attempts", -1, ">= 0"),
        ("board.type", "", "non-empty string"),
        ("encoders.zero_at_start", "yes", "true or false"),
    ],
)
def test_config_errors_name_the_key(path, value, message):
    with pytest.raises(ConfigError) as err:
        config_from_dict(_with(path, value))
    assert err.value.key.startswith(path) and message in str(err.value)


def test_config_refuses_unknown_keys_and_sections_and_accepts_numeric_identifier(tmp_path):
    data = copy.deepcopy(RAW)
    data["board"]["sample_rate"] = 1.0
    with pytest.raises(ConfigError, match="board.sample_rate: unknown key"):
        config_from_dict(data)
    data = copy.deepcopy(RAW)
    data["extra"] = {}
    with pytest.raises(ConfigError, match="extra: unknown section"):
        config_from_dict(data)
    data = copy.deepcopy(RAW)
    del data["reconnect"]
    with pytest.raises(ConfigError, match="reconnect: missing section"):
        config_from_dict(data)
    data = copy.deepcopy(RAW)
    data["board"]["identifier"] = 0
    assert config_from_dict(data).board.identifier == "0"
    bad = tmp_path / "bad.yaml"
    bad.write_text("board: [unclosed")
    with pytest.raises(ConfigError, match="not valid YAML"):
        load_config(bad)


# --------------------------------------------------------------------------- calibration arithmetic


def test_encoder_zero_takes_the_median_and_refuses_moving_legs():
    counts = np.array([[10, -5], [11, -5], [10, -6], [10, -5]])
    zero = encoder_zero(counts, max_spread=2)
    assert zero.zero_counts == (10, -5) and zero.spread_counts == (1, 1) and zero.samples == 4
    with pytest.raises(CalibrationError, match="legs moved"):
        encoder_zero(np.array([[0, 0], [5, 0]]), max_spread=2)
    with pytest.raises(CalibrationError):
        encoder_zero(np.zeros((0, 2)), max_spread=2)


def test_inclinometer_zero_makes_a_standing_walker_read_half_alpha():
    rng = np.random.default_rng(0)
    alpha = math.radians(16.0)
    offset = math.radians(1.5) - math.radians(2.05)  # X3M mounting minus the ramp
    raw = alpha / 2 + offset + rng.normal(0, math.radians(0.05), 2000)
    zero = inclinometer_zero(raw, np.full(2000, alpha), math.radians(0.5))
    assert zero.offset == pytest.approx(offset, abs=math.radians(0.01))
    assert zero.expected == pytest.approx(alpha / 2)
    assert math.degrees(zero.std_raw) == pytest.approx(0.05, rel=0.1)
    assert (raw - zero.offset).mean() == pytest.approx(alpha / 2)
    with pytest.raises(CalibrationError, match="did not stand still"):
        inclinometer_zero(raw, np.linspace(alpha, alpha + 0.1, 2000), math.radians(0.5))
    with pytest.raises(CalibrationError, match="not enough"):
        inclinometer_zero(np.full(10, np.nan), np.full(10, alpha), 1.0)


def test_calibration_file_round_trip(tmp_path):
    cal = Calibration(
        encoder_zero_counts=(3, -4),
        inclinometer_offset=0.0123,
        inclinometer_record={"offset_rad": 0.0123, "std_raw_deg": 0.05},
    )
    path = save_calibration(tmp_path / "sub" / "cal.yaml", cal, {"board": {"type": "q8"}})
    data = load_calibration(path)
    assert data["encoders"]["zero_counts"] == [3, -4] and data["board"]["type"] == "q8"
    assert inclinometer_offset_from(data) == pytest.approx(0.0123)
    (tmp_path / "other.yaml").write_text(yaml.safe_dump({"format": "something else"}))
    with pytest.raises(CalibrationError, match="is not a"):
        load_calibration(tmp_path / "other.yaml")


# --------------------------------------------------------------------------- monitors


def test_encoder_stale_monitor_flags_one_frozen_encoder_while_the_other_moves():
    mon = EncoderStaleMonitor(window=100, min_counts=20)
    moving = np.arange(100)
    assert mon.update(np.column_stack((moving, np.zeros(100)))) == [False, True]
    mon.reset()
    assert mon.update(np.column_stack((moving, moving[::-1]))) == [False, False]
    mon.reset()
    assert mon.update(np.zeros((100, 2))) == [False, False]  # both still: a standing walker


def test_rail_monitor_needs_the_hold_time():
    mon = RailMonitor(-10.0, 10.0, 0.05, hold=50, channels=2)
    v = np.zeros((40, 2))
    v[:, 1] = 9.999
    assert mon.update(v) == [False, False]
    assert mon.update(v) == [False, True]  # 80 samples at the rail
    v[-1, 1] = 0.0
    assert mon.update(v) == [False, False]  # left the rail


def test_heel_strike_detector_and_step_noise():
    mag = np.full(3000, 9.8)
    for k in (500, 1100, 1700, 2300):
        mag[k : k + 6] = [20, 40, 55, 40, 20, 12]
    mag[1105] = 60.0  # ringing inside the refractory time: same strike
    det = ThresholdPeakCounter(threshold=24.5, refractory=200)
    found = det.update(mag[:1200], 0) + det.update(mag[1200:], 1200)
    assert found == [502, 1102, 1702, 2302] and det.count == 4
    rng = np.random.default_rng(1)
    trend = np.linspace(0, 0.5, 400)
    assert step_noise(trend + rng.normal(0, 0.01, 400)) == pytest.approx(0.01, rel=0.15)
    assert step_noise(trend) == pytest.approx(0.0, abs=1e-12)
    noise = StepNoiseMonitor(usable=0.005)
    for i in range(0, 1000, 25):
        noise.add(i, 0.001 * i + rng.normal(0, 0.01))
    assert noise.strike(100) is None and noise.strike(900) == pytest.approx(0.01, rel=0.5)
    assert not noise.usable_now
