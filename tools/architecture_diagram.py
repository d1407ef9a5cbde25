#!/usr/bin/env python3
"""Draw docs/img/architecture.png: the layers of .importlinter and the imports between the parts.

The parts are the subpackages (and the top-level modules) of walker_ros, walker_sim, walker_daq and walker_analysis;
each part is drawn in the row of its layer (read from the ``layers`` contract of ``.importlinter``, so the
picture cannot drift from what CI checks), and an arrow A -> B means "some module of A imports some module of
B" (from the grimp import graph that import-linter checks), with the number of such module-to-module imports.

    python tools/architecture_diagram.py [--out docs/img/architecture.png] [--print]

``--print`` also prints the part-level edges. Needs grimp (installed with import-linter) and matplotlib.
"""

from __future__ import annotations

import argparse
import configparser
import sys
from collections import Counter, defaultdict
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
ROOT_PACKAGES = ("walker_ros", "walker_sim", "walker_daq", "walker_analysis")
LAYER_NAMES = ("nodes and CLIs (ROS only here)", "analysis", "acquisition and data", "physics (ROS-free)")
LAYER_COLOURS = ("#f4c7a1", "#c9e4c5", "#bcd7f0", "#e3d3f2")


def contract_layers(config: Path = ROOT / ".importlinter") -> list[list[str]]:
    """The module lists of the layers contract, top layer first."""
    cp = configparser.ConfigParser()
    cp.read(config)
    text = cp["importlinter:contract:layers"]["layers"]
    return [
        [m.strip().strip("()") for m in line.replace("|", ":").split(":") if m.strip()]
        for line in text.strip().splitlines()
        if line.strip()
    ]


def part_of(module: str) -> str:
    """walker_sim.simulation -> walker_sim (physics modules); walker_daq.bags.reader -> walker_daq.bags;
    the stability/postprocess CLIs -> '<package> CLIs'."""
    parts = module.split(".")
    if parts[0] == "walker_sim" and (len(parts) == 1 or parts[1] not in ("nodes", "cli")):
        return "walker_sim"
    if parts[0] == "walker_ros":
        return "walker_ros.contract" if parts[1:2] == ["contract"] else "walker_ros (node runtime)"
    if len(parts) >= 3 and parts[1] in ("stability", "postprocess") and parts[2] == "cli":
        return f"{parts[0]}.{parts[1]} CLIs"
    if parts[0] == "walker_daq" and len(parts) >= 2 and parts[1].endswith("_cli"):
        return "walker_daq CLIs"
    return ".".join(parts[:2])


def part_graph() -> tuple[dict[str, int], Counter]:
    """(part -> layer index, Counter of (importer part, imported part) -> module imports)."""
    import grimp

    sys.path.insert(0, str(ROOT))
    graph = grimp.build_graph(*ROOT_PACKAGES, cache_dir=None)
    layer_of_module = {}
    for i, members in enumerate(contract_layers()):
        for m in members:
            layer_of_module[m] = i

    def layer(module: str) -> int | None:
        while module:
            if module in layer_of_module:
                return layer_of_module[module]
            module = module.rpartition(".")[0]
        return None

    parts: dict[str, int] = {}
    edges: Counter = Counter()
    for m in sorted(graph.modules):
        if not m.startswith(ROOT_PACKAGES):
            continue
        li = layer(m)
        if li is None:
            continue  # package __init__ modules (they import nothing)
        parts.setdefault(part_of(m), li)
        for imported in graph.find_modules_directly_imported_by(m):
            if imported.startswith(ROOT_PACKAGES) and layer(imported) is not None:
                a, b = part_of(m), part_of(imported)
                if a != b:
                    edges[(a, b)] += 1
    return parts, edges


def draw(parts: dict[str, int], edges: Counter, out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import FancyArrowPatch, FancyBboxPatch

    rows: dict[int, list[str]] = defaultdict(list)
    for p, li in sorted(parts.items(), key=lambda kv: (kv[1], kv[0])):
        rows[li].append(p)
    n_layers = len(LAYER_NAMES)
    width = max(len(v) for v in rows.values())
    fig, ax = plt.subplots(figsize=(2.3 * width + 2.5, 2.0 * n_layers + 0.6))
    box_w, box_h = 1.9, 0.62
    pos: dict[str, tuple[float, float]] = {}
    for li in range(n_layers):
        y = (n_layers - 1 - li) * 2.0
        ax.add_patch(
            FancyBboxPatch(
                (-0.2, y - 0.75),
                2.3 * width + 0.1,
                1.5,
                boxstyle="round,pad=0.02",
                facecolor=LAYER_COLOURS[li],
                edgecolor="none",
                alpha=0.45,
                zorder=0,
            )
        )
        ax.text(
            -0.35, y, f"{n_layers - li}. {LAYER_NAMES[li]}", ha="right", va="center", fontsize=10, fontweight="bold"
        )
        names = rows.get(li, [])
        x0 = (width - len(names)) * 2.3 / 2
        for k, p in enumerate(names):
            x = x0 + k * 2.3 + box_w / 2
            pos[p] = (x, y)
            ax.add_patch(
                FancyBboxPatch(
                    (x - box_w / 2, y - box_h / 2),
                    box_w,
                    box_h,
                    boxstyle="round,pad=0.03",
                    facecolor="white",
                    edgecolor="#444444",
                    zorder=3,
                )
            )
            label = "walker_sim\n(physics modules)" if p == "walker_sim" else p
            ax.text(
                x,
                y,
                label.replace(".", ".\n", 1) if len(label) > 18 else label,
                ha="center",
                va="center",
                fontsize=7.5,
                zorder=4,
            )
    for (a, b), n in sorted(edges.items()):
        (xa, ya), (xb, yb) = pos[a], pos[b]
        upward = parts[b] < parts[a]  # imports a higher layer: what the contract forbids
        cyclic = (b, a) in edges  # a cycle between two parts
        rad = 0.0 if parts[a] != parts[b] else 0.35
        ax.add_patch(
            FancyArrowPatch(
                (xa, ya - (box_h / 2 if ya > yb else -box_h / 2 if ya < yb else 0)),
                (xb, yb + (box_h / 2 if ya > yb else -box_h / 2 if ya < yb else 0)),
                arrowstyle="-|>",
                mutation_scale=9,
                connectionstyle=f"arc3,rad={rad}",
                color="#cc0000" if upward else "#e07b00" if cyclic else "#555555",
                alpha=0.9 if upward or cyclic else 0.35,
                linewidth=0.6 + 0.25 * min(n, 8),
                zorder=2,
            )
        )
    ax.set_xlim(-4.4, 2.3 * width + 0.2)
    ax.set_ylim(-1.0, 2.0 * (n_layers - 1) + 1.0)
    ax.axis("off")
    ax.set_title(
        "walker testbed: layers (rows, as in .importlinter) and imports between packages\n"
        "(arrow: importer -> imported, width ~ number of module imports; red: upward, forbidden; "
        "orange: a cycle between two packages)",
        fontsize=10,
    )
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110, bbox_inches="tight")
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default=str(ROOT / "docs" / "img" / "architecture.png"))
    ap.add_argument("--print", action="store_true", help="print the part-level imports")
    args = ap.parse_args(argv)
    parts, edges = part_graph()
    if args.print:
        for (a, b), n in sorted(edges.items()):
            print(f"{a} -> {b} ({n})")
    draw(parts, edges, Path(args.out))
    print(f"{args.out}: {len(parts)} parts, {len(edges)} part-level imports", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
