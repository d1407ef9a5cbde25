"""The Foxglove view (walker-foxglove) over real DDS and a real WebSocket, both on 127.0.0.1 only.

A WebSocket client of the test's own speaks the Foxglove protocol (subprotocol ``foxglove.sdk.v1``: JSON
``serverInfo``/``advertise``, ``subscribe``; binary message data = opcode 1, subscription id, log time,
payload) during a simulated trial: it decodes the CDR of ``walker/ground_truth/steps`` with rosbags'
typestore and the protobuf ``foxglove.SceneUpdate`` with the schema the server advertised, and compares the
scene's leg angles with the ground truth state it received on the same connection. Bad input: a port in use,
a client that vanishes mid-stream.
"""

import asyncio
import base64
import bisect
import json
import math
import re
import socket
import struct
import sys
import time
from pathlib import Path

import pytest

websockets = pytest.importorskip("websockets")
pytest.importorskip("foxglove")

from walker_ros import contract as C  # noqa: E402

FOXGLOVE = [sys.executable, "-m", "walker_analysis.nodes.foxglove_node"]
SIM = [str(Path(sys.executable).with_name("walker-sim"))]
SETTLED_PERIOD = 0.49075  # s, settled gait of table5_1 from (5.1) (docs/physics.md)


def _server_url(node, timeout=20.0):
    """The ws:// address the node logs once it is serving."""
    node.wait_for_output("Foxglove WebSocket server at ws://", timeout=timeout, stream="stderr")
    return re.search(r"server at (ws://127\.0\.0\.1:\d+)", node.stderr_text()).group(1)


class FoxgloveClient:
    """Minimal Foxglove WebSocket protocol client (what the Foxglove app does on connect)."""

    def __init__(self, ws):
        self.ws = ws
        self.channels = {}  # topic -> advertised channel (dict)
        self.sub_topic = {}  # subscription id -> topic
        self.messages = {}  # topic -> [(log_time_ns, payload bytes)]
        self.closed = None  # why the server closed the connection, if it did

    @classmethod
    async def connect(cls, url):
        ws = await websockets.connect(url, subprotocols=["foxglove.sdk.v1"], max_size=None)
        return cls(ws)

    async def pump(self, seconds, until=None):
        end = time.monotonic() + seconds
        while time.monotonic() < end and not (until and until()):
            try:
                frame = await asyncio.wait_for(self.ws.recv(), timeout=max(0.01, end - time.monotonic()))
            except asyncio.TimeoutError:
                break
            except websockets.exceptions.ConnectionClosed as exc:
                self.closed = exc  # the assertions on what arrived decide
                break
            if isinstance(frame, str):
                msg = json.loads(frame)
                if msg.get("op") == "advertise":
                    for ch in msg["channels"]:
                        self.channels[ch["topic"]] = ch
            elif frame[0] == 1:
                sub, log_time = struct.unpack_from("<IQ", frame, 1)
                self.messages.setdefault(self.sub_topic[sub], []).append((log_time, bytes(frame[13:])))

    async def subscribe(self, *topics):
        subs = []
        for topic in topics:
            sid = len(self.sub_topic) + 1
            self.sub_topic[sid] = topic
            subs.append({"id": sid, "channelId": self.channels[topic]["id"]})
        await self.ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))

    def count(self, topic):
        return len(self.messages.get(topic, []))


def _protobuf_class(channel, full_name):
    """Message class of a protobuf channel from the FileDescriptorSet the server advertised."""
    from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

    fds = descriptor_pb2.FileDescriptorSet.FromString(base64.b64decode(channel["schema"]))
    pool = descriptor_pool.DescriptorPool()
    for fd in fds.file:
        pool.Add(fd)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(full_name))


def _ramp_angle_of_leg(points, ramp_angle):
    """Leg angle from the ramp normal of a leg line (hip -> leg end) drawn in the world frame (z up)."""
    (x0, z0), (x1, z1) = [(p.x, p.z) for p in points[:2]]
    c, s = math.cos(ramp_angle), math.sin(ramp_angle)
    dx, dz = x1 - x0, z1 - z0
    along, normal = dx * c - dz * s, dx * s + dz * c  # world -> ramp frame (inverse of ramp_to_world)
    return math.atan2(along, -normal)


def test_foxglove_serves_steps_and_scene_during_a_trial(ros_node, tmp_path):
    from rosbags.typesys import Stores, get_typestore  # noqa: F401 - rosbags is what decodes the CDR here

    from walker_daq.bags.typestore import walker_typestore
    from walker_sim.params import load_params

    store = walker_typestore()
    ramp_angle = load_params("table5_1").ramp_angle
    mcap_path = tmp_path / "view.mcap"
    fox = ros_node(
        FOXGLOVE
        + [
            "--ros-args",
            "-p",
            "port:=0",
            "-p",
            "params:=table5_1",
            "-p",
            "scene_rate:=20.0",
            "-p",
            f"mcap_output:={mcap_path}",
        ],
        name="foxglove",
    )
    url = _server_url(fox)
    # a second view as on the rig: encoders + inclinometer only (what a replayed rig bag carries)
    rig = ros_node(
        FOXGLOVE
        + [
            "--ros-args",
            "-p",
            "port:=0",
            "-p",
            "params:=table5_1",
            "-p",
            "scene_rate:=20.0",
            "-p",
            f"topics:=[{C.ENCODERS.name},{C.INCLINOMETER.name}]",
        ],
        name="foxglove_rig",
    )
    rig_url = _server_url(rig)
    sim = ros_node(
        SIM
        + [
            "--ros-args",
            "-p",
            "params:=table5_1",
            "-p",
            "duration:=10.0",
            "-p",
            "rate_factor:=1.5",
            "-p",
            "wait_for_subscribers:=1",
        ],
        name="sim",
    )

    async def run():
        # a first client that vanishes mid-stream (no close frame): the server must go on
        dropped = await FoxgloveClient.connect(url)
        await dropped.pump(3.0, until=lambda: C.FOXGLOVE_SCENE in dropped.channels)
        await dropped.subscribe(C.GROUND_TRUTH_STATE.bag_name, C.FOXGLOVE_SCENE)
        # (the simulator starts its trial once it has subscribers; a loaded machine can take a while)
        await dropped.pump(45.0, until=lambda: dropped.count(C.GROUND_TRUTH_STATE.bag_name) > 50)
        assert dropped.count(C.GROUND_TRUTH_STATE.bag_name) > 50, "no ground truth before the drop"
        dropped.ws.transport.abort()

        client = await FoxgloveClient.connect(url)
        await client.pump(3.0, until=lambda: C.FOXGLOVE_SCENE in client.channels)
        steps = C.GROUND_TRUTH_STEPS.bag_name
        for topic, schema in (
            (C.GROUND_TRUTH_STEPS.bag_name, "walker_msgs/msg/GaitStep"),
            (C.ENCODERS.bag_name, "sensor_msgs/msg/JointState"),
            (C.GROUND_TRUTH_STATE.bag_name, "walker_msgs/msg/ModelState"),
        ):
            ch = client.channels[topic]
            assert (ch["encoding"], ch["schemaName"], ch["schemaEncoding"]) == ("cdr", schema, "ros2msg")
        assert "MSG: std_msgs/Header" in client.channels[steps]["schema"]
        await client.subscribe(steps, C.GROUND_TRUTH_STATE.bag_name, C.FOXGLOVE_SCENE)
        rig_client = await FoxgloveClient.connect(rig_url)
        await rig_client.pump(3.0, until=lambda: C.FOXGLOVE_SCENE in rig_client.channels)
        assert C.GROUND_TRUTH_STATE.bag_name not in rig_client.channels
        await rig_client.subscribe(C.FOXGLOVE_SCENE)
        # both clients read at once (a client that is not read fills its backlog at the server, which then drops)
        await asyncio.gather(
            client.pump(40.0, until=lambda: client.count(steps) >= 8 and client.count(C.FOXGLOVE_SCENE) >= 20),
            rig_client.pump(40.0, until=lambda: client.count(steps) >= 8 and rig_client.count(C.FOXGLOVE_SCENE) >= 20),
        )
        assert client.closed is None and rig_client.closed is None, (client.closed, rig_client.closed)
        await client.ws.close()
        await rig_client.ws.close()
        return client, rig_client

    client, rig_client = asyncio.run(run())
    assert fox.running(), fox.describe()
    assert re.search(r"client \d+ left", fox.stderr_text()), "the vanished client is logged"

    # steps: CDR GaitStep with the right period
    gait_steps = [
        store.deserialize_cdr(p, "walker_msgs/msg/GaitStep") for _, p in client.messages[C.GROUND_TRUTH_STEPS.bag_name]
    ]
    assert len(gait_steps) >= 8
    times = [s.heel_strike_time.sec + s.heel_strike_time.nanosec * 1e-9 for s in gait_steps]
    pairs = [
        (b, tb - ta)
        for a, b, ta, tb in zip(gait_steps, gait_steps[1:], times, times[1:])
        if b.step_index == a.step_index + 1
    ]
    assert len(pairs) >= 6
    for step, between in pairs:
        assert step.step_period == pytest.approx(between, abs=1e-6)
    assert gait_steps[-1].step_period == pytest.approx(SETTLED_PERIOD, rel=0.02)
    assert {s.header.frame_id for s in gait_steps} == {"ramp"}

    # scene: leg angles of the drawn legs and of the metadata = the ground truth at the scene's stamp
    truth = {}
    for _, payload in client.messages[C.GROUND_TRUTH_STATE.bag_name]:
        state = store.deserialize_cdr(payload, "walker_msgs/msg/ModelState")
        truth[state.header.stamp.sec * 1_000_000_000 + state.header.stamp.nanosec] = state
    SceneUpdate = _protobuf_class(client.channels[C.FOXGLOVE_SCENE], "foxglove.SceneUpdate")
    matched = 0
    for _, payload in client.messages[C.FOXGLOVE_SCENE]:
        update = SceneUpdate.FromString(payload)
        walker = next(e for e in update.entities if e.id == "walker")
        meta = {kv.key: kv.value for kv in walker.metadata}
        assert meta["source"] == "ground_truth"
        state = truth.get(int(meta["stamp_ns"]))
        if state is None:
            continue  # that sample was published before the client subscribed
        matched += 1
        assert float(meta["theta1"]) == pytest.approx(state.theta1, abs=1e-12)
        assert float(meta["theta2"]) == pytest.approx(state.theta2, abs=1e-12)
        legs = [line for line in walker.lines if len(line.points) == 2]
        assert _ramp_angle_of_leg(legs[0].points, ramp_angle) == pytest.approx(state.theta1, abs=1e-5)
        assert _ramp_angle_of_leg(legs[1].points, ramp_angle) == pytest.approx(state.theta2, abs=1e-5)
        assert {e.id for e in update.entities} == {"ramp", "walker", "heel_strikes"}
    assert matched >= 10
    last = SceneUpdate.FromString(client.messages[C.FOXGLOVE_SCENE][-1][1])
    strikes = next(e for e in last.entities if e.id == "heel_strikes")
    assert len(strikes.cubes) >= 3, "the true heel strikes are marked on the ramp"

    # the rig's view: leg 1 from the inclinometer, leg 2 = leg 1 - alpha; alpha is the encoders' (7200 counts/rev)
    # (the test's client may lose ground-truth samples under load: compare with the nearest one within 5 ms,
    # allowing for alpha's change over the gap at the true rate)
    stamps = sorted(truth)
    quantum = 2 * math.pi / 7200
    matched = 0
    for _, payload in rig_client.messages[C.FOXGLOVE_SCENE]:
        walker = next(e for e in SceneUpdate.FromString(payload).entities if e.id == "walker")
        meta = {kv.key: kv.value for kv in walker.metadata}
        assert meta["source"] == "sensors"
        ns = int(meta["stamp_ns"])
        k = bisect.bisect_left(stamps, ns)
        near = min(stamps[max(0, k - 1) : k + 1], key=lambda t: abs(t - ns), default=None)
        if near is None or abs(near - ns) > 5_000_000:
            continue
        state, gap = truth[near], abs(near - ns) * 1e-9
        matched += 1
        alpha = float(meta["theta1"]) - float(meta["theta2"])
        rate = abs(state.theta1_dot - state.theta2_dot)
        assert alpha == pytest.approx(state.theta1 - state.theta2, abs=2 * quantum + 1.5 * rate * gap)
        # (leg 1 itself is the inclinometer's reading: tens of degrees off at a heel strike, no bound to test)
    assert matched >= 5
    sim.stop()

    # the same served channels in the mcap file (what the layout reads on a recorded trial)
    assert fox.stop() == 0
    from mcap.reader import make_reader

    with open(mcap_path, "rb") as f:
        summary = make_reader(f).get_summary()
    channels = {c.topic: c for c in summary.channels.values()}
    schemas = summary.schemas
    assert schemas[channels[C.GROUND_TRUTH_STEPS.bag_name].schema_id].encoding == "ros2msg"
    assert schemas[channels[C.FOXGLOVE_SCENE].schema_id].name == "foxglove.SceneUpdate"
    counts = summary.statistics.channel_message_counts
    for topic in (C.GROUND_TRUTH_STEPS.bag_name, C.FOXGLOVE_SCENE, C.FOXGLOVE_SIGNALS, C.ENCODERS.bag_name):
        assert counts.get(channels[topic].id, 0) > 0, topic


def test_port_in_use_is_logged_and_retried(ros_node):
    """A taken port: one clear error line, the node keeps running and binds once the port is free."""
    blocker = socket.socket()
    blocker.bind(("127.0.0.1", 0))
    blocker.listen(1)
    port = blocker.getsockname()[1]
    try:
        fox = ros_node(FOXGLOVE + ["--ros-args", "-p", f"port:={port}", "-p", "retry_period:=0.5"], name="foxglove")
        fox.wait_for_output(f"port {port} on 127.0.0.1 is in use", timeout=20.0, stream="stderr")
        time.sleep(1.5)
        assert fox.running(), fox.describe()
        assert fox.stderr_text().count("is in use") == 1, "the error is not repeated at every retry"
    finally:
        blocker.close()
    assert _server_url(fox, timeout=10.0) == f"ws://127.0.0.1:{port}"
    assert fox.stop() == 0


@pytest.mark.parametrize(
    "arg, field",
    [
        ("host:=not-an-address", "host"),
        ("topics:=[walker/encoderz]", "topics"),
        ("scene_source:=truth", "scene_source"),
        ("params:=no_such_set", "params"),
    ],
)
def test_bad_input_refuses_to_start(ros_node, arg, field):
    fox = ros_node(FOXGLOVE + ["--ros-args", "-p", arg, "-p", "port:=0"], name="foxglove")
    assert fox.wait(20.0) == 2
    err = fox.stderr_text()
    assert f"refusing to start: {field}:" in err or f"refusing to start: parameter '{field}':" in err
