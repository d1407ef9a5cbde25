"""Channel health of the running DAQ, as diagnostic items (no ROS; the node turns them into /diagnostics).

Fed with every converted chunk (:meth:`Health.update`), it keeps the channel monitors of
:mod:`walker_daq.rig.monitors` and the rates achieved, and reports one :class:`DiagItem` per sensor.
The board's own state (open, running, faults) is reported by :mod:`walker_daq.rig.acquisition`.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from .config import DaqConfig
from .converter import Samples
from .monitors import EncoderStaleMonitor, RailMonitor, RateMonitor, StepNoiseMonitor, ThresholdPeakCounter
from .pwm import PwmDecoder

OK, WARN, ERROR, STALE = 0, 1, 2, 3  # diagnostic_msgs/DiagnosticStatus levels
LEGS = ("leg1", "leg2")
AXES = ("x", "y", "z")


@dataclass
class DiagItem:
    name: str
    level: int
    message: str
    values: list[tuple[str, str]] = field(default_factory=list)


def commensurability(period_samples: float) -> float:
    """Distance (0 .. 0.5 samples) of the PWM period from a whole number of samples: near 0 the edges all
    quantise alike and the decode window's errors stop averaging out."""
    frac = period_samples - math.floor(period_samples)
    return min(frac, 1.0 - frac)


class Health:
    def __init__(self, config: DaqConfig):
        self.config = config
        b, d = config.board, config.diagnostics
        self.encoders = EncoderStaleMonitor(
            int(round(d.stale_encoder_window * b.publish_rate)), d.stale_encoder_min_counts
        )
        lo, hi = config.accelerometer.input_range
        self.rails = RailMonitor(lo, hi, d.rail_margin, int(round(d.rail_hold * b.sample_rate)), 3)
        self.heel = ThresholdPeakCounter(d.heel_strike_threshold, int(round(d.heel_strike_refractory * b.publish_rate)))
        self.noise = StepNoiseMonitor(d.inclinometer_usable_noise)
        self.board_rate = RateMonitor()
        self.publish_rate = RateMonitor()
        self.pwm_stale_samples = d.pwm_stale_periods * config.pwm_period_samples()
        self.pwm_period = math.nan  # board samples, the decoder's mean period (copied by the reader thread)
        self.pwm_stuck = False
        self.pwm_level = 0
        self.last_angles = np.full(2, np.nan)
        self.last_counts = np.zeros(2, dtype=np.int64)
        self.last_incl = math.nan
        self.heel_strikes = 0
        self.task = 0
        self.strikes: deque[tuple[int, int]] = deque(maxlen=1000)  # (task, published-sample index) of recent strikes

    def reset_task(self) -> None:
        """A new reader task: sample indices start again (the stale-line and step state restart)."""
        self.encoders.reset()
        self.rails.reset()
        self.heel.reset()
        self.noise.reset()
        self.pwm_stuck = False
        self.task += 1

    def update(self, samples: Samples, board_volts: np.ndarray, decoder: PwmDecoder) -> list[int]:
        """One converted chunk (the reader thread); returns the heel strikes found (published-sample indices in
        the task). The publish rate is counted where the samples are published."""
        n = len(samples)
        self.board_rate.add(board_volts.shape[0])
        self.encoders.update(samples.counts)
        self.rails.update(board_volts)
        # the diagnostics run in another thread than the reader: they read copies, never the decoder itself
        self.pwm_period = decoder.mean_period()
        self.pwm_stuck = (
            decoder.samples >= self.pwm_stale_samples and decoder.samples_since_edge() >= self.pwm_stale_samples
        )
        self.pwm_level = int(decoder.level or 0)
        d = self.config.board.decimation
        for end, angle in zip(samples.period_ends, samples.period_angles):
            self.noise.add(int(end) // d, float(angle))
        mag = np.linalg.norm(samples.accel, axis=1)
        strikes = self.heel.update(mag, samples.first_block)
        for s in strikes:
            self.noise.strike(s)
            self.strikes.append((self.task, s))
        self.heel_strikes += len(strikes)
        if n:
            self.last_angles = samples.angles[-1].copy()
            self.last_counts = samples.counts[-1].copy()
            self.last_incl = float(samples.incl[-1])
        return strikes

    # --- report ---------------------------------------------------------------------------------
    def items(self, referenced: bool, zero_counts: tuple[int, int] | None) -> list[DiagItem]:
        cfg = self.config
        deg = math.degrees
        out = []
        # encoders
        stuck = [LEGS[i] for i in range(2) if self.encoders.stuck[i]]
        values = [
            ("referenced", str(referenced)),
            ("zero_counts", str(list(zero_counts) if zero_counts else None)),
            ("counts", str(self.last_counts.tolist())),
            ("angles_deg", str([round(deg(a), 3) if math.isfinite(a) else None for a in self.last_angles])),
            ("stuck", ", ".join(stuck) or "none"),
        ]
        if stuck:
            other = LEGS[1 - LEGS.index(stuck[0])] if len(stuck) == 1 else "the other"
            msg = (
                f"encoder {', '.join(stuck)} stuck: no count change in {cfg.diagnostics.stale_encoder_window:g} s "
                f"while {other} moved"
            )
            out.append(DiagItem("walker_daq: encoders", ERROR, msg, values))
        elif not referenced:
            out.append(
                DiagItem(
                    "walker_daq: encoders",
                    ERROR,
                    "encoders not referenced: lock the feet together and "
                    "call walker/calibrate_encoders (nothing is published until then)",
                    values,
                )
            )
        else:
            out.append(DiagItem("walker_daq: encoders", OK, "ok", values))
        # accelerometer
        railed = [AXES[i] for i in range(3) if self.rails.stuck[i]]
        values = [(f"{AXES[i]}_volts", f"{self.rails.level[i]:.4f}") for i in range(3)]
        values.append(("at_rail", ", ".join(railed) or "none"))
        values.append(("heel_strikes", str(self.heel_strikes)))
        if railed:
            lo, hi = cfg.accelerometer.input_range
            out.append(
                DiagItem(
                    "walker_daq: accelerometer",
                    ERROR,
                    f"accelerometer axis {', '.join(railed)} stuck at a rail of [{lo:g}, {hi:g}] V",
                    values,
                )
            )
        else:
            out.append(DiagItem("walker_daq: accelerometer", OK, "ok", values))
        # inclinometer
        period = self.pwm_period / cfg.board.sample_rate
        comm = commensurability(cfg.pwm_period_samples())
        values = [
            ("pwm_period_s", f"{period:.6f}"),
            ("pwm_period_nominal_s", f"{cfg.inclinometer.pwm_period:.6f}"),
            ("pwm_period_samples_nominal", f"{cfg.pwm_period_samples():.3f}"),
            ("decode_window_s", f"{cfg.inclinometer.decode_window:g}"),
            ("decode_resolution_deg", f"{deg(cfg.decode_resolution()):.4f}"),
            ("angle_deg", f"{deg(self.last_incl):.3f}" if math.isfinite(self.last_incl) else "nan"),
            ("noise_last_step_deg", f"{deg(self.noise.last):.3f}"),
            ("noise_mean_deg", f"{deg(self.noise.mean):.3f}"),
            ("noise_steps", str(len(self.noise.noise))),
            ("line_stuck", str(self.pwm_stuck)),
        ]
        if self.pwm_stuck:
            out.append(
                DiagItem(
                    "walker_daq: inclinometer",
                    ERROR,
                    f"inclinometer PWM line stuck {'high' if self.pwm_level else 'low'}: no edge for "
                    f"{cfg.diagnostics.pwm_stale_periods:g} periods (published angle is NaN)",
                    values,
                )
            )
        elif math.isfinite(period) and abs(period / cfg.inclinometer.pwm_period - 1.0) > 0.02:
            out.append(
                DiagItem(
                    "walker_daq: inclinometer",
                    WARN,
                    f"PWM period {period * 1e3:.3f} ms differs from the configured "
                    f"{cfg.inclinometer.pwm_period * 1e3:.3f} ms by more than 2 %",
                    values,
                )
            )
        elif not self.noise.usable_now:
            out.append(
                DiagItem(
                    "walker_daq: inclinometer",
                    WARN,
                    f"inclinometer noise {deg(self.noise.last):.2f} deg over the last step (> "
                    f"{deg(cfg.diagnostics.inclinometer_usable_noise):g} deg): unusable under heel-strike "
                    "vibration",
                    values,
                )
            )
        elif comm < 0.1:
            out.append(
                DiagItem(
                    "walker_daq: inclinometer",
                    WARN,
                    f"PWM period is {cfg.pwm_period_samples():.3f} board samples, nearly a whole number: "
                    "the decoder's quantisation errors do not average out (change board.sample_rate_hz)",
                    values,
                )
            )
        else:
            out.append(DiagItem("walker_daq: inclinometer", OK, "ok", values))
        return out
