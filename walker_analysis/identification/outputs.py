"""What an identification writes: the simulator's parameter file, the JSON record and the Fig. 5.5-style figure.

* ``identified_params.yaml``: ``/**/walker_sim: ros__parameters:`` with every model parameter as a
  ``walker.<field>`` override (SI, rad) on a bundled parameter set (a parameter not identifiable from the trials
  at its start value), so
  ``walker-sim --ros-args --params-file identified_params.yaml`` (``ros2 run walker_sim sim ...``) runs the fitted
  walker from that set's initial state (5.1).
* ``identification.json``: the record (:meth:`IdentificationResult.to_dict`, ``walker_identification/1``) with
  the command and the software version.
* ``fit_kinematics.png``: measured and fitted inner-leg angle alpha, its rate and acceleration (Fig. 5.5; the
  measured rate and acceleration from the Savitzky-Golay smoother, the model's from its state) over four steps,
  and the encoder residuals of the whole run in encoder counts.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from walker_sim.params import ARRAY_FIELDS, bundled_names

from .parameters import SYMBOLS

PARAMS_FILE = "identified_params.yaml"
RECORD_FILE = "identification.json"
FIGURE_FILE = "fit_kinematics.png"
COUNT = 2.0 * math.pi / 7200.0


def sim_params_yaml(record: Mapping[str, Any]) -> str:
    """The ros__parameters file of the fitted walker for the sim node."""
    fitted = record["fitted_params"]
    base = record.get("start_params") or "table5_1"
    base = base if base in bundled_names() else "table5_1"
    lines = [
        f"# Walker parameters identified by walker-identify from trial {record['trial']} ({record['bag']}).",
        "#   walker-sim --ros-args --params-file identified_params.yaml",
        "#   ros2 run walker_sim sim --ros-args --params-file identified_params.yaml",
        "# Every model parameter is given (SI units, rad); the base set only supplies the initial state (5.1).",
        "# Fitted (free) parameters and their verdicts:",
    ]
    for p in record["parameters"]:
        lo, hi = p["ci95_profile"] or p["ci95_jacobian"]
        lines.append(
            f"#   {p['symbol']:>6} = {p['estimate']:.6g} {p['unit']}  95 % [{_fmt(lo)}, {_fmt(hi)}]  {p['verdict']}"
        )
    kept = {p["name"]: p["start"] for p in record["parameters"] if p["verdict"] != "identified" and "name" in p}
    if kept:
        lines.append("# Not identifiable from these trials, so kept at the start value: " + ", ".join(sorted(kept)))
    lines += ["/**/walker_sim:", "  ros__parameters:", f"    params: {base}"]
    for name in ARRAY_FIELDS:
        lines.append(f"    walker.{name}: {float(kept.get(name, fitted[name]))!r}")
    return "\n".join(lines) + "\n"


def _fmt(v: Any) -> str:
    if isinstance(v, str):
        return v
    return "nan" if v is None else f"{float(v):.4g}"


def write_outputs(
    record: Mapping[str, Any], trace: Mapping[str, Any] | None, out: Path, figure: bool = True
) -> list[Path]:
    """Write the three files of a converged fit into ``out``; returns their paths."""
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    p = out / PARAMS_FILE
    p.write_text(sim_params_yaml(record))
    paths.append(p)
    p = out / RECORD_FILE
    p.write_text(json.dumps(record, indent=1) + "\n")
    paths.append(p)
    if figure and trace:
        p = out / FIGURE_FILE
        kinematics_figure(trace, p, record["trial"])
        paths.append(p)
    return paths


def kinematics_figure(trace: Mapping[str, Any], path: Path, title: str, steps: int = 4) -> Path:
    """Fig. 5.5 style: alpha, alpha_dot, alpha_ddot measured vs fitted over ``steps`` steps, and the residuals."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = np.asarray(trace["t"])
    th_m = np.asarray(trace["theta_measured"])
    th_f = np.asarray(trace["theta_model"])
    om_f = np.asarray(trace["theta_dot_model"])
    sm_t = np.asarray(trace["smooth_t"])
    sm_w = np.asarray(trace["smooth_theta_dot"])
    sm_a = np.asarray(trace["smooth_theta_ddot"])
    strikes = np.asarray(trace["strikes"])
    t0 = float(strikes[min(1, strikes.size - 1)])
    t1 = float(strikes[min(1 + steps, strikes.size - 1)])
    sel = (t >= t0) & (t <= t1)
    ssel = (sm_t >= t0) & (sm_t <= t1)
    alpha_m, alpha_f = th_m[:, 0] - th_m[:, 1], th_f[:, 0] - th_f[:, 1]
    w_f = om_f[:, 0] - om_f[:, 1]
    fig, ax = plt.subplots(4, 1, figsize=(8, 10), sharex=False)
    ax[0].plot(t[sel] - t0, np.degrees(alpha_m[sel]), "k.", ms=1.5, label="measured (encoders)")
    ax[0].plot(t[sel] - t0, np.degrees(alpha_f[sel]), "C3-", lw=1, label="fitted model")
    ax[0].set_ylabel("alpha [deg]")
    ax[0].legend(loc="upper right", fontsize=8)
    ax[1].plot(sm_t[ssel] - t0, sm_w[ssel, 0] - sm_w[ssel, 1], "k-", lw=0.8, label="measured (Savitzky-Golay)")
    ax[1].plot(t[sel] - t0, w_f[sel], "C3-", lw=1, label="fitted model")
    ax[1].set_ylabel("alpha rate [rad/s]")
    ax[1].legend(loc="upper right", fontsize=8)
    a_f = np.gradient(w_f[sel], t[sel]) if sel.sum() > 2 else np.zeros(sel.sum())
    ax[2].plot(sm_t[ssel] - t0, sm_a[ssel, 0] - sm_a[ssel, 1], "k-", lw=0.8, label="measured (Savitzky-Golay)")
    ax[2].plot(t[sel] - t0, a_f, "C3-", lw=1, label="fitted model")
    ax[2].set_ylabel("alpha accel. [rad/s^2]")
    ax[2].set_xlabel(f"t from the heel strike at {t0:.2f} s [s]")
    ax[2].legend(loc="upper right", fontsize=8)
    for leg in range(2):
        ax[3].plot(t, (th_f[:, leg] - th_m[:, leg]) / COUNT, ".", ms=1, label=f"leg {leg + 1}")
    ax[3].set_ylabel("model - encoder [counts]")
    ax[3].set_xlabel("trial time [s]")
    ax[3].legend(loc="upper right", fontsize=8, markerscale=6)
    fig.suptitle(f"{title}: measured and identified kinematics")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def summary_lines(record: Mapping[str, Any]) -> list[str]:
    """The human-readable report of one fit (what the CLI prints)."""
    out = [
        f"trial {record['trial']}: {record['segments']} steps, "
        f"{'converged' if record['converged'] else 'NOT converged'} ({record['message']})",
        f"  reduced chi-square {record['reduced_chi2']:.3f}, encoder residual lag-1 autocorrelation "
        f"{record['residual_autocorrelation']:.2f} (variance factor {record['variance_factor']:.2f}); "
        f"wall {record['wall_s']:.1f} s, "
        f"{record['evaluations']['segment_simulations']} segment simulations",
        "  parameter          estimate        start           95 % CI                       verdict",
    ]
    for p in record["parameters"]:
        lo, hi = p["ci95_profile"] or p["ci95_jacobian"]
        src = "profile" if p["ci95_profile"] else "Jacobian"
        out.append(
            f"  {p['symbol']:<8} {p['estimate']:>14.6g} {p['start']:>14.6g}   [{_fmt(lo):>10}, {_fmt(hi):>10}] "
            f"({src})  {p['verdict']}"
        )
        if p["verdict"] != "identified":
            out.append(f"           reason: {p['reason']}")
    names = [SYMBOLS.get(p["name"], p["name"]) for p in record["parameters"]]
    out.append("  correlation: " + "  ".join(f"{n:>7}" for n in names))
    for n, row in zip(names, record["correlation"]):
        out.append(f"  {n:>11}  " + "  ".join(f"{_fmt(v):>7}" for v in row))
    for ch, c in record["channels"].items():
        out.append(
            f"  residual {ch:<14} rms {c['rms']:.3g} {c['unit']} ({c['rms_normalised']:.2f} x noise "
            f"{c['noise']:.3g}), max {c['max_abs']:.3g}"
        )
    mg, fg = record["measured_gait"], record.get("fitted_gait")
    for k, unit in (("step_period", "s"), ("step_length", "m"), ("hip_velocity", "m/s")):
        f = fg.get(k) if fg else None
        rel = f"{100 * (f - mg[k]) / mg[k]:+.2f} %" if isinstance(f, (int, float)) else "-"
        out.append(f"  gait {k:<13} measured {mg[k]:.5f} {unit}  fitted model {_fmt(f)} {unit}  ({rel})")
    return out
