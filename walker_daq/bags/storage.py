"""What every storage back-end of the bag reader provides (the way rosbags splits ``storage_*``).

:class:`~walker_daq.bags.reader.BagReader` opens a bag with one back-end:

* :mod:`.storage_rosbags` -- a well-formed bag (rosbags' reader: mcap, sqlite3, split files, compression);
* :mod:`.storage_mcap` -- an mcap file rosbags refuses (not closed, truncated tail): the tolerant scanner;
* :mod:`.storage_sqlite3` -- a sqlite3 file without (usable) ``metadata.yaml``, read directly.

A back-end fills the description attributes of :class:`Storage` when it is opened and yields the raw
messages of the topics asked for in timestamp order.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

from rosbags.interfaces import Qos

from ..errors import WalkerDaqError


class BagError(WalkerDaqError):
    """A bag cannot be read (or not as asked). The message names the file and the problem."""

    def __init__(self, path: Path | str, problem: str):
        super().__init__(f"{path}: {problem}")
        self.path = Path(path)
        self.problem = problem


class BagMessage(NamedTuple):
    topic: str
    msgtype: str
    timestamp: int  # bag timestamp, ns
    data: bytes  # serialized (CDR) message


@dataclass
class TopicInfo:
    name: str
    msgtype: str
    count: int = 0
    qos: list[Qos] = field(default_factory=list)
    msgdef: str = ""
    msgdef_format: str = "ros2msg"
    digest: str = ""
    serialization_format: str = "cdr"


def normalize_topic(topic: str) -> str:
    return topic if topic.startswith("/") else "/" + topic


def normalize_type(msgtype: str) -> str:
    """``pkg/msg/Name`` (rosbag2) from ``pkg/Name`` (ROS 1 style, used by some mcap writers)."""
    parts = msgtype.split("/")
    return f"{parts[0]}/msg/{parts[1]}" if len(parts) == 2 and all(parts) else msgtype


def storage_files_in(d: Path) -> list[Path]:
    """The storage files (.mcap, .db3) of a bag directory, sorted."""
    return sorted(f for f in d.iterdir() if f.suffix in (".mcap", ".db3") and f.is_file())


class Storage:
    """An open back-end. ``warnings`` is the reader's list: a back-end appends what it skipped."""

    def __init__(self, warnings: list[str]):
        self.warnings = warnings
        self.storage = ""  # "mcap" | "sqlite3"
        self.storage_files: list[Path] = []
        self.topics: dict[str, TopicInfo] = {}
        self.custom_data: dict[str, str] = {}
        self.start_ns = 0
        self.end_ns = 0
        self.message_count = 0
        self.ros_distro = ""

    def messages(
        self, types: dict[str, str], start_ns: int | None, stop_ns: int | None
    ) -> Iterator[BagMessage]:  # pragma: no cover - interface
        """Messages of the topics in ``types`` (bag topic -> message type), start_ns <= t < stop_ns, in time order."""
        raise NotImplementedError

    def close(self) -> None:
        """Release the files (best effort: the storage may be damaged)."""


def load_yaml(text: str) -> Any:
    from ruamel.yaml import YAML

    return YAML(typ="safe").load(text)
