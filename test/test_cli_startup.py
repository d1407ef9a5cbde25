"""The command lines start without the physics core: ``--help`` imports neither numba nor matplotlib.

Each check runs in a fresh interpreter (the test process has long imported both), builds the console script's
parser and prints its help, then reports which heavy modules got imported.
"""

from __future__ import annotations

import subprocess
import sys

import pytest

#: console script -> (module with build_parser(), argv whose help is printed)
CASES = {
    "walker": ("walker_sim.cli", ["--help"]),
    "walker simulate": ("walker_sim.cli", ["simulate", "--help"]),
    "walker-stability": ("walker_analysis.stability.cli", ["--help"]),
    "walker-stability cycle": ("walker_analysis.stability.cli", ["cycle", "--help"]),
    "walker-stability sweep": ("walker_analysis.stability.cli", ["sweep", "--help"]),
    "walker-postprocess": ("walker_analysis.postprocess.cli", ["--help"]),
    "walker-postprocess validate": ("walker_analysis.postprocess.cli", ["validate", "--help"]),
    "walker-bag": ("walker_daq.bag_cli", ["--help"]),
}
HEAVY = ("numba", "matplotlib")

_PROBE = """
import contextlib, io, json, sys
from {module} import build_parser
out = io.StringIO()
with contextlib.redirect_stdout(out):
    try:
        build_parser().parse_args({argv!r})
    except SystemExit:
        pass
print(json.dumps({{"help": out.getvalue(), "heavy": [m for m in {heavy!r} if m in sys.modules]}}))
"""


def _probe(module: str, argv: list[str]) -> dict:
    import json

    code = _PROBE.format(module=module, argv=argv, heavy=HEAVY)
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout.strip().splitlines()[-1])


@pytest.mark.parametrize("name", list(CASES))
def test_help_imports_neither_numba_nor_matplotlib(name: str) -> None:
    module, argv = CASES[name]
    result = _probe(module, argv)
    assert result["help"].startswith("usage:"), result["help"][:200]
    assert result["heavy"] == [], f"{name} --help imported {result['heavy']}"


def test_help_still_lists_the_physics_choices() -> None:
    # the choices now come from walker_sim.names; they must be the ones the physics core accepts
    from walker_sim import impact_model, simulation
    from walker_sim.names import IMPACT_VARIANTS, MODELS

    assert simulation.MODELS == MODELS and impact_model.IMPACT_VARIANTS == IMPACT_VARIANTS
    text = _probe("walker_sim.cli", ["simulate", "--help"])["help"]
    assert all(m in text for m in MODELS) and all(v in text for v in IMPACT_VARIANTS)
