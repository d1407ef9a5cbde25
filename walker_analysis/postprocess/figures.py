"""Figures of the post-processing (matplotlib, Agg): the selection of a trial, and the thesis's figures 3.5,
5.4 and 5.5. Each function writes PNG and PDF and returns the PNG path; the data behind each figure is written
as CSV by the caller (validation.py / cli.py)."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from ..gait import acceleration_magnitude  # noqa: E402
from .process import TrialResult  # noqa: E402
from .tables import UNITS  # noqa: E402

LABELS = {"step_period": "step period", "step_length": "step length", "hip_velocity": "average hip velocity"}


def _save(fig, path_png: Path) -> Path:
    path_png.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path_png, dpi=110)
    fig.savefig(path_png.with_suffix(".pdf"))
    plt.close(fig)
    return path_png


def selection_figure(result: TrialResult, path_png: Path) -> Path:
    """alpha over the whole trial with the usable runs (green), used steps, rejected sections (grey, numbered
    with their reasons), and |a| with the detected heel strikes."""
    trial = result.trial
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(12, 6.5), sharex=True)
    ax1.plot(trial.encoder_times, np.degrees(trial.alpha), lw=0.6, color="k")
    reasons = []
    for s in result.sections:
        if not s.usable:
            reasons.append(s.reason)
            ax1.axvspan(s.start, s.end, color="0.85", lw=0)
            ax1.text(
                0.5 * (s.start + s.end),
                0.97,
                f"x{len(reasons)}",
                transform=ax1.get_xaxis_transform(),
                ha="center",
                va="top",
                fontsize=7,
                color="0.3",
            )
    for run in result.runs:
        colour = "tab:green" if run.usable else "tab:red"
        ax1.axvspan(run.section.start, run.section.end, color=colour, alpha=0.15, lw=0)
        ax1.text(
            0.5 * (run.section.start + run.section.end),
            0.03,
            f"run {run.number}" + (f": {len(run.used)} steps" if run.usable else ": rejected"),
            transform=ax1.get_xaxis_transform(),
            ha="center",
            fontsize=8,
            color=colour,
        )
        for k, step in enumerate(run.steps):
            used = run.first_used <= k < run.last_used
            ax1.axvline(step.heel_strike_time, color="tab:green" if used else "tab:orange", lw=0.5, alpha=0.7)
    ax1.set_ylabel("inner-leg angle α [deg]")
    ax1.set_title(f"trial {result.name}: selection (green: used steps, orange: dropped, grey: rejected)")
    mag = acceleration_magnitude(trial.accel_xyz)
    ax2.plot(trial.accel_times, mag, lw=0.5, color="tab:blue")
    strikes = result.analysis.strikes
    if strikes.size:
        ax2.plot(strikes[:, 1], strikes[:, 2], "s", ms=3, mfc="none", color="tab:red", label="heel strike peaks")
        ax2.legend(loc="upper right", fontsize=8)
    ax2.set_ylabel("|a| [m/s²]")
    ax2.set_xlabel("time [s]")
    if reasons:
        fig.text(
            0.01,
            0.005,
            "\n".join(f"x{k + 1}: {r}" for k, r in enumerate(reasons)),
            fontsize=6,
            va="bottom",
            family="monospace",
        )
        fig.subplots_adjust(bottom=0.1 + 0.018 * len(reasons), hspace=0.08)
    return _save(fig, path_png)


def figure_3_5(
    t: np.ndarray,
    alpha: np.ndarray,
    accel_t: np.ndarray,
    accel: np.ndarray,
    strike_t: np.ndarray,
    strike_a: np.ndarray,
    trial: str,
    path_png: Path,
) -> Path:
    """Figure 3.5: raw alpha and acceleration magnitude with the detected heel strikes (peaks, squares)."""
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(9, 5.5), sharex=True)
    ax1.plot(t, np.degrees(alpha), lw=0.8, color="k")
    ax1.set_ylabel("inner-leg angle α [deg]")
    ax1.set_title(f"trial {trial}: experimental data (raw) with the detected heel strikes")
    for ts in strike_t:
        ax1.axvline(ts, color="tab:red", lw=0.5, alpha=0.5)
    ax2.plot(accel_t, accel, lw=0.6, color="tab:blue", label="|a|")
    ax2.plot(strike_t, strike_a, "s", ms=5, mfc="none", color="tab:red", label="heel strike (peak)")
    ax2.set_ylabel("acceleration |a| [m/s²]")
    ax2.set_xlabel("time [s]")
    ax2.legend(loc="upper right", fontsize=8)
    return _save(fig, path_png)


def figure_5_4(
    b_over_l: np.ndarray,
    experiment: Mapping[str, np.ndarray],
    models: Mapping[str, Mapping[str, np.ndarray]],
    path_png: Path,
) -> Path:
    """Figure 5.4 a-c: step length, period, hip velocity against b/l: experiment (mean, Steps Stdv and Trial
    Stdv bars), each model (mean +- step std where given)."""
    order = ("step_length", "step_period", "hip_velocity")
    fig, axes = plt.subplots(1, 3, figsize=(14, 4.5))
    x = 100 * np.asarray(b_over_l)
    dx = 0.02 * max(float(np.ptp(x)), 5.0)  # Trial Stdv bars beside the Steps Stdv bars
    styles = {"proposed": ("tab:blue", "o-"), "impact": ("tab:orange", "^--")}
    for ax, m, letter in zip(axes, order, "abc"):
        ax.errorbar(
            x,
            experiment[m],
            yerr=experiment[m + "_steps_std"],
            fmt="ks",
            capsize=4,
            ms=5,
            label="experiment ± Steps Stdv",
        )
        ax.errorbar(
            x + dx,
            experiment[m],
            yerr=experiment[m + "_trial_std"],
            fmt="none",
            ecolor="0.5",
            capsize=2,
            label="experiment ± Trial Stdv",
        )
        for name, data in models.items():
            colour, fmt = styles.get(name, ("tab:green", "d-"))
            std = data.get(m + "_std")
            ax.errorbar(x, data[m], yerr=std, fmt=fmt, color=colour, capsize=3, ms=5, label=f"{name} model")
        ax.set_xlabel("centre of mass b/l [%]")
        ax.set_ylabel(f"{LABELS[m]} [{UNITS[m]}]")
        ax.set_title(f"5.4{letter}) {LABELS[m]}")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7)
    fig.tight_layout()
    return _save(fig, path_png)


def figure_5_5(exp: Mapping[str, np.ndarray], model: Mapping[str, Any], trial: str, path_png: Path) -> Path:
    """Figure 5.5 a-c: alpha, alpha_dot, alpha_ddot of the experiment (Fourier fit) and the proposed model,
    against the time since a heel strike of the same leg (phase-aligned). ``model`` is the proposed model's
    data, or a mapping label -> data of several models (e.g. the proposed and the impact model)."""
    models = {"proposed model": model} if "t" in model else dict(model)
    styles = [("tab:blue", "--"), ("tab:orange", ":"), ("tab:green", "-.")]
    fig, axes = plt.subplots(3, 1, figsize=(8, 8), sharex=True)
    keys = (("alpha", "α [deg]"), ("alpha_dot", "α̇ [deg/s]"), ("alpha_ddot", "α̈ [deg/s²]"))
    for ax, (k, label), letter in zip(axes, keys, "abc"):
        ax.plot(exp["t"], np.degrees(exp[k]), color="k", lw=1.2, label="experiment (Fourier fit)")
        for (name, data), (colour, ls) in zip(models.items(), styles):
            ax.plot(data["t"], np.degrees(data[k]), color=colour, lw=1.0, ls=ls, label=name)
        ax.set_ylabel(label)
        ax.set_title(f"5.5{letter})", loc="left", fontsize=9)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8, loc="upper right")
    fig.suptitle(f"trial {trial}: inner-leg angle kinematics, experiment vs " + " and ".join(models), fontsize=11)
    axes[-1].set_xlabel("time since a heel strike of leg 1 [s]")
    fig.tight_layout()
    return _save(fig, path_png)
