"""What the recorder does with a message once it has it, without ROS: :class:`RecordingSession`.

The recorder node (:mod:`walker_daq.nodes.recorder_node`) subscribes and hands every serialized message to
:meth:`RecordingSession.on_message`; the session

* stamps it: the message's own ``header.stamp`` for header-stamped topics, the recorder clock otherwise;
* puts receive-stamped topics into the data's time base: the first header stamp fixes the offset between
  the recorder clock and the data (non-zero only when they are over :data:`CLOCK_SKEW_LIMIT_NS` apart, e.g.
  a simulation with ``real_time:=false`` recorded without ``use_sim_time``); receive-stamped messages that
  come before it wait (at most :data:`PENDING_LIMIT_S`, then the recorder clock is the time base);
* counts what was lost: gaps in each publisher's sequence numbers (like rosbag2's recorder) or the
  middleware's message-lost events, whichever reports more;
* keeps per-topic spans (first, last bag timestamp, count) for ``metadata.yaml`` and warns once per topic
  when time goes back;
* keeps the trial metadata (:class:`~walker_daq.bags.metadata.TrialMetadata`) and adopts what the trial
  says about itself: the simulator's ``started`` event fields, the simulator's parameters, an upstream
  replay's metadata -- never over a field the operator set;
* writes the metadata to ``walker/trial_metadata`` and ``custom_data``, and stops cleanly on a storage
  error (disk full, ...), keeping what was written readable.

Everything that needs the ROS graph (subscriptions, discovery, QoS matching, the simulator's parameter
service, diagnostics) stays in the node. The session is thread-safe (one lock).
"""

from __future__ import annotations

import builtins
import datetime as _dt
import json
import logging
import math
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from walker_ros.contract import EVENTS, TRIAL_METADATA, QosSpec, bag_name, parse_event_detail

from .labels import slug
from .metadata import (
    CUSTOM_DATA_KEY,
    MISSING_START_KEY,
    TOPIC_STATS_KEY,
    TrialMetadata,
    now_iso,
    parse_calibration,
    parse_started_detail,
    software_info,
)
from .writer import BagWriteError, BagWriter

CLOCK_SKEW_LIMIT_NS = 600 * 10**9  # header stamps this far from the recorder clock: another time base
PENDING_LIMIT_S = 1.0  # s receive-stamped messages wait for a header stamp to fix the time base
TIME_BACK_WARN_NS = 10**9  # a topic whose stamps go back by more than this gets one warning

_METADATA_TOPIC = TRIAL_METADATA.bag_name
_OPERATOR_FIELDS = ("trial_label", "source", "operator_notes", "calibration")


def header_stamp_ns(data: bytes) -> int | None:
    """header.stamp (ns) read straight from the CDR bytes of a message whose first field is a Header."""
    if len(data) < 12:
        return None
    little = data[1] & 1
    order: Literal["little", "big"] = "little" if little else "big"
    sec = int.from_bytes(data[4:8], order, signed=True)
    nsec = int.from_bytes(data[8:12], order, signed=False)
    if nsec >= 1_000_000_000:
        return None
    return sec * 1_000_000_000 + nsec


@dataclass
class TopicStats:
    msgtype: str
    bag_name: str = ""
    count: int = 0
    bytes: int = 0
    errors: int = 0
    seq_lost: int = 0  # gaps in the publishers' sequence numbers
    event_lost: int = 0  # the middleware's message-lost events (the same losses, where it reports them)
    header_stamped: bool = False
    latched: bool = False
    missing_start: int = 0  # samples of the trial published before the recorder joined (see missing_start_spans)
    last_seq: dict[builtins.bytes, int] = field(default_factory=dict)  # (builtins: the field above is "bytes")

    @property
    def lost(self) -> int:
        return max(self.seq_lost, self.event_lost) + self.missing_start

    def count_message(self, data: builtins.bytes, info: Mapping[str, Any] | None) -> None:
        """Count one message; ``info``: rclpy's message info (publication sequence number, publisher gid)."""
        self.count += 1
        self.bytes += len(data)
        seq = info.get("publication_sequence_number") if isinstance(info, Mapping) else None
        gid = info.get("publisher_gid") if isinstance(info, Mapping) else None
        if seq:
            key = bytes(gid["data"]) if isinstance(gid, Mapping) and "data" in gid else b""
            last = self.last_seq.get(key)
            if last is not None and seq > last + 1:
                self.seq_lost += seq - last - 1
            if last is None or seq > last:
                self.last_seq[key] = seq


def default_output(label: str, now: _dt.datetime | None = None) -> str:
    """``walker_<label>_<YYYYmmdd-HHMMSS>`` (label without ``#`` and characters unsafe in a file name, at most
    100 characters and a hash: :func:`walker_daq.bags.labels.slug`)."""
    clean = slug(label)
    return f"walker_{clean}_{(now or _dt.datetime.now()).strftime('%Y%m%d-%H%M%S')}"


def initial_metadata(
    *,
    trial_label: str = "",
    source: str = "",
    operator_notes: str = "",
    calibration: str = "",
    params: str = "",
    ramp_angle: float = math.nan,
    metadata_json: str = "",
    recorder: Mapping[str, Any] | None = None,
) -> tuple[TrialMetadata, set[str]]:
    """The trial metadata from the recorder's parameters, and the names of the fields the operator set.

    ``ramp_angle`` rad (NaN: from the parameter set); ``metadata_json``: a JSON object of further fields.
    Raises ValueError (naming the parameter) for bad input.
    """
    meta = TrialMetadata(
        trial_label=trial_label,
        source=source,
        operator_notes=operator_notes,
        calibration=parse_calibration(calibration),
        software=software_info(),
    )
    if params:
        meta.set_params(params)
        if trial_label:
            meta.trial_label = trial_label
    if not math.isnan(ramp_angle):
        meta.ramp_angle = ramp_angle
    if metadata_json:
        try:
            extra = json.loads(metadata_json)
        except ValueError as exc:
            raise ValueError(f"metadata_json: not JSON ({exc})") from None
        if not isinstance(extra, dict):
            raise ValueError("metadata_json must be a JSON object")
        known = TrialMetadata.from_dict(extra)
        for key in extra:
            if key in TrialMetadata.__dataclass_fields__ and key != "format":
                setattr(meta, key, getattr(known, key))
        meta.extra.update(known.extra)
    meta.recorder = dict(recorder or {})
    user_set = {
        name for name, value in zip(_OPERATOR_FIELDS, (trial_label, source, operator_notes, calibration)) if value
    }
    if params:
        user_set |= {"params_name", "walker_params"}
    if not math.isnan(ramp_angle):
        user_set.add("ramp_angle")
    return meta, user_set


class RecordingSession:
    """One recording into ``writer``. See the module docstring.

    ``clock_ns()``: the recorder clock (ns; ROS time in the node, sim time with ``use_sim_time``).
    ``header_time_base``: False = every message is stamped with the recorder clock (``timestamps:=receive``).
    ``on_metadata(json_text)``: called whenever the metadata changed (the node publishes it).
    ``on_fail(message)``: called once when a storage error stops the recording (the node unsubscribes).
    ``log``: a logger with ``info``/``warning``/``error`` (rclpy's or :mod:`logging`'s).
    """

    def __init__(
        self,
        writer: BagWriter,
        meta: TrialMetadata,
        *,
        clock_ns: Callable[[], int],
        user_set: set[str] | None = None,
        header_time_base: bool = True,
        log: Any = None,
        on_metadata: Callable[[str], None] | None = None,
        on_fail: Callable[[str], None] | None = None,
        monotonic: Callable[[], float] = time.monotonic,
    ):
        self.writer = writer
        self.meta = meta
        self.typestore = writer.typestore
        self.user_set = set(user_set or ())
        self._user_label = meta.trial_label if "trial_label" in self.user_set else None
        self._clock_ns = clock_ns
        self._monotonic = monotonic
        self.log = log if log is not None else logging.getLogger("walker_daq.recording")
        self._on_metadata = on_metadata
        self._on_fail = on_fail
        self._lock = threading.RLock()
        self.state = "recording"  # recording | error | closed
        self.error = ""
        self.stats: dict[str, TopicStats] = {}  # by the caller's key (the node: the topic's graph name)
        self.spans: dict[str, list[int]] = {}  # bag topic -> [first, last, count] of the bag timestamps
        self.header_time_base = header_time_base
        self._clock_offset_ns: int | None = None if header_time_base else 0
        self._pending: list[tuple[str, int, bytes]] = []  # receive-stamped messages before the time base
        self._pending_since = 0.0
        self._metadata_written = False
        self._metadata_dirty = False
        self._last_meta_json = ""
        self._last_bag_ns = 0
        self._time_went_back: set[str] = set()
        # header stamp of the trial's first sample: its started event's, or the rig's first_sample event's
        self.trial_start_ns: int | None = None
        self._started_seen = False
        self.trial_rate_hz: float | None = None  # its sample_rate_hz, when it says
        self.missing_start: dict[str, dict[str, Any]] = {}
        self._missing_logged: set[str] = set()
        writer.set_custom_data(CUSTOM_DATA_KEY, meta.to_json())

    # --- topics ----------------------------------------------------------------------------------
    @property
    def recording(self) -> bool:
        return self.state == "recording"

    @property
    def instance(self) -> str:
        return str(self.meta.recorder.get("instance", ""))

    def has_header(self, msgtype: str) -> bool:
        fields: Sequence[Any] = self.typestore.fielddefs.get(msgtype, ((), ()))[1]
        return bool(fields) and fields[0][0] == "header"

    def add_topic(
        self, key: str, name: str, msgtype: str, qos: QosSpec, *, header_stamped: bool = False
    ) -> TopicStats | None:
        """Record a topic: ``key`` the caller's name for it, ``name`` its name in the bag, ``qos`` the offered
        profile stored in the bag. ``header_stamped``: stamp with header.stamp (when the type has a header and
        the session uses the header time base, i.e. not ``timestamps:=receive``).
        Returns its stats, or None when the bag refused it (the session has then failed)."""
        with self._lock:
            try:
                self.writer.add_topic(bag_name(name), msgtype, qos=qos)
            except BagWriteError as exc:
                self.fail(str(exc))
                return None
            stats = self.stats[key] = TopicStats(
                msgtype,
                bag_name(name),
                latched=qos.latched,
                header_stamped=header_stamped and self.header_time_base and self.has_header(msgtype),
            )
            return stats

    # --- messages --------------------------------------------------------------------------------
    def on_message(self, key: str, data: bytes, info: Mapping[str, Any] | None = None) -> Any:
        """Record one serialized message of topic ``key``. Returns the decoded TrialEvent for event topics
        (after adopting what a ``started``/``reset`` event says), else None."""
        stats = self.stats[key]
        with self._lock:
            if self.state != "recording":
                return None
            stats.count_message(data, info)
            stamp = header_stamp_ns(data) if stats.header_stamped else None
            if stamp is not None:
                if self._clock_offset_ns is None:
                    self._set_time_base(stamp)
                self._write(stats, stamp, data)
            else:
                now = self._clock_ns()
                if self._clock_offset_ns is None:
                    if not self._pending:
                        self._pending_since = self._monotonic()
                    self._pending.append((key, now, data))
                else:
                    self._write(stats, now + self._clock_offset_ns, data)
        if stats.msgtype == EVENTS.msgtype:
            return self._on_event(data)
        return None

    def _set_time_base(self, stamp: int) -> None:
        """First header stamp: keep receive-stamped topics (diagnostics, ...) in the data's time base."""
        now = self._clock_ns()
        offset = 0
        if abs(stamp - now) > CLOCK_SKEW_LIMIT_NS:
            offset = stamp - now
            self.log.warning(
                f"header stamps are {offset * 1e-9:.0f} s away from the recorder clock (a simulation with "
                "real_time:=false? then run the recorder with use_sim_time:=true): receive-stamped topics "
                "are shifted into the header time base"
            )
        self._clock_offset_ns = offset
        pending, self._pending = self._pending, []
        for key, t, data in pending:
            self._write(self.stats[key], t + offset, data)

    def _write(self, stats: TopicStats, stamp: int, data: bytes) -> None:
        if self.state != "recording":
            return
        if not self._metadata_written:
            self._metadata_written = True
            self._write_metadata(stamp)
        name = stats.bag_name
        span = self.spans.get(name)
        if (
            span is not None
            and stamp < span[1] - TIME_BACK_WARN_NS
            and name not in self._time_went_back
            and not stats.latched
        ):
            # (per topic: time bases of different topics may differ; latched topics deliver old messages
            # to a late joiner by design)
            self._time_went_back.add(name)
            self.log.warning(
                f"{name}: time went back by {(span[1] - stamp) * 1e-9:.3f} s "
                "(trial reset, or a clock jump); the bag holds out-of-order timestamps"
            )
        self._last_bag_ns = max(self._last_bag_ns, stamp)
        if span is None:
            self.spans[name] = [stamp, stamp, 1]
        else:
            span[0], span[1], span[2] = min(span[0], stamp), max(span[1], stamp), span[2] + 1
        try:
            self.writer.write(name, stamp, data)
        except BagWriteError as exc:
            self.fail(str(exc))

    # --- trial metadata --------------------------------------------------------------------------
    def _write_metadata(self, stamp: int | None = None) -> None:
        if self.state != "recording":
            return
        self._metadata_dirty = False
        text = self._last_meta_json = self.meta.to_json()
        try:
            self.writer.set_custom_data(CUSTOM_DATA_KEY, text)
            if _METADATA_TOPIC not in self.writer.topics:
                self.writer.add_topic(_METADATA_TOPIC, TRIAL_METADATA.msgtype, qos=TRIAL_METADATA.qos)
            msgtype = TRIAL_METADATA.msgtype
            data = bytes(self.typestore.serialize_cdr(self.typestore.types[msgtype](data=text), msgtype))
            t = stamp if stamp is not None else max(self._last_bag_ns, self._clock_ns() + (self._clock_offset_ns or 0))
            self.writer.write(_METADATA_TOPIC, t, data)
        except BagWriteError as exc:
            self.fail(str(exc))

    def metadata_changed(self) -> None:
        """The metadata changed: publish it (``on_metadata``) and write it (now, or with the first message)."""
        self.meta.recorder["topics"] = sorted(s.bag_name for s in self.stats.values())
        if self._on_metadata is not None:
            self._on_metadata(self.meta.to_json())
        with self._lock:
            if self._metadata_written:
                self._write_metadata()
            else:
                self._metadata_dirty = True
                if self.state == "recording":
                    self.writer.set_custom_data(CUSTOM_DATA_KEY, self.meta.to_json())

    def _on_event(self, data: bytes) -> Any:
        try:
            msg: Any = self.typestore.deserialize_cdr(data, EVENTS.msgtype)
        except Exception:  # noqa: BLE001 - not ours to judge: it is recorded as it came
            return None
        stamp_ns = int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)
        if msg.event == "started" and not self._started_seen:
            self._started_seen = True
            fields = parse_event_detail(msg.detail)
            rate = fields.get("sample_rate_hz")
            self.trial_rate_hz = float(rate) if isinstance(rate, (int, float)) and rate > 0 else None
            # (the rig streams from its first_sample event on: the samples before it were never published)
            if not fields.get("first_sample_event") and self.trial_start_ns is None:
                self.trial_start_ns = stamp_ns
        if msg.event == "first_sample" and self.trial_start_ns is None:
            self.trial_start_ns = stamp_ns
        if msg.event in ("started", "reset"):
            self.adopt_started_event(msg.detail)
        return msg

    def update_missing_start(self) -> dict[str, dict[str, Any]]:
        """The start of the trial each sampled topic lacks: its first recorded stamp later than the trial's
        ``started`` event by more than 1.5 sample periods (the recorder joined late: the sensor topics are
        volatile). Counted as lost (``TopicStats.missing_start``) and written to the bag's metadata
        (``walker_missing_start``), so that ``walker-bag info`` and post-processing show it."""
        t0 = self.trial_start_ns
        if t0 is None:
            return self.missing_start
        for stats in self.stats.values():
            span = self.spans.get(stats.bag_name)
            if not stats.header_stamped or stats.latched or span is None or span[2] < 2:
                continue
            first, last, count = span
            rate = self.trial_rate_hz or (count - 1) / max(1e-9, (last - first) * 1e-9)
            period_ns = 1e9 / rate
            gap = first - t0
            if gap <= 1.5 * period_ns:
                continue
            stats.missing_start = int(round(gap / period_ns))
            self.missing_start[stats.bag_name] = {
                "from_ns": t0,
                "to_ns": first,
                "count": stats.missing_start,
                "cause": "the trial had started before the recording (the recorder joined late)",
            }
            if stats.bag_name not in self._missing_logged:
                self._missing_logged.add(stats.bag_name)
                self.log.warning(
                    f"{stats.bag_name}: the first {gap * 1e-9:.3f} s of the trial (about "
                    f"{stats.missing_start} samples) are not in the recording: the trial had started "
                    "before the recorder joined; counted as lost"
                )
        return self.missing_start

    def adopt_started_event(self, detail: str) -> bool:
        """Model, parameter set and initial state from a simulator's ``started`` event detail (JSON fields)."""
        info = parse_started_detail(detail)
        if not info:
            return False
        sim = dict(self.meta.simulation or {})
        sim.update(model=info["model"], initial_state=info.get("initial_state"), params=info["params"])
        for key in ("initial_support", "initial_state_source"):
            if key in info:
                sim[key] = info[key]
        self.meta.simulation = sim
        if "source" not in self.user_set:
            self.meta.source = "simulation"
        if "params_name" not in self.user_set and info["params"] != self.meta.params_name:
            try:
                self.meta.set_params(info["params"])
            except Exception as exc:  # noqa: BLE001 - a YAML path of another machine, ...
                self.meta.params_name = info["params"]
                self.log.warning(f"parameter set {info['params']!r} of the simulator not found: {exc}")
        self.metadata_changed()
        return True

    def adopt_sim_parameters(self, params: Mapping[str, Any]) -> bool:
        """The simulator's parameters (name -> value; ``walker.<field>`` = parameter-set overrides)."""
        # unset on the simulator: no answer (None), or its empty value (NaN, [] -- walker_ros.params.fill_unset)
        params = {
            n: v
            for n, v in params.items()
            if v is not None
            and not (isinstance(v, float) and math.isnan(v))
            and not (hasattr(v, "__len__") and not isinstance(v, str) and len(v) == 0)
        }
        if not params:
            return False
        overrides = {n[7:]: float(v) for n, v in params.items() if n.startswith("walker.")}
        sim = dict(self.meta.simulation or {})
        sim.update(
            {
                n: (list(v) if isinstance(v, (list, tuple)) or hasattr(v, "tolist") else v)
                for n, v in params.items()
                if not n.startswith("walker.")
            }
        )
        if overrides:
            sim["walker_overrides"] = overrides
        if "initial_state" not in params and "initial_state" not in sim and self.meta.walker_params:
            # unset = the parameter set's default, exactly
            key = "initial_state_impact" if sim.get("model") == "impact" else "initial_state_hunt_crossley"
            default = self.meta.walker_params.get(key)
            if default is not None:
                sim["initial_state"] = list(default)
                sim["initial_state_source"] = "parameter set default"
        self.meta.simulation = sim
        if "source" not in self.user_set:
            self.meta.source = "simulation"
        if "params_name" not in self.user_set and params.get("params"):
            try:
                self.meta.set_params(str(params["params"]), **overrides)
                if self._user_label is not None:
                    self.meta.trial_label = self._user_label
            except Exception:  # noqa: BLE001 - the set of another machine: the simulation fields still count
                pass
        self.metadata_changed()
        return True

    def adopt_upstream(self, upstream: Mapping[str, Any]) -> bool:
        """Trial metadata of a replay (the trial being recorded again is that one); not our own."""
        if upstream.get("recorder", {}).get("instance") == self.instance:
            return False
        up = TrialMetadata.from_dict(upstream)
        for name in TrialMetadata.__dataclass_fields__:
            if name in ("software", "recorder", "format") or name in self.user_set:
                continue
            value = getattr(up, name)
            if value not in (None, "", {}, []):
                setattr(self.meta, name, value)
        self.meta.extra["upstream_recorder"] = up.recorder
        self.meta.extra["upstream_software"] = up.software
        self.metadata_changed()
        return True

    # --- housekeeping ----------------------------------------------------------------------------
    def tick(self) -> None:
        """Periodic work (the node calls it every <= 0.25 s): time base without header stamps, pending
        metadata, the writer's flush."""
        with self._lock:
            if self.state != "recording":
                return
            self.update_missing_start()
            if self._pending and self._monotonic() - self._pending_since > PENDING_LIMIT_S:
                self._set_time_base(self._clock_ns())  # no header-stamped data: the recorder clock it is
            if self._metadata_dirty and self._metadata_written:
                self._write_metadata()
            try:
                self.writer.flush_if_due()
            except BagWriteError as exc:
                self.fail(str(exc))

    def fail(self, message: str) -> None:
        """Stop recording after a storage error (the bag written so far stays readable)."""
        with self._lock:
            if self.state == "error":
                return
            self.state, self.error = "error", message
        self.log.error(message)
        if self._on_fail is not None:
            self._on_fail(message)

    @property
    def messages_lost(self) -> int:
        return sum(s.lost for s in self.stats.values())

    @property
    def messages_recorded(self) -> int:
        return sum(s.count for s in self.stats.values())

    def topic_stats(self) -> dict[str, dict[str, int]]:
        """bag topic -> {first_ns, last_ns, count, lost} (``metadata.yaml`` custom_data ``walker_topic_stats``)."""
        lost = {s.bag_name: s.lost for s in self.stats.values()}
        return {
            t: {"first_ns": a, "last_ns": b, "count": n, "lost": lost.get(t, 0)} for t, (a, b, n) in self.spans.items()
        }

    def close(self) -> Path | None:
        """Write what is pending and close the bag; returns its path (None when it was closed before).

        Raises BagWriteError when the bag cannot be finished (``walker-bag repair`` then rebuilds it)."""
        with self._lock:
            if self._pending:
                self._set_time_base(self._clock_ns())
            w = self.writer
            if w.closed:
                return None
            if not self.meta.source:
                self.meta.source = "rig"  # no simulator and no upstream recording seen
            if self.state == "recording" and self._metadata_written and self.meta.to_json() != self._last_meta_json:
                self._write_metadata()  # the final state of the metadata, also on the topic
            if self.state == "recording":
                self.state = "closed"
            w.set_custom_data(CUSTOM_DATA_KEY, self.meta.to_json())
            self.update_missing_start()
            w.set_custom_data(TOPIC_STATS_KEY, json.dumps(self.topic_stats(), sort_keys=True))
            if self.missing_start:
                w.set_custom_data(MISSING_START_KEY, json.dumps(self.missing_start, sort_keys=True))
            w.close()
            return w.path


def recorder_info(node: str, instance: str, timestamps: str) -> dict[str, Any]:
    """The ``recorder`` field of the metadata."""
    return {"node": node, "instance": instance, "started_wall_time": now_iso(), "timestamps": timestamps}
