"""The monitor's figure (matplotlib): what a researcher watches during a trial.

Top: alpha(t) and |acceleration|(t) over the last ``window`` seconds with a marker at every heel strike.
Bottom: step period, step length and hip velocity against step index. Pure drawing code fed with arrays, so
the live monitor, the headless PNG export and the tests draw the same figure.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from matplotlib.figure import Figure


@dataclass
class MonitorData:
    times: np.ndarray  # s, sensor sample times
    alpha: np.ndarray  # rad, inner-leg angle
    accel: np.ndarray  # m/s^2, |specific force|
    strike_times: Sequence[float] = ()  # s, detected heel strikes
    step_index: Sequence[int] = ()
    step_period: Sequence[float] = ()  # s
    step_length: Sequence[float] = ()  # m
    hip_velocity: Sequence[float] = ()  # m/s
    title: str = ""
    status: str = ""


class MonitorFigure:
    """Creates the figure once; :meth:`update` only moves data. The signal panel's x axis is the time before the
    newest sample (fixed [-window, 0]) and its y limits only widen, so :meth:`draw` can blit the moving lines over
    a cached background; the whole figure is redrawn only when limits or the step panels change (<= 2 Hz)."""

    def __init__(self, window: float = 5.0, figure: Figure | None = None):
        import matplotlib.pyplot as plt

        self.window = window
        self.fig = figure or plt.figure(figsize=(11, 7))
        gs = self.fig.add_gridspec(2, 3, height_ratios=[1.3, 1.0], hspace=0.45, wspace=0.35)
        self.ax_alpha = self.fig.add_subplot(gs[0, :])
        self.ax_accel = self.ax_alpha.twinx()
        self.ax_steps = [self.fig.add_subplot(gs[1, i]) for i in range(3)]
        (self.line_alpha,) = self.ax_alpha.plot([], [], color="tab:blue", lw=1.2, label="alpha")
        (self.line_accel,) = self.ax_accel.plot([], [], color="tab:red", lw=0.8, alpha=0.7, label="|a|")
        (self.strike_markers,) = self.ax_accel.plot([], [], "s", color="darkred", ms=6, mfc="none", label="heel strike")
        self.ax_alpha.set_xlabel("time before now [s]")
        self.ax_alpha.set_xlim(-window, 0.0)
        self.ax_alpha.set_ylim(-30.0, 30.0)
        self.ax_accel.set_ylim(0.0, 80.0)
        for artist in (self.line_alpha, self.line_accel, self.strike_markers):
            artist.set_animated(True)
        self._background = None
        self._full_redraw = True
        self._n_steps = -1
        self._title: str | None = None
        self.t_end = 0.0
        self.ax_alpha.set_ylabel("inner-leg angle alpha [deg]", color="tab:blue")
        self.ax_accel.set_ylabel("|acceleration| [m/s$^2$]", color="tab:red")
        self.step_lines = []
        for ax, (label, unit) in zip(
            self.ax_steps, (("step period", "s"), ("step length", "m"), ("hip velocity", "m/s"))
        ):
            (line,) = ax.plot([], [], "o-", ms=3, lw=1)
            ax.set_xlabel("step index")
            ax.set_ylabel(f"{label} [{unit}]")
            self.step_lines.append(line)
        self.status_text = self.fig.text(0.01, 0.01, "", fontsize=9, family="monospace")

    def update(self, data: MonitorData) -> None:
        t = np.asarray(data.times)
        if t.size:
            t_end = self.t_end = float(t[-1])
            keep = t >= t_end - self.window
            tk = t[keep]
            acc = np.asarray(data.accel)[keep]
            alpha_deg = np.degrees(np.asarray(data.alpha)[keep])
            self.line_alpha.set_data(tk - t_end, alpha_deg)
            self.line_accel.set_data(tk - t_end, acc)
            strikes = np.asarray([s for s in data.strike_times if tk[0] <= s <= t_end]) if tk.size else np.zeros(0)
            # the thesis marks each strike at its acceleration peak (figure 3.5): the largest |a| in the 25 ms
            # after the detected touchdown
            marker_t = np.empty(strikes.size)
            marker_y = np.empty(strikes.size)
            for i, s0 in enumerate(strikes):
                near = (tk >= s0) & (tk <= s0 + 0.025)
                k = int(np.argmax(np.where(near, acc, -np.inf))) if near.any() else int(np.argmin(np.abs(tk - s0)))
                marker_t[i], marker_y[i] = tk[k] - t_end, acc[k]
            self.strike_markers.set_data(marker_t, marker_y)
            self.strike_times_drawn = marker_t + t_end
            span = float(np.nanmax(np.abs(alpha_deg))) * 1.15 if alpha_deg.size else 0.0
            if span > self.ax_alpha.get_ylim()[1]:
                self.ax_alpha.set_ylim(-span, span)
                self._full_redraw = True
            top = float(np.nanmax(acc)) * 1.1 if acc.size else 0.0
            if top > self.ax_accel.get_ylim()[1]:
                self.ax_accel.set_ylim(0.0, top)
                self._full_redraw = True
        if len(data.step_index) != self._n_steps:
            self._n_steps = len(data.step_index)
            for line, ax, values in zip(
                self.step_lines, self.ax_steps, (data.step_period, data.step_length, data.hip_velocity)
            ):
                line.set_data(np.asarray(data.step_index, dtype=float), np.asarray(values, dtype=float))
                if len(values):
                    ax.relim()
                    ax.autoscale_view()
            self.status_text.set_text(data.status)
            self._full_redraw = True
        if data.title != self._title:
            self._title = data.title
            self.fig.suptitle(data.title)
            self._full_redraw = True

    def draw(self) -> None:
        """Render: blit the moving lines, or redraw everything when something static changed."""
        canvas: Any = self.fig.canvas  # copy_from_bbox, restore_region: the blitting backends' (Agg), not the base's
        if self._full_redraw or self._background is None:
            canvas.draw()
            self._background = canvas.copy_from_bbox(self.ax_alpha.bbox)
            self._full_redraw = False
        else:
            canvas.restore_region(self._background)
        for artist in (self.line_alpha, self.line_accel, self.strike_markers):
            self.ax_accel.draw_artist(artist)
        canvas.blit(self.ax_alpha.bbox)

    @property
    def strike_marker_count(self) -> int:
        return len(np.asarray(self.strike_markers.get_xdata()))

    def save_png(self, path: str | Path, dpi: int = 100) -> Path:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        for artist in (self.line_alpha, self.line_accel, self.strike_markers):
            artist.set_animated(False)  # savefig draws only non-animated artists
        try:
            self.fig.savefig(path, dpi=dpi)
        finally:
            for artist in (self.line_alpha, self.line_accel, self.strike_markers):
                artist.set_animated(True)
            self._full_redraw = True
        return path


def status_line(
    steps: int, period: Sequence[float], length: Sequence[float], velocity: Sequence[float], health: str
) -> str:
    if not steps:
        return f"steps 0   {health}"
    tail = slice(-min(10, len(period)), None)
    p, l, v = (np.asarray(x)[tail] for x in (period, length, velocity))
    return (
        f"steps {steps}   period {p.mean():.4f}+-{p.std():.4f} s   length {l.mean():.4f}+-{l.std():.4f} m   "
        f"hip velocity {v.mean():.4f}+-{v.std():.4f} m/s   cadence {60.0 / p.mean() if p.mean() > 0 else math.nan:.1f}"
        f" steps/min   {health}"
    )
