#!/usr/bin/env python3
"""Write docs/node_parameters.md from the nodes' parameter tables (``--check``: exit 1 when it is not current).

python tools/node_parameters_doc.py            # rewrite the file
python tools/node_parameters_doc.py --check    # what test/test_param_tables.py checks
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from walker_analysis.nodes import analysis_params, foxglove_params, monitor_params  # noqa: E402
from walker_daq.nodes import daq_params, recorder_params, replay_params  # noqa: E402
from walker_ros.param_table import markdown_document  # noqa: E402
from walker_sim.nodes import sim_params  # noqa: E402

SPECS = [
    m.SPEC
    for m in (sim_params, daq_params, analysis_params, monitor_params, recorder_params, replay_params, foxglove_params)
]
DOC = ROOT / "docs" / "node_parameters.md"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="exit 1 when the file differs from the tables")
    args = parser.parse_args(argv)
    text = markdown_document(SPECS)
    if args.check:
        current = DOC.read_text(encoding="utf-8") if DOC.exists() else ""
        if current != text:
            print(f"{DOC.relative_to(ROOT)} is not current: run python tools/node_parameters_doc.py")
            return 1
        return 0
    DOC.write_text(text, encoding="utf-8")
    print(f"wrote {DOC.relative_to(ROOT)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
