"""Bad samples never become steps, through the live node's callbacks (no spinning: the node's own context, outputs
captured): bad samples are rejected and counted, /diagnostics names the reason and the count, no NaN or inf in
any published message."""

import math

import numpy as np
import pytest
from gait_truth import sensor_trial


@pytest.fixture(scope="module")
def samples():
    from walker_sim.params import load_params

    p = load_params("table5_1")
    r, t, enc, acc = sensor_trial(p, "hunt_crossley", 6.0, seed=11, t_offset=50.0)
    return r, t, enc, acc


class Fed:
    """A GaitAnalysisNode whose publishers append to lists; feed() sends JointState/Imu messages to it."""

    def __init__(self, context):
        from rclpy.parameter import Parameter

        from walker_analysis.nodes.analysis_node import GaitAnalysisNode

        self.node = GaitAnalysisNode(context=context, parameter_overrides=[Parameter("params", value="table5_1")])
        self.steps, self.summaries, self.diagnostics = [], [], []
        self.node.pub_steps.publish = self.steps.append
        self.node.pub_summary.publish = self.summaries.append
        self.node.pub_diag.publish = self.diagnostics.append

    def feed(self, t, enc, acc, names=("leg1", "leg2"), acc_t=None):
        from builtin_interfaces.msg import Time
        from sensor_msgs.msg import Imu, JointState

        acc_t = t if acc_t is None else acc_t
        for k in range(t.size):
            sec, ns = divmod(int(round(t[k] * 1e9)), 10**9)
            m = JointState(name=list(names), position=[float(v) for v in enc[k][: len(names)]])
            m.header.stamp = Time(sec=sec, nanosec=ns)
            self.node._on_encoders(m)
            sec, ns = divmod(int(round(acc_t[k] * 1e9)), 10**9)
            a = Imu()
            a.header.stamp = Time(sec=sec, nanosec=ns)
            a.linear_acceleration.x, a.linear_acceleration.y, a.linear_acceleration.z = (float(v) for v in acc[k])
            self.node._on_accel(a)

    def status(self):
        self.node._publish_diagnostics()
        s = self.diagnostics[-1].status[0]
        return s.level, s.message, {kv.key: kv.value for kv in s.values}

    def all_finite(self):
        fields = ("step_period", "step_length", "hip_velocity", "lead_angle", "trail_angle")
        sums = (
            "step_period_mean",
            "step_period_std",
            "step_length_mean",
            "step_length_std",
            "hip_velocity_mean",
            "hip_velocity_std",
            "cadence",
        )
        return all(math.isfinite(getattr(m, f)) for m in self.steps for f in fields) and all(
            math.isfinite(getattr(m, f)) for m in self.summaries for f in sums
        )


@pytest.fixture
def fed(rclpy_context):
    f = Fed(rclpy_context)
    try:
        yield f
    finally:
        f.node.destroy_node()


def test_nan_encoder_positions(fed, samples):
    """NaN encoder positions give no NaN steps and no NaN summary means."""
    from diagnostic_msgs.msg import DiagnosticStatus

    r, t, enc, acc = samples
    enc = enc.copy()
    enc[2000:2700, 0] = np.nan
    fed.feed(t, enc, acc)
    assert fed.steps and fed.summaries and fed.all_finite()
    assert len(fed.steps) >= len(r.steps) - 4
    level, message, values = fed.status()
    assert level == DiagnosticStatus.WARN
    assert "encoders: non-finite x700" in message and values["rejected: encoders: non-finite"] == "700"


def test_one_joint_joint_states_are_rejected_and_the_encoders_not_fresh(fed, samples):
    """JointStates with 1 joint are reported, and the encoders do not count as fresh."""
    from diagnostic_msgs.msg import DiagnosticStatus

    r, t, enc, acc = samples
    fed.feed(t[:1500], enc[:1500], acc[:1500], names=("leg1",))
    level, message, values = fed.status()
    assert level == DiagnosticStatus.ERROR
    assert "signal missing or stale: encoders" in message and "encoders: joint count x1500" in message
    assert values["encoders_age_s"] == "never" and not fed.steps


def test_nan_accelerations_and_backwards_stamps(fed, samples):
    """NaN accelerations and backwards timestamps are reported."""
    from diagnostic_msgs.msg import DiagnosticStatus

    r, t, enc, acc = samples
    acc = acc.copy()
    acc[1000:1005, 1] = np.nan
    at = t.copy()
    at[3000] = at[2900]
    fed.feed(t, enc, acc, acc_t=at)
    level, message, values = fed.status()
    assert level == DiagnosticStatus.WARN
    assert "accelerometer: non-finite x5" in message and "accelerometer: stamp not increasing x1" in message
    assert fed.all_finite() and len(fed.steps) >= len(r.steps) - 3


def test_a_burst_10_us_apart_makes_no_implausible_step(fed, samples):
    """A burst of samples 10 us apart gives no implausible steps (0.13 s, 1.61 m/s) with diagnostics
    OK. The burst: 0.36 s of samples stamped 10 us apart, the stream going on from the burst's end."""
    from diagnostic_msgs.msg import DiagnosticStatus

    r, t, enc, acc = samples
    a, n = 2850, 360
    tb = t.copy()
    tb[a : a + n] = t[a] + np.arange(n) * 1e-5
    tb[a + n :] = t[a + n :] - (t[a + n] - (tb[a + n - 1] + 1e-3))
    fed.feed(tb, enc, acc)
    level, message, values = fed.status()
    assert level == DiagnosticStatus.WARN and "rate implausible" in message
    assert int(values["rejected: accelerometer: rate implausible"]) > 250
    periods = np.array([m.step_period for m in fed.steps])
    truth = np.array([s.step_period for s in r.steps])
    # every published period is one of the walker's (0.47-0.52 s here), none shortened or lengthened by the burst
    assert periods.size >= len(r.steps) - 4
    assert truth.min() * 0.99 < periods.min() and periods.max() < truth.max() * 1.01
    for m in fed.steps:
        end = m.heel_strike_time.sec + m.heel_strike_time.nanosec * 1e-9
        assert not (end - m.step_period <= tb[a + n - 1] and end >= tb[a])
