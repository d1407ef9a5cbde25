"""3-D scene of the compass-gait walker for Foxglove (ROS-free): ramp, two legs with arc feet, hip mass,
contact points and the last heel strikes, as a ``foxglove.SceneUpdate``.

Geometry. The pose of the walker is given in the ramp frame of the topic contract (x down the ramp, y along
the ramp normal, leg angles from the ramp normal, positive when the foot is ahead of the hip). A leg of
length l ends in an arc foot of radius rho whose centre lies rho from the leg end, rotated back by the foot
offset delta; the contact point of (2.14) is the lowest point of that circle
(:func:`walker_sim.hunt_crossley.foot_geometry` is used for it, not recomputed here). The scene is drawn in
a ``world`` frame with z up: the ramp plane descends along +x by the ramp angle gamma, legs sit either side of
the sagittal plane (leg 1 at +y).

Two ways to get a pose:

* simulation (and a replayed simulated trial): the ground truth ``walker/ground_truth/state``
  (:func:`pose_from_ground_truth`);
* the rig (and any replayed bag): leg 1's angle from the inclinometer and the inner-leg angle
  alpha = encoder leg1 - leg2 from the encoders (theta2 = theta1 - alpha); the hip is placed above the
  lower foot, which rolls without slipping (:class:`SensorPoseEstimator`).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import Any

import numpy as np

from walker_sim.hunt_crossley import foot_geometry
from walker_sim.params import WalkerParams

__all__ = [
    "WalkerPose",
    "SensorPoseEstimator",
    "WalkerScene",
    "pose_from_ground_truth",
    "choose_pose",
    "ramp_to_world",
    "leg_points",
    "foot_arc_points",
    "contact_point",
    "SCENE_FRAME",
    "HIP_FRAME",
]

SCENE_FRAME = "world"
HIP_FRAME = "walker_hip"
LEG_SPACING = 0.06  # m between the two legs' planes (for the picture only: the model is planar)
FOOT_ARC_HALF_ANGLE = 0.6  # rad of the arc foot drawn either side of the leg end
DOUBLE_SUPPORT_GAP = 0.002  # m: both contact points this close to the ramp count as double support (sensors)


@dataclass(frozen=True)
class WalkerPose:
    """Planar pose of the walker in the ramp frame (m, rad) and which feet touch the ramp."""

    stamp_ns: int
    x_hip: float
    y_hip: float
    theta1: float
    theta2: float
    contact1: bool
    contact2: bool
    source: str  # "ground_truth" or "sensors"


def ramp_to_world(x: np.ndarray | float, y: np.ndarray | float, ramp_angle: float) -> tuple[np.ndarray, np.ndarray]:
    """(x along the ramp, y along its normal) -> (X horizontal forward, Z up), m: a rotation by the ramp angle."""
    c, s = math.cos(ramp_angle), math.sin(ramp_angle)
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    return x * c + y * s, -x * s + y * c


def contact_point(p: WalkerParams, x_hip: float, y_hip: float, theta: float) -> tuple[float, float]:
    """Contact point (lowest foot point) of a leg at angle ``theta`` in the ramp frame, m (2.14)."""
    cx, cy = foot_geometry(p.as_array(), float(theta))
    return x_hip + cx, y_hip - cy


def leg_points(
    p: WalkerParams, x_hip: float, y_hip: float, theta: float
) -> tuple[tuple[float, float], tuple[float, float]]:
    """Hip and leg end (where the arc foot is attached) in the ramp frame, m."""
    return (x_hip, y_hip), (x_hip + p.leg_length * math.sin(theta), y_hip - p.leg_length * math.cos(theta))


def foot_arc_points(p: WalkerParams, x_hip: float, y_hip: float, theta: float, n: int = 13) -> np.ndarray:
    """Points (n, 2) of the arc foot in the ramp frame, m: the circle of radius rho through the leg end whose
    lowest point is the contact point of (2.14), spanning +-FOOT_ARC_HALF_ANGLE around the leg end."""
    cx, cy = contact_point(p, x_hip, y_hip, theta)
    centre = np.array([cx, cy + p.foot_radius])
    phi = (theta - p.foot_offset) + np.linspace(-FOOT_ARC_HALF_ANGLE, FOOT_ARC_HALF_ANGLE, n)
    return centre + p.foot_radius * np.column_stack([np.sin(phi), -np.cos(phi)])


def pose_from_ground_truth(stamp_ns: int, state: Any) -> WalkerPose:
    """Pose from a ``walker_msgs/ModelState`` (any object with its fields): contact where the normal force
    is positive; the impact model (forces NaN) touches with its stance foot, both in double support."""
    forces = list(getattr(state, "normal_force", [math.nan, math.nan]))
    if all(math.isfinite(f) for f in forces):
        c1, c2 = forces[0] > 0.0, forces[1] > 0.0
    else:
        stance = int(getattr(state, "stance_leg", 0))
        both = bool(getattr(state, "double_support", False))
        c1, c2 = both or stance == 1, both or stance == 2
    return WalkerPose(
        int(stamp_ns),
        float(state.x_hip),
        float(state.y_hip),
        float(state.theta1),
        float(state.theta2),
        c1,
        c2,
        "ground_truth",
    )


def choose_pose(
    gt_pose: WalkerPose | None,
    gt_age_s: float,
    gt_publishers: int,
    sensor_pose: WalkerPose | None,
    sensors_after_gt_s: float,
    fresh_s: float,
) -> WalkerPose | None:
    """The pose that drives the scene when its source is ``auto``.

    The ground truth while it is fresh (``gt_age_s`` < ``fresh_s``: wall s since its last message, e.g. a
    replayed simulated trial) or while a simulator publishes it (``gt_publishers``); never the sensors while a
    ground truth is on its way, so the scene does not jump. After the ground truth has stopped it stays, unless
    the sensors go on without it (``sensors_after_gt_s``: wall s from the last ground truth to the last sensor
    pose, at least ``fresh_s``: a rig after a simulated trial). Else the sensors' estimate (None: no pose yet).
    """
    if gt_pose is not None and gt_age_s < fresh_s:
        return gt_pose
    if gt_publishers > 0:
        return gt_pose
    if gt_pose is not None and sensors_after_gt_s < fresh_s:
        return gt_pose
    return sensor_pose


class SensorPoseEstimator:
    """Pose from the rig's sensors: theta1 = inclination, theta2 = theta1 - alpha (encoders).

    The hip sits above the lower foot (the stance foot, the one with the larger depth of (2.14)); while the
    stance foot rolls without slipping its contact point advances by -rho d(theta) along the ramp, and at a
    change of stance the new foot's contact point is where it touches. The walking distance is therefore a
    kinematic reconstruction (it drifts with the inclinometer's errors), the leg angles are measured.
    """

    def __init__(self, p: WalkerParams, x0: float = 0.0) -> None:
        self.p = p
        self._pv = p.as_array()
        self._stance: int | None = None
        self._contact_x = x0
        self._last_theta = 0.0
        self._x_hip = x0

    def reset(self, x0: float = 0.0) -> None:
        self._stance, self._contact_x, self._x_hip = None, x0, x0

    def update(self, stamp_ns: int, alpha: float, inclination: float) -> WalkerPose:
        th1 = float(inclination)
        th2 = th1 - float(alpha)
        (cx1, cy1), (cx2, cy2) = foot_geometry(self._pv, th1), foot_geometry(self._pv, th2)
        stance = 1 if cy1 >= cy2 else 2
        th_s, cx_s = (th1, cx1) if stance == 1 else (th2, cx2)
        if self._stance is None:
            self._contact_x = self._x_hip + cx_s
        elif stance != self._stance:
            self._contact_x = self._x_hip + cx_s  # the new stance foot touches where it is
        else:
            self._contact_x -= self.p.foot_radius * (th_s - self._last_theta)  # rolling without slipping
        self._stance, self._last_theta = stance, th_s
        self._x_hip = self._contact_x - cx_s
        y_hip = max(cy1, cy2)
        both = abs(cy1 - cy2) < DOUBLE_SUPPORT_GAP
        return WalkerPose(
            int(stamp_ns), self._x_hip, y_hip, th1, th2, both or stance == 1, both or stance == 2, "sensors"
        )


class WalkerScene:
    """Builds the ``foxglove.SceneUpdate`` of a pose, remembering the last ``max_heel_strikes`` heel strikes."""

    def __init__(self, p: WalkerParams, max_heel_strikes: int = 20) -> None:
        self.p = p
        self.heel_strikes: deque[tuple[float, str]] = deque(maxlen=max_heel_strikes)  # (x on the ramp, kind)

    def add_heel_strike(self, pose: WalkerPose, stance_leg: int, kind: str = "measured") -> float:
        """Mark a heel strike at the contact point of ``stance_leg`` (1/2) in ``pose``; returns its x, m."""
        theta = pose.theta1 if stance_leg == 1 else pose.theta2
        x, _ = contact_point(self.p, pose.x_hip, pose.y_hip, theta)
        self.heel_strikes.append((x, kind))
        return x

    def clear(self) -> None:
        self.heel_strikes.clear()

    # -- foxglove messages ---------------------------------------------------------------------------------
    def scene_update(self, pose: WalkerPose, label: str = ""):
        """The scene of ``pose``: entities ``ramp``, ``walker`` (legs, feet, hip, contact points) and
        ``heel_strikes``; the walker entity's metadata carries the pose (stamp_ns, x_hip, y_hip, theta1,
        theta2 in SI units) so a client can read it without parsing the geometry."""
        from foxglove.messages import (
            Color,
            CubePrimitive,
            KeyValuePair,
            LinePrimitive,
            LinePrimitiveLineType,
            Point3,
            Pose,
            Quaternion,
            SceneEntity,
            SceneUpdate,
            SpherePrimitive,
            TextPrimitive,
            Timestamp,
            Vector3,
        )

        p = self.p
        gam = p.ramp_angle
        stamp = Timestamp(pose.stamp_ns // 1_000_000_000, pose.stamp_ns % 1_000_000_000)
        identity = Pose(position=Vector3(x=0.0, y=0.0, z=0.0), orientation=Quaternion(x=0.0, y=0.0, z=0.0, w=1.0))

        def world(x: float, y: float, lateral: float = 0.0) -> Point3:
            X, Z = ramp_to_world(x, y, gam)
            return Point3(x=float(X), y=float(lateral), z=float(Z))

        def at(x: float, y: float, lateral: float = 0.0) -> Pose:
            X, Z = ramp_to_world(x, y, gam)
            return Pose(
                position=Vector3(x=float(X), y=float(lateral), z=float(Z)),
                orientation=Quaternion(x=0.0, y=math.sin(gam / 2), z=0.0, w=math.cos(gam / 2)),
            )

        # ramp: a 4 m slab under the walker (re-centred on whole metres, so it seems to stay put)
        length, thickness = 4.0, 0.02
        x_c = math.floor(pose.x_hip) + 0.5
        ramp = SceneEntity(
            timestamp=stamp,
            frame_id=SCENE_FRAME,
            id="ramp",
            cubes=[
                CubePrimitive(
                    pose=at(x_c, -thickness / 2),
                    size=Vector3(x=length, y=0.5, z=thickness),
                    color=Color(r=0.55, g=0.55, b=0.6, a=1.0),
                )
            ],
            lines=[
                LinePrimitive(
                    type=LinePrimitiveLineType.LineList,
                    pose=identity,
                    thickness=0.003,
                    points=[
                        q for k in range(-2, 3) for q in (world(x_c + k, 0.0005, -0.25), world(x_c + k, 0.0005, 0.25))
                    ],
                    color=Color(r=0.2, g=0.2, b=0.2, a=1.0),
                )
            ],
        )

        legs, spheres = [], []
        colours = (Color(r=0.1, g=0.4, b=0.9, a=1.0), Color(r=0.9, g=0.5, b=0.1, a=1.0))
        for k, (theta, touching) in enumerate(((pose.theta1, pose.contact1), (pose.theta2, pose.contact2))):
            lateral = LEG_SPACING / 2 if k == 0 else -LEG_SPACING / 2
            hip, end = leg_points(p, pose.x_hip, pose.y_hip, theta)
            legs.append(
                LinePrimitive(
                    type=LinePrimitiveLineType.LineStrip,
                    pose=identity,
                    thickness=0.012,
                    points=[world(*hip, lateral), world(*end, lateral)],
                    color=colours[k],
                )
            )
            arc = foot_arc_points(p, pose.x_hip, pose.y_hip, theta)
            legs.append(
                LinePrimitive(
                    type=LinePrimitiveLineType.LineStrip,
                    pose=identity,
                    thickness=0.008,
                    points=[world(ax, ay, lateral) for ax, ay in arc],
                    color=colours[k],
                )
            )
            if touching:
                cx, cy = contact_point(p, pose.x_hip, pose.y_hip, theta)
                spheres.append(
                    SpherePrimitive(
                        pose=at(cx, cy, lateral),
                        size=Vector3(x=0.015, y=0.015, z=0.015),
                        color=Color(r=0.9, g=0.1, b=0.1, a=1.0),
                    )
                )
        spheres.append(
            SpherePrimitive(
                pose=at(pose.x_hip, pose.y_hip),
                size=Vector3(x=0.05, y=0.05, z=0.05),
                color=Color(r=0.2, g=0.2, b=0.2, a=1.0),
            )
        )
        meta = [
            KeyValuePair(key=k, value=repr(v))
            for k, v in (
                ("stamp_ns", pose.stamp_ns),
                ("x_hip", pose.x_hip),
                ("y_hip", pose.y_hip),
                ("theta1", pose.theta1),
                ("theta2", pose.theta2),
            )
        ] + [KeyValuePair(key="source", value=pose.source)]
        texts = [
            TextPrimitive(
                pose=at(pose.x_hip, pose.y_hip + 0.12),
                billboard=True,
                font_size=14.0,
                scale_invariant=True,
                color=Color(r=0.0, g=0.0, b=0.0, a=1.0),
                text=label or pose.source,
            )
        ]
        walker = SceneEntity(
            timestamp=stamp, frame_id=SCENE_FRAME, id="walker", lines=legs, spheres=spheres, texts=texts, metadata=meta
        )
        strike_colours = {"measured": Color(r=0.1, g=0.7, b=0.2, a=1.0), "true": Color(r=0.5, g=0.1, b=0.7, a=1.0)}
        strikes = SceneEntity(
            timestamp=stamp,
            frame_id=SCENE_FRAME,
            id="heel_strikes",
            cubes=[
                CubePrimitive(
                    pose=at(x, 0.003, 0.1 if kind == "measured" else -0.1),
                    size=Vector3(x=0.01, y=0.04, z=0.006),
                    color=strike_colours.get(kind, strike_colours["measured"]),
                )
                for x, kind in self.heel_strikes
            ],
        )
        return SceneUpdate(entities=[ramp, walker, strikes])

    def hip_transform(self, pose: WalkerPose):
        """``world`` -> ``walker_hip`` (a frame for the 3-D panel to follow)."""
        from foxglove.messages import FrameTransform, Quaternion, Timestamp, Vector3

        X, Z = ramp_to_world(pose.x_hip, pose.y_hip, self.p.ramp_angle)
        return FrameTransform(
            timestamp=Timestamp(pose.stamp_ns // 1_000_000_000, pose.stamp_ns % 1_000_000_000),
            parent_frame_id=SCENE_FRAME,
            child_frame_id=HIP_FRAME,
            translation=Vector3(x=float(X), y=0.0, z=float(Z)),
            rotation=Quaternion(x=0.0, y=0.0, z=0.0, w=1.0),
        )
