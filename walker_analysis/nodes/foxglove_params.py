"""The parameter table of the Foxglove view ``walker_foxglove`` (no rclpy, no foxglove-sdk)."""

from __future__ import annotations

from walker_ros.param_table import DOUBLE, INTEGER, STRING, STRING_ARRAY, NodeSpec, Param, launch

SCENE_SOURCES = ("auto", "ground_truth", "sensors")

SPEC = NodeSpec(
    name="walker_foxglove",
    executables=("walker-foxglove", "ros2 run walker_analysis foxglove"),
    summary="A Foxglove WebSocket server: the contract topics raw, the walker in 3-D and its signals.",
    params=(
        Param(
            "host",
            STRING,
            "127.0.0.1",
            "address to bind; 127.0.0.1 = this machine only. Any other address "
            "(0.0.0.0 = every interface) serves the trial with no authentication to everyone who can reach it "
            "(a WARN says so); prefer an SSH tunnel: ssh -L 8765:127.0.0.1:8765 HOST",
        ),
        Param("port", INTEGER, 8765, "WebSocket port; 0 = any free port", range=(0, 65535)),
        Param(
            "topics",
            STRING_ARRAY,
            [""],
            "topics to serve raw (CDR + ros2msg); [] = the contract's topics except /clock",
        ),
        Param(
            "params",
            STRING,
            "",
            "walker parameter set for the scene geometry; empty = the trial's (metadata / "
            "started event), table5_1 until known",
        ),
        Param("scene_source", STRING, "auto", "where the scene's pose comes from", choices=SCENE_SOURCES),
        Param("scene_rate", DOUBLE, 30.0, "scene updates per wall second", unit="Hz", range=(1.0, 200.0)),
        Param(
            "signal_rate",
            DOUBLE,
            200.0,
            "samples per trial second on /walker/foxglove/signals",
            unit="Hz",
            range=(1.0, 10000.0),
        ),
        Param("max_heel_strikes", INTEGER, 20, "heel strikes kept as markers in the scene", range=(0, 1000)),
        Param(
            "mcap_output",
            STRING,
            "",
            "also write everything served (contract topics, scene, signals) to this new .mcap file; empty = no file",
        ),
        Param(
            "retry_period",
            DOUBLE,
            2.0,
            "time between attempts to bind a port that is in use",
            unit="s",
            range=(0.1, 600.0),
        ),
    ),
)


def main(argv: list[str] | None = None) -> int:
    """The console script: ``--help`` from :data:`SPEC` alone, else
    :func:`walker_analysis.nodes.foxglove_node.main`."""
    return launch(SPEC, "walker_analysis.nodes.foxglove_node", argv)
