"""The topic contract's QoS specs (plain data, :mod:`walker_ros.contract`) as rclpy ``QoSProfile``."""

from __future__ import annotations

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from .contract import QosSpec, Topic

_RELIABILITY = {"reliable": ReliabilityPolicy.RELIABLE, "best_effort": ReliabilityPolicy.BEST_EFFORT}
_DURABILITY = {"volatile": DurabilityPolicy.VOLATILE, "transient_local": DurabilityPolicy.TRANSIENT_LOCAL}
_HISTORY = {"keep_last": HistoryPolicy.KEEP_LAST, "keep_all": HistoryPolicy.KEEP_ALL}


def to_profile(spec: QosSpec | Topic, depth: int | None = None) -> QoSProfile:
    """rclpy profile of a contract QoS spec (or of a topic's spec); ``depth`` overrides the history depth."""
    if isinstance(spec, Topic):
        spec = spec.qos
    return QoSProfile(
        history=_HISTORY[spec.history],
        depth=int(depth if depth is not None else spec.depth),
        reliability=_RELIABILITY[spec.reliability],
        durability=_DURABILITY[spec.durability],
    )


def from_profile(profile: QoSProfile) -> QosSpec:
    """The contract spec of an rclpy profile (e.g. a discovered publisher's); SYSTEM_DEFAULT etc. -> defaults."""
    rel = "best_effort" if profile.reliability == ReliabilityPolicy.BEST_EFFORT else "reliable"
    dur = "transient_local" if profile.durability == DurabilityPolicy.TRANSIENT_LOCAL else "volatile"
    hist = "keep_all" if profile.history == HistoryPolicy.KEEP_ALL else "keep_last"
    return QosSpec(rel, max(1, int(profile.depth or 1)), dur, hist)
