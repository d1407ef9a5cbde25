"""``walker-monitor`` / ``ros2 run walker_analysis monitor``: what a researcher watches during a trial.

* Terminal view, a status line every ``print_period`` s: trial time, sample rate, alpha, |a|, inclinometer,
  steps counted and the last step's period/length/hip velocity from the live analysis node
  (walker/gait/steps), running means +- std and cadence (walker/gait/summary), the heel-strike rate, the health
  of every node on /diagnostics, and "WALKER FELL" when it happens. With the simulator running, the ground-truth
  step is shown beside the measured one.
* Live plot window (``plot:=true``, needs a display): alpha(t) and |a|(t) over the last ``window`` s with the
  heel-strike markers, and the step metrics against step index, redrawn at ``plot_rate`` Hz
  (:mod:`walker_analysis.nodes.monitor_plot`).
* Headless: the same figure saved as PNG at the end (``png_path``; ``save_png_at_end:=true``) or on demand
  (service walker/monitor/save_png, std_srvs/Trigger).
Bounded: it exits after ``duration`` s of trial time (0 = until a "finished" or "fell" event; after
"finished", once the samples up to the trial's end are shown) and prints a summary. Exit status 0 when steps
were seen and the walker did not fall, 1 otherwise.
"""

from __future__ import annotations

import math
import os
import threading
import time
from collections import deque
from typing import TYPE_CHECKING, Any

import numpy as np

from walker_ros import contract
from walker_ros.node import exit_now, run_node
from walker_ros.qos import to_profile
from walker_ros.stamps import to_seconds as _seconds

from .monitor_params import SPEC

if TYPE_CHECKING:
    from .monitor_plot import MonitorFigure

try:
    import rclpy
    import rclpy.executors
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
    from rclpy.node import Node
    from sensor_msgs.msg import Imu, JointState
    from std_srvs.srv import Trigger

    from walker_msgs.msg import GaitStep, GaitSummary, Inclination, TrialEvent
except ImportError as exc:  # pragma: no cover
    raise SystemExit(
        f"walker-monitor needs ROS 2 (rclpy) and walker_msgs: {exc}. Run `make setup` and "
        "`source .venv/walker_env.sh`, or source your ROS 2 workspace."
    ) from exc

SENSOR_QOS = to_profile(contract.SENSOR_QOS, depth=contract.DISPLAY_QUEUE_DEPTH)  # a display: the present
EVENT_QOS = to_profile(contract.EVENT_QOS)
LEVELS = {
    DiagnosticStatus.OK: "OK",
    DiagnosticStatus.WARN: "WARN",
    DiagnosticStatus.ERROR: "ERROR",
    DiagnosticStatus.STALE: "STALE",
}
FINISH_SLACK_S = 2e-3  # a sample this close to the finished event's stamp is the trial's last one
FINISH_DRAIN_S = 2.0  # s without a sample after the finished event: none are left on the way


class _Ring:
    """Fixed-size ring of (t, alpha, |a|) samples for the plot; O(1) append."""

    def __init__(self, size: int):
        self.t = np.zeros(size)
        self.v = np.zeros(size)
        self.n = 0

    def append(self, t: float, v: float) -> None:
        i = self.n % self.t.size
        self.t[i] = t
        self.v[i] = v
        self.n += 1

    def arrays(self) -> tuple[np.ndarray, np.ndarray]:
        if self.n <= self.t.size:
            return self.t[: self.n].copy(), self.v[: self.n].copy()
        i = self.n % self.t.size
        return np.concatenate((self.t[i:], self.t[:i])), np.concatenate((self.v[i:], self.v[:i]))


class ConsoleMonitor(Node):
    stopping: threading.Event  # set by walker_ros.node.run_node
    stopped_by_signal: bool  # set by walker_ros.node.run_node

    def __init__(self) -> None:
        super().__init__("walker_monitor")
        SPEC.declare(self)  # the table: types, ranges, unknown names refused
        self.duration = float(self.get_parameter("duration").value)
        self.create_subscription(JointState, contract.ENCODERS.name, self._on_encoders, SENSOR_QOS)
        self.create_subscription(Imu, contract.ACCELEROMETER.name, self._on_accel, SENSOR_QOS)
        self.create_subscription(Inclination, contract.INCLINOMETER.name, self._on_incl, SENSOR_QOS)
        self.create_subscription(GaitStep, str(self.get_parameter("steps_topic").value), self._on_step, EVENT_QOS)
        self.create_subscription(GaitStep, str(self.get_parameter("truth_topic").value), self._on_truth, EVENT_QOS)
        self.create_subscription(GaitSummary, contract.GAIT_SUMMARY.name, self._on_summary, EVENT_QOS)
        self.create_subscription(TrialEvent, contract.EVENTS.name, self._on_event, EVENT_QOS)
        self.create_subscription(
            DiagnosticArray, contract.DIAGNOSTICS.name, self._on_diag, to_profile(contract.DIAGNOSTICS)
        )
        self.create_service(Trigger, contract.MONITOR_SAVE_PNG.name, self._on_save_png)
        size = int(float(self.get_parameter("window").value) * 2000) + 10
        self.alpha_ring = _Ring(size)
        self.accel_ring = _Ring(size)
        self.samples = 0
        self.first_stamp: float | None = None
        self.last_stamp: float | None = None
        self.arrivals: deque[float] = deque(maxlen=2000)
        self.alpha = math.nan
        self.accel = math.nan
        self.peak_accel = 0.0
        self.incl = math.nan
        self.steps: list[GaitStep] = []
        self.truth: dict[int, GaitStep] = {}
        self.summary_msg: GaitSummary | None = None
        self.fell: str | None = None
        self.finished: str | None = None
        # stamp of the trial's end (its finished event): the samples up to it are still shown, then it ends
        self.finish_stamp: float | None = None
        self.health: dict[str, str] = {}
        self.started_wall = time.monotonic()
        self.last_arrival: float | None = None
        self.done = False
        self.figure: MonitorFigure | None = None
        self.create_timer(float(self.get_parameter("print_period").value), self._print_status)
        self.get_logger().info(
            "watching "
            + (f"{self.duration:g} s of trial" if self.duration > 0 else "until the trial's finished/fell event")
        )

    # --- callbacks --------------------------------------------------------------------------
    def _on_encoders(self, msg: JointState) -> None:
        t = _seconds(msg.header.stamp)
        if self.first_stamp is None:
            self.first_stamp = t
        self.last_stamp = t
        self.samples += 1
        self.last_arrival = time.monotonic()
        self.arrivals.append(self.last_arrival)
        if len(msg.position) >= 2:
            self.alpha = msg.position[0] - msg.position[1]
            self.alpha_ring.append(t, self.alpha)
        if self.duration > 0 and t - self.first_stamp >= self.duration - 1e-9:
            self.done = True
        if self.finish_stamp is not None and t >= self.finish_stamp - FINISH_SLACK_S:
            self.done = True

    def _on_accel(self, msg: Imu) -> None:
        a = msg.linear_acceleration
        self.accel = math.sqrt(a.x * a.x + a.y * a.y + a.z * a.z)
        self.peak_accel = max(self.peak_accel, self.accel)
        self.accel_ring.append(_seconds(msg.header.stamp), self.accel)

    def _on_incl(self, msg: Inclination) -> None:
        self.incl = msg.angle

    def _on_step(self, msg: GaitStep) -> None:
        self.steps.append(msg)

    def _on_truth(self, msg: GaitStep) -> None:
        self.truth[msg.step_index] = msg

    def _on_summary(self, msg: GaitSummary) -> None:
        self.summary_msg = msg

    def _on_event(self, msg: TrialEvent) -> None:
        text = contract.parse_event_detail(msg.detail).get("message", "")  # detail: JSON (message + fields)
        if msg.event == "fell":
            self.fell = text or "fell"
            print(f"*** WALKER FELL: {self.fell}", flush=True)
            self.done = True
        elif msg.event == "finished":
            # the trial is over: stop once its last samples are shown (the event overtakes a backlog of them),
            # even if fewer than `duration` arrived (a lossy link, a short trial)
            self.finished = text
            self.finish_stamp = _seconds(msg.header.stamp)
            if self.last_stamp is None or self.last_stamp >= self.finish_stamp - FINISH_SLACK_S:
                self.done = True
        elif msg.event in ("started", "reset"):
            print(f"[event] {msg.event}: {text}", flush=True)

    def _on_diag(self, msg: DiagnosticArray) -> None:
        for status in msg.status:
            self.health[status.name] = f"{LEVELS.get(status.level, status.level)} {status.message}"
            if (
                "fell" in status.message
                and status.level >= DiagnosticStatus.WARN
                and self.fell is None
                and status.name.startswith("walker_analysis")
            ):
                print(f"*** WALKER STOPPED/FELL (analysis): {status.message}", flush=True)

    def _on_save_png(self, request: Any, response: Any) -> Any:
        try:
            path = self.save_png()
            response.success, response.message = True, f"saved {path}"
        except Exception as exc:  # disk full, bad path: answer, don't die
            response.success, response.message = False, f"could not save the figure: {exc}"
        return response

    # --- views ------------------------------------------------------------------------------
    def _rate(self) -> float:
        if len(self.arrivals) < 2 or self.arrivals[-1] - self.arrivals[0] <= 0:
            return 0.0
        return (len(self.arrivals) - 1) / (self.arrivals[-1] - self.arrivals[0])

    def _health_text(self) -> str:
        if not self.health:
            return "no diagnostics yet"
        return "; ".join(f"{name.split(':')[0]}: {text}" for name, text in sorted(self.health.items()))

    def _strike_rate(self) -> float:
        if len(self.steps) < 2:
            return 0.0
        recent = self.steps[-min(len(self.steps), 10) :]
        span = _seconds(recent[-1].heel_strike_time) - _seconds(recent[0].heel_strike_time)
        return (len(recent) - 1) / span if span > 0 else 0.0

    def _print_status(self) -> None:
        if self.finished is not None and not self.done:
            quiet = time.monotonic() - (self.last_arrival or self.started_wall)
            if quiet > FINISH_DRAIN_S:  # the trial has finished and no samples are left on the way
                self.done = True
        if self.last_arrival is not None and time.monotonic() - self.last_arrival > float(
            self.get_parameter("data_timeout").value
        ):
            print("sensor data stopped: ending the monitor", flush=True)
            self.done = True
        if self.samples == 0:
            if time.monotonic() - self.started_wall > float(self.get_parameter("startup_timeout").value):
                print("no sensor data received: is the simulator or the DAQ running on this ROS_DOMAIN_ID?", flush=True)
                self.done = True
            return
        t = (self.last_stamp or 0.0) - (self.first_stamp or 0.0)
        line = (
            f"t={t:7.2f} s {self._rate():6.0f} Hz  alpha={math.degrees(self.alpha):6.1f} deg  "
            f"|a|={self.accel:5.1f} m/s2  incl={math.degrees(self.incl):5.1f} deg  steps={len(self.steps):3d} "
            f"strikes/s={self._strike_rate():4.2f}"
        )
        if self.steps:
            s = self.steps[-1]
            line += f" | last T={s.step_period:.4f} s L={s.step_length:.4f} m v={s.hip_velocity:.4f} m/s"
            truth = self._truth_for(s)
            if truth is not None:
                line += f" (true {truth.step_period:.4f} {truth.step_length:.4f} {truth.hip_velocity:.4f})"
        if self.summary_msg is not None:
            m = self.summary_msg
            line += (
                f" | mean T={m.step_period_mean:.4f}+-{m.step_period_std:.4f} L={m.step_length_mean:.4f}"
                f"+-{m.step_length_std:.4f} v={m.hip_velocity_mean:.4f}+-{m.hip_velocity_std:.4f} "
                f"cadence={m.cadence:.1f}/min"
            )
        print(line + f" | {self._health_text()}", flush=True)

    def _truth_for(self, step: GaitStep) -> GaitStep | None:
        t = _seconds(step.heel_strike_time)
        best = None
        for truth in list(self.truth.values())[-8:]:
            if abs(_seconds(truth.heel_strike_time) - t) < 0.02:
                best = truth
        return best

    def plot_data(self):
        from .monitor_plot import MonitorData, status_line

        t_a, alpha = self.alpha_ring.arrays()
        t_acc, accel = self.accel_ring.arrays()
        n = min(t_a.size, t_acc.size)
        steps = self.steps
        t0 = self.first_stamp or 0.0  # plot trial time, not the epoch
        return MonitorData(
            times=(t_acc[-n:] if n else t_acc) - t0,
            alpha=np.interp(t_acc[-n:], t_a, alpha) if n else alpha,
            accel=accel[-n:] if n else accel,
            strike_times=[_seconds(s.heel_strike_time) - t0 for s in steps],
            step_index=[s.step_index for s in steps],
            step_period=[s.step_period for s in steps],
            step_length=[s.step_length for s in steps],
            hip_velocity=[s.hip_velocity for s in steps],
            title="walker trial" + (" - WALKER FELL" if self.fell else ""),
            status=status_line(
                len(steps),
                [s.step_period for s in steps],
                [s.step_length for s in steps],
                [s.hip_velocity for s in steps],
                self._health_text(),
            ),
        )

    def ensure_figure(self, interactive: bool):
        if self.figure is None:
            import matplotlib

            if not interactive:
                matplotlib.use("Agg")
            from .monitor_plot import MonitorFigure

            self.figure = MonitorFigure(window=float(self.get_parameter("window").value))
            if interactive:
                import matplotlib.pyplot as plt

                plt.ion()
                plt.show(block=False)
        return self.figure

    def redraw(self) -> None:
        fig = self.ensure_figure(interactive=True)
        fig.update(self.plot_data())
        fig.draw()
        fig.fig.canvas.flush_events()

    def save_png(self, path: str | None = None) -> str:
        fig = self.ensure_figure(interactive=bool(self.get_parameter("plot").value))
        fig.update(self.plot_data())
        return str(fig.save_png(path or str(self.get_parameter("png_path").value)))

    def summary(self) -> str:
        n = len(self.steps)
        lines = [f"summary: {self.samples} sensor samples, {n} measured steps"]
        if not n and self.samples:  # the steps are the live analysis's: sensor data alone has none
            lines[0] += f" (nothing on {contract.GAIT_STEPS.name}: is walker-analysis running?)"
        if n:
            tail = self.steps[-min(n, 10) :]
            for name, unit in (("step_period", "s"), ("step_length", "m"), ("hip_velocity", "m/s")):
                values = np.array([getattr(s, name) for s in tail])
                lines.append(f"  {name:13s} {values.mean():.5f} +- {values.std():.5f} {unit} (last {len(tail)} steps)")
        lines.append(f"  peak |acceleration| {self.peak_accel:.1f} m/s^2 (heel strikes)")
        lines.append("  walker FELL: " + self.fell if self.fell else "  walker did not fall")
        return "\n".join(lines)


def _watch(node: ConsoleMonitor) -> None:
    """The main thread's part (callbacks spin in their own thread): the live plot, until the monitor is done."""
    plot = bool(node.get_parameter("plot").value)
    if plot and not os.environ.get("DISPLAY") and not os.environ.get("WAYLAND_DISPLAY"):
        print("plot:=true but no display: drawing headless (use save_png_at_end or the save_png service)", flush=True)
        plot = False
    period = 1.0 / float(node.get_parameter("plot_rate").value)
    try:
        while rclpy.ok() and not node.done and not node.stopping.is_set():
            if plot:
                node.redraw()
            time.sleep(period if plot else 0.05)
    except (KeyboardInterrupt, rclpy.executors.ExternalShutdownException):
        pass
    node.done = True


def _report(node: ConsoleMonitor) -> int:
    """The summary at the end; status 0 when steps were seen and the walker did not fall, or when stopped
    with SIGINT/SIGTERM."""
    node._print_status()
    print(node.summary(), flush=True)
    if bool(node.get_parameter("save_png_at_end").value):
        try:
            print(f"figure saved: {node.save_png()}", flush=True)
        except Exception as exc:
            print(f"could not save the figure: {exc}", flush=True)
    if node.stopped_by_signal:
        return 0
    return 0 if node.steps and node.fell is None else 1


def main(argv: list[str] | None = None) -> int:
    return run_node(ConsoleMonitor, "walker_monitor", argv, spec=SPEC, refuse=(), foreground=_watch, finish=_report)


if __name__ == "__main__":
    exit_now(main())
