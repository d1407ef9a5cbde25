"""ROS message classes by interface name (``sensor_msgs/msg/Imu`` -> ``sensor_msgs.msg.Imu``)."""

from __future__ import annotations

import importlib
from typing import Any


def msg_class(msgtype: str) -> Any:
    """Python class of a ROS interface name like ``sensor_msgs/msg/Imu``.

    Raises ImportError / AttributeError when the interface is not installed, ValueError for a malformed name.
    """
    pkg, kind, name = msgtype.split("/")
    return getattr(importlib.import_module(f"{pkg}.{kind}"), name)
