"""Loading a trial bag for post-processing (thesis 3.6 steps 1-2): sensor arrays, metadata, geometry, and the
inclinometer calibration to the ramp normal (3.5); :func:`write_trial_bag` writes simulated sensor arrays as one.

Times are seconds since the first sensor sample, from ``header.stamp`` (the acquisition time; the bag
timestamp when a header stamp is zero). Every problem is a :class:`TrialError` naming the trial and what is
missing, so a batch can report it and go on.
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from walker_daq.bags.labels import clip
from walker_daq.bags.metadata import METADATA_TOPIC, TrialMetadata
from walker_daq.bags.reader import BagError, BagReader, open_bag
from walker_daq.bags.typestore import walker_typestore
from walker_daq.bags.writer import BagWriter, default_qos
from walker_ros import contract
from walker_sim.gait import lead_trail_angles
from walker_sim.params import ParameterError, WalkerParams, params_from_mapping, validate

from ..gait import WalkerGeometry, inner_leg_angle
from .errors import PostprocessError

ENCODERS, ACCELEROMETER, INCLINOMETER = (t.bag_name for t in contract.SENSOR_TOPICS)  # as stored in a bag
REQUIRED_TOPICS = {ENCODERS: "sensor_msgs/msg/JointState", ACCELEROMETER: "sensor_msgs/msg/Imu"}
OPTIONAL_TOPICS = {INCLINOMETER: "walker_msgs/msg/Inclination"}
MIN_SAMPLES = 100
EPOCH_S = 1_700_000_000  # start of a written trial bag, s since the epoch (any fixed value)


class TrialError(PostprocessError):
    """A trial that cannot be processed; the message names the trial and the problem."""

    def __init__(self, trial: str, problem: str, path: Path | str | None = None, damage: Sequence[str] = ()) -> None:
        where = f" ({path})" if path is not None and Path(path).name != trial else ""
        super().__init__(f"trial {trial}{where}: {problem}")
        self.trial = trial
        self.problem = problem
        self.path = path
        self.damage = list(damage)  # the bag's lost spans (BagReader.described_losses): they may be why


@dataclass
class InclinometerCalibration:
    offset: float  # rad, subtracted from the raw reading
    window: tuple[float, float]  # s, the still standing section used (nan, nan: none found)
    note: str = ""


@dataclass
class TrialData:
    name: str  # trial label, else the bag's directory name
    path: Path
    metadata: TrialMetadata
    params: WalkerParams
    geometry: WalkerGeometry
    start_ns: int  # epoch ns of t = 0
    encoder_times: np.ndarray  # s
    encoder_positions: np.ndarray  # (n, 2) rad, legs 1 and 2 from the encoders' zero (feet together)
    accel_times: np.ndarray  # s
    accel_xyz: np.ndarray  # (n, 3) m/s^2, specific force
    incl_times: np.ndarray  # s (empty when the bag has no inclinometer)
    incl_raw: np.ndarray  # rad, as recorded
    calibration: InclinometerCalibration | None = None
    warnings: list[str] = field(default_factory=list)
    damage: list[str] = field(default_factory=list)  # the bag's damaged spans that were skipped (messages lost)

    @property
    def alpha(self) -> np.ndarray:
        """Inner-leg angle alpha = leg 1 - leg 2, rad, at encoder_times."""
        return inner_leg_angle(self.encoder_positions)

    @property
    def inclination(self) -> np.ndarray:
        """Inclinometer calibrated to the ramp normal (leg 1's angle from it), rad."""
        off = self.calibration.offset if self.calibration else 0.0
        return self.incl_raw - off

    @property
    def duration(self) -> float:
        return float(self.encoder_times[-1]) if self.encoder_times.size else 0.0


def trial_params(meta: TrialMetadata, name: str) -> WalkerParams:
    """The walker parameters of a trial from its metadata; TrialError when missing or inconsistent."""
    if not meta.walker_params:
        raise TrialError(
            name,
            "trial metadata has no walker_params (the walker geometry and mass properties: "
            "record with a parameter set, or `walker-bag import --params`)",
        )
    try:
        params = params_from_mapping(dict(meta.walker_params), meta.params_name or "trial")
        validate(params)
    except (ParameterError, TypeError, ValueError) as exc:
        raise TrialError(name, f"trial metadata walker_params are invalid: {exc}") from None
    if meta.ramp_angle is not None and not math.isclose(float(meta.ramp_angle), params.ramp_angle, abs_tol=1e-9):
        raise TrialError(
            name,
            f"trial metadata inconsistent: ramp_angle {meta.ramp_angle!r} rad but walker_params "
            f"ramp_angle {params.ramp_angle!r} rad",
        )
    if not 0.0 < params.com_distance < params.leg_length:
        raise TrialError(
            name,
            f"trial metadata inconsistent: centre of mass b = {params.com_distance} m is not "
            f"inside the leg (0, l = {params.leg_length} m)",
        )
    return params


def load_trial(path: Path | str, progress: Callable[[str], None] | None = None) -> TrialData:
    """Read a trial bag: the contract's sensor topics and the trial metadata (thesis 3.6 step 1).

    TrialError (naming the trial and the bag) when a topic, the metadata or the data are missing or wrong."""
    try:
        return _load_trial(Path(path), progress)
    except TrialError as exc:
        if exc.path is not None:
            raise
        raise TrialError(exc.trial, exc.problem, path, exc.damage) from None


@contextlib.contextmanager
def _noting_damage(bag: BagReader) -> Iterator[BagReader]:
    """``with bag``, and a TrialError raised inside carries the bag's lost spans."""
    with bag:
        try:
            yield bag
        except TrialError as exc:
            exc.damage = exc.damage or bag.described_losses()
            raise


def _load_trial(path: Path, progress: Callable[[str], None] | None) -> TrialData:
    name = path.name
    try:
        bag = open_bag(path)
    except BagError as exc:
        raise TrialError(name, f"cannot read the bag: {exc.problem}") from None
    with _noting_damage(bag):
        meta = bag.trial_metadata()
        if meta is None:
            raise TrialError(
                name,
                "no trial metadata (neither a walker/trial_metadata message nor metadata.yaml "
                "custom_data['walker_trial'])",
            )
        name = clip(meta.trial_label) or name  # a label in logs and messages: <= 200 characters
        missing = [
            f"{t.lstrip('/')} ({typ})"
            for t, typ in REQUIRED_TOPICS.items()
            if t not in bag.topics or not bag.topics[t].count
        ]
        if missing:
            raise TrialError(
                name,
                f"missing topic(s) {', '.join(missing)}; the bag has "
                f"{', '.join(sorted(t.lstrip('/') for t in bag.topics)) or 'no topics'}",
            )
        for t, typ in {**REQUIRED_TOPICS, **OPTIONAL_TOPICS}.items():
            if t in bag.topics and bag.topics[t].msgtype != typ:
                raise TrialError(name, f"topic {t.lstrip('/')} has type {bag.topics[t].msgtype}, expected {typ}")
        params = trial_params(meta, name)
        topics = [t for t in (ENCODERS, ACCELEROMETER, INCLINOMETER) if t in bag.topics]
        total = sum(bag.topics[t].count for t in topics)
        if progress:
            progress(f"{name}: reading {total:,} messages from {path}")
        if meta.trial_label and params.label and meta.trial_label != params.label:
            warnings_meta = [
                f"trial {name}: label {clip(meta.trial_label)!r} but walker_params are those of "
                f"{params.label!r} ({params.name})"
            ]
        else:
            warnings_meta = []
        _, missing_start = bag.recording_losses()  # the recorder joined after the trial had started
        for topic, span in sorted(missing_start.items()):
            warnings_meta.append(
                f"trial {name}: {topic}: the first {(span['to_ns'] - span['from_ns']) * 1e-9:.3f} s "
                f"of the trial ({span['count']} samples) are missing: "
                f"{span.get('cause', 'not recorded')}"
            )
        enc_t, enc_p, acc_t, acc_v, inc_t, inc_v = [], [], [], [], [], []
        report_every = max(500_000, total // 10)
        for k, (m, msg) in enumerate(bag.decoded(topics)):
            if progress and k and k % report_every == 0:
                progress(f"{name}: {100 * k / total:.0f} % read")
            stamp = msg.header.stamp
            ns = stamp.sec * 1_000_000_000 + stamp.nanosec or m.timestamp  # bag time when unstamped
            if m.topic == ENCODERS:
                pos = msg.position
                if len(pos) < 2:
                    continue
                enc_t.append(ns)
                enc_p.append((pos[0], pos[1]))
            elif m.topic == ACCELEROMETER:
                a = msg.linear_acceleration
                acc_t.append(ns)
                acc_v.append((a.x, a.y, a.z))
            else:
                inc_t.append(ns)
                inc_v.append(msg.angle)
        warnings = list(bag.warnings) + warnings_meta
        damage = bag.described_losses()  # now, and what a repair left out before
    if len(enc_t) < MIN_SAMPLES or len(acc_t) < MIN_SAMPLES:
        raise TrialError(
            name,
            f"too little data: {len(enc_t)} encoder and {len(acc_t)} accelerometer samples "
            f"with two leg angles / three axes (need >= {MIN_SAMPLES})",
            damage=damage,
        )
    start_ns = min(enc_t[0], acc_t[0])

    def seconds(v: list[int]) -> np.ndarray:
        return (np.asarray(v, dtype=np.int64) - start_ns) * 1e-9

    enc_times, acc_times = seconds(enc_t), seconds(acc_t)
    for label, times in (("encoders", enc_times), ("accelerometer", acc_times)):
        if np.any(np.diff(times) <= 0):
            order_problem = int(np.argmax(np.diff(times) <= 0))
            raise TrialError(name, f"walker/{label}: sample times do not increase at sample {order_problem + 1}")
    trial = TrialData(
        name,
        path,
        meta,
        params,
        WalkerGeometry.from_params(params),
        start_ns,
        enc_times,
        np.asarray(enc_p, dtype=np.float64),
        acc_times,
        np.asarray(acc_v, dtype=np.float64),
        seconds(inc_t),
        np.asarray(inc_v, dtype=np.float64),
        warnings=warnings,
        damage=damage,
    )
    if not inc_t:
        trial.warnings.append(f"trial {name}: no walker/inclinometer data: inclinometer not calibrated")
    else:
        trial.calibration = calibrate_inclinometer(trial)
        if trial.calibration.note:
            trial.warnings.append(f"trial {name}: {trial.calibration.note}")
    return trial


def still_windows(
    times: np.ndarray, alpha: np.ndarray, min_duration: float = 1.0, max_alpha_std: float = math.radians(0.1)
) -> list[tuple[float, float]]:
    """Sections (s) of at least ``min_duration`` where alpha stays within a few encoder counts (walker still)."""
    if times.size < 3:
        return []
    dt = float(np.median(np.diff(times)))
    n = max(3, int(round(0.25 / dt)))  # 0.25 s blocks
    blocks = times.size // n
    if blocks == 0:
        return []
    a = alpha[: blocks * n].reshape(blocks, n)
    still = a.std(axis=1) < max_alpha_std
    out, k = [], 0
    while k < blocks:
        if still[k]:
            j = k
            while j + 1 < blocks and still[j + 1] and abs(a[j + 1].mean() - a[k].mean()) < 4 * max_alpha_std:
                j += 1
            t0, t1 = float(times[k * n]), float(times[(j + 1) * n - 1])
            if t1 - t0 >= min_duration:
                out.append((t0, t1))
            k = j + 1
        else:
            k += 1
    return out


def calibrate_inclinometer(trial: TrialData) -> InclinometerCalibration:
    """Offset of the inclinometer from the ramp normal (3.5): in the first still section of the trial (the
    walker standing on both feet, placed at the start as the procedure says), leg 1's true angle follows from
    alpha by (3.1)/(3.2) (alpha/2 with delta = 0); the offset is the median of reading minus that angle."""
    windows = still_windows(trial.encoder_times, trial.alpha)
    if not windows:
        return InclinometerCalibration(
            0.0, (math.nan, math.nan), "no still standing section (>= 1 s): inclinometer left uncalibrated"
        )
    t0, t1 = windows[0]
    enc = (trial.encoder_times >= t0) & (trial.encoder_times <= t1)
    alpha = float(np.median(trial.alpha[enc]))
    g = trial.geometry
    lead, trail = lead_trail_angles(abs(alpha), g.leg_length, g.foot_radius, g.foot_offset)
    leg1 = lead if alpha >= 0 else trail
    # finite readings only: the DAQ publishes NaN where the PWM line cannot be decoded (the first decode
    # window after a task start, a stuck line), and one NaN would make the median, the offset, NaN
    inc = (trial.incl_times >= t0) & (trial.incl_times <= t1) & np.isfinite(trial.incl_raw)
    if not inc.any():
        return InclinometerCalibration(0.0, (t0, t1), "no inclinometer samples in the standing section")
    return InclinometerCalibration(float(np.median(trial.incl_raw[inc]) - leg1), (t0, t1))


def write_trial_bag(
    path: Path | str,
    times: np.ndarray,
    encoder_angles: np.ndarray,
    specific_force: np.ndarray,
    inclination: np.ndarray,
    metadata: TrialMetadata | None,
    topics: Sequence[str] = (ENCODERS, ACCELEROMETER, INCLINOMETER),
) -> Path:
    """Write sensor arrays (times in s from the bag start at :data:`EPOCH_S`, SI units) as a trial bag with the
    contract's topics and ``metadata`` (none when None): what :func:`load_trial` reads. For simulated trials
    (the measured-stability study's disturbed trials, the test data of :mod:`walker_analysis.testing`)."""
    store = walker_typestore()
    T = store.types
    Time, Header = T["builtin_interfaces/msg/Time"], T["std_msgs/msg/Header"]
    Vec3, Quat = T["geometry_msgs/msg/Vector3"], T["geometry_msgs/msg/Quaternion"]
    JointState, Imu, Incl = T["sensor_msgs/msg/JointState"], T["sensor_msgs/msg/Imu"], T["walker_msgs/msg/Inclination"]
    custom = {"walker_trial": metadata.to_json()} if metadata is not None else {}
    writer = BagWriter(path, typestore=store, custom_data=custom)
    stamps = EPOCH_S * 1_000_000_000 + np.round(np.asarray(times) * 1e9).astype(np.int64)
    empty, not_measured, zeros9 = np.zeros(0), np.array([-1.0] + [0.0] * 8), np.zeros(9)
    try:
        if metadata is not None:
            latched = default_qos(transient_local=True, depth=1)
            writer.add_topic("/" + METADATA_TOPIC, "std_msgs/msg/String", qos=latched)
            writer.write(
                "/" + METADATA_TOPIC,
                int(stamps[0]),
                bytes(store.serialize_cdr(T["std_msgs/msg/String"](data=metadata.to_json()), "std_msgs/msg/String")),
            )
        types = {
            ENCODERS: "sensor_msgs/msg/JointState",
            ACCELEROMETER: "sensor_msgs/msg/Imu",
            INCLINOMETER: "walker_msgs/msg/Inclination",
        }
        for topic in topics:
            writer.add_topic(topic, types[topic], qos=default_qos())
        for i, st in enumerate(stamps.tolist()):
            stamp = Time(sec=st // 1_000_000_000, nanosec=st % 1_000_000_000)
            if ENCODERS in topics:
                msg = JointState(
                    header=Header(stamp=stamp, frame_id="hip"),
                    name=["leg1", "leg2"],
                    position=encoder_angles[i],
                    velocity=empty,
                    effort=empty,
                )
                writer.write(ENCODERS, st, bytes(store.serialize_cdr(msg, types[ENCODERS])))
            if ACCELEROMETER in topics:
                f = specific_force[i]
                msg = Imu(
                    header=Header(stamp=stamp, frame_id="accelerometer"),
                    orientation=Quat(x=0.0, y=0.0, z=0.0, w=1.0),
                    orientation_covariance=not_measured,
                    angular_velocity=Vec3(x=0.0, y=0.0, z=0.0),
                    angular_velocity_covariance=not_measured,
                    linear_acceleration=Vec3(x=float(f[0]), y=float(f[1]), z=float(f[2])),
                    linear_acceleration_covariance=zeros9,
                )
                writer.write(ACCELEROMETER, st, bytes(store.serialize_cdr(msg, types[ACCELEROMETER])))
            if INCLINOMETER in topics:
                msg = Incl(
                    header=Header(stamp=stamp, frame_id="inclinometer"), angle=float(inclination[i]), angle_variance=0.0
                )
                writer.write(INCLINOMETER, st, bytes(store.serialize_cdr(msg, types[INCLINOMETER])))
        writer.close()
    except BaseException:
        writer.abort()
        raise
    return Path(path)
