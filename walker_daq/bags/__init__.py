"""Trials as rosbag2 bags: record, replay, inspect, convert, repair (written with ``rosbags``; no ROS here).

* :mod:`.writer` -- :class:`BagWriter`: crash-safe mcap/sqlite3 writer (periodic flush, disk-full handling)
* :mod:`.reader` -- :func:`open_bag` / :class:`BagReader`: any rosbag2 bag; damage is skipped and reported;
  one back-end per storage: :mod:`.storage_mcap` (every mcap file, closed or not: verified chunks through
  :mod:`.mcap_scan`), :mod:`.storage_rosbags` (well-formed sqlite3 bags), :mod:`.storage_sqlite3` (sqlite3
  read directly); the common types in :mod:`.storage`
* :mod:`.recording` -- :class:`RecordingSession`: what the recorder does with each message (stamps, time
  base, loss counting, spans, metadata adoption), without ROS
* :mod:`.replay` -- :class:`BagReplayer`: paced playback engine (rate, loop, offset, duration, pause, /clock)
* :mod:`.repair` -- :func:`repair_bag`: salvage around damage, rebuild the mcap summary / metadata.yaml
* :mod:`.convert` -- export to CSV/npz/mat, import of legacy CSV/mat logs
* :mod:`.metadata` -- :class:`TrialMetadata`, the self-description of a trial
* :mod:`.typestore` -- ROS 2 Kilted + walker_msgs rosbags typestore

The nodes are :mod:`walker_daq.nodes.recorder_node` (``walker-record``) and
:mod:`walker_daq.nodes.replay_node` (``walker-replay``); the CLI is :mod:`walker_daq.bag_cli` (``walker-bag``).
"""

from .metadata import TrialMetadata
from .reader import BagError, BagMessage, BagReader, TopicInfo, open_bag
from .replay import BagReplayer, ReplayStats
from .writer import BagWriteError, BagWriter

__all__ = [
    "BagError",
    "BagMessage",
    "BagReader",
    "BagReplayer",
    "BagWriteError",
    "BagWriter",
    "ReplayStats",
    "TopicInfo",
    "TrialMetadata",
    "open_bag",
]
