"""The monitor shows a trial to its end: a ``finished`` event that overtakes the trial's last samples (a
backlog on a busy machine: events are few, samples many) ends it only once the samples up to the event's
stamp have been shown."""

import re
import sys
import time

from walker_ros import contract

T0 = 100.0  # s, the trial's first stamp
RATE = 1000.0  # Hz


def _stamp(t):
    from builtin_interfaces.msg import Time

    sec, ns = divmod(int(round(t * 1e9)), 10**9)
    return Time(sec=sec, nanosec=ns)


def test_a_finished_event_ahead_of_the_last_samples_waits_for_them(ros_node, rclpy_context, unique_name):
    import rclpy
    from sensor_msgs.msg import Imu, JointState

    from walker_msgs.msg import GaitStep, TrialEvent
    from walker_ros.qos import to_profile

    ns = "/" + unique_name
    monitor = ros_node(
        [sys.executable, "-m", "walker_analysis.nodes.console_monitor", "--ros-args", "-r", f"__ns:={ns}"],
        name="monitor",
    )
    node = rclpy.create_node("feeder", namespace=ns, context=rclpy_context)
    enc = node.create_publisher(JointState, contract.ENCODERS.name, to_profile(contract.ENCODERS))
    acc = node.create_publisher(Imu, contract.ACCELEROMETER.name, to_profile(contract.ACCELEROMETER))
    steps = node.create_publisher(GaitStep, contract.GAIT_STEPS.name, to_profile(contract.GAIT_STEPS))
    events = node.create_publisher(TrialEvent, contract.EVENTS.name, to_profile(contract.EVENTS))
    deadline = time.monotonic() + 60
    while not all(p.get_subscription_count() for p in (enc, acc, steps, events)):
        assert time.monotonic() < deadline and monitor.running(), monitor.describe()
        time.sleep(0.05)

    def samples(a, b):
        for k in range(int(a * RATE), int(b * RATE)):
            t = T0 + k / RATE
            j = JointState(name=["leg1", "leg2"], position=[0.2 * (k % 500) / 500, 0.0])
            j.header.stamp = _stamp(t)
            i = Imu()
            i.header.stamp = _stamp(t)
            i.linear_acceleration.y = 9.81
            enc.publish(j)
            acc.publish(i)
            if k % 20 == 0:
                time.sleep(0.01)  # about real time: no sample is dropped from the monitor's queue

    samples(0.0, 1.0)
    for n in range(1, 4):
        s = GaitStep(step_index=n, step_period=0.5, step_length=0.17, hip_velocity=0.4)
        s.heel_strike_time = _stamp(T0 + 0.25 * n)
        steps.publish(s)
    end = TrialEvent(
        event="finished", detail=contract.event_detail("finished: 3 steps in 2 s", steps=3, duration_s=2.0)
    )
    end.header.stamp = _stamp(T0 + 2.0 - 1.0 / RATE)  # the last sample's stamp
    events.publish(end)
    time.sleep(0.2)  # the event is there before the second half of the samples
    samples(1.0, 2.0)
    rc = monitor.wait(60)
    node.destroy_node()
    out = monitor.stdout_text()
    assert rc == 0, monitor.describe()
    shown = [float(t) for t in re.findall(r"^t=\s*([0-9.]+) s", out, re.M)]
    assert shown and shown[-1] >= 1.99, out[-2000:]  # the trial to its last sample
    assert re.search(r"summary: (\d+) sensor samples, 3 measured steps", out), out[-2000:]
