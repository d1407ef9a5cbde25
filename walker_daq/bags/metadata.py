"""Trial metadata: what makes a bag self-describing.

A trial bag carries one JSON document (``TrialMetadata.to_json()``), in two places so that every
reader finds it:

* ``metadata.yaml`` ``custom_data["walker_trial"]`` (rosbag2's own place for user data; written when
  the bag is closed, rebuilt by ``repair``), and
* the topic ``walker/trial_metadata`` (``std_msgs/msg/String``, JSON), written at the start of the
  recording and again whenever the metadata changes (e.g. when the simulator's ``started`` event
  names the model and initial state). The last message is the valid one. This copy survives a
  crash of the recorder, and replay republishes it (latched) for live consumers.

Fields (all optional except ``format``; SI units, angles in rad)::

    format            "walker_trial/1"
    trial_label       e.g. "L#4"
    source            "simulation" | "rig" | "replay" | "import"
    params_name       walker parameter set, e.g. "trial_L4"
    walker_params     WalkerParams.to_dict() of that set (with overrides)
    ramp_angle        rad (also in walker_params)
    calibration       free mapping (encoder offsets, accelerometer bias/scale, ...)
    operator_notes    free text
    simulation        {model, impact_variant, initial_state, sample_rate, seed, sensors, ...}
    software          {walker_testbed, git_commit, rosbags, python, ros_distro}
    recorder          {node, topics, storage, started_wall_time}
    imported_from     legacy file for "import"
    extra             any other user fields
"""

from __future__ import annotations

import datetime as _dt
import functools
import json
import platform
import subprocess
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field
from importlib import metadata as _im
from pathlib import Path
from typing import Any

from walker_ros.contract import TRIAL_METADATA, parse_event_detail

FORMAT = "walker_trial/1"
CUSTOM_DATA_KEY = "walker_trial"
TOPIC_STATS_KEY = "walker_topic_stats"  # {topic: {first_ns, last_ns, count, lost}} written by the recorder
REPAIR_KEY = "walker_repair"  # {"from": "a damaged bag", "messages_lost": N | null, "spans": [lines]}: what
#   walker-bag repair left out (every repair of the bag, oldest first)
MISSING_START_KEY = "walker_missing_start"  # {topic: {from_ns, to_ns, count, cause}}: a trial's start the recorder
#   did not see (it joined after the trial's started event)
METADATA_TOPIC = TRIAL_METADATA.name
METADATA_TYPE = TRIAL_METADATA.msgtype
REPO_ROOT = Path(__file__).resolve().parents[2]


@dataclass
class TrialMetadata:
    trial_label: str = ""
    source: str = ""
    params_name: str = ""
    walker_params: dict[str, Any] | None = None
    ramp_angle: float | None = None
    calibration: dict[str, Any] = field(default_factory=dict)
    operator_notes: str = ""
    simulation: dict[str, Any] | None = None
    software: dict[str, Any] = field(default_factory=dict)
    recorder: dict[str, Any] = field(default_factory=dict)
    imported_from: str = ""
    extra: dict[str, Any] = field(default_factory=dict)
    format: str = FORMAT

    def to_dict(self) -> dict[str, Any]:
        return _jsonable(asdict(self))

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), sort_keys=True, allow_nan=True)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> TrialMetadata:
        known = set(cls.__dataclass_fields__)
        kwargs = {k: v for k, v in data.items() if k in known}
        extra = dict(kwargs.get("extra") or {})
        extra.update({k: v for k, v in data.items() if k not in known})
        kwargs["extra"] = extra
        return cls(**kwargs)

    @classmethod
    def from_json(cls, text: str) -> TrialMetadata:
        data = json.loads(text)
        if not isinstance(data, dict):
            raise ValueError("trial metadata is not a JSON object")
        return cls.from_dict(data)

    def set_params(self, name_or_path: str, **overrides: Any) -> None:
        """Fill params_name, walker_params and ramp_angle from a walker_sim parameter set."""
        from walker_sim.params import load_params

        params = load_params(name_or_path, **overrides)
        self.params_name = params.name
        self.walker_params = params.to_dict()
        self.ramp_angle = float(params.ramp_angle)
        if not self.trial_label and params.label:
            self.trial_label = params.label


def _jsonable(value: Any) -> Any:
    if isinstance(value, Mapping):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if hasattr(value, "tolist"):
        return value.tolist()
    if isinstance(value, (str, int, float, bool)) or value is None:
        return value
    return str(value)


def _version(dist: str) -> str:
    try:
        return _im.version(dist)
    except _im.PackageNotFoundError:
        return ""


@functools.lru_cache(maxsize=1)
def software_info() -> dict[str, str]:
    """Versions of this software (walker_testbed + git commit when run from a checkout) and its stack."""
    info = {
        "walker_testbed": _version("walker_testbed"),
        "rosbags": _version("rosbags"),
        "python": platform.python_version(),
        "ros_distro": "kilted",
    }
    try:
        out = subprocess.run(
            ["git", "-C", str(REPO_ROOT), "describe", "--always", "--dirty", "--abbrev=12"],
            capture_output=True,
            text=True,
            timeout=5,
        )
        if out.returncode == 0 and out.stdout.strip():
            info["git_commit"] = out.stdout.strip()
    except (OSError, subprocess.SubprocessError):
        pass
    return info


def now_iso() -> str:
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="milliseconds")


def parse_started_detail(detail: str) -> dict[str, Any]:
    """Model, parameter set and initial state from the simulator's ``started`` TrialEvent detail.

    The detail is the contract's JSON object (:func:`walker_ros.contract.event_detail`) with the fields
    ``model``, ``params`` and ``initial_state`` (rad, m, rad/s, m/s; full precision), and where the simulator
    gives them ``initial_support`` ([stance leg, double support]) and ``initial_state_source``. Returns {} when the
    event does not carry them (another publisher, a bag recorded before the details were structured).
    """
    fields = parse_event_detail(detail)
    if not isinstance(fields.get("model"), str) or not isinstance(fields.get("params"), str):
        return {}
    out: dict[str, Any] = {"model": fields["model"], "params": fields["params"]}
    state = fields.get("initial_state")
    if isinstance(state, list) and all(isinstance(v, (int, float)) for v in state):
        out["initial_state"] = [float(v) for v in state]
    support = fields.get("initial_support")
    if isinstance(support, list) and len(support) == 2:
        out["initial_support"] = [int(support[0]), bool(support[1])]
    if isinstance(fields.get("initial_state_source"), str) and fields["initial_state_source"]:
        out["initial_state_source"] = fields["initial_state_source"]
    return out


def parse_calibration(text: str) -> dict[str, Any]:
    """Calibration from a parameter: empty, a JSON/YAML mapping, or a path to a JSON/YAML file."""
    text = (text or "").strip()
    if not text:
        return {}
    path = Path(text)
    source = ""
    if len(text) < 4096 and "\n" not in text and not text.startswith("{") and path.is_file():
        source, text = str(path), path.read_text(encoding="utf-8")
    import yaml

    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ValueError(f"calibration: not JSON/YAML ({exc})") from None
    if not isinstance(data, dict):
        raise ValueError(f"calibration: expected a mapping or a file path, got {text[:80]!r}")
    if source:
        data = dict(data, _file=source)
    return _jsonable(data)
