"""A trial recorded through the emulated rig: simulator -> emulated Q8 -> DAQ engine -> bag (test data).

Unlike :mod:`.synthetic` (the sensor model sampled straight into a bag), this goes the real rig's path, all
in-process, without DDS and on a virtual clock (deterministic, faster than real time):

* :class:`walker_daq.rig.emulated_rig.EmulatedRig` is the world: the walker model phase by phase (``locked``,
  ``stand``, ``walk``: each walk phase a fresh simulated run from the parameter set's initial state), the
  sensors as wired to the board (7200-count encoders, accelerometer volts with noise through the 14-bit ADC,
  the X3M's PWM line with its 1.5 deg mounting offset), at the board's 40 kHz;
* :class:`walker_daq.rig.acquisition.DaqEngine` is the DAQ node's acquisition: it zeroes the encoders at the
  first open (the scenario starts with the feet locked together), reads the task and converts counts to rad,
  volt block means to m/s^2 and the PWM decode window to rad, published at 1 kHz;
* :class:`_BagRecorder` (the engine's Listener) builds exactly the messages ``walker_daq.nodes.daq_node`` publishes
  and writes them as a recorder does (bag time = header stamp), with the trial metadata of a rig recording:
  ``source: rig``, label, walker parameters, the DAQ's calibration mapping, the recorder; no simulation
  block and no ground-truth topic. ``walker/events`` carries the engine's trial events.

The ground truth (:class:`RigTrialTruth`) comes from the rig itself: its phases, the heel strikes and the
steps of each walk phase's simulator, and the offset the inclinometer calibration must find. All its times
are trial seconds as the post-processing counts them (from the first published sample).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from walker_daq.bags.metadata import METADATA_TOPIC, TrialMetadata, software_info
from walker_daq.bags.typestore import walker_typestore
from walker_daq.bags.writer import BagWriter, default_qos
from walker_daq.rig.acquisition import DaqEngine
from walker_daq.rig.calibration import Calibration, calibration_to_dict
from walker_daq.rig.clocks import VirtualClock
from walker_daq.rig.config import DaqConfig, load_config
from walker_daq.rig.converter import Samples
from walker_daq.rig.emulated_hil import make_api
from walker_daq.rig.emulated_rig import EmulatedRig, EmulatorSettings
from walker_daq.rig.scenario import parse_scenario
from walker_ros import contract
from walker_sim.gait import StepRecord
from walker_sim.params import WalkerParams

ENCODERS, ACCELEROMETER, INCLINOMETER = (t.bag_name for t in contract.SENSOR_TOPICS)  # as stored in a bag
EVENTS = contract.EVENTS.bag_name
EPOCH_NS = 1_700_000_000 * 1_000_000_000  # rig time 0 as a wall-clock stamp (any fixed value)

# Placed with the feet locked (the encoders' zero), standing (the inclinometer calibration), a good run, put
# back standing, a bad push (1.3 s: about two steps, too few to use), standing, a good run: 28.3 s.
DEFAULT_SCENARIO = "locked:1,stand:4,walk:9,stand:2,walk:1.3,stand:2,walk:9"


@dataclass(frozen=True)
class PhaseSpan:
    kind: str  # locked | stand | walk
    start: float  # s, trial time
    end: float  # s, trial time (clipped to the recording)
    index: int  # position in the scenario


@dataclass
class WalkTruth:
    """One walk phase: what its simulator did."""

    span: PhaseSpan
    steps: list[StepRecord]  # complete steps, heel_strike_time in trial s, ending inside the span
    fell: bool  # the walker fell (or stopped) before the phase ended


@dataclass
class RigTrialTruth:
    path: Path
    params: WalkerParams
    scenario: str
    phases: list[PhaseSpan]
    walks: list[WalkTruth]
    heel_strike_times: np.ndarray  # s, trial time, every heel strike of the rig's simulators
    heel_strike_legs: np.ndarray  # 0 / 1
    inclinometer_mount_offset: float  # rad, X3M axis vs leg 1 (EmulatorSettings.x3m_mount_offset)
    inclinometer_offset: float  # rad, recorded reading minus leg 1's angle from the ramp normal
    time_origin: float  # s, rig time of trial time 0 (the first published sample)
    duration: float  # s, trial time of the last published sample
    samples: int  # published samples (per sensor topic)
    events: list[tuple[str, str, float]] = field(default_factory=list)  # (name, detail, trial s)

    @property
    def truth_steps(self) -> list[StepRecord]:
        return [s for w in self.walks for s in w.steps]


class _BagRecorder:
    """The engine's Listener: the DAQ node's messages, written to a bag with the recorder's conventions."""

    def __init__(
        self, writer: BagWriter, config: DaqConfig, end_time: float, meta: TrialMetadata, calibration: Calibration
    ):
        self.writer = writer
        self.end_time = end_time  # rig s: nothing after this is recorded; the engine stops there
        self.meta = meta
        self.calibration = calibration
        self.engine: DaqEngine | None = None
        self.samples = 0
        self.first_stamp: float | None = None
        self.events: list[tuple[str, str, float]] = []
        store = writer.typestore
        self.store = store
        T = store.types
        self.T = T
        ac, ic = config.accelerometer, config.inclinometer
        self.accel_var = ac.noise_std**2  # as daq_node: the Imu covariance is diag(noise^2)
        self.incl_var = ic.noise_std**2
        self.empty = np.zeros(0)
        self.not_measured = np.array([-1.0] + [0.0] * 8)  # REP 145: orientation, rates not measured
        self.accel_cov = np.array([self.accel_var, 0, 0, 0, self.accel_var, 0, 0, 0, self.accel_var], float)
        sensor_qos = default_qos()  # RELIABLE, KEEP_LAST 1000, as the node publishes
        writer.add_topic(ENCODERS, "sensor_msgs/msg/JointState", qos=sensor_qos)
        writer.add_topic(ACCELEROMETER, "sensor_msgs/msg/Imu", qos=sensor_qos)
        writer.add_topic(INCLINOMETER, "walker_msgs/msg/Inclination", qos=sensor_qos)
        writer.add_topic(EVENTS, "walker_msgs/msg/TrialEvent", qos=default_qos(transient_local=True, depth=100))
        writer.add_topic("/" + METADATA_TOPIC, "std_msgs/msg/String", qos=default_qos(transient_local=True, depth=1))
        self._meta_written = False

    @staticmethod
    def _ns(t: float) -> int:
        return EPOCH_NS + int(round(t * 1e9))

    def _stamp(self, ns: int):
        return self.T["builtin_interfaces/msg/Time"](sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)

    def _header(self, ns: int, frame: str):
        return self.T["std_msgs/msg/Header"](stamp=self._stamp(ns), frame_id=frame)

    def _write(self, topic: str, ns: int, msg, msgtype: str) -> None:
        self.writer.write(topic, ns, bytes(self.store.serialize_cdr(msg, msgtype)))

    def _write_metadata(self, ns: int) -> None:
        # the calibration as the DAQ node stores it (its calibration file), known once the board is open
        self.meta.calibration = calibration_to_dict(self.calibration)
        text = self.meta.to_json()
        self._write("/" + METADATA_TOPIC, ns, self.T["std_msgs/msg/String"](data=text), "std_msgs/msg/String")
        self.writer.set_custom_data("walker_trial", text)
        self._meta_written = True

    # --- Listener -----------------------------------------------------------------------------
    def on_samples(self, samples: Samples, base: float, mask: np.ndarray) -> None:
        T = self.T
        # integer ns as daq_node: the base to the float's precision, the offsets exact
        base_ns = int(round(base * 1e9))
        idx = np.nonzero(mask)[0]
        for i in idx.tolist():
            t = base + float(samples.offsets[i])
            if t > self.end_time + 1e-9:
                if self.engine is not None:
                    self.engine.stop()
                return
            ns = EPOCH_NS + base_ns + int(round(float(samples.offsets[i]) * 1e9))
            if not self._meta_written:
                self._write_metadata(ns)
            if self.first_stamp is None:
                self.first_stamp = t
            a = samples.accel[i]
            angle = float(samples.incl[i])
            self._write(
                ENCODERS,
                ns,
                T["sensor_msgs/msg/JointState"](
                    header=self._header(ns, "hip"),
                    name=["leg1", "leg2"],
                    position=np.asarray(samples.angles[i], dtype=np.float64),
                    velocity=self.empty,
                    effort=self.empty,
                ),
                "sensor_msgs/msg/JointState",
            )
            V3 = T["geometry_msgs/msg/Vector3"]
            self._write(
                ACCELEROMETER,
                ns,
                T["sensor_msgs/msg/Imu"](
                    header=self._header(ns, "accelerometer"),
                    orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
                    orientation_covariance=self.not_measured,
                    angular_velocity=V3(x=0.0, y=0.0, z=0.0),
                    angular_velocity_covariance=self.not_measured,
                    linear_acceleration=V3(x=float(a[0]), y=float(a[1]), z=float(a[2])),
                    linear_acceleration_covariance=self.accel_cov,
                ),
                "sensor_msgs/msg/Imu",
            )
            # NaN with infinite variance where the PWM line cannot be decoded (the first decode window)
            self._write(
                INCLINOMETER,
                ns,
                T["walker_msgs/msg/Inclination"](
                    header=self._header(ns, "inclinometer"),
                    angle=angle,
                    angle_variance=self.incl_var if math.isfinite(angle) else math.inf,
                ),
                "walker_msgs/msg/Inclination",
            )
            self.samples += 1
        if idx.size and base + float(samples.offsets[idx[-1]]) >= self.end_time - 1e-9 and self.engine is not None:
            self.engine.stop()

    def on_event(self, name: str, detail: str, stamp: float) -> None:
        self.events.append((name, detail, stamp))
        ns = self._ns(stamp)
        step = int(self.engine.heel_strikes) if self.engine is not None else 0
        self._write(
            EVENTS,
            ns,
            self.T["walker_msgs/msg/TrialEvent"](
                header=self._header(ns, "ramp"), event=name, detail=detail, step_index=step
            ),
            "walker_msgs/msg/TrialEvent",
        )

    def on_fault(self) -> None:
        pass


def _phase_spans(scenario: str, end: float) -> list[tuple[str, float, float, int]]:
    """(kind, start, end, index) in rig time, clipped to ``end``."""
    spans, t = [], 0.0
    for k, ph in enumerate(parse_scenario(scenario)):
        if t >= end:
            break
        spans.append((ph.kind, t, min(t + ph.duration, end), k))
        t += ph.duration
    return spans


def write_rig_trial(
    path: Path | str,
    scenario: str = DEFAULT_SCENARIO,
    params: str = "trial_L4",
    seed: int = 0,
    duration: float | None = None,
    *,
    label: str | None = None,
    config: DaqConfig | None = None,
    x3m_mount_offset: float = math.radians(1.5),
    initial_state: tuple[float, ...] | None = None,
    initial_support: tuple[int, bool] | None = None,
) -> RigTrialTruth:
    """Record ``scenario`` through the emulated rig and the DAQ engine into the bag ``path`` (must not exist).

    ``duration``: rig seconds to record (default: the scenario's total; required when its last phase has no
    duration). ``params``: walker_sim parameter set of the walker (also written to the metadata);
    ``initial_state``/``initial_support``: where its walks start (default: where the simulator starts the
    parameter set, on its own gait: walker_sim.gait_start.trial_start).
    """
    cfg = config or load_config()
    phases = parse_scenario(scenario)
    total = sum(p.duration for p in phases)
    end = float(duration) if duration is not None else total
    if not math.isfinite(end) or end <= 0:
        raise ValueError(f"scenario {scenario!r}: give a finite duration (the last phase lasts forever)")
    clock = VirtualClock()
    # record_truth off: the per-board-sample truth (40 kHz) is not needed; the heel strikes and steps come
    # from the rig's simulators, which keep them anyway
    rig = EmulatedRig(
        cfg,
        EmulatorSettings(
            scenario=scenario,
            params=params,
            seed=seed,
            record_truth=False,
            x3m_mount_offset=x3m_mount_offset,
            initial_state=initial_state,
            initial_support=initial_support,
        ),
        clock=clock,
    )
    p = rig.params
    meta = TrialMetadata(
        trial_label=label or p.label,
        source="rig",
        software=software_info(),
        operator_notes=f"recorded through the emulated Q8 (walker_daq.rig), scenario {scenario}",
    )
    meta.set_params(params)
    if label:
        meta.trial_label = label
    meta.recorder = {
        "node": "/walker_record",
        "timestamps": "header",
        "storage": "mcap",
        "topics": sorted([ENCODERS, ACCELEROMETER, INCLINOMETER, EVENTS, "/" + METADATA_TOPIC]),
    }
    # the DAQ starts with the configured inclinometer zero (not calibrated live): the post-processing does it
    calibration = Calibration(inclinometer_offset=cfg.inclinometer.zero_offset)
    writer = BagWriter(path, typestore=walker_typestore())
    try:
        rec = _BagRecorder(writer, cfg, end, meta, calibration)
        engine = DaqEngine(
            make_api(rig), cfg, calibration, rec, policy="stop", now=clock.now, sleep=clock.advance, source="emulated"
        )
        rec.engine = engine
        engine.run()  # in this thread: the virtual clock jumps; the recorder stops it at `end`
        if engine.exit_code or rec.first_stamp is None:
            raise RuntimeError(f"the emulated acquisition failed: {engine.message}; events {rec.events}")
        writer.close()
    except BaseException:
        writer.abort()
        raise
    t0 = rec.first_stamp
    last = t0 + (rec.samples - 1) / cfg.board.publish_rate
    spans = [PhaseSpan(kind, a - t0, b - t0, k) for kind, a, b, k in _phase_spans(scenario, end)]
    walks = []
    for span in spans:
        if span.kind != "walk":
            continue
        sim = rig.motion._sims[span.index]
        start = float(rig.motion.starts[span.index])
        steps = [replace(s, heel_strike_time=s.heel_strike_time + start - t0) for s in sim.steps]
        steps = [s for s in steps if s.heel_strike_time <= min(span.end, last - t0)]
        walks.append(WalkTruth(span, steps, sim.fell is not None))
    truth = rig.truth_arrays()
    hs_t = truth["heel_strike_time"] - t0
    keep = hs_t <= last - t0
    # what the calibration must find: the X3M reads leg 1's angle from the vertical (the ramp normal is
    # ramp_angle from it) plus its mounting offset, and the DAQ subtracted its configured zero offset
    # (inclinometer.sign +1, as configured: leg 1's angle and the X3M's increase together)
    offset = cfg.inclinometer.sign * (x3m_mount_offset - p.ramp_angle) - calibration.inclinometer_offset
    return RigTrialTruth(
        Path(path),
        p,
        scenario,
        spans,
        walks,
        hs_t[keep],
        truth["heel_strike_leg"][keep],
        x3m_mount_offset,
        float(offset),
        t0,
        last - t0,
        rec.samples,
        [(n, d, s - t0) for n, d, s in rec.events],
    )
