"""The calibration procedure of thesis 3.5, as pure functions, and the calibration file.

1. Encoders: the feet are locked together (a rod through the feet bolt holes), so alpha = 0: the counts
   read then are each encoder's zero. :func:`encoder_zero` takes the counts of a short window and refuses
   when a leg moved (the feet are not locked).
2. Inclinometer: with the foot offset delta = 0, a walker standing still on the ramp stands symmetrically,
   legs at +-alpha/2 from the ramp normal, so leg 1's inclinometer should read alpha/2 (alpha from the
   zeroed encoders). :func:`inclinometer_zero` takes the raw inclinometer readings and alpha over the 20 s
   stand and returns the offset that makes the mean reading alpha/2, with the readings' mean and spread.

:class:`Calibration` is what the DAQ applies (encoder zero counts, inclinometer offset); it is written to a
YAML file with the trial (:func:`save_calibration`) together with the numbers the procedure measured.
"""

from __future__ import annotations

import datetime as _dt
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from ..errors import WalkerDaqError

FORMAT = "walker_daq_calibration/1"


class CalibrationError(WalkerDaqError, ValueError):
    """The calibration condition does not hold (legs moving, walker not standing still, no data)."""


@dataclass(frozen=True)
class EncoderZero:
    zero_counts: tuple[int, int]  # counts read with the feet locked together
    spread_counts: tuple[int, int]  # max - min of each encoder over the window
    samples: int


@dataclass(frozen=True)
class InclinometerZero:
    offset: float  # rad: subtract from the raw reading
    mean_raw: float  # rad, raw inclinometer (sign applied, no offset) over the stand
    std_raw: float  # rad
    mean_alpha: float  # rad, inner-leg angle over the stand
    std_alpha: float  # rad
    expected: float  # rad, alpha/2: what the calibrated inclinometer reads standing
    samples: int


def encoder_zero(counts: np.ndarray, max_spread: int) -> EncoderZero:
    """Zero counts of both encoders from ``counts`` (n, 2) read with the feet locked together.

    Raises :class:`CalibrationError` when either encoder moved by more than ``max_spread`` counts.
    """
    c = np.asarray(counts, dtype=np.int64)
    if c.ndim != 2 or c.shape[1] != 2 or c.shape[0] == 0:
        raise CalibrationError(f"no encoder samples to zero from (got shape {c.shape})")
    spread = c.max(axis=0) - c.min(axis=0)
    if (spread > max_spread).any():
        raise CalibrationError(
            f"the legs moved during zeroing (encoder spread {spread.tolist()} counts > "
            f"{max_spread}): lock the feet together and try again"
        )
    median: np.ndarray = np.median(c, axis=0)  # (numpy's stub: Any, which np.round takes for a scalar)
    zero = np.round(median).astype(np.int64)
    return EncoderZero((int(zero[0]), int(zero[1])), (int(spread[0]), int(spread[1])), int(c.shape[0]))


def inclinometer_zero(raw_angle: np.ndarray, alpha: np.ndarray, max_alpha_spread: float) -> InclinometerZero:
    """Offset of the inclinometer from a standing walker: mean(raw) - mean(alpha)/2 (thesis 3.5, delta = 0).

    ``raw_angle``: the inclinometer's readings (rad, sign applied, no offset) over the stand (NaN = no
    reading, ignored); ``alpha``: encoder1 - encoder2 (rad) over the same time. Raises
    :class:`CalibrationError` when the walker did not stand still (alpha range > ``max_alpha_spread``).
    """
    raw = np.asarray(raw_angle, dtype=np.float64)
    a = np.asarray(alpha, dtype=np.float64)
    raw = raw[np.isfinite(raw)]
    a = a[np.isfinite(a)]
    if raw.size < 2 or a.size < 2:
        raise CalibrationError(f"not enough readings over the stand ({raw.size} inclinometer, {a.size} encoder)")
    a_spread = float(a.max() - a.min())
    if a_spread > max_alpha_spread:
        raise CalibrationError(
            f"the walker did not stand still: alpha varied by {math.degrees(a_spread):.3f} deg "
            f"(> {math.degrees(max_alpha_spread):.3f} deg)"
        )
    mean_raw, mean_alpha = float(raw.mean()), float(a.mean())
    return InclinometerZero(
        offset=mean_raw - 0.5 * mean_alpha,
        mean_raw=mean_raw,
        std_raw=float(raw.std()),
        mean_alpha=mean_alpha,
        std_alpha=float(a.std()),
        expected=0.5 * mean_alpha,
        samples=int(raw.size),
    )


@dataclass
class Calibration:
    """What the DAQ applies, and where it came from."""

    encoder_zero_counts: tuple[int, int] | None = None  # None: encoders not referenced
    inclinometer_offset: float = 0.0  # rad
    encoder_record: dict[str, Any] = field(default_factory=dict)
    inclinometer_record: dict[str, Any] = field(default_factory=dict)

    @property
    def encoders_referenced(self) -> bool:
        return self.encoder_zero_counts is not None


def _utc() -> str:
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")


def encoder_record(zero: EncoderZero, counts_per_rev: int, board: str) -> dict[str, Any]:
    return {
        "zero_counts": list(zero.zero_counts),
        "spread_counts": list(zero.spread_counts),
        "samples": zero.samples,
        "counts_per_rev": counts_per_rev,
        "board": board,
        "time_utc": _utc(),
        "method": "feet locked together (alpha = 0), thesis 3.5",
    }


def inclinometer_record(zero: InclinometerZero, duration: float) -> dict[str, Any]:
    d = math.degrees
    return {
        "offset_rad": zero.offset,
        "offset_deg": d(zero.offset),
        "mean_raw_deg": d(zero.mean_raw),
        "std_raw_deg": d(zero.std_raw),
        "mean_alpha_deg": d(zero.mean_alpha),
        "std_alpha_deg": d(zero.std_alpha),
        "expected_deg": d(zero.expected),
        "samples": zero.samples,
        "stand_duration_s": duration,
        "time_utc": _utc(),
        "method": "standing walker, delta = 0: inclinometer = alpha/2, thesis 3.5",
    }


def calibration_to_dict(cal: Calibration, extra: dict[str, Any] | None = None) -> dict[str, Any]:
    data: dict[str, Any] = {
        "format": FORMAT,
        "written_utc": _utc(),
        "encoders": dict(cal.encoder_record) if cal.encoder_record else None,
        "inclinometer": dict(cal.inclinometer_record) if cal.inclinometer_record else None,
    }
    if cal.encoder_zero_counts is not None and data["encoders"] is None:
        data["encoders"] = {"zero_counts": list(cal.encoder_zero_counts)}
    if data["inclinometer"] is None:
        data["inclinometer"] = {
            "offset_rad": cal.inclinometer_offset,
            "offset_deg": math.degrees(cal.inclinometer_offset),
            "method": "configured",
        }
    if extra:
        data.update(extra)
    return data


def save_calibration(path: str | Path, cal: Calibration, extra: dict[str, Any] | None = None) -> Path:
    """Write the calibration YAML (atomically: a temporary file renamed over the target)."""
    p = Path(path)
    if p.parent and not p.parent.exists():
        p.parent.mkdir(parents=True, exist_ok=True)
    tmp = p.with_name(p.name + ".tmp")
    tmp.write_text(yaml.safe_dump(calibration_to_dict(cal, extra), sort_keys=False))
    tmp.replace(p)
    return p


def load_calibration(path: str | Path) -> dict[str, Any]:
    """The mapping of a calibration file; CalibrationError if it is not one."""
    p = Path(path)
    try:
        data = yaml.safe_load(p.read_text())
    except (OSError, yaml.YAMLError) as exc:
        raise CalibrationError(f"cannot read calibration file {p}: {exc}") from exc
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise CalibrationError(f"{p} is not a {FORMAT} file")
    return data


def inclinometer_offset_from(data: dict[str, Any]) -> float | None:
    """The inclinometer offset (rad) stored in a calibration mapping, if any."""
    incl = data.get("inclinometer") or {}
    value = incl.get("offset_rad")
    if isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value):
        return float(value)
    return None


def as_dict(obj: Any) -> dict[str, Any]:
    return asdict(obj)
