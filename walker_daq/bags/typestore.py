"""rosbags typestore of the walker testbed: ROS 2 Kilted standard types plus ``walker_msgs``.

The ``walker_msgs`` definitions are read at run time from the installed interface package
(``share/walker_msgs/msg/*.msg``, found with ``ament_index_python``), falling back to the source
tree ``msg_defs/walker_msgs/msg`` of this repository, so the bag tools work with and without a
built workspace.  Types that a bag carries but this store does not know (bags of other tools)
are registered from the bag's own message definitions (:func:`register_bag_types`).
"""

from __future__ import annotations

import functools
import os
import re
import threading
from collections.abc import Iterable
from pathlib import Path

from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

REPO_ROOT = Path(__file__).resolve().parents[2]
SOURCE_MSG_DIR = REPO_ROOT / "msg_defs" / "walker_msgs" / "msg"
_BASE_STORE = Stores.ROS2_KILTED
_lock = threading.Lock()


def walker_msg_dir() -> Path:
    """Directory of the walker_msgs ``.msg`` files: the installed package, else the source tree."""
    try:
        from ament_index_python.packages import PackageNotFoundError, get_package_share_directory

        try:
            installed = Path(get_package_share_directory("walker_msgs")) / "msg"
            if any(installed.glob("*.msg")):
                return installed
        except (PackageNotFoundError, ValueError, LookupError):
            pass
    except ImportError:  # pragma: no cover - ament_index_python is part of the ROS set-up
        pass
    if any(SOURCE_MSG_DIR.glob("*.msg")):
        return SOURCE_MSG_DIR
    raise FileNotFoundError(
        "walker_msgs message definitions not found (neither an installed share/walker_msgs/msg "
        f"on AMENT_PREFIX_PATH={os.environ.get('AMENT_PREFIX_PATH', '')!r} nor {SOURCE_MSG_DIR})"
    )


def msg_types_from_dir(directory: Path, package: str) -> dict:
    types: dict = {}
    for path in sorted(Path(directory).glob("*.msg")):
        types.update(get_types_from_msg(path.read_text(encoding="utf-8"), f"{package}/msg/{path.stem}"))
    return types


@functools.lru_cache(maxsize=1)
def _walker_types() -> dict:
    return msg_types_from_dir(walker_msg_dir(), "walker_msgs")


def walker_typestore() -> Typestore:
    """A new typestore: ROS 2 Kilted + walker_msgs (a fresh object: callers may register more types)."""
    store = get_typestore(_BASE_STORE)
    store.register(_walker_types())
    return store


@functools.lru_cache(maxsize=1)
def shared_typestore() -> Typestore:
    """One process-wide typestore (ROS 2 Kilted + walker_msgs) for read-only use."""
    return walker_typestore()


def _split_msgdef(msgtype: str, msgdef: str) -> Iterable[tuple[str, str]]:
    """Split a rosbag2 ``ros2msg`` definition (main type + ``MSG: pkg/Name`` sections) into (type, text)."""
    parts = re.split(r"^={80}\n", msgdef, flags=re.MULTILINE)
    yield msgtype, parts[0]
    for part in parts[1:]:
        head, _, body = part.partition("\n")
        if head.startswith("MSG: "):
            name = head[5:].strip()
            if "/msg/" not in name and name.count("/") == 1:
                name = name.replace("/", "/msg/")
            yield name, body


def register_bag_types(store: Typestore, connections: Iterable) -> list[str]:
    """Register the types of ``connections`` (rosbags Connection objects) that ``store`` lacks.

    Uses each connection's message definition (rosbag2 stores it in the bag). Returns the names of
    the types that stay unknown (no or unparsable definition): their messages can be replayed and
    exported raw but not decoded.
    """
    unknown: list[str] = []
    with _lock:
        for conn in connections:
            if conn.msgtype in store.fielddefs:
                continue
            text = getattr(conn.msgdef, "data", "") or ""
            fmt = getattr(getattr(conn.msgdef, "format", None), "name", "")
            if not text or fmt not in ("MSG", ""):
                if conn.msgtype not in unknown:
                    unknown.append(conn.msgtype)
                continue
            types: dict = {}
            try:
                for name, body in _split_msgdef(conn.msgtype, text):
                    if name not in store.fielddefs:
                        types.update(get_types_from_msg(body, name))
                store.register(types)
            except Exception:  # noqa: BLE001 - any parse failure means: not decodable
                if conn.msgtype not in unknown:
                    unknown.append(conn.msgtype)
    return unknown
