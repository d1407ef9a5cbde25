"""The Foxglove layout file and the 3-D scene geometry (no ROS, no network)."""

import json
import math

import numpy as np
import pytest

pytest.importorskip("foxglove")

from walker_analysis.visual import layout  # noqa: E402
from walker_analysis.visual.scene import (  # noqa: E402
    SensorPoseEstimator,
    WalkerPose,
    WalkerScene,
    choose_pose,
    contact_point,
    foot_arc_points,
    leg_points,
    pose_from_ground_truth,
    ramp_to_world,
)
from walker_ros import contract  # noqa: E402
from walker_sim.params import load_params  # noqa: E402


def test_committed_layout_is_the_generated_one():
    assert layout.LAYOUT_PATH.read_text(encoding="utf-8") == layout.layout_json(), (
        "regenerate with: python -m walker_analysis.visual.layout"
    )


def test_layout_reads_only_served_topics():
    data = json.loads(layout.LAYOUT_PATH.read_text(encoding="utf-8"))
    topics = layout.plotted_topics(data)
    served = set(contract.FOXGLOVE_CHANNELS)
    served |= {t.bag_name for t in contract.TOPICS}
    assert topics <= served, topics - served
    # the panels the issue asks for
    kinds = {p.get("panelType") for p in _panels(data["content"])}
    assert {"Plot", "ThreeDee", "DiagnosticsSummary"} <= kinds
    per_step = [p for p in _panels(data["content"]) if p.get("config", {}).get("xAxisVal") == "custom"]
    fields = {s["value"] for p in per_step for s in p["config"]["paths"]}
    for f in ("step_period", "step_length", "hip_velocity"):
        assert {f"{contract.GAIT_STEPS.bag_name}.{f}", f"{contract.GROUND_TRUTH_STEPS.bag_name}.{f}"} <= fields


def _panels(node):
    if node.get("type") == "panel":
        yield node
    for item in node.get("items", []):
        yield from _panels(item["content"])


@pytest.fixture(scope="module")
def walker():
    return load_params("table5_1")


def test_arc_foot_geometry(walker):
    """The arc foot passes through the leg end, its lowest point is the (2.14) contact point."""
    p = walker.replace(foot_offset=0.1)
    for theta in (-0.3, 0.0, 0.2):
        arc = foot_arc_points(p, 0.0, 0.5, theta, n=2001)
        _, end = leg_points(p, 0.0, 0.5, theta)
        assert np.min(np.hypot(arc[:, 0] - end[0], arc[:, 1] - end[1])) < 1e-3
        cx, cy = contact_point(p, 0.0, 0.5, theta)
        # (2.14) written out independently
        assert cx == pytest.approx(p.leg_length * math.sin(theta) - p.foot_radius * math.sin(theta - p.foot_offset))
        assert 0.5 - cy == pytest.approx(
            p.leg_length * math.cos(theta) - p.foot_radius * (math.cos(theta - p.foot_offset) - 1.0)
        )
        lowest = arc[np.argmin(arc[:, 1])]
        assert lowest == pytest.approx([cx, cy], abs=1e-4)


def test_ramp_to_world_descends(walker):
    X, Z = ramp_to_world(np.array([0.0, 1.0]), np.array([0.0, 0.0]), walker.ramp_angle)
    assert Z[1] - Z[0] == pytest.approx(-math.sin(walker.ramp_angle))
    assert X[1] - X[0] == pytest.approx(math.cos(walker.ramp_angle))


def test_sensor_pose_rolls_the_stance_foot(walker):
    """theta1 = inclination, theta2 = theta1 - alpha; the hip above the stance foot advances by the rolling
    distance: for delta = 0 a stance leg going from +a to -a moves the hip 2 a rho + 2 (l - rho) sin a."""
    p = walker.replace(foot_offset=0.0)
    est = SensorPoseEstimator(p)
    a = 0.15
    thetas = np.linspace(a, -a, 301)
    poses = [est.update(k, alpha=th - (-0.5), inclination=th) for k, th in enumerate(thetas)]  # leg 2 far ahead
    assert all(pose.theta2 == pytest.approx(-0.5) for pose in poses)
    assert all(pose.contact1 and not pose.contact2 for pose in poses[1:-1])
    travel = poses[-1].x_hip - poses[0].x_hip
    assert travel == pytest.approx(2 * a * p.foot_radius + 2 * (p.leg_length - p.foot_radius) * math.sin(a), rel=1e-9)
    for pose in poses:  # the stance foot touches the ramp
        assert contact_point(p, pose.x_hip, pose.y_hip, pose.theta1)[1] == pytest.approx(0.0, abs=1e-12)


def test_scene_update_from_ground_truth(walker):
    class State:
        x_hip, y_hip, theta1, theta2 = 1.2, 0.41, 0.1, -0.12
        normal_force, stance_leg, double_support = [5.0, 0.0], 1, False

    pose = pose_from_ground_truth(123_000_000_456, State())
    assert (pose.contact1, pose.contact2) == (True, False)
    scene = WalkerScene(walker)
    scene.add_heel_strike(pose, 1)
    update = scene.scene_update(pose)
    assert len(update.encode()) > 100
    impact = State()
    impact.normal_force = [math.nan, math.nan]
    impact.stance_leg = 2
    assert pose_from_ground_truth(0, impact).contact2 and not pose_from_ground_truth(0, impact).contact1


def test_the_scene_keeps_the_ground_truth_after_a_simulated_trial_ends():
    """auto: the ground truth while fresh or published; once it stops it stays the scene (a finished simulated
    trial), unless the sensors go on without it (a rig after the simulator); no ground truth: the sensors."""
    truth = WalkerPose(1, 0.0, 0.4, 0.1, -0.1, True, False, "ground_truth")
    sensed = WalkerPose(2, 0.0, 0.4, 0.1, -0.1, True, False, "sensors")
    fresh = 0.5
    assert choose_pose(truth, 0.1, 0, sensed, 0.0, fresh) is truth  # fresh
    assert choose_pose(truth, 3.0, 1, sensed, 2.9, fresh) is truth  # stale, but a simulator publishes it
    assert choose_pose(None, math.inf, 1, sensed, math.inf, fresh) is None  # a ground truth on its way
    assert choose_pose(truth, 3.0, 0, sensed, 0.001, fresh) is truth  # the trial has ended: both stopped
    assert choose_pose(truth, 3.0, 0, sensed, 2.9, fresh) is sensed  # the sensors went on without it
    assert choose_pose(None, math.inf, 0, sensed, math.inf, fresh) is sensed  # the rig: no ground truth
