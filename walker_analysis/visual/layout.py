"""The Foxglove layout of a walker trial, built with ``foxglove.layouts`` (foxglove-sdk).

``python -m walker_analysis.visual.layout [PATH]`` writes it (default: the repository's
``walker_analysis/foxglove/walker_layout.json``, installed to ``share/walker_analysis/foxglove/``);
``test/test_foxglove_layout.py`` checks that the committed file is what this module builds and that every
topic it plots is one the Foxglove node serves (or a contract topic in a bag).

Panels: alpha and |a| against time with the measured (and true) heel strikes as points; step period,
step length and hip velocity against step index, measured (walker/gait/steps) and true
(walker/ground_truth/steps); the 3-D scene (walker_foxglove's /walker/foxglove/scene, following the hip);
the diagnostics of every node. Time series use ``header.stamp``, so the plots are the same live and on a
recorded bag.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import foxglove.layouts as fl

from walker_ros import contract as C

LAYOUT_PATH = Path(__file__).resolve().parents[1] / "foxglove" / "walker_layout.json"

# the Foxglove node's own channels (not ROS topics) and the contract topics the layout plots, by bag name
SIGNALS = C.FOXGLOVE_SIGNALS
HEEL_STRIKES = C.FOXGLOVE_HEEL_STRIKES
TRUE_HEEL_STRIKES = C.FOXGLOVE_TRUE_HEEL_STRIKES
SCENE = C.FOXGLOVE_SCENE
TF = C.FOXGLOVE_TF
STEPS = C.GAIT_STEPS.bag_name
TRUE_STEPS = C.GROUND_TRUTH_STEPS.bag_name
DIAGNOSTICS = C.DIAGNOSTICS.bag_name

MEASURED, TRUE = "#1f77b4", "#7f3fbf"


def _time_series(value: str, label: str, color: str, *, points: bool = False) -> fl.PlotSeries:
    return fl.PlotSeries(
        value=value,
        label=label,
        color=color,
        timestamp_method="headerStamp",
        show_line=not points,
        line_size=1.0 if not points else None,
    )


def _per_step(field: str, label: str) -> fl.PlotPanel:
    return fl.PlotPanel(
        title=f"{label} vs step index",
        config=fl.PlotConfig(
            x_axis_val="custom",
            x_axis_label="step index",
            y_axis_label=label,
            show_legend=True,
            legend_display="floating",
            paths=[
                fl.PlotSeries(
                    value=f"{STEPS}.{field}",
                    x_value_path=f"{STEPS}.step_index",
                    label="measured",
                    color=MEASURED,
                    show_line=True,
                ),
                fl.PlotSeries(
                    value=f"{TRUE_STEPS}.{field}",
                    x_value_path=f"{TRUE_STEPS}.step_index",
                    label="true",
                    color=TRUE,
                    show_line=True,
                    line_style="dashed",
                ),
            ],
        ),
    )


def build_layout() -> fl.Layout:
    alpha = fl.PlotPanel(
        title="alpha (rad) with heel strikes",
        config=fl.PlotConfig(
            x_axis_val="timestamp",
            time_window_mode="sliding",
            following_view_width=5.0,
            show_legend=True,
            legend_display="floating",
            y_axis_label="alpha, rad",
            paths=[
                _time_series(f"{SIGNALS}.alpha", "alpha = encoder leg1 - leg2", MEASURED),
                _time_series(f"{HEEL_STRIKES}.alpha", "heel strike (measured)", "#2ca02c", points=True),
                _time_series(f"{TRUE_HEEL_STRIKES}.alpha", "heel strike (true)", TRUE, points=True),
            ],
        ),
    )
    accel = fl.PlotPanel(
        title="|a| (m/s^2) with heel strikes",
        config=fl.PlotConfig(
            x_axis_val="timestamp",
            time_window_mode="sliding",
            following_view_width=5.0,
            show_legend=True,
            legend_display="floating",
            y_axis_label="|a|, m/s^2",
            paths=[
                _time_series(f"{SIGNALS}.accel_norm", "|a| (peak per sample sent)", "#d62728"),
                _time_series(f"{HEEL_STRIKES}.accel_norm", "heel strike (measured)", "#2ca02c", points=True),
                _time_series(f"{TRUE_HEEL_STRIKES}.accel_norm", "heel strike (true)", TRUE, points=True),
            ],
        ),
    )
    scene = fl.ThreeDeePanel(
        title="walker (3-D)",
        config=fl.ThreeDeeConfig(
            follow_tf="walker_hip",
            follow_mode="follow-position",
            camera_state=fl.ThreeDeeCameraState(
                distance=1.6, perspective=True, phi=80.0, theta_offset=-90.0, target_offset=(0.0, 0.0, 0.0)
            ),
            topics={SCENE: fl.BaseRendererSceneUpdateTopicSettings(visible=True)},
        ),
    )
    diagnostics = fl.DiagnosticsSummaryPanel(
        title="diagnostics", config=fl.DiagnosticsSummaryConfig(topic_to_render=DIAGNOSTICS, sort_by_level=True)
    )
    left = fl.SplitContainer(
        direction="column",
        items=[
            fl.SplitItem(content=alpha),
            fl.SplitItem(content=accel),
            fl.SplitItem(
                content=fl.SplitContainer(
                    direction="row",
                    items=[
                        fl.SplitItem(content=_per_step("step_period", "step period, s")),
                        fl.SplitItem(content=_per_step("step_length", "step length, m")),
                        fl.SplitItem(content=_per_step("hip_velocity", "hip velocity, m/s")),
                    ],
                )
            ),
        ],
    )
    right = fl.SplitContainer(
        direction="column",
        items=[fl.SplitItem(proportion=2, content=scene), fl.SplitItem(proportion=1, content=diagnostics)],
    )
    return fl.Layout(
        content=fl.SplitContainer(
            direction="row", items=[fl.SplitItem(proportion=3, content=left), fl.SplitItem(proportion=2, content=right)]
        )
    )


def layout_json() -> str:
    """The layout as the JSON file the Foxglove app imports (indented, stable key order)."""
    return json.dumps(json.loads(build_layout().to_json()), indent=2) + "\n"


def plotted_topics(layout: dict) -> set[str]:
    """Every topic a layout's panels read (plot series and x paths, 3-D topics, diagnostics)."""
    found: set[str] = set()

    def walk(node: object) -> None:
        if isinstance(node, dict):
            for key, value in node.items():
                if key in ("value", "xValuePath") and isinstance(value, str) and value.startswith("/"):
                    found.add(value.split(".", 1)[0])
                elif key == "topicToRender" and isinstance(value, str):
                    found.add(value)
                elif key == "topics" and isinstance(value, dict):
                    found.update(value)
                walk(value)
        elif isinstance(node, list):
            for item in node:
                walk(item)

    walk(layout)
    return found


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    path = Path(args[0]) if args else LAYOUT_PATH
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(layout_json(), encoding="utf-8")
    print(path)
    return 0


if __name__ == "__main__":
    sys.exit(main())
