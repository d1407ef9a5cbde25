"""``walker-bag``: inspect, convert and repair trial bags; record and play them.

    walker-bag info BAG [--json] [--no-verify]           topics, counts, rates, duration, trial metadata, damage
    walker-bag export BAG -o OUT [--format csv|npz|mat] [--topics T ...]
    walker-bag import LOG.csv|LOG.mat -o BAG [--map COLUMN=TARGET[:UNIT] ...] [--start-time S]
                      [--label L#4] [--params trial_L4] [--notes TEXT] [--storage mcap|sqlite3]
    walker-bag repair BAG [--dry-run] [-o NEW]           salvage around damage, rebuild the index / metadata.yaml
    walker-bag play BAG [--rate R] [--loop] [--start S] [--duration D] [--topics T ...] [--paused] [--no-clock]
    walker-bag record [-o BAG] [--storage ...] [--topics T ...] [--label ...] [--params ...] [--notes ...]

BAG is a bag directory or a single .mcap/.db3 file. ``play`` and ``record`` run the replay and recorder
nodes (``walker-replay``, ``walker-record``; ROS arguments may follow ``--ros-args``). Exit status:
0 ok, 1 a problem with the input (the message names the file and the problem), 2 usage error.
A progress bar appears on stderr (on a terminal, or with ``--progress``) once a task takes over 1 s.
"""

from __future__ import annotations

import argparse
import datetime as _dt
import json
import logging
import math
import sys
from pathlib import Path
from typing import Any

from walker_sim.longrun import run_cli, warn_renamed

# the bag readers (numpy, mcap, sqlite back-ends) are imported where they are used: --help stays cheap


def _fmt_time(ns: int) -> str:
    try:
        return _dt.datetime.fromtimestamp(ns * 1e-9, _dt.timezone.utc).strftime("%Y-%m-%d %H:%M:%S.%f")[:-3] + " UTC"
    except (OverflowError, OSError, ValueError):
        return f"{ns} ns"


def _size(paths: list[Path]) -> int:
    return sum(p.stat().st_size for p in paths if p.exists())


def _open(args: argparse.Namespace) -> Any:
    """open_bag with a progress bar for the scan of a damaged (unindexed) file."""
    from .bags.progress import Progress
    from .bags.reader import open_bag

    bar = Progress(
        "scanning", 1.0, enabled=getattr(args, "progress", None), force=bool(getattr(args, "progress", None))
    )
    try:
        return open_bag(args.bag, progress=lambda done, total: bar.update(done / max(total, 1)))
    finally:
        bar.close()


def _verify(bag: Any, args: argparse.Namespace) -> None:
    """Every chunk verified before anything is printed: the counts shown are those the readers deliver."""
    from .bags.progress import Progress

    with Progress("verifying", 1.0, enabled=args.progress, force=bool(args.progress)) as bar:
        bag.verify(lambda done, total: bar.update(done / max(total, 1)))


def cmd_info(args: argparse.Namespace) -> int:
    with _open(args) as bag:
        if not args.no_verify:
            _verify(bag, args)
        if args.json:
            print(json.dumps(bag.summary(), indent=2, sort_keys=True, default=str))
            return 0
        dur = bag.duration_ns * 1e-9
        print(f"bag:       {bag.path}")
        print(
            f"storage:   {bag.storage}, {len(bag.storage_files)} file(s), {_size(bag.storage_files) / 2**20:.2f} MiB"
            + ("  [DAMAGED: read up to the damage; run `walker-bag repair`]" if bag.damaged else "")
        )
        if bag.message_count:
            print(f"duration:  {dur:.3f} s   ({_fmt_time(bag.start_ns)} .. {_fmt_time(bag.end_ns)})")
        else:
            print("duration:  0 s (no messages)")
        print(
            f"messages:  {bag.message_count}"
            + ("   (--no-verify: as the summary claims)" if args.no_verify else "")
            + (
                ""
                if not bag.losses
                else f"   (lost: {bag.messages_lost if bag.messages_lost is not None else 'an unknown number'}"
                f" in {len(bag.losses)} damaged span(s), listed below)"
            )
        )
        meta = bag.trial_metadata()
        if meta is not None:
            print("trial:")
            rows = [
                ("label", meta.trial_label),
                ("source", meta.source),
                ("parameters", meta.params_name),
                (
                    "ramp angle",
                    f"{meta.ramp_angle:.6g} rad ({math.degrees(meta.ramp_angle):.4g} deg)"
                    if meta.ramp_angle is not None
                    else "",
                ),
                ("notes", meta.operator_notes),
                ("calibration", json.dumps(meta.calibration) if meta.calibration else ""),
                ("imported from", meta.imported_from),
            ]
            if meta.simulation:
                sim = meta.simulation
                rows.append(("model", str(sim.get("model", ""))))
                if sim.get("initial_state") is not None:
                    rows.append(("initial state", "[" + ", ".join(f"{v:.6g}" for v in sim["initial_state"]) + "]"))
                rest = {k: v for k, v in sim.items() if k not in ("model", "initial_state", "params")}
                if rest:
                    rows.append(("simulation", json.dumps(rest, sort_keys=True)))
            sw = meta.software
            if sw:
                rows.append(("software", ", ".join(f"{k} {v}" for k, v in sw.items() if v)))
            for k, v in rows:
                if v:
                    print(f"  {k + ':':15s}{v}")
        else:
            print("trial:     (no trial metadata)")
        from .bags.progress import Progress

        with Progress("reading timestamps", bag.message_count, enabled=args.progress, force=bool(args.progress)) as bar:
            spans = bag.topic_spans(bar.update)
        print("topics:    (rate: messages per second between the topic's first and last message)")
        width = max((len(t) for t in bag.topics), default=10)
        twidth = max((len(t.msgtype) for t in bag.topics.values()), default=10)
        for t in sorted(bag.topics.values(), key=lambda x: x.name):
            first, last, n = spans.get(t.name, (0, 0, t.count))
            rate = f"{(n - 1) / ((last - first) * 1e-9):10.1f} Hz" if n > 2 and last > first else " " * 13
            print(f"  {t.name:{width}s}  {t.msgtype:{twidth}s}  {t.count:9d} msgs {rate}")
        record = bag.repair_record()
        if record:
            from .bags.lost_spans import span_text

            n = record.get("messages_lost")
            print(
                f"warning: repaired from a damaged bag: {'an unknown number of' if n is None else n} messages "
                f"lost in {len(record.get('spans', []))} span(s):"
            )
            for span in record.get("spans", []):
                print(f"  {span_text(span)}")
        lost, missing = bag.recording_losses()
        if lost:
            print(
                f"warning: lost while recording: {sum(lost.values())} messages ("
                + ", ".join(f"{t} {n}" for t, n in sorted(lost.items()))
                + ")"
            )
        for t, span in sorted(missing.items()):
            print(
                f"warning: {t}: the trial's first {(span['to_ns'] - span['from_ns']) * 1e-9:.3f} s "
                f"({span['count']} samples, {_fmt_time(span['from_ns'])} .. {_fmt_time(span['to_ns'])}) are missing: "
                f"{span.get('cause', 'not recorded')}"
            )
        for w in bag.warnings:
            print(f"warning: {w}")
        if bag.unknown_types:
            print(f"warning: no message definition for {', '.join(bag.unknown_types)}: not decodable")
    return 0


def cmd_export(args: argparse.Namespace) -> int:
    from .bags.convert import export_bag

    with _open(args) as bag:
        files = export_bag(bag, args.output, args.format, args.topics or None, progress=args.progress)
        if bag.losses:  # each damaged span was logged when it was met; the total once more at the end
            n = bag.messages_lost
            print(
                f"walker-bag export: warning: {bag.path} is damaged: {'an unknown number of' if n is None else n} "
                f"messages in {len(bag.losses)} span(s) were skipped, everything else exported",
                file=sys.stderr,
            )
    for f in files:
        print(f)
    return 0


def cmd_import(args: argparse.Namespace) -> int:
    from .bags.convert import import_legacy

    mapping = {}
    for item in args.map or []:
        column, sep, target = item.rpartition("=")
        if not sep or not column:
            raise SystemExit(f"walker-bag import: --map expects COLUMN=TARGET[:UNIT], got {item!r}")
        mapping[column] = target
    start = args.start_time
    try:
        float(start)
        start_s: Any = start  # kept as text: exact nanoseconds
    except ValueError:
        try:
            when = _dt.datetime.fromisoformat(start)
        except ValueError:
            raise ValueError(f"--start-time: not epoch seconds or an ISO time: {start!r}") from None
        if when.tzinfo is None:
            when = when.replace(tzinfo=_dt.timezone.utc)
        start_s = repr(when.timestamp())
    result = import_legacy(
        args.log,
        args.output,
        column_map=mapping,
        start_time=start_s,
        storage=args.storage,
        trial_label=args.label,
        params=args.params,
        operator_notes=args.notes,
        progress=args.progress,
    )
    print(f"{result['out']}: {result['rows']} rows -> " + ", ".join(f"{t} {n}" for t, n in result["topics"].items()))
    print("columns: " + ", ".join(f"{k}={v}" for k, v in result["columns"].items()))
    if result["ignored_columns"]:
        print("ignored columns: " + ", ".join(result["ignored_columns"]))
    return 0


def cmd_repair(args: argparse.Namespace) -> int:
    from .bags.progress import Progress
    from .bags.repair import repair_bag

    bar = Progress("scan", 1.0, enabled=args.progress, force=bool(args.progress))
    report = repair_bag(
        args.bag, progress=lambda pos, size: bar.update(pos / max(size, 1)), dry_run=args.dry_run, output=args.output
    )
    bar.close()
    print(("(dry run) " if args.dry_run else "") + str(report))
    return 0


def cmd_play(args: argparse.Namespace, ros_args: list[str]) -> int:
    from .nodes.replay_node import main as replay_main

    p = [
        "-p",
        f"bag:={args.bag}",
        "-p",
        f"rate_factor:={float(args.rate)}",
        "-p",
        f"loop:={str(args.loop).lower()}",
        "-p",
        f"start_offset:={float(args.start)}",
        "-p",
        f"duration:={float(args.duration)}",
        "-p",
        f"paused:={str(args.paused).lower()}",
        "-p",
        f"clock:={str(not args.no_clock).lower()}",
    ]
    if args.topics:
        p += ["-p", "topics:=[" + ",".join(args.topics) + "]"]
    return replay_main(["walker-replay", "--ros-args", *p, *ros_args])


def cmd_record(args: argparse.Namespace, ros_args: list[str]) -> int:
    from walker_daq.nodes.recorder_node import main as record_main

    p = ["-p", f"storage:={args.storage}"]
    if args.output:
        p += ["-p", f"output:={args.output}"]
    if args.topics:
        p += ["-p", "topics:=[" + ",".join(args.topics) + "]"]
    for name, value in (("trial_label", args.label), ("params", args.params), ("operator_notes", args.notes)):
        if value:
            p += ["-p", f"{name}:={json.dumps(value)}"]
    if args.duration:
        p += ["-p", f"duration:={float(args.duration)}"]
    return record_main(["walker-record", "--ros-args", *p, *ros_args])


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="walker-bag", description="Inspect, convert, repair, record and play trial bags.")
    ap.add_argument("-q", "--quiet", action="store_true", help="no progress and no warnings on stderr")
    sub = ap.add_subparsers(dest="command", required=True)

    def progress_opts(p: argparse.ArgumentParser) -> None:
        g = p.add_mutually_exclusive_group()
        g.add_argument(
            "--progress", action="store_true", default=None, help="show progress even when not on a terminal"
        )
        g.add_argument("--no-progress", dest="progress", action="store_false", help=argparse.SUPPRESS)  # -q

    p = sub.add_parser("info", help="topics, counts, rates, duration, trial metadata")
    p.add_argument("bag")
    p.add_argument("--json", action="store_true", help="machine-readable output")
    p.add_argument(
        "--no-verify",
        action="store_true",
        help="do not read every chunk first (fast on long bags; the counts are then the summary's, "
        "damage inside chunks is not found)",
    )
    progress_opts(p)
    p = sub.add_parser("export", help="topics to CSV, .npz or MATLAB .mat")
    p.add_argument("bag")
    p.add_argument("-o", "--out", dest="output", help="CSV: a directory; npz/mat: a file (required)")
    p.add_argument("--output", dest="output", help=argparse.SUPPRESS)
    p.add_argument("-f", "--format", choices=["csv", "npz", "mat"], default="csv")
    p.add_argument("-t", "--topics", nargs="+", help="topics to export (default: all)")
    progress_opts(p)
    p = sub.add_parser("import", help="a legacy trial log (CSV or .mat with named columns) to a bag")
    p.add_argument("log")
    p.add_argument("-o", "--out", dest="output", help="bag directory to create (required)")
    p.add_argument("--output", dest="output", help=argparse.SUPPRESS)
    p.add_argument(
        "--map",
        action="append",
        metavar="COLUMN=TARGET[:UNIT]",
        help="map a column (targets: time, encoder1, encoder2, accel_x/y/z, inclination; "
        "units: deg, rad, g, s, ms, us, ns)",
    )
    p.add_argument(
        "--start-time", default="0", help="epoch seconds or ISO time (UTC unless it has an offset) of t = 0 (default 0)"
    )
    p.add_argument("--storage", choices=["mcap", "sqlite3"], default="mcap")
    p.add_argument("--label", default="", help="trial label, e.g. L#4")
    p.add_argument("--params", default="", help="walker parameter set, e.g. trial_L4")
    p.add_argument("--notes", default="", help="operator notes")
    progress_opts(p)
    p = sub.add_parser("repair", help="rebuild the index and metadata.yaml of a bag that was not closed")
    p.add_argument("bag")
    p.add_argument("--dry-run", action="store_true", help="only say what would be done")
    p.add_argument(
        "-o",
        "--out",
        dest="output",
        default=None,
        help="repair a copy at this new path (BAG is left as it is; else a rewritten file is kept as FILE.damaged)",
    )
    p.add_argument("--output", dest="output", help=argparse.SUPPRESS)
    progress_opts(p)
    p = sub.add_parser("play", help="replay a bag (walker-replay)")
    p.add_argument("bag")
    p.add_argument("-r", "--rate", type=float, default=1.0, help="rate factor (0 = as fast as possible)")
    p.add_argument("-l", "--loop", action="store_true")
    p.add_argument("--start", type=float, default=0.0, help="start offset, s")
    p.add_argument("--duration", type=float, default=0.0, help="s of bag time to play (0 = all)")
    p.add_argument("-t", "--topics", nargs="+")
    p.add_argument(
        "--paused",
        action="store_true",
        help="start paused (resume: ros2 service call /walker_replay/resume std_srvs/srv/Trigger)",
    )
    p.add_argument("--no-clock", action="store_true", help="do not publish /clock")
    p = sub.add_parser("record", help="record a trial (walker-record)")
    p.add_argument("-o", "--out", dest="output", default="", help="bag directory (default walker_trial_<time>)")
    p.add_argument("--output", dest="output", help=argparse.SUPPRESS)
    p.add_argument("-s", "--storage", choices=["mcap", "sqlite3"], default="mcap")
    p.add_argument("-t", "--topics", nargs="+")
    p.add_argument("--label", default="")
    p.add_argument("--params", default="")
    p.add_argument("--notes", default="")
    p.add_argument("--duration", type=float, default=0.0, help="stop after this many wall seconds")
    return ap


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    ros_args: list[str] = []
    if "--ros-args" in argv:
        i = argv.index("--ros-args")
        argv, ros_args = argv[:i], argv[i + 1 :]
    parser = build_parser()
    args = parser.parse_args(argv)
    warn_renamed("walker-bag", argv, {"--output": "-o/--out", "--no-progress": "-q/--quiet"})
    if args.command in ("export", "import") and not args.output:
        parser.error(f"{args.command}: the following arguments are required: -o/--out")
    if args.quiet and getattr(args, "progress", None) is None:
        args.progress = False
    logging.basicConfig(
        level=logging.ERROR if args.quiet else logging.WARNING, format="walker-bag: warning: %(message)s"
    )
    # Ctrl-C: one line and exit 130, no traceback (walker_sim.longrun, as every long command)
    return run_cli(f"walker-bag {args.command}", lambda interrupt: _run(args, ros_args), polls=False)


def _run(args: argparse.Namespace, ros_args: list[str]) -> int:
    from walker_sim.errors import WalkerError

    try:
        if args.command == "play":
            return cmd_play(args, ros_args)
        if args.command == "record":
            return cmd_record(args, ros_args)
        return {"info": cmd_info, "export": cmd_export, "import": cmd_import, "repair": cmd_repair}[args.command](args)
    except WalkerError as exc:
        print(f"walker-bag {args.command}: error: {exc}", file=sys.stderr)
        return 1
    except (ValueError, OSError) as exc:
        print(f"walker-bag {args.command}: error: {exc}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
