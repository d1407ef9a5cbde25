"""The long runs' results in docs/results/: one folder per study, each with a RESULT.md written here.

Each folder holds the run's files and ``run.json``: the study, the command(s), the commit, the machine, the
date and the wall time of the run. This script writes every folder's RESULT.md (those facts, a summary of the
stored files and the folder's NOTES.md, if any, linked) and docs/results/README.md (the index):

    python bench/results.py                  # RESULT.md and README.md from what is stored (seconds)
    python bench/results.py --run lyapunov   # run the study's command(s) again into its folder, then the above

``--run`` (hours for the sweep) runs the command(s) with ``{out}`` a fresh temporary folder, copies the files
the folder lists, and records the commit (git HEAD), the machine (machine_info.describe), the date and the wall
time in run.json. ``make results`` runs the first form; ``make results RESULTS_RUN=<study>`` the second.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shlex
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "docs" / "results"
sys.path.insert(0, str(Path(__file__).resolve().parent))

from machine_info import describe  # noqa: E402


def _read_jsonl(path: Path) -> list[dict[str, Any]]:
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


def _fmt(value: Any, digits: int = 4) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "—"
    return f"{value:.{digits}g}" if isinstance(value, float) else str(value)


# ---------------------------------------------------------------------------------------------------------
# summaries of the stored files, one per study


def summary_basin_sweep(folder: Path) -> list[str]:
    """The areas (|angle offset| < pi/2) of every basin, with its evaluations; the last record of a key counts."""
    records = {r["key"]: r for r in _read_jsonl(folder / "basin_summary.jsonl")[1:]}
    results = [r["result"] for r in records.values()]
    fractions = sorted({round(100 * r["com_fraction"]) for r in results})
    lines = [
        "Area of each basin, |Δθ| < π/2 [rad²/s] (evaluations); `edge_open`: not closed (typed):",
        "",
        "| POI | " + " | ".join(f"{f} %" for f in fractions) + " |",
        "|---|" + "---|" * len(fractions),
    ]
    for poi in sorted({r["poi"] for r in results}):
        cells = []
        for f in fractions:
            r = next((r for r in results if r["poi"] == poi and round(100 * r["com_fraction"]) == f), None)
            if r is None:
                cells.append("not run")
            elif r["outcome"] == "ok":
                cells.append(f"{r['area_half_pi']:.4g} ({r['evaluations']})")
            else:
                cells.append(f"{r['outcome']} ({r.get('evaluations', '—')})")
        lines.append(f"| {poi} | " + " | ".join(cells) + " |")
    closed = sum(r["outcome"] == "ok" for r in results)
    walls = [r["wall_s"] for r in results if "wall_s" in r]
    lines += [
        "",
        f"{closed} of {len(results)} basins closed; {sum(r.get('evaluations', 0) for r in results)} "
        f"evaluations in all; wall per basin median {statistics.median(walls):.0f} s, max "
        f"{max(walls):.0f} s.",
    ]
    return lines


def summary_basin_fig5_8(folder: Path) -> list[str]:
    data = json.loads((folder / "basin.json").read_text())
    r = next(iter(data["results"].values()))
    grid = r.get("grid") or {}
    return [
        "| evaluations (thesis: 8043) | edge points | area [rad²/s] | area, \\|Δθ\\| < π/2 | grid | "
        "grid agrees with the edge | wall, edge / grid |",
        "|---|---|---|---|---|---|---|",
        f"| {r['evaluations']} | {r['edge_points']} | {r['area']:.6f} | {r['area_half_pi']:.6f} | "
        f"{grid.get('evaluations', '—')} points | {100 * grid.get('agreement', math.nan):.2f} % | "
        f"{r['wall_s']:.1f} s / {grid.get('wall_s', math.nan):.1f} s |",
    ]


def summary_lyapunov(folder: Path) -> list[str]:
    d = json.loads((folder / "lyapunov.json").read_text())
    rows = [
        "| | " + " | ".join(f"λ{i + 1}" for i in range(len(d["tail_mean_per_s"]))) + " |",
        "|---|" + "---|" * len(d["tail_mean_per_s"]),
        "| Benettin, tail mean [1/s] | " + " | ".join(f"{v:.6g}" for v in d["tail_mean_per_s"]) + " |",
        "| Floquet [1/s] | " + " | ".join(f"{v:.6g}" for v in d["floquet_exponents_per_s"]) + " |",
        "| relative difference | "
        + " | ".join("—" if v is None else f"{v:+.2e}" for v in d["relative_difference_to_floquet"])
        + " |",
        "| thesis table 5.4 [1/s] | " + " | ".join(f"{v:.6g}" for v in d["thesis_table_5_4"]) + " |",
    ]
    return [
        f"{d['duration_s']:g} s simulated, status {d['status']}, integration {d['wall_time_s']:.0f} s wall.",
        "",
    ] + rows


def summary_momentum(folder: Path) -> list[str]:
    d = json.loads((folder / "momentum.json").read_text())
    lines = [
        "| walker | period [s] | hip velocity [m/s] | mean \\|H\\| [kg m²/s] | max \\|H\\| | "
        "mean \\|τ\\| [N m] | max \\|τ\\| |",
        "|---|---|---|---|---|---|---|",
    ]
    for key, r in d["results"].items():
        if r.get("outcome") != "ok":
            lines.append(f"| {key} | {r.get('outcome')} | | | | | |")
            continue
        lines.append(
            f"| {key} | {r['period_s']:.5f} | {r['hip_velocity_m_s']:.4f} | "
            f"{r['mean_abs_angular_momentum']:.4f} | {r['max_abs_angular_momentum']:.4f} | "
            f"{r['mean_abs_torque']:.4f} | {r['max_abs_torque']:.4f} |"
        )
    return lines


def summary_impact_model(folder: Path) -> list[str]:
    c = json.loads((folder / "cycle_table5_1.json").read_text())
    return [
        f"Cycle at Table 5.1 ({c['impact_variant']} impact map): {c['status']}, period "
        f"{_fmt(c['step_period_s'], 6)} s, step length {_fmt(c['step_length_m'], 5)} m, hip velocity "
        f"{_fmt(c['hip_velocity_m_s'], 5)} m/s, fixed point {', '.join(f'{v:.5f}' for v in c['fixed_point'])}. "
        "The continuation, the validation trials and figure 5.4 are in the files listed."
    ]


SUMMARIES: dict[str, Callable[[Path], list[str]]] = {
    "basin_sweep": summary_basin_sweep,
    "basin_fig5_8": summary_basin_fig5_8,
    "lyapunov": summary_lyapunov,
    "momentum": summary_momentum,
    "impact_model": summary_impact_model,
}


# ---------------------------------------------------------------------------------------------------------
# RESULT.md and the index


def result_md(folder: Path) -> str:
    run = json.loads((folder / "run.json").read_text())
    wall = "not recorded" if run.get("wall_s") is None else f"{run['wall_s']:g} s"
    lines = [
        f"# {folder.name}: {run['study']}",
        "",
        "Written by `python bench/results.py` (`make results`) from `run.json` and the files here.",
        "",
        "| | |",
        "|---|---|",
        "| command | " + "<br>".join(f"`{c.format(out='<dir>')}`" for c in run["commands"]) + " |",
        f"| commit | {run['commit']} |",
        f"| machine | {run['machine']} |",
        f"| date | {run['date']} |",
        f"| wall time | {wall} |",
    ]
    if run.get("note"):
        lines.append(f"| note | {run['note']} |")
    lines += ["", "Files: " + ", ".join(f"[{f}]({f})" for f in run["files"]) + "."]
    if (folder / "NOTES.md").exists():
        lines += ["", "What the numbers mean, and how they were checked: [NOTES.md](NOTES.md)."]
    summary = SUMMARIES.get(folder.name)
    if summary is not None:
        lines += ["", "## Summary", ""] + summary(folder)
    return "\n".join(lines) + "\n"


def index_md(folders: list[Path]) -> str:
    lines = [
        "# Results of the long runs",
        "",
        "One folder per study, each with a RESULT.md (command, commit, machine, date, wall time, a summary) "
        "written by `python bench/results.py` (`make results`), which also reruns a study "
        "(`make results RESULTS_RUN=<study>`).",
        "",
        "| folder | study | commit | date |",
        "|---|---|---|---|",
    ]
    for folder in folders:
        run = json.loads((folder / "run.json").read_text())
        lines.append(
            f"| [{folder.name}/]({folder.name}/RESULT.md) | {run['study']} | {run['commit']} | {run['date']} |"
        )
    return "\n".join(lines) + "\n"


def write_all() -> list[Path]:
    folders = sorted(p.parent for p in RESULTS.glob("*/run.json"))
    written = []
    for folder in folders:
        (folder / "RESULT.md").write_text(result_md(folder))
        written.append(folder / "RESULT.md")
    (RESULTS / "README.md").write_text(index_md(folders))
    return written + [RESULTS / "README.md"]


# ---------------------------------------------------------------------------------------------------------
# rerunning a study


def _strip_edges(store: Path, summary: Path) -> None:
    """The runner's store without the edge point lists (the summary kept in the repository)."""
    out = []
    for entry in _read_jsonl(store):
        if "result" in entry:
            entry = {**entry, "result": {k: v for k, v in entry["result"].items() if k != "edge"}}
        out.append(json.dumps(entry, separators=(",", ":")))
    summary.write_text("\n".join(out) + "\n")


def rerun(name: str) -> None:
    folder = RESULTS / name
    run = json.loads((folder / "run.json").read_text())
    commit = subprocess.run(
        ["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True, check=True
    ).stdout.strip()
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        for command in run["commands"]:
            argv = shlex.split(command.format(out=tmp))
            print(f"results: {' '.join(argv)}", file=sys.stderr, flush=True)
            done = subprocess.run(argv, cwd=tmp, capture_output=argv[:2] == ["walker", "trials"], text=True)
            if done.returncode not in (0, 1):
                raise SystemExit(f"results: {argv[0]} exited {done.returncode}")
            if argv[:2] == ["walker", "trials"]:
                Path(tmp, "walker_trials.json").write_text(done.stdout)
        wall = time.perf_counter() - t0
        if Path(tmp, "basin_store.jsonl").exists():
            _strip_edges(Path(tmp, "basin_store.jsonl"), Path(tmp, "basin_summary.jsonl"))
        missing = []
        for f in run["files"]:
            if Path(tmp, f).exists():
                shutil.copy2(Path(tmp, f), folder / f)
            else:
                missing.append(f)
    run.update(
        commit=commit,
        machine=describe(),
        date=datetime.now(timezone.utc).date().isoformat(),
        wall_s=round(wall, 1),
        note=f"load average {os.getloadavg()[0]:.1f} at the end",
    )
    (folder / "run.json").write_text(json.dumps(run, indent=1) + "\n")
    if missing:
        print(f"results: not written by the command(s), kept as they were: {', '.join(missing)}", file=sys.stderr)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--run", metavar="STUDY", help=f"rerun one study first ({', '.join(SUMMARIES)})")
    args = ap.parse_args()
    if args.run is not None:
        if not (RESULTS / args.run / "run.json").exists():
            print(f"results: no study {args.run!r} in {RESULTS} (known: {', '.join(SUMMARIES)})", file=sys.stderr)
            return 2
        try:
            rerun(args.run)
        except KeyboardInterrupt:
            print("results: interrupted (Ctrl-C); the folder is unchanged", file=sys.stderr)
            return 130
    for path in write_all():
        print(path.relative_to(ROOT))
    return 0


if __name__ == "__main__":
    sys.exit(main())
