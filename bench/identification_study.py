"""The identification's validation study (docs/identification.md): writes the committed result folder.

    python bench/identification_study.py --out docs/results/identification [--walk 22] [--duration 20]

1. Recovery: the two perturbed walkers (kd x0.5 and x2, each with ks x1.5, mu_s and mu_k -20 %, gamma +0.3 deg)
   recorded through the emulated Q8 (``walker_analysis.testing.identification_trials``), 20 s of walking fitted
   from trial_L4 with kd, ks, mu_s, mu_k, gamma free (profiles of kd and gamma); the estimates against the truth,
   the fitted model's settled gait against the true model's.
2. Honesty: sigma1 and mu_s each freed alone (the rest at the truth), verdicts and intervals (Jacobian, profile).
3. The thesis's procedure (5.4): trials L#1..L#6 recorded with a "true" kd = 0.6 x Table 5.2's; kd fitted alone on
   L#1 from Table 5.2's value; L#2..L#6 predicted with it (the model's settled gait) against their measured
   (synthetic) gaits, Fig. 5.4-style (fig5_4_identified.png).

Writes RESULT.md (the command, commit, machine, date, wall time and the tables), study.json, and per fit the
walker-identify outputs (identified_params.yaml, identification.json, fit_kinematics.png) in <out>/<case>/.
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Mapping
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import numpy as np  # noqa: E402
from machine_info import describe  # noqa: E402

from walker_analysis.identification.data import DataSettings, IdentificationInputError, load_steps  # noqa: E402
from walker_analysis.identification.outputs import write_outputs  # noqa: E402
from walker_analysis.identification.study import StudySettings, identify  # noqa: E402
from walker_analysis.postprocess.validation import model_gait  # noqa: E402
from walker_analysis.testing.identification_trials import PERTURBATIONS, perturbed, write_trial  # noqa: E402
from walker_sim.params import load_params  # noqa: E402

GAIT = ("step_period", "step_length", "hip_velocity")


def _log(msg: str) -> None:
    print(f"[identification_study] {msg}", file=sys.stderr, flush=True)


def _commit() -> str:
    try:
        sha = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, check=True).stdout.strip()
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no"], capture_output=True, text=True
        ).stdout.strip()
        return sha + (" (with uncommitted changes)" if dirty else "")
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def _save(result, out: Path, command: str) -> dict:
    record = dict(result.to_dict(), command=command)
    if result.converged:
        write_outputs(record, result.trace, out)
    return record


def recovery(tmp: Path, out: Path, walk: float, duration: float, command: str) -> list[dict]:
    rows = []
    for case, (factors, ramp) in PERTURBATIONS.items():
        truth = perturbed("trial_L4", factors, ramp)
        bag = tmp / case
        _log(f"{case}: recording {walk:g} s through the emulated Q8")
        write_trial(bag, truth, walk=walk)
        _log(f"{case}: fitting {duration:g} s")
        result = identify(
            bag,
            StudySettings(start="trial_L4", profile=("kd", "gamma"), data=DataSettings(duration=duration)),
            progress=_log,
        )
        record = _save(result, out / f"recovery_{case}", command)
        true_gait = model_gait(truth, "hunt_crossley")
        params = []
        for p in result.parameters:
            t = float(getattr(truth, p.name))
            err = math.degrees(p.estimate - t) if p.name == "ramp_angle" else (p.estimate - t) / t
            lo, hi = p.ci_profile or p.ci_jacobian
            params.append(
                {
                    "name": p.name,
                    "truth": t,
                    "estimate": p.estimate,
                    "error": err,
                    "error_unit": "deg" if p.name == "ramp_angle" else "relative",
                    "ci95": [lo, hi],
                    "truth_inside": bool(lo <= t <= hi),
                    "verdict": p.verdict,
                    "reason": p.reason,
                }
            )
        gait = {
            k: {
                "true_model": true_gait[k],
                "fitted_model": (result.fitted_gait or {}).get(k),
                "measured": result.measured_gait[k],
            }
            for k in GAIT
        }
        rows.append(
            {
                "case": case,
                "converged": result.converged,
                "wall_s": result.wall_s,
                "evaluations": record["evaluations"],
                "parameters": params,
                "gait": gait,
                "channels": record["channels"],
                "reduced_chi2": result.reduced_chi2,
            }
        )
    return rows


def honesty(tmp: Path, out: Path, duration: float, command: str) -> list[dict]:
    bag = tmp / "kd_x2"
    truth_yaml = str(bag) + ".truth.yaml"
    rows = []
    for free in ("sigma1", "mu_s"):
        _log(f"{free} alone")
        result = identify(
            bag,
            StudySettings(
                start=truth_yaml, free=(free,), profile=(free,), gait=False, data=DataSettings(duration=duration)
            ),
            progress=_log,
        )
        _save(result, out / f"honesty_{free}", command)
        (p,) = result.parameters
        rows.append(
            {
                "free": free,
                "estimate": p.estimate,
                "truth": float(getattr(load_params(truth_yaml), p.name)),
                "ci95_jacobian": list(p.ci_jacobian),
                "ci95_profile": list(p.ci_profile) if p.ci_profile else None,
                "profile": p.profile,
                "verdict": p.verdict,
                "reason": p.reason,
            }
        )
    return rows


def thesis_procedure(tmp: Path, out: Path, walk: float, duration: float, command: str) -> dict:
    # the true kd: 0.8 x Table 5.2's; every trial walks from its own gait, reached from L#4's by continuation in
    # b/l (5.2), as the HM2L walked at all six CoM positions (at 0.6 x, the L#6 walker's gait is not reached)
    kd_factor = 0.8
    measured: dict[str, Mapping[str, float | None]] = {}  # None: the trial refused
    b_over_l = {}
    l4 = perturbed("trial_L4", {"contact_damping": kd_factor}, name="L4")
    for k in range(1, 7):
        label = f"L{k}"
        truth = perturbed(f"trial_L{k}", {"contact_damping": kd_factor}, name=label)
        _log(f"{label}: recording {walk:g} s (true kd = {truth.contact_damping:.4g})")
        write_trial(tmp / label, truth, walk=walk, start_from=None if k == 4 else l4)
        b_over_l[label] = truth.com_distance / truth.leg_length
    fit = identify(
        tmp / "L1",
        StudySettings(start="trial_L1", free=("kd",), profile=("kd",), gait=True, data=DataSettings(duration=duration)),
        progress=_log,
    )
    _save(fit, out / "thesis_L1_kd", command)
    (kd,) = fit.parameters
    rows = []
    for k in range(1, 7):
        label = f"L{k}"
        try:
            measured[label] = load_steps(tmp / label, DataSettings(duration=duration)).measured_gait
            refused = None
        except IdentificationInputError as exc:  # e.g. the walk from (5.1) falls at this b/l
            measured[label], refused = {g: None for g in GAIT}, str(exc)
            _log(f"{label}: {refused}")
        start = load_params(f"trial_L{k}")
        _log(f"{label}: the model's gait with the fitted kd and with Table 5.2's")
        predicted = model_gait(start.replace(contact_damping=kd.estimate, name=f"{label}_kd_fit"), "hunt_crossley")
        table = model_gait(start, "hunt_crossley")
        rows.append(
            {
                "trial": label,
                "b_over_l": b_over_l[label],
                "measured": measured[label],
                "refused": refused,
                "predicted": {g: predicted.get(g) for g in GAIT},
                "table_kd": {g: table.get(g) for g in GAIT},
                "predicted_fell": predicted.get("fell"),
                "table_fell": table.get("fell"),
            }
        )
    _trend_figure(rows, out / "fig5_4_identified.png", kd.estimate)
    table_kd = load_params("trial_L1").contact_damping
    return {
        "true_kd": table_kd * kd_factor,
        "start_kd": table_kd,
        "fitted_kd": kd.estimate,
        "ci95": list(kd.ci_profile or kd.ci_jacobian),
        "verdict": kd.verdict,
        "trials": rows,
    }


def _trend_figure(rows: list[dict], path: Path, kd: float) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 3, figsize=(12, 3.8))
    x = [100 * r["b_over_l"] for r in rows]
    for a, key, label in zip(
        ax, ("step_length", "step_period", "hip_velocity"), ("step length [m]", "step period [s]", "hip velocity [m/s]")
    ):
        a.plot(
            x,
            [np.nan if r["measured"][key] is None else r["measured"][key] for r in rows],
            "ko",
            label="measured (synthetic)",
        )
        a.plot(
            x,
            [np.nan if r["predicted"][key] is None else r["predicted"][key] for r in rows],
            "C3s-",
            label=f"model, kd fitted on L#1 ({kd:.3g})",
        )
        a.plot(
            x,
            [np.nan if r["table_kd"][key] is None else r["table_kd"][key] for r in rows],
            "C0^--",
            label="model, Table 5.2's kd",
        )
        a.set_xlabel("b/l [%]")
        a.set_ylabel(label)
    ax[0].legend(fontsize=7)
    fig.suptitle("Fig. 5.4 with the identified kd: L#2-L#6 predicted from L#1")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _fmt(v, spec=".4g") -> str:
    return "-" if v is None else format(v, spec)


def result_md(study: dict) -> str:
    lines = [
        "# Identification study (walker-identify)",
        "",
        f"- command: `{study['command']}`",
        f"- commit: {study['commit']}",
        f"- {study['machine']}",
        f"- date: {study['date']}",
        f"- wall time: {study['wall_s']:.0f} s (load average at the start "
        f"{study['load_start']:.1f}, at the end {study['load_end']:.1f}: the 2-core machine was shared)",
        "",
        "## 1. Recovery (emulated Q8, 5 free parameters, start trial_L4)",
        "",
    ]
    for row in study["recovery"]:
        lines += [
            f"### {row['case']}: converged {row['converged']}, {row['wall_s']:.0f} s, "
            f"{row['evaluations']['least_squares_nfev']} evaluations, reduced chi-square "
            f"{row['reduced_chi2']:.3f}",
            "",
            "| parameter | truth | estimate | error | 95 % interval | truth inside | verdict |",
            "|---|---|---|---|---|---|---|",
        ]
        for p in row["parameters"]:
            err = f"{p['error']:+.4f} deg" if p["error_unit"] == "deg" else f"{100 * p['error']:+.2f} %"
            lines.append(
                f"| {p['name']} | {p['truth']:.5g} | {p['estimate']:.5g} | {err} | "
                f"[{_fmt(p['ci95'][0])}, {_fmt(p['ci95'][1])}] | {p['truth_inside']} | {p['verdict']} |"
            )
        lines += [
            "",
            "| gait | true model | fitted model | difference | measured (pipeline) |",
            "|---|---|---|---|---|",
        ]
        for k, g in row["gait"].items():
            diff = (
                f"{100 * (g['fitted_model'] - g['true_model']) / g['true_model']:+.3f} %"
                if g["fitted_model"] is not None and g["true_model"] is not None
                else "-"
            )
            lines.append(
                f"| {k} | {_fmt(g['true_model'], '.5f')} | {_fmt(g['fitted_model'], '.5f')} | {diff} | "
                f"{g['measured']:.5f} |"
            )
        lines.append("")
    lines += [
        "## 2. One parameter freed alone (the others at the truth, kd x2 trial)",
        "",
        "| free | truth | estimate | Jacobian 95 % | profile 95 % | verdict | reason |",
        "|---|---|---|---|---|---|---|",
    ]
    for h in study["honesty"]:
        prof = f"[{_fmt(h['ci95_profile'][0])}, {_fmt(h['ci95_profile'][1])}]" if h["ci95_profile"] else "-"
        lines.append(
            f"| {h['free']} | {h['truth']:.5g} | {h['estimate']:.5g} | [{_fmt(h['ci95_jacobian'][0])}, "
            f"{_fmt(h['ci95_jacobian'][1])}] | {prof} | {h['verdict']} | {h['reason']} |"
        )
    lines.append("")
    t = study["thesis"]
    lines += [
        "## 3. The thesis's procedure: kd on L#1, L#2-L#6 predicted",
        "",
        f"true kd {t['true_kd']:.5g}, start {t['start_kd']:.5g}, fitted {t['fitted_kd']:.5g} "
        f"(95 % [{_fmt(t['ci95'][0])}, {_fmt(t['ci95'][1])}], {t['verdict']}).",
        "",
        "Measured: the gait pipeline's steps of the synthetic trial (20 s); predicted: the model's settled gait "
        "with the fitted kd (walker_analysis.postprocess.validation.model_gait).",
        "",
        "| trial | b/l | measured L | predicted L | measured T | predicted T | measured v | predicted v |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in t["trials"]:
        m, p = r["measured"], r["predicted"]
        lines.append(
            f"| {r['trial']} | {100 * r['b_over_l']:.2f} % | {_fmt(m['step_length'])} | "
            f"{_fmt(p['step_length'])} | {_fmt(m['step_period'])} | {_fmt(p['step_period'])} | "
            f"{_fmt(m['hip_velocity'])} | {_fmt(p['hip_velocity'])} |"
        )
        if r.get("refused"):
            lines.append(f"|  | {r['refused']} |  |  |  |  |  |  |")
    lines += ["", "![Fig. 5.4 with the identified kd](fig5_4_identified.png)", ""]
    return "\n".join(lines) + "\n"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--walk", type=float, default=22.0, help="s of walking recorded per trial")
    ap.add_argument("--duration", type=float, default=20.0, help="s of walking fitted")
    ap.add_argument("--resume", action="store_true", help="reuse the sections already in <out>/parts/")
    args = ap.parse_args()
    command = "python bench/identification_study.py " + " ".join(sys.argv[1:])
    args.out.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    study = {
        "command": command,
        "commit": _commit(),
        "machine": describe(),
        "date": dt.datetime.now(dt.timezone.utc).isoformat(timespec="seconds"),
        "load_start": os.getloadavg()[0],
    }
    parts = args.out / "parts"  # each section's result as it finishes (--resume reuses them)
    parts.mkdir(exist_ok=True)
    with tempfile.TemporaryDirectory() as tmp_name:
        tmp = Path(tmp_name)
        for section, run in (
            ("recovery", lambda: recovery(tmp, args.out, args.walk, args.duration, command)),
            ("honesty", lambda: honesty(tmp, args.out, args.duration, command)),
            ("thesis", lambda: thesis_procedure(tmp, args.out, args.walk, args.duration, command)),
        ):
            part = parts / f"{section}.json"
            if args.resume and part.is_file():
                study[section] = json.loads(part.read_text())
                continue
            if section == "honesty" and not (tmp / "kd_x2").exists():
                write_trial(tmp / "kd_x2", perturbed("trial_L4", *PERTURBATIONS["kd_x2"]), walk=args.walk)
            study[section] = run()
            part.write_text(json.dumps(study[section], indent=1, default=lambda o: None) + "\n")
    study["wall_s"] = time.perf_counter() - start
    study["load_end"] = os.getloadavg()[0]
    (args.out / "study.json").write_text(json.dumps(study, indent=1, default=lambda o: None) + "\n")
    (args.out / "RESULT.md").write_text(result_md(study))
    print((args.out / "RESULT.md").read_text())


if __name__ == "__main__":
    main()
