"""``walker-stability``: the stability studies as one command with a subcommand per study.

One module per study here (``cli/<study>.py``) registers its subcommand with ``register(subparsers)`` and sets
``func`` (called with the parsed arguments, returning the exit code); the science is in the study's subpackage
(``walker_analysis.stability.<study>``). ``cli/common.py``: what the study commands share.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from walker_sim.errors import WalkerError
from walker_sim.longrun import run_cli, warn_renamed

#: The study subcommand modules, in the order ``--help`` lists them.
SUBCOMMAND_MODULES = ("cycle", "continuation", "lyapunov", "basin", "momentum", "measured")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="walker-stability",
        description="Stability studies of the passive walker (thesis ch. 4, 5.5-5.6) from a trial bag "
        "or a parameter file + initial condition.",
    )
    sub = parser.add_subparsers(dest="study", required=True, metavar="STUDY")
    for name in SUBCOMMAND_MODULES:
        importlib.import_module(f"{__package__}.{name}").register(sub)
    for study in sub.choices.values():  # one quiet option for every study (kept where a study declares it)
        try:
            study.add_argument(
                "-q", "--quiet", dest="no_progress", action="store_true", help="no progress lines on stderr"
            )
        except argparse.ArgumentError:
            pass
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    prog = f"walker-stability {args.study}"
    warn_renamed(
        prog, sys.argv[1:] if argv is None else argv, {"--state": "--initial-state", "--no-progress": "-q/--quiet"}
    )

    def run(interrupt: object) -> int:
        # a study that cannot run on its input: one line and exit 2 (every package's errors share the base WalkerError)
        try:
            return int(args.func(args) or 0)
        except WalkerError as exc:
            print(f"{prog}: {exc}", file=sys.stderr)
            return 2

    # Ctrl-C: one line and exit 130, no traceback (the long studies resume with --resume)
    return run_cli(prog, run, polls=False)


if __name__ == "__main__":
    sys.exit(main())
