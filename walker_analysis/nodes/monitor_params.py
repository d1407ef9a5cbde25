"""The parameter table of the terminal monitor ``walker_monitor`` (no rclpy, no matplotlib)."""

from __future__ import annotations

from walker_ros import contract
from walker_ros.param_table import BOOL, DOUBLE, STRING, NodeSpec, Param, launch

SPEC = NodeSpec(
    name="walker_monitor",
    executables=("walker-monitor", "ros2 run walker_analysis monitor"),
    summary="The trial in the terminal (and a live plot on request): sensor rates, measured against true steps, "
    "health; a summary at the end. Exit status 0 when steps were seen and the walker did not fall (and "
    "after SIGINT/SIGTERM), else 1.",
    params=(
        Param(
            "duration",
            DOUBLE,
            0.0,
            "trial time to watch (0 = until the trial's finished/fell event)",
            unit="s",
            range=(0.0, 1e7),
        ),
        Param("print_period", DOUBLE, 0.5, "wall time between status lines", unit="s", range=(0.05, 60.0)),
        Param(
            "startup_timeout",
            DOUBLE,
            30.0,
            "give up when no sensor data arrives for this long",
            unit="s",
            range=(1.0, 3600.0),
        ),
        Param(
            "data_timeout",
            DOUBLE,
            5.0,
            "stop when sensor data stops for this long after it started",
            unit="s",
            range=(0.5, 3600.0),
        ),
        Param("steps_topic", STRING, contract.GAIT_STEPS.name, "measured steps (walker_msgs/GaitStep)"),
        Param("truth_topic", STRING, contract.GROUND_TRUTH_STEPS.name, "simulator's true steps"),
        Param("plot", BOOL, False, "open a live matplotlib window (needs a display)"),
        Param("plot_rate", DOUBLE, 10.0, "plot redraws per second", unit="Hz", range=(0.5, 60.0)),
        Param("window", DOUBLE, 5.0, "seconds of signal in the plot", unit="s", range=(0.5, 120.0)),
        Param("png_path", STRING, "walker_monitor.png", "where the figure is saved"),
        Param("save_png_at_end", BOOL, False, "save the figure as PNG when the monitor ends"),
    ),
)


def main(argv: list[str] | None = None) -> int:
    """The console script: ``--help`` from :data:`SPEC` alone, else
    :func:`walker_analysis.nodes.console_monitor.main`."""
    return launch(SPEC, "walker_analysis.nodes.console_monitor", argv)
