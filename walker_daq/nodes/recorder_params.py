"""The parameter table of the recorder node ``walker_record`` (no rclpy)."""

from __future__ import annotations

import math

from walker_ros import contract as C
from walker_ros.param_table import BOOL, DOUBLE, INTEGER, STRING, STRING_ARRAY, NodeSpec, Param, launch

HEADER_STAMP_TOPICS = [t.name for t in C.HEADER_STAMPED]

SPEC = NodeSpec(
    name="walker_record",
    executables=("walker-record", "ros2 run walker_daq record"),
    summary="Record the walker's topics as a rosbag2 bag (mcap or sqlite3) with the trial metadata. A recorder "
    "that cannot record (output exists or cannot be created) refuses to start (exit 2).",
    params=(
        Param(
            "output",
            STRING,
            "",
            "bag directory (must not exist); empty = walker_<label>_<YYYYmmdd-HHMMSS> in the working directory",
        ),
        Param("storage", STRING, "mcap", "bag storage", choices=("mcap", "sqlite3")),
        Param(
            "compression",
            STRING,
            "zstd",
            "mcap chunk compression (zstd level 1); chunk CRCs always",
            choices=("zstd", "lz4", "none"),
        ),
        Param("topics", STRING_ARRAY, [""], "topics to record, 'name' or 'name:pkg/msg/Type'; empty = the default set"),
        Param("record_walker_types", BOOL, True, "also record every discovered topic of a walker_msgs type"),
        Param(
            "timestamps",
            STRING,
            "header",
            "bag timestamps: header (header.stamp of the header_stamp_topics, "
            "the recorder clock for the others) or receive",
            choices=("header", "receive"),
        ),
        Param("header_stamp_topics", STRING_ARRAY, HEADER_STAMP_TOPICS, "topics whose header.stamp is the sample time"),
        Param(
            "flush_period",
            DOUBLE,
            0.5,
            "time between writes through to the OS (a SIGKILL loses at most this)",
            unit="s",
            range=(0.01, 60.0),
        ),
        Param(
            "queue_depth",
            INTEGER,
            C.RECORDER_QUEUE_DEPTH,
            "subscription queue depth (messages per topic held while the recorder is busy)",
            unit="messages",
            range=(1, 10_000_000),
        ),
        Param(
            "duration",
            DOUBLE,
            0.0,
            "stop after this much wall time (0 = until SIGINT/SIGTERM)",
            unit="s",
            range=(0.0, 1e9),
        ),
        Param("trial_label", STRING, "", "trial label, e.g. L#4"),
        Param("params", STRING, "", "walker parameter set (name or YAML path); empty = as reported by the simulator"),
        Param("operator_notes", STRING, "", "free text"),
        Param("calibration", STRING, "", "calibration: JSON/YAML mapping or path to a JSON/YAML file"),
        Param(
            "ramp_angle", DOUBLE, math.nan, "ramp angle (NaN = from the parameter set)", unit="rad", range=(-1.6, 1.6)
        ),
        Param("source", STRING, "", "simulation, rig, ...; empty = simulation when a simulator is seen, else rig"),
        Param("sim_node", STRING, "walker_sim", "simulator node to ask for its parameters (empty = don't)"),
        Param("metadata_json", STRING, "", "extra metadata fields, a JSON object"),
    ),
)


def main(argv: list[str] | None = None) -> int:
    """The console script: ``--help`` from :data:`SPEC` alone, else
    :func:`walker_daq.nodes.recorder_node.main`."""
    return launch(SPEC, "walker_daq.nodes.recorder_node", argv)
