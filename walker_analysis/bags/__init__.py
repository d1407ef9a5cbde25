"""Trials as rosbag2 bags: record, replay, inspect, convert, repair (written with ``rosbags``).

* :mod:`.writer` -- :class:`BagWriter`: crash-safe mcap/sqlite3 writer (periodic flush, disk-full handling)
* :mod:`.reader` -- :func:`open_bag` / :class:`BagReader`: any rosbag2 bag, damaged ones up to the damage
* :mod:`.replay` -- :class:`BagReplayer`: paced playback engine (rate, loop, offset, duration, pause, /clock)
* :mod:`.replay_node` -- ``walker-replay``: a node publishing a bag
* :mod:`.repair` -- :func:`repair_bag`: rebuild the mcap summary / metadata.yaml of an unclosed bag
* :mod:`.convert` -- export to CSV/npz/mat, import of legacy CSV/mat logs
* :mod:`.metadata` -- :class:`TrialMetadata`, the self-description of a trial
* :mod:`.typestore` -- ROS 2 Kilted + walker_msgs rosbags typestore
* :mod:`.cli` -- ``walker-bag info|export|import|repair|play|record``

The recorder node is :mod:`walker_analysis.recorder_node` (``walker-record``).
"""

from .metadata import TrialMetadata
from .reader import BagError, BagMessage, BagReader, TopicInfo, open_bag
from .replay import BagReplayer, ReplayStats
from .writer import BagWriteError, BagWriter

__all__ = ["BagError", "BagMessage", "BagReader", "BagReplayer", "BagWriteError", "BagWriter", "ReplayStats",
           "TopicInfo", "TrialMetadata", "open_bag"]
