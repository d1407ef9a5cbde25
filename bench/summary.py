"""One table of the project's benchmarks `make bench`.

Runs the individual benches (each in its own interpreter, one after the other), reads the ``key=value`` line
each ends with, and prints one row per figure: the figure, its baseline measured in the same run, and the
goal. A bench that fails or is missing shows as such in its row; the table is printed anyway. The load average
before and after is printed with it: on a shared machine the wall times measure the load too.

    python bench/summary.py [--quick] [--only simulate,evaluation,...] [--log DIR]

``--quick``: shorter runs (the basins at 1e-2 and 300 agreement points, 10 s of walking, 5 s of Lyapunov):
minutes instead of about half an hour. ``--log DIR`` keeps every bench's full output there.
"""

from __future__ import annotations

import argparse
import math
import os
import re
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))  # run as a script or loaded from its file
from machine_info import describe  # noqa: E402

HERE = Path(__file__).resolve().parent


@dataclass(frozen=True)
class Bench:
    name: str
    script: str
    args: tuple[str, ...]
    quick_args: tuple[str, ...]


@dataclass(frozen=True)
class Row:
    bench: str
    what: str
    figure: Callable[[dict], str]
    baseline: Callable[[dict], str]
    goal: str


BENCHES = (
    Bench("simulate", "bench_simulate.py", ("--skip-candidates",), ("--skip-candidates", "--duration", "10")),
    Bench("lyapunov", "bench_lyapunov.py", (), ("--duration", "5")),
    Bench("evaluation", "bench_evaluation.py", (), ("--quick",)),
    Bench("saddle", "bench_saddle.py", (), ("--quick",)),
    Bench("limp", "bench_saddle.py", ("--poi", "3", "--com", "0.2032"), ("--poi", "3", "--com", "0.2032", "--quick")),
    Bench("sweep", "bench_sweep.py", (), ("--pois", "5", "6")),
    Bench("cli", "bench_cli.py", (), ("--repeat", "3")),
)


def _f(key: str, fmt: str = "{:.3g}", unit: str = "") -> Callable[[dict], str]:
    def get(v: dict) -> str:
        return fmt.format(float(v[key])) + unit if key in v else "—"

    return get


def _const(text: str) -> Callable[[dict], str]:
    return lambda v: text


def _saddle_rows(bench: str, where: str, rows: str) -> tuple[Row, Row]:
    """bench_saddle.py's two rows: the per-evaluation cost at the ``where`` edge and the verdicts' agreement."""
    return (
        Row(
            bench,
            f"per-evaluation cost at the {where} edge, median [ms]",
            _f("saddle_median_ms", "{:.2f}", " ms"),
            _f("full_median_ms", "{:.2f}", " ms (full length, 200 steps)"),
            f"({rows} of goal 1)",
        ),
        Row(
            bench,
            f"verdicts = full length at the {where} edge",
            _f("agreement", "{:.4f}"),
            lambda v: (
                (
                    f"farthest {float(v['max_disagreement_cells']):.2f} cells; uniform over the box "
                    f"{float(v['grid_agreement']):.4f}"
                )
                if "grid_agreement" in v
                else "—"
            ),
            ">= 0.999, within 1 cell of the edge",
        ),
    )


ROWS = (
    Row(
        "simulate",
        "simulation, fast path [x real time]",
        _f("rtf_fast", "{:.0f}", "x"),
        _f("rtf_reference", "{:.2f}", "x (reference BDF)"),
        "fast vs reference <= 1e-4 (the bench checks)",
    ),
    Row(
        "lyapunov",
        "Lyapunov, 8450 s extrapolated [min]",
        _f("extrapolated_8450s_min", "{:.1f}", " min"),
        _f("baseline_8450s_min", "{:.1f}", " min (all ten by Gram-Schmidt)"),
        "<= 8 min, Floquet within 0.5 %",
    ),
    Row(
        "evaluation",
        "one basin, figure 5.8 [s]",
        _f("basin_wall_s", "{:.1f}", " s"),
        lambda v: (
            f"{float(v['evaluations']):.0f} evaluations (thesis 8043); full length "
            f"~{float(v['evaluations']) * float(v['full_mean_ms']) / 1e3:.0f} s (est.)"
            if "full_mean_ms" in v
            else f"{v.get('evaluations', '—')} evaluations (thesis 8043)"
        ),
        "<= 20 s at 1e-4, <= 8043 evaluations",
    ),
    Row(
        "evaluation",
        "per-evaluation cost, median [ms]",
        _f("evaluation_median_ms", "{:.2f}", " ms"),
        lambda v: (
            (f"{float(v['full_median_ms']):.2f} ms (full length)" if "full_median_ms" in v else "—")
            + (
                f"; {float(v['plain_median_ms']):.2f} ms (plain modal norm)"
                if math.isfinite(float(v.get("plain_median_ms", "nan")))
                else ""
            )
        ),
        "<= 3 ms, same verdicts",
    ),
    Row(
        "evaluation",
        "verdicts = reference, the tracer's points",
        _f("agreement", "{:.4f}"),
        lambda v: (
            (
                f"farthest {float(v['max_disagreement_cells']):.2f} cells; reference at rtol 1e-8 vs 1e-6: "
                f"{float(v['converged_agreement']):.4f}"
            )
            if "converged_agreement" in v
            else "—"
        ),
        ">= 0.999, within 1 cell of the edge",
    ),
    Row(
        "evaluation",
        "verdicts = reference, uniform over the box",
        _f("grid_agreement", "{:.4f}"),
        lambda v: (
            f"farthest {float(v['grid_max_disagreement_cells']):.2f} cells"
            if "grid_max_disagreement_cells" in v
            else "—"
        ),
        ">= 0.999, within 1 cell of the edge",
    ),
    *_saddle_rows("saddle", "16 %", "the 16 % row"),
    *_saddle_rows("limp", "50 %", "the 45/50 % rows"),
    Row(
        "sweep",
        "sweep throughput, 2 workers [basins/min]",
        _f("basins_per_min_2_workers", "{:.2f}"),
        lambda v: (
            (
                f"1 worker {float(v['sweep_1_worker_s']):.0f} s vs 2: {float(v['sweep_2_workers_s']):.0f} s "
                f"({float(v['speedup_2_workers']):.2f}x); Dask {float(v['dask_2_workers_s']):.0f} s, identical "
                f"{bool(int(v['dask_identical']) == 1)}"
            )
            if "sweep_1_worker_s" in v
            else "—"
        ),
        "full 1e-4 sweep <= 20 min on 2 workers",
    ),
    Row(
        "cli",
        "CLI start-up, slowest --help [s]",
        _f("cli_startup_max_s", "{:.2f}", " s"),
        _f("baseline_s", "{:.2f}", " s (python -c pass)"),
        "<= 0.5 s each",
    ),
)

_KV = re.compile(r"([A-Za-z_][A-Za-z0-9_]*)=([-+0-9.eEinfa]+)")


def last_values(output: str) -> dict[str, str]:
    """The ``key=value`` pairs of the last line that has any."""
    for line in reversed(output.strip().splitlines()):
        pairs = dict(_KV.findall(line))
        if pairs:
            return pairs
    return {}


def run_bench(bench: Bench, quick: bool, log: Path | None) -> tuple[dict[str, str], str]:
    script = HERE / bench.script
    if not script.exists():
        return {}, "missing"
    argv = [sys.executable, str(script), *(bench.quick_args if quick else bench.args)]
    sys.stderr.write(f"summary: running {' '.join(argv[1:])}\n")
    sys.stderr.flush()
    t0 = time.perf_counter()
    proc = subprocess.run(argv, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if log is not None:
        log.mkdir(parents=True, exist_ok=True)
        (log / f"{bench.name}.txt").write_text(proc.stdout + "\n--- stderr ---\n" + proc.stderr)
    if proc.returncode != 0:
        tail = (proc.stderr.strip().splitlines() or ["?"])[-1]
        return last_values(proc.stdout), f"failed (exit {proc.returncode}: {tail[:80]})"
    return last_values(proc.stdout), f"{wall:.0f} s"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--only", help="comma-separated bench names: " + ",".join(b.name for b in BENCHES))
    ap.add_argument("--log", type=Path, help="keep each bench's output in this directory")
    args = ap.parse_args()
    wanted = set(args.only.split(",")) if args.only else {b.name for b in BENCHES}
    unknown = wanted - {b.name for b in BENCHES}
    if unknown:
        print(f"summary: --only: unknown bench {sorted(unknown)[0]!r}", file=sys.stderr)
        return 2
    load0 = os.getloadavg()[0]
    values: dict[str, dict[str, str]] = {}
    status: dict[str, str] = {}
    for bench in BENCHES:
        if bench.name in wanted:
            values[bench.name], status[bench.name] = run_bench(bench, args.quick, args.log)
    rows = [("figure", "measured", "same-run baseline", "goal", "bench")]
    for row in ROWS:
        if row.bench not in values:
            continue
        v = values[row.bench]
        try:
            fig, base = row.figure(v), row.baseline(v)
        except (KeyError, ValueError, TypeError):
            fig, base = "—", "—"
        what = row.what + (" (--quick: 1e-2)" if args.quick and row.what.startswith("one basin") else "")
        rows.append((what, fig, base, row.goal, f"{row.bench}: {status[row.bench]}"))
    widths = [max(len(r[i]) for r in rows) for i in range(5)]
    print(describe())
    print(
        f"load average {load0:.1f} before, {os.getloadavg()[0]:.1f} after, {os.cpu_count()} cores"
        f"{' (--quick)' if args.quick else ''}"
    )
    for n, r in enumerate(rows):
        print(" | ".join(c.ljust(w) for c, w in zip(r, widths)))
        if n == 0:
            print("-+-".join("-" * w for w in widths))
    return 0


if __name__ == "__main__":
    sys.exit(main())
