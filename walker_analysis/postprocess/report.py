"""``walker-postprocess report``: one self-contained HTML page per trial and an index page for the batch.

Each trial goes through :func:`walker_analysis.postprocess.validation.run_validation` on its own (the
post-processing of 3.6 and the model gaits of 5.4; its figures and CSV land in ``DIR/data/<trial>/``), then
the page shows: the trial metadata; figure 3.5 (alpha and |a| with the heel strikes); the selection figure;
the step table (every step of every run, used or dropped); mean +- Steps Stdv and Trial Stdv (5.4) next to
both models' gaits; figure 5.5 (alpha, alpha_dot, alpha_ddot of the experiment against the proposed and the
impact model); with ``--stability`` the limit cycle's multipliers and the data-driven stability of the
recorded trial, from ``walker-stability cycle`` and ``walker-stability measured`` run on the bag (their outputs
in ``DIR/data/<trial>/stability/``).

Figures are PNG embedded as base64 ``data:`` URIs and the style sheet is inline: a page opens from anywhere,
without network or neighbouring files.
"""

from __future__ import annotations

import base64
import datetime as _dt
import html
import json
import math
import subprocess
import sys
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from walker_sim.params import WalkerParams
from walker_sim.simulation import simulate

from .batch import safe_name
from .figures import figure_5_5
from .selection import TrialSelection
from .settling import SettlingRule
from .tables import MEASURES, UNITS, step_rows, trial_summary
from .validation import MODELS, experiment_kinematics, model_kinematics, run_validation

LABELS = {"step_period": "step period", "step_length": "step length", "hip_velocity": "hip velocity"}
#: parameter sets that are cases of the thesis: what the thesis shows of them
THESIS_CASES = {
    "table5_1": "Table 5.1, the walker of figures 5.1-5.3 and 5.6-5.8",
    **{
        f"trial_L{i}": f"trial L#{i} of Tables 5.2/5.3, figure 5.4" + (" and 5.5" if i == 4 else "")
        for i in range(1, 7)
    },
}

CSS = """
body{font-family:system-ui,-apple-system,'Segoe UI',sans-serif;margin:1.5em auto;max-width:1100px;color:#222}
h1{font-size:1.5em}h2{font-size:1.15em;border-bottom:1px solid #ccc;padding-bottom:.2em;margin-top:1.6em}
table{border-collapse:collapse;font-size:.85em;margin:.5em 0}th,td{border:1px solid #ccc;padding:.2em .5em;text-align:right}
th{background:#f3f3f3}td.l,th.l{text-align:left}tr.dropped td{color:#999}
img{max-width:100%;height:auto;border:1px solid #eee}.note{color:#666;font-size:.85em}.bad{color:#b00}
details pre{white-space:pre-wrap;font-size:.85em;margin:.3em 0}h3{font-size:1em;margin-top:1.2em}
"""


@dataclass
class TrialReport:
    name: str
    bag: Path
    page: Path | None
    summary: dict[str, Any] = field(default_factory=dict)
    gaits: dict[str, dict] = field(default_factory=dict)
    problem: str = ""
    stability: dict[str, Any] | None = None
    damaged: str = ""  # the DAMAGED note: the bag's lost spans (batch.damage_message)


@dataclass
class ReportBatch:
    index: Path
    trials: list[TrialReport] = field(default_factory=list)

    @property
    def pages(self) -> list[Path]:
        return [t.page for t in self.trials if t.page is not None]


def _png(path: Path) -> str:
    return "data:image/png;base64," + base64.b64encode(Path(path).read_bytes()).decode("ascii")


def _num(v: Any, digits: int = 4) -> str:
    if isinstance(v, (float, np.floating)):
        return "–" if not math.isfinite(float(v)) else f"{float(v):.{digits}f}"
    return html.escape(str(v))


def _table(
    head: Sequence[str],
    rows: Sequence[Sequence[Any]],
    *,
    left: int = 1,
    row_class: Sequence[str] = (),
    table_id: str = "",
) -> str:
    ths = "".join(
        f'<th class="l">{html.escape(h)}</th>' if i < left else f"<th>{html.escape(h)}</th>" for i, h in enumerate(head)
    )
    body = []
    for k, row in enumerate(rows):
        cls = f' class="{row_class[k]}"' if k < len(row_class) and row_class[k] else ""
        tds = "".join(f'<td class="l">{c}</td>' if i < left else f"<td>{c}</td>" for i, c in enumerate(row))
        body.append(f"<tr{cls}>{tds}</tr>")
    ident = f' id="{table_id}"' if table_id else ""
    return f"<table{ident}><thead><tr>{ths}</tr></thead><tbody>{''.join(body)}</tbody></table>"


def _figure(path: Path, alt: str, caption: str) -> str:
    return (
        f'<figure><img class="figure" src="{_png(path)}" alt="{html.escape(alt)}">'
        f"<figcaption class=note>{html.escape(caption)}</figcaption></figure>"
    )


def impact_kinematics(
    params: WalkerParams, steps: int, impact_variant: str = "thesis", sample_rate: float = 1000.0
) -> dict[str, np.ndarray] | None:
    """alpha, alpha_dot, alpha_ddot of the impact model from (5.2) over ``steps`` steps from a late heel strike of
    leg 1 (t from it; rad, rad/s, rad/s^2), the counterpart of :func:`validation.model_kinematics`; None when
    the impact model falls before that."""
    run = simulate(params, "impact", 14.0, sample_rate=sample_rate, impact_variant=impact_variant)
    if run.samples is None or len(run.heel_strikes) < steps + 2:
        return None
    s = run.samples
    times = [h.time for h in run.heel_strikes]
    period = float(np.median(np.diff(times)))
    starts = [h.time for h in run.heel_strikes if h.leg == 0 and h.time + steps * period < s[-1, 0] - 0.05]
    if not starts:
        return None
    sel = (s[:, 0] >= starts[-1]) & (s[:, 0] <= starts[-1] + steps * period)
    t = s[sel, 0]
    alpha_dot = s[sel, 7] - s[sel, 8]
    alpha_ddot = np.gradient(alpha_dot, t)
    for ts in times:  # alpha_dot jumps at an impact: no derivative across it
        alpha_ddot[np.abs(t - ts) < 1.5 / sample_rate] = np.nan
    return {"t": t - starts[-1], "alpha": s[sel, 3] - s[sel, 4], "alpha_dot": alpha_dot, "alpha_ddot": alpha_ddot}


def trial_stability(bag: Path, out: Path) -> dict[str, Any]:
    """``walker-stability cycle`` and ``walker-stability measured`` on the bag, as the lab runs them (their
    outputs in ``out/cycle`` and ``out/measured``): the limit cycle seeded from the trial metadata and the
    data-driven measures of the recorded trial. Run as processes: the stability package reads trials through
    this package, so importing it here would make the two depend on each other."""
    result: dict[str, Any] = {}
    for study, extra in (("cycle", []), ("measured", ["--workers", "1", "--quiet"])):
        run = subprocess.run(
            [
                sys.executable,
                "-m",
                "walker_analysis.stability.cli",
                study,
                "--bag",
                str(bag),
                "--out",
                str(out / study),
                *extra,
            ],
            capture_output=True,
            text=True,
        )
        data_file = out / study / f"{study}.json"
        data = json.loads(data_file.read_text(encoding="utf-8")) if data_file.is_file() else {}
        last = (run.stderr.strip().splitlines() or [""])[-1]
        result[study] = {
            "exit_status": run.returncode,
            "data": data,
            "message": last,
            "figure": out / study / "cycle_multipliers.png" if study == "cycle" else None,
        }
    return result


def _metadata_rows(result: Any) -> list[tuple[str, str]]:
    meta = result.trial.metadata
    p = result.trial.params
    rows = [
        ("trial", result.name),
        ("bag", str(result.trial.path)),
        ("source", meta.source or "–"),
        ("parameter set", meta.params_name or "–"),
        ("duration", f"{result.trial.duration:.2f} s"),
        (
            "recorded",
            _dt.datetime.fromtimestamp(result.trial.start_ns / 1e9, _dt.timezone.utc).isoformat(timespec="seconds")
            if result.trial.start_ns
            else "–",
        ),
        ("b/l, r_g/l", f"{p.com_distance / p.leg_length:.4f}, {p.radius_of_gyration / p.leg_length:.4f}"),
        (
            "l, rho, delta, ramp",
            f"{p.leg_length:g} m, {p.foot_radius:g} m, {p.foot_offset:g} rad, {math.degrees(p.ramp_angle):.3f} deg",
        ),
        ("operator notes", meta.operator_notes or "–"),
    ]
    if meta.simulation:
        rows.append(("simulation", json.dumps(meta.simulation, default=str, indent=1)))
    simulated = (meta.source or "") == "simulation"
    rows += [("note", n) for n in result.notes]
    # a simulated trial's inclinometer is the model's, zeroed by construction: no calibration to warn about
    rows += [("warning", w) for w in result.trial.warnings if not (simulated and "calibrat" in w)]
    return rows


def _metadata_cell(value: str) -> str:
    """A metadata value, whole; a long one folded in a <details> element."""
    if len(value) <= 160 and "\n" not in value:
        return html.escape(value)
    first = value.splitlines()[0][:120]
    return f"<details><summary>{html.escape(first)} …</summary><pre>{html.escape(value)}</pre></details>"


def _summary_table(summary: Mapping[str, Any], gaits: Mapping[str, Mapping[str, Any]]) -> str:
    rows = []
    for m in MEASURES:
        row = [
            f"{LABELS[m]} [{UNITS[m]}]",
            _num(summary[m]),
            _num(summary[m + "_steps_std"]),
            _num(summary[m + "_trial_std"]),
        ]
        for name, _ in MODELS:
            g = gaits.get(name, {})
            row.append(_num(g.get(m, math.nan)) + (f" ± {_num(g.get(m + '_std', math.nan))}" if g else ""))
            row.append(_num(100 * (g[m] - summary[m]) / summary[m], 2) if g and summary[m] else "–")
        rows.append(row)
    head = ["measure", "mean", "Steps Stdv", "Trial Stdv"]
    for name, _ in MODELS:
        head += [f"{name} model", f"{name} error %"]
    return _table(head, rows, table_id="summary")


def _verdict(stable: bool | None, text: str) -> str:
    word = "stable" if stable else "unstable" if stable is not None else "no verdict"
    return f"<p class=verdict><b{'' if stable else ' class=bad'}>{word}</b>: {text}</p>"


def _stability_html(st: Mapping[str, Any]) -> str:
    """The stability section: one verdict line per study, then its numbers with units (no raw keys)."""
    parts = ["<h2>Stability</h2>"]
    cycle = st["cycle"]
    c = cycle["data"]
    if c.get("poincare_multipliers_re_im"):
        mu = [complex(re, im) for re, im in c["poincare_multipliers_re_im"]]
        largest = c.get("max_nontrivial_multiplier_abs")
        margin = f"; margin {1.0 - largest:.3f} to the unit circle" if largest is not None else ""
        parts.append("<h3>Limit cycle of the proposed model (<code>walker-stability cycle</code>)</h3>")
        parts.append(
            _verdict(
                bool(c.get("stable")),
                f"largest non-trivial Floquet multiplier |μ| = {_num(largest, 4)}{margin} (the walker "
                f"returns to its gait after a small disturbance when every |μ| < 1)",
            )
        )
        parts.append(
            f"<p>Newton shooting from the trial metadata: step period {c['step_period_s']:.5f} s, step "
            f"length {c.get('step_length_m', math.nan):.4f} m, hip velocity "
            f"{c.get('hip_velocity_m_s', math.nan):.4f} m/s. Multipliers of the heel-strike map (one is "
            f"the trivial 1 of the translation along the ramp, one the 0 of the flow).</p>"
        )
        rows = [[str(k + 1), _num(m.real, 5), _num(m.imag, 5), _num(abs(m), 5)] for k, m in enumerate(mu)]
        parts.append(_table(["multiplier", "Re μ", "Im μ", "|μ|"], rows, table_id="multipliers"))
        if cycle["figure"] is not None and Path(cycle["figure"]).is_file():
            parts.append(
                _figure(cycle["figure"], "cycle multipliers", "multipliers against the unit circle; Floquet exponents")
            )
    else:
        parts.append(_verdict(None, f"no limit cycle found: {html.escape(str(c.get('message') or cycle['message']))}"))
    results = list((st["measured"]["data"].get("results") or {}).values())
    parts.append("<h3>Data-driven stability of the recording (<code>walker-stability measured</code>, no model)</h3>")
    r = results[0] if results else {}
    if r.get("outcome", "ok") == "ok" and r.get("variability"):
        v, rm, ros = r["variability"], r.get("return_map") or {}, r.get("rosenstein") or {}
        m = rm.get("max_multiplier")
        if isinstance(m, (int, float)) and math.isfinite(m):
            parts.append(
                _verdict(
                    abs(m) < 1.0,
                    f"largest multiplier of the mid-swing return map |μ| = {abs(m):.3f}"
                    f" (margin {1.0 - abs(m):.3f}), estimated from {r.get('sections', 0)} "
                    "mid-swing states",
                )
            )
        n = v.get("n_steps", 0)
        rows = []
        for key, label, unit in (
            ("step_period", "step period", "s"),
            ("step_length", "step length", "m"),
            ("hip_velocity", "hip velocity", "m/s"),
        ):
            suffix = "m_s" if key == "hip_velocity" else unit
            rows.append(
                [
                    label,
                    unit,
                    _num(v.get(f"{key}_mean_{suffix}", math.nan), 5),
                    _num(v.get(f"{key}_std_{suffix}", math.nan), 5),
                    _num(100 * v.get(f"{key}_cv", math.nan), 3),
                ]
            )
        parts.append(
            f"<p>Step variability over all {n} steps of the recording (no run selection: the start "
            "transient included, so its std is larger than the Steps Stdv above, which is over the "
            "settled steps only).</p>"
        )
        parts.append(_table(["measure", "unit", "mean", "std over all steps", "CV %"], rows, table_id="measured"))
        if isinstance(ros.get("lyapunov_per_step"), (int, float)):
            parts.append(
                f"<p>Rosenstein's largest finite-time Lyapunov exponent of α: "
                f"{ros['lyapunov_per_step']:.4f} per step ({ros.get('lyapunov_per_s', math.nan):.4f} 1/s); "
                "positive means nearby states spread within a step, which a stable gait can show "
                "(local divergence), not a verdict on its own.</p>"
            )
    else:
        reason = r.get("error") or st["measured"]["message"] or "no result"
        parts.append(_verdict(None, html.escape(str(reason))))
    return "".join(parts)


def read_fit(path: Path | str) -> dict[str, Any]:
    """A walker-identify record: its ``identification.json``, or the folder holding it (ValueError if neither)."""
    p = Path(path)
    p = p / "identification.json" if p.is_dir() else p
    try:
        record = json.loads(p.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise ValueError(f"{path}: not a walker-identify record ({exc})") from None
    if not isinstance(record, dict) or record.get("format") != "walker_identification/1":
        raise ValueError(f"{path}: not a walker-identify record (format walker_identification/1)")
    record["_path"] = str(p)
    return record


def _ci(p: Mapping[str, Any]) -> str:
    lo, hi = p.get("ci95_profile") or p["ci95_jacobian"]  # (a record always has the Jacobian's)
    src = "profile" if p.get("ci95_profile") else "Jacobian"
    return f"[{_fmt_value(lo)}, {_fmt_value(hi)}] ({src})"


def _fmt_value(v: Any) -> str:
    if isinstance(v, (int, float)) and not isinstance(v, bool):
        return f"{float(v):.5g}"
    return html.escape(str(v))


def fit_section(record: Mapping[str, Any]) -> str:
    """The trial page's section on a walker-identify fit of the trial: estimates, intervals, verdicts, the
    residuals per channel, the fitted model's gait against the measured one and the fit figure."""
    body = [
        "<h2 id=identification>Model identification (walker-identify)</h2>",
        f"<p>{html.escape(str(record.get('segments')))} steps fitted by multiple shooting from "
        f"{html.escape(str(record.get('start_params')))}; {'converged' if record.get('converged') else 'NOT converged'} "
        f"({html.escape(str(record.get('message')))}); reduced chi-square {_fmt_value(record.get('reduced_chi2'))}.</p>",
    ]
    rows = [
        [
            html.escape(p["symbol"]),
            html.escape(p.get("unit", "")),
            _fmt_value(p["estimate"]),
            _fmt_value(p["start"]),
            _ci(p),
            f'<span class="{"" if p["verdict"] == "identified" else "bad"}">{html.escape(p["verdict"])}</span>',
            html.escape(p.get("reason", "")),
        ]
        for p in record.get("parameters", [])
    ]
    body.append(
        _table(
            ["parameter", "unit", "estimate", "start", "95 % interval", "verdict", "reason"],
            rows,
            left=2,
            table_id="fit_parameters",
        )
    )
    gait_rows = []
    for key, unit in (("step_period", "s"), ("step_length", "m"), ("hip_velocity", "m/s")):
        m = (record.get("measured_gait") or {}).get(key)
        f = (record.get("fitted_gait") or {}).get(key)
        rel = f"{100 * (f - m) / m:+.2f} %" if isinstance(f, (int, float)) and isinstance(m, (int, float)) else "–"
        gait_rows.append([html.escape(key), unit, _fmt_value(m), _fmt_value(f), rel])
    body.append(
        _table(["gait", "unit", "measured", "fitted model", "difference"], gait_rows, left=2, table_id="fit_gait")
    )
    ch_rows = [
        [
            html.escape(ch),
            html.escape(c["unit"]),
            _fmt_value(c["rms"]),
            _fmt_value(c["noise"]),
            _fmt_value(c["rms_normalised"]),
            _fmt_value(c["max_abs"]),
        ]
        for ch, c in record.get("channels", {}).items()
    ]
    body.append(
        _table(
            ["channel", "unit", "residual rms", "noise", "rms / noise", "max |residual|"],
            ch_rows,
            left=2,
            table_id="fit_channels",
        )
    )
    fig = Path(record.get("_path", "")).with_name("fit_kinematics.png")
    if fig.is_file():
        body.append(
            _figure(
                fig,
                "fit kinematics",
                "measured (encoders; rate and acceleration from the "
                "Savitzky-Golay smoother) against the fitted model, and the "
                "encoder residuals in counts",
            )
        )
    return "".join(body)


def _page(title: str, body: str) -> str:
    return (
        f"<!DOCTYPE html><html lang=en><head><meta charset=utf-8><title>{html.escape(title)}</title>"
        f"<style>{CSS}</style></head><body>{body}</body></html>\n"
    )


def _damage_html(damage: Sequence[str]) -> str:
    """The DAMAGED note of a trial page: every lost span of the bag (empty: the bag is whole)."""
    if not damage:
        return ""
    items = "".join(f"<li>{html.escape(line)}</li>" for line in damage)
    return (
        "<p class=verdict><b class=bad>DAMAGED</b>: the bag is damaged; the trial is processed without what "
        f"was lost ({len(damage)} span(s)):</p><ul id=damage>{items}</ul>"
    )


def trial_page(
    result: Any,
    data_dir: Path,
    fig55: Path,
    gaits: Mapping[str, Mapping[str, Any]],
    stability: Mapping[str, Any] | None,
    notes: Sequence[str],
    fit: Mapping[str, Any] | None = None,
) -> str:
    summary = trial_summary(result)
    steps = step_rows(result)
    body = [
        f"<h1>Trial {html.escape(result.name)}</h1><p class=note><a href=index.html>all trials</a></p>",
        _damage_html(result.trial.damage),
        "<h2>Metadata</h2>",
        _table(
            ["field", "value"],
            [(html.escape(k), _metadata_cell(v)) for k, v in _metadata_rows(result)],
            left=2,
            table_id="metadata",
        ),
        "<h2>Steps: mean ± Steps Stdv, Trial Stdv (5.4), and the models</h2>",
        f"<p>{summary['runs']} run(s), {summary['steps']} used step(s) (the settled steps of the selected runs). "
        f"Steps Stdv: the sample standard deviation over those used steps; Trial Stdv: over the runs' "
        f"averages. The models' ± is the standard deviation over their last 10 simulated steps.</p>",
        _summary_table(summary, gaits),
        "<h2>Figure 3.5: α and |a| with the heel strikes</h2>",
        _figure(
            data_dir / "fig3_5.png",
            "figure 3.5",
            "raw α and |a| over 3 s of the longest run; squares: the detected heel-strike peaks",
        ),
        "<h2>Selection</h2>",
        _figure(
            next(data_dir.glob("*/selection.png")),
            "selection figure",
            "green: runs and used steps; orange: dropped steps; grey: rejected sections",
        ),
        "<h2>Figure 5.5: α, α̇, α̈ against both models</h2>",
        _figure(
            fig55,
            "figure 5.5",
            "experiment (Fourier fit) against the proposed and the impact model, from a heel strike of leg 1",
        ),
    ]
    body += [f"<p class=note>{html.escape(n)}</p>" for n in notes]
    case = THESIS_CASES.get(result.trial.metadata.params_name or "")
    if case:
        body.append(
            f"<p class=note>A thesis case ({html.escape(case)}). The thesis publishes its measured and "
            "simulated gaits of these trials only as the plots of figure 5.4, with no numbers to put in a "
            "column: the proposed-model column above is the thesis's model at this trial's parameters, "
            "as reproduced here (docs/physics.md).</p>"
        )
    body.append(f"<h2>Step table ({len(steps)} steps)</h2>")
    body.append(
        _table(
            [
                "run",
                "step",
                "used",
                "heel strike [s]",
                "stance leg",
                "period [s]",
                "length [m]",
                "hip velocity [m/s]",
                "lead angle [rad]",
                "trail angle [rad]",
            ],
            [
                [
                    str(r["run"]),
                    str(r["step"]),
                    "yes" if r["used"] else "no",
                    _num(r["heel_strike_time_s"]),
                    str(r["stance_leg"]),
                    _num(r["step_period_s"]),
                    _num(r["step_length_m"]),
                    _num(r["hip_velocity_mps"]),
                    _num(r["lead_angle_rad"]),
                    _num(r["trail_angle_rad"]),
                ]
                for r in steps
            ],
            left=0,
            row_class=["" if r["used"] else "dropped" for r in steps],
            table_id="steps",
        )
    )
    if stability is not None:
        body.append(_stability_html(stability))
    if fit is not None:
        body.append(fit_section(fit))
    return _page(f"walker trial {result.name}", "".join(body))


def index_page(trials: Sequence[TrialReport]) -> str:
    rows = []
    for t in trials:
        link = f'<a href="{html.escape(t.page.name)}">{html.escape(t.name)}</a>' if t.page else html.escape(t.name)
        if t.damaged:
            link += f' <span class=bad title="{html.escape(t.damaged)}">DAMAGED</span>'
        if t.problem:
            rows.append(
                [link, html.escape(str(t.bag)), f'<span class=bad>{html.escape(t.problem)}</span>', "", "", "", ""]
            )
            continue
        s = t.summary
        rows.append(
            [link, html.escape(str(t.bag)), f"{s['b_over_l']:.4f}", str(s["steps"])]
            + [f"{_num(s[m])} ± {_num(s[m + '_steps_std'])}" for m in MEASURES]
        )
    body = (
        "<h1>Walker trials</h1>" + f"<p class=note>{len(trials)} trial(s), written "
        f"{_dt.datetime.now(_dt.timezone.utc).isoformat(timespec='seconds')}</p>"
        + _table(
            ["trial", "bag", "b/l", "used steps"] + [f"{LABELS[m]} [{UNITS[m]}] mean ± Steps Stdv" for m in MEASURES],
            rows,
            left=2,
            table_id="trials",
        )
    )
    return _page("walker trials", body)


def write_reports(
    bags: Sequence[Path | str],
    out: Path,
    selections: Mapping[str, TrialSelection] | None = None,
    *,
    stability: bool = False,
    impact_variant: str = "thesis",
    rule: SettlingRule | None = None,
    progress: Callable[[str], None] | None = None,
    fits: Sequence[Mapping[str, Any]] = (),
) -> ReportBatch:
    """``out/<trial>.html`` for each bag and ``out/index.html``; the figures and CSV behind them in
    ``out/data/<trial>/``. A trial that cannot be processed is listed in the index with the reason. ``fits``:
    walker-identify records (:func:`read_fit`); a trial whose bag or name is a record's gets its section."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    batch = ReportBatch(out / "index.html")
    used_names: set[str] = set()
    for bag in map(Path, bags):
        name = safe_name(bag.name)
        while name in used_names:
            name += "_"
        used_names.add(name)
        data_dir = out / "data" / name
        val = run_validation([bag], data_dir, selections, impact_variant=impact_variant, rule=rule, progress=progress)
        damaged = "; ".join(msg for _, msg in val.batch.damaged)
        if not val.batch.results:
            problem = "; ".join(msg for _, msg in val.batch.failures + val.batch.damaged) or "not usable"
            batch.trials.append(TrialReport(bag.name, bag, None, problem=problem, damaged=damaged))
            continue
        result = val.batch.results[0]
        gaits = val.gaits.get(result.name, {})
        if progress:
            progress(f"{result.name}: figure 5.5 against both models")
        ek = experiment_kinematics(result)
        models = {"proposed model": model_kinematics(result.trial.params, steps=int(ek["steps"]))}
        notes = []
        ik = impact_kinematics(result.trial.params, int(ek["steps"]), impact_variant)
        if ik is None:
            notes.append(
                "the impact model falls from (5.2) at these parameters: figure 5.5 shows the proposed model only"
            )
        else:
            models["impact model"] = ik
        fig55 = figure_5_5(ek, models, result.name, data_dir / "fig5_5_models.png")
        st = None
        if stability:
            if progress:
                progress(f"{result.name}: limit cycle and data-driven stability")
            st = trial_stability(bag, data_dir / "stability")
        fit = next(
            (
                f
                for f in fits
                if Path(str(f.get("bag", ""))).resolve() == bag.resolve() or f.get("trial") == result.name
            ),
            None,
        )
        page = out / f"{name}.html"
        page.write_text(trial_page(result, data_dir, fig55, gaits, st, notes, fit), encoding="utf-8")
        batch.trials.append(
            TrialReport(result.name, bag, page, trial_summary(result), dict(gaits), stability=st, damaged=damaged)
        )
    batch.index.write_text(index_page(batch.trials), encoding="utf-8")
    return batch
