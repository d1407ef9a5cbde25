"""The DAQ configuration of a rig (board, channels, sensor constants), loaded from YAML.

:func:`load_config` reads a file like ``walker_daq/config/hm2l_q8.yaml`` (the HM2L rig on a Quanser Q8).
Every key is required and unknown keys are refused, so that a typo cannot silently fall back to a default;
a bad value raises :class:`ConfigError` naming the key (``"inclinometer.pwm_period_s: must be > 0 s"``).
Values are converted to SI: angles in rad (the YAML uses deg where the key says so), times in s, rates in Hz.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import yaml

from ..errors import WalkerDaqError

DEFAULT_CONFIG = "hm2l_q8.yaml"


class ConfigError(WalkerDaqError, ValueError):
    """A configuration key is missing, unknown or has a bad value; ``key`` names it (dotted path)."""

    def __init__(self, key: str, message: str):
        super().__init__(f"{key}: {message}")
        self.key = key


@dataclass(frozen=True)
class BoardConfig:
    type: str  # HIL board type, e.g. "q8", "q8_usb"
    identifier: str  # HIL board identifier, e.g. "0"
    hardware_clock: int  # 0 or 1: Clock.HARDWARE_CLOCK_0/1
    sample_rate: float  # Hz, the reader task's hardware clock
    publish_rate: float  # Hz, topic rate (sample_rate / decimation)
    samples_in_buffer: int  # task buffer, samples
    read_chunk: int  # samples per task_read
    publish_queue: float = 10.0  # s of samples held between the board reader and the publisher
    read_timeout: float = 1.0  # s: a task_read that has not returned for this long means the board is gone

    @property
    def decimation(self) -> int:
        """Board samples per published sample."""
        return int(round(self.sample_rate / self.publish_rate))


@dataclass(frozen=True)
class EncoderConfig:
    channels: tuple[int, int]  # encoder inputs of leg 1 and leg 2
    counts_per_rev: int  # counts per revolution in the configured quadrature mode
    quadrature: int  # 1, 2 or 4 (X1, X2, X4)
    signs: tuple[int, int]  # +1/-1 per leg
    zero_at_start: bool  # zero the counters at the first board open (feet locked together)


@dataclass(frozen=True)
class AccelerometerConfig:
    channels: tuple[int, int, int]  # analog inputs of the x, y, z axes
    sensitivity: tuple[float, float, float]  # V/g per axis
    offsets: tuple[float, float, float]  # V at zero specific force, per axis
    input_range: tuple[float, float]  # V, analog input range (min, max)
    adc_bits: int  # ADC resolution, bits
    range_g: float  # sensor full scale, +-g
    noise_std: float  # m/s^2 per published sample
    mount_distance: float  # m from the hip along leg 1


@dataclass(frozen=True)
class InclinometerConfig:
    channel: int  # digital input of the PWM line
    pwm_period: float  # s, nominal PWM period
    duty_min: float  # duty cycle at angle_min
    duty_max: float  # duty cycle at angle_max
    angle_min: float  # rad
    angle_max: float  # rad
    sign: int  # +1/-1
    zero_offset: float  # rad, reading at the ramp normal before calibration
    decode_window: float  # s, sliding decode window
    noise_std: float  # rad, for Inclination.angle_variance

    @property
    def rad_per_duty(self) -> float:
        """Slope of the duty-cycle-to-angle map, rad per unit duty."""
        return (self.angle_max - self.angle_min) / (self.duty_max - self.duty_min)


@dataclass(frozen=True)
class CalibrationConfig:
    encoder_zero_duration: float  # s
    encoder_zero_max_spread: int  # counts
    stand_duration: float  # s
    stand_max_alpha_spread: float  # rad


@dataclass(frozen=True)
class DiagnosticsConfig:
    period: float  # s
    stale_encoder_window: float  # s
    stale_encoder_min_counts: int  # counts
    rail_margin: float  # V
    rail_hold: float  # s
    pwm_stale_periods: float  # PWM periods
    heel_strike_threshold: float  # m/s^2
    heel_strike_refractory: float  # s
    inclinometer_usable_noise: float  # rad
    fault_hold: float  # s


@dataclass(frozen=True)
class ReconnectConfig:
    initial_backoff: float  # s
    max_backoff: float  # s
    max_attempts: int  # 0 = never give up


@dataclass(frozen=True)
class DaqConfig:
    board: BoardConfig
    encoders: EncoderConfig
    accelerometer: AccelerometerConfig
    inclinometer: InclinometerConfig
    calibration: CalibrationConfig
    diagnostics: DiagnosticsConfig
    reconnect: ReconnectConfig
    source: str = ""  # where it was loaded from

    @property
    def window_samples(self) -> int:
        """PWM decode window in board samples."""
        return int(round(self.inclinometer.decode_window * self.board.sample_rate))

    def decode_resolution(self) -> float:
        """Angle of one board sample over the decode window, rad: the inclinometer decoder's resolution scale."""
        return self.inclinometer.rad_per_duty / (self.inclinometer.decode_window * self.board.sample_rate)

    def pwm_period_samples(self) -> float:
        """Nominal PWM period in board samples."""
        return self.inclinometer.pwm_period * self.board.sample_rate


# --- schema ----------------------------------------------------------------------------------------
G0 = 9.80665  # m/s^2 per g (same as walker_sim.sensors.STANDARD_GRAVITY)


def _number(key: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(float(value)):
        raise ConfigError(key, f"must be a finite number, got {value!r}")
    return float(value)


def _integer(key: str, value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise ConfigError(key, f"must be an integer, got {value!r}")
    return int(value)


def _positive(key: str, value: Any) -> float:
    v = _number(key, value)
    if v <= 0:
        raise ConfigError(key, f"must be > 0, got {v:g}")
    return v


def _non_negative(key: str, value: Any) -> float:
    v = _number(key, value)
    if v < 0:
        raise ConfigError(key, f"must be >= 0, got {v:g}")
    return v


def _channel(key: str, value: Any) -> int:
    v = _integer(key, value)
    if v < 0:
        raise ConfigError(key, f"channel numbers must be >= 0, got {v}")
    return v


def _sign(key: str, value: Any) -> int:
    v = _integer(key, value)
    if v not in (1, -1):
        raise ConfigError(key, f"must be 1 or -1, got {v}")
    return v


def _list(key: str, value: Any, n: int, item: Callable[[str, Any], Any]) -> tuple:
    if not isinstance(value, (list, tuple)) or len(value) != n:
        raise ConfigError(key, f"must be a list of {n} values, got {value!r}")
    return tuple(item(f"{key}[{i}]", v) for i, v in enumerate(value))


def _text(key: str, value: Any) -> str:
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        value = str(value)  # identifier: 0 and "0" alike
    if not isinstance(value, str) or not value.strip():
        raise ConfigError(key, f"must be a non-empty string, got {value!r}")
    return value.strip()


def _bool(key: str, value: Any) -> bool:
    if not isinstance(value, bool):
        raise ConfigError(key, f"must be true or false, got {value!r}")
    return value


def _section(
    data: Mapping[str, Any], name: str, keys: tuple[str, ...], optional: tuple[str, ...] = ()
) -> dict[str, Any]:
    if name not in data:
        raise ConfigError(name, "missing section")
    section = data[name]
    if not isinstance(section, Mapping):
        raise ConfigError(name, f"must be a mapping, got {section!r}")
    for key in keys:
        if key not in section:
            raise ConfigError(f"{name}.{key}", "missing key")
    unknown = sorted(set(section) - set(keys) - set(optional))
    if unknown:
        raise ConfigError(f"{name}.{unknown[0]}", f"unknown key (known: {', '.join(keys + optional)})")
    return dict(section)


SECTIONS = ("board", "encoders", "accelerometer", "inclinometer", "calibration", "diagnostics", "reconnect")


def config_from_dict(data: Mapping[str, Any], source: str = "") -> DaqConfig:
    """Validate a parsed YAML mapping; raises :class:`ConfigError` naming the first bad key."""
    if not isinstance(data, Mapping):
        raise ConfigError("<file>", f"must be a YAML mapping of sections, got {type(data).__name__}")
    unknown = sorted(set(data) - set(SECTIONS))
    if unknown:
        raise ConfigError(unknown[0], f"unknown section (known: {', '.join(SECTIONS)})")

    b = _section(
        data,
        "board",
        (
            "type",
            "identifier",
            "hardware_clock",
            "sample_rate_hz",
            "publish_rate_hz",
            "samples_in_buffer",
            "read_chunk_samples",
        ),
        optional=("publish_queue_s", "read_timeout_s"),
    )
    clock = _integer("board.hardware_clock", b["hardware_clock"])
    if clock not in (0, 1):
        raise ConfigError("board.hardware_clock", f"must be 0 or 1, got {clock}")
    rate = _positive("board.sample_rate_hz", b["sample_rate_hz"])
    publish = _positive("board.publish_rate_hz", b["publish_rate_hz"])
    if publish > rate:
        raise ConfigError("board.publish_rate_hz", f"must be <= board.sample_rate_hz ({rate:g}), got {publish:g}")
    decimation = rate / publish
    if abs(decimation - round(decimation)) > 1e-9 * decimation:
        raise ConfigError(
            "board.publish_rate_hz",
            f"must divide board.sample_rate_hz ({rate:g} Hz) into a whole number of samples, got {publish:g} Hz",
        )
    chunk = _integer("board.read_chunk_samples", b["read_chunk_samples"])
    if chunk <= 0 or chunk % int(round(decimation)):
        raise ConfigError(
            "board.read_chunk_samples",
            f"must be a positive multiple of sample_rate/publish_rate = {int(round(decimation))}, got {chunk}",
        )
    buffer = _integer("board.samples_in_buffer", b["samples_in_buffer"])
    if buffer < 2 * chunk:
        raise ConfigError("board.samples_in_buffer", f"must be >= 2 * read_chunk_samples = {2 * chunk}, got {buffer}")
    queue_s = _positive("board.publish_queue_s", b.get("publish_queue_s", BoardConfig.publish_queue))
    if queue_s * rate < 2 * chunk:
        raise ConfigError(
            "board.publish_queue_s", f"must hold at least two reads (>= {2 * chunk / rate:g} s), got {queue_s:g}"
        )
    timeout = _positive("board.read_timeout_s", b.get("read_timeout_s", BoardConfig.read_timeout))
    if timeout <= 2 * chunk / rate:
        raise ConfigError(
            "board.read_timeout_s", f"must be longer than two reads ({2 * chunk / rate:g} s), got {timeout:g}"
        )
    board = BoardConfig(
        _text("board.type", b["type"]),
        _text("board.identifier", b["identifier"]),
        clock,
        rate,
        publish,
        buffer,
        chunk,
        queue_s,
        timeout,
    )

    e = _section(data, "encoders", ("channels", "counts_per_rev", "quadrature", "signs", "zero_at_start"))
    channels = _list("encoders.channels", e["channels"], 2, _channel)
    if channels[0] == channels[1]:
        raise ConfigError("encoders.channels", f"must be two different channels, got {list(channels)}")
    cpr = _integer("encoders.counts_per_rev", e["counts_per_rev"])
    if cpr <= 0:
        raise ConfigError("encoders.counts_per_rev", f"must be a positive integer, got {cpr}")
    quad = _integer("encoders.quadrature", e["quadrature"])
    if quad not in (1, 2, 4):
        raise ConfigError("encoders.quadrature", f"must be 1, 2 or 4 (X1, X2, X4), got {quad}")
    if cpr % quad:
        raise ConfigError("encoders.counts_per_rev", f"must be a multiple of the quadrature factor {quad}, got {cpr}")
    encoders = EncoderConfig(
        channels,
        cpr,
        quad,
        _list("encoders.signs", e["signs"], 2, _sign),
        _bool("encoders.zero_at_start", e["zero_at_start"]),
    )

    a = _section(
        data,
        "accelerometer",
        (
            "channels",
            "sensitivity_v_per_g",
            "offset_v",
            "input_range_v",
            "adc_bits",
            "range_g",
            "noise_std_mps2",
            "mount_distance_m",
        ),
    )
    achannels = _list("accelerometer.channels", a["channels"], 3, _channel)
    if len(set(achannels)) != 3:
        raise ConfigError("accelerometer.channels", f"must be three different channels, got {list(achannels)}")
    sens = _list("accelerometer.sensitivity_v_per_g", a["sensitivity_v_per_g"], 3, _number)
    if any(s == 0 for s in sens):
        raise ConfigError("accelerometer.sensitivity_v_per_g", f"must be non-zero, got {list(sens)}")
    vrange = _list("accelerometer.input_range_v", a["input_range_v"], 2, _number)
    if not vrange[0] < vrange[1]:
        raise ConfigError("accelerometer.input_range_v", f"must be [min, max] with min < max, got {list(vrange)}")
    bits = _integer("accelerometer.adc_bits", a["adc_bits"])
    if not 1 <= bits <= 32:
        raise ConfigError("accelerometer.adc_bits", f"must be 1..32, got {bits}")
    accelerometer = AccelerometerConfig(
        achannels,
        sens,
        _list("accelerometer.offset_v", a["offset_v"], 3, _number),
        vrange,
        bits,
        _positive("accelerometer.range_g", a["range_g"]),
        _non_negative("accelerometer.noise_std_mps2", a["noise_std_mps2"]),
        _non_negative("accelerometer.mount_distance_m", a["mount_distance_m"]),
    )

    i = _section(
        data,
        "inclinometer",
        (
            "digital_channel",
            "pwm_period_s",
            "duty_min",
            "duty_max",
            "angle_min_deg",
            "angle_max_deg",
            "sign",
            "zero_offset_deg",
            "decode_window_s",
            "noise_std_deg",
        ),
    )
    period = _positive("inclinometer.pwm_period_s", i["pwm_period_s"])
    dmin, dmax = _number("inclinometer.duty_min", i["duty_min"]), _number("inclinometer.duty_max", i["duty_max"])
    if not 0.0 < dmin < 1.0:
        raise ConfigError("inclinometer.duty_min", f"must be strictly between 0 and 1, got {dmin:g}")
    if not dmin < dmax < 1.0:
        raise ConfigError("inclinometer.duty_max", f"must be between duty_min ({dmin:g}) and 1, got {dmax:g}")
    amin = math.radians(_number("inclinometer.angle_min_deg", i["angle_min_deg"]))
    amax = math.radians(_number("inclinometer.angle_max_deg", i["angle_max_deg"]))
    if not amin < amax:
        raise ConfigError("inclinometer.angle_max_deg", "must be > angle_min_deg")
    window = _positive("inclinometer.decode_window_s", i["decode_window_s"])
    if window < 2.0 * period:
        raise ConfigError(
            "inclinometer.decode_window_s", f"must span at least 2 PWM periods (>= {2 * period:g} s), got {window:g}"
        )
    if period * rate < 20:
        raise ConfigError(
            "inclinometer.pwm_period_s",
            f"must span at least 20 board samples (>= {20 / rate:g} s at {rate:g} Hz), got {period:g}",
        )
    inclinometer = InclinometerConfig(
        _channel("inclinometer.digital_channel", i["digital_channel"]),
        period,
        dmin,
        dmax,
        amin,
        amax,
        _sign("inclinometer.sign", i["sign"]),
        math.radians(_number("inclinometer.zero_offset_deg", i["zero_offset_deg"])),
        window,
        math.radians(_non_negative("inclinometer.noise_std_deg", i["noise_std_deg"])),
    )

    c = _section(
        data,
        "calibration",
        ("encoder_zero_duration_s", "encoder_zero_max_spread_counts", "stand_duration_s", "stand_max_alpha_spread_deg"),
    )
    spread = _integer("calibration.encoder_zero_max_spread_counts", c["encoder_zero_max_spread_counts"])
    if spread < 0:
        raise ConfigError("calibration.encoder_zero_max_spread_counts", f"must be >= 0, got {spread}")
    calibration = CalibrationConfig(
        _positive("calibration.encoder_zero_duration_s", c["encoder_zero_duration_s"]),
        spread,
        _positive("calibration.stand_duration_s", c["stand_duration_s"]),
        math.radians(_non_negative("calibration.stand_max_alpha_spread_deg", c["stand_max_alpha_spread_deg"])),
    )

    d = _section(
        data,
        "diagnostics",
        (
            "period_s",
            "stale_encoder_window_s",
            "stale_encoder_min_counts",
            "rail_margin_v",
            "rail_hold_s",
            "pwm_stale_periods",
            "heel_strike_threshold_g",
            "heel_strike_refractory_s",
            "inclinometer_usable_noise_deg",
            "fault_hold_s",
        ),
    )
    min_counts = _integer("diagnostics.stale_encoder_min_counts", d["stale_encoder_min_counts"])
    if min_counts <= 0:
        raise ConfigError("diagnostics.stale_encoder_min_counts", f"must be a positive integer, got {min_counts}")
    diagnostics = DiagnosticsConfig(
        _positive("diagnostics.period_s", d["period_s"]),
        _positive("diagnostics.stale_encoder_window_s", d["stale_encoder_window_s"]),
        min_counts,
        _non_negative("diagnostics.rail_margin_v", d["rail_margin_v"]),
        _positive("diagnostics.rail_hold_s", d["rail_hold_s"]),
        _positive("diagnostics.pwm_stale_periods", d["pwm_stale_periods"]),
        G0 * _positive("diagnostics.heel_strike_threshold_g", d["heel_strike_threshold_g"]),
        _non_negative("diagnostics.heel_strike_refractory_s", d["heel_strike_refractory_s"]),
        math.radians(_positive("diagnostics.inclinometer_usable_noise_deg", d["inclinometer_usable_noise_deg"])),
        _non_negative("diagnostics.fault_hold_s", d["fault_hold_s"]),
    )

    r = _section(data, "reconnect", ("initial_backoff_s", "max_backoff_s", "max_attempts"))
    initial = _positive("reconnect.initial_backoff_s", r["initial_backoff_s"])
    maximum = _positive("reconnect.max_backoff_s", r["max_backoff_s"])
    if maximum < initial:
        raise ConfigError("reconnect.max_backoff_s", f"must be >= initial_backoff_s ({initial:g}), got {maximum:g}")
    attempts = _integer("reconnect.max_attempts", r["max_attempts"])
    if attempts < 0:
        raise ConfigError("reconnect.max_attempts", f"must be >= 0 (0 = never give up), got {attempts}")
    reconnect = ReconnectConfig(initial, maximum, attempts)

    return DaqConfig(board, encoders, accelerometer, inclinometer, calibration, diagnostics, reconnect, source)


def default_config_path() -> Path:
    """The bundled HM2L/Q8 configuration file."""
    return Path(str(resources.files("walker_daq").joinpath("config", DEFAULT_CONFIG)))


def load_config_dict(path: str | Path | None = None) -> dict[str, Any]:
    """The raw YAML mapping of a configuration file (default: the bundled HM2L/Q8 file)."""
    p = default_config_path() if path in (None, "") else Path(path)
    try:
        text = p.read_text()
    except OSError as exc:
        raise ConfigError("config", f"cannot read {p}: {exc.strerror or exc}") from exc
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ConfigError("config", f"{p} is not valid YAML: {exc}") from exc
    return data


def load_config(path: str | Path | None = None) -> DaqConfig:
    """Load and validate a DAQ configuration file (default: the bundled HM2L/Q8 file)."""
    p = default_config_path() if path in (None, "") else Path(path)
    return config_from_dict(load_config_dict(p), str(p))
