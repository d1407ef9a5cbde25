"""Stamps: seconds (float) <-> builtin_interfaces/Time, shared by the project's nodes."""

from __future__ import annotations

import math
from typing import Any

from builtin_interfaces.msg import Time as TimeMsg


def to_stamp(seconds: float) -> TimeMsg:
    sec = math.floor(seconds)
    return TimeMsg(sec=int(sec), nanosec=min(999_999_999, int(round((seconds - sec) * 1e9))))


def to_seconds(stamp: Any) -> float:
    return stamp.sec + stamp.nanosec * 1e-9
