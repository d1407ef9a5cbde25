"""The parameter table of the live gait analysis node ``walker_analysis`` (no rclpy, no numba: ``--help``,
the docs and the params-file test read it). The detector defaults are :class:`DetectorConfig`'s
(test/test_param_tables.py checks that they agree)."""

from __future__ import annotations

from walker_ros.param_table import AT_ONCE, DOUBLE, INTEGER, STRING, NodeSpec, Param, launch

SPEC = NodeSpec(
    name="walker_analysis",
    executables=("walker-analysis", "ros2 run walker_analysis analysis"),
    summary="Live gait measures from the sensor topics: walker/gait/steps, walker/gait/summary and /diagnostics.",
    params=(
        Param(
            "params",
            STRING,
            "",
            "walker parameter set for the geometry (e.g. table5_1); empty = use "
            "leg_length/foot_radius/foot_offset; a replayed trial's metadata wins over both",
            applies=AT_ONCE,
        ),
        Param("leg_length", DOUBLE, 0.4143, "leg length l", unit="m", range=(0.01, 5.0), applies=AT_ONCE),
        Param("foot_radius", DOUBLE, 0.086, "foot radius rho", unit="m", range=(0.001, 5.0), applies=AT_ONCE),
        Param("foot_offset", DOUBLE, 0.0, "foot offset delta", unit="rad", range=(-1.5, 1.5), applies=AT_ONCE),
        Param(
            "threshold_ratio",
            DOUBLE,
            2.0,
            "heel-strike candidate when |a| > ratio x running level",
            range=(1.05, 100.0),
            applies=AT_ONCE,
        ),
        Param(
            "level_time_constant",
            DOUBLE,
            1.0,
            "running level time constant",
            unit="s",
            range=(0.01, 100.0),
            applies=AT_ONCE,
        ),
        Param(
            "refractory_fraction",
            DOUBLE,
            0.5,
            "refractory period as a fraction of the expected step period",
            range=(0.01, 0.99),
            applies=AT_ONCE,
        ),
        Param(
            "expected_step_period",
            DOUBLE,
            0.5,
            "step period assumed before one is measured",
            unit="s",
            range=(0.05, 5.0),
            applies=AT_ONCE,
        ),
        Param(
            "confirm_window", DOUBLE, 0.015, "peak confirmation window", unit="s", range=(0.001, 0.2), applies=AT_ONCE
        ),
        Param(
            "max_gap",
            DOUBLE,
            0.1,
            "a longer pause in the accelerometer data breaks the step chain",
            unit="s",
            range=(0.002, 10.0),
            applies=AT_ONCE,
        ),
        Param(
            "max_step_period",
            DOUBLE,
            1.5,
            "a longer interval between strikes is no step",
            unit="s",
            range=(0.1, 10.0),
            applies=AT_ONCE,
        ),
        Param(
            "fall_timeout",
            DOUBLE,
            2.0,
            "no heel strike for this long while data arrives = walker stopped or fell",
            unit="s",
            range=(0.1, 100.0),
            applies=AT_ONCE,
        ),
        Param(
            "stale_timeout",
            DOUBLE,
            0.5,
            "no sensor message for this long (node clock) after data came = stale",
            unit="s",
            range=(0.01, 100.0),
            applies=AT_ONCE,
        ),
        Param(
            "summary_window",
            INTEGER,
            10,
            "steps in the running summary",
            unit="steps",
            range=(1, 100000),
            applies=AT_ONCE,
        ),
    ),
)


def main(argv: list[str] | None = None) -> int:
    """The console script: ``--help`` from :data:`SPEC` alone, else
    :func:`walker_analysis.nodes.analysis_node.main`."""
    return launch(SPEC, "walker_analysis.nodes.analysis_node", argv)
