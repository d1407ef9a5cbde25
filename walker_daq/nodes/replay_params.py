"""The parameter table of the replay node ``walker_replay`` (no rclpy)."""

from __future__ import annotations

from walker_ros.param_table import AT_ONCE, BOOL, DOUBLE, STRING, STRING_ARRAY, NodeSpec, Param, launch

#: the namespace the derived topics of a bag (the gait analysis' results, other nodes' /diagnostics) are
#: published under when ``derived_topics`` is ``remap``
REPLAY_NAMESPACE = "replay"

SPEC = NodeSpec(
    name="walker_replay",
    executables=("walker-replay", "ros2 run walker_daq replay"),
    summary="Publish a recorded bag with its original timing, QoS and /clock, as raw serialized messages.",
    params=(
        Param("bag", STRING, "", "bag directory or .mcap/.db3 file (required)"),
        Param("topics", STRING_ARRAY, [""], "topics to replay (empty = all but the derived ones, see derived_topics)"),
        Param("exclude_topics", STRING_ARRAY, [""], "topics not to replay"),
        Param(
            "derived_topics",
            STRING,
            "omit",
            "the bag's derived topics (walker/gait/*: the live analysis' "
            "results; /diagnostics: the health of the recorded nodes): omit = not replayed, so a live analysis "
            "fed by the replay owns walker/gait/* and /diagnostics shows only running nodes; remap = published "
            f"under /{REPLAY_NAMESPACE}/ (e.g. /{REPLAY_NAMESPACE}/walker/gait/steps); keep = as recorded "
            "(no live analysis in the graph)",
            choices=("omit", "remap", "keep"),
        ),
        Param(
            "rate_factor",
            DOUBLE,
            1.0,
            "bag seconds per wall second (0 = as fast as possible)",
            range=(0.0, 1000.0),
            applies=AT_ONCE,
        ),
        Param("loop", BOOL, False, "start again after the end"),
        Param("start_offset", DOUBLE, 0.0, "bag time after the bag start to begin at", unit="s", range=(0.0, 1e9)),
        Param("duration", DOUBLE, 0.0, "bag time to play (0 = to the end)", unit="s", range=(0.0, 1e9)),
        Param("clock", BOOL, True, "publish /clock with the recorded time"),
        Param("clock_period", DOUBLE, 0.001, "bag time between /clock messages", unit="s", range=(1e-6, 10.0)),
        Param("paused", BOOL, False, "pause playback", applies=AT_ONCE),
        Param(
            "wait_for_subscribers",
            DOUBLE,
            0.0,
            "before playing, wait at most this long for a subscriber on the encoders and on the accelerometer (0 = don't)",
            unit="s",
            range=(0.0, 3600.0),
        ),
        Param("exit_on_end", BOOL, True, "exit (status 0) when playback ends; false = stay up until stopped"),
    ),
)


def main(argv: list[str] | None = None) -> int:
    """The console script: ``--help`` from :data:`SPEC` alone, else
    :func:`walker_daq.nodes.replay_node.main`."""
    return launch(SPEC, "walker_daq.nodes.replay_node", argv)
