"""bench/summary.py: it reads each bench's last key=value line and prints one table."""

from __future__ import annotations

import importlib.util
import os
import sys
from pathlib import Path

import pytest

_PATH = Path(__file__).resolve().parents[1] / "bench" / "summary.py"


@pytest.fixture(scope="module")
def summary():
    spec = importlib.util.spec_from_file_location("bench_summary", _PATH)
    module = importlib.util.module_from_spec(spec)
    sys.modules["bench_summary"] = module  # dataclasses look their module up there
    spec.loader.exec_module(module)
    return module


def test_last_key_value_line_is_read(summary):
    out = "(a) something x=1\nresult: 3 s\nrtf_reference=3.10 rtf_fast=641.2 speedup=206.8\n\n"
    assert summary.last_values(out) == {"rtf_reference": "3.10", "rtf_fast": "641.2", "speedup": "206.8"}
    assert summary.last_values("no figures here\n") == {}
    assert summary.last_values("a=nan b=-1e-3\n") == {"a": "nan", "b": "-1e-3"}


def test_every_row_has_a_bench_and_a_goal(summary):
    names = {b.name for b in summary.BENCHES}
    assert {r.bench for r in summary.ROWS} <= names
    assert all(r.goal for r in summary.ROWS)
    # a bench whose line lacks a figure shows a dash, not an exception
    assert all(r.figure({}) == "—" for r in summary.ROWS)
    for script in {b.script for b in summary.BENCHES} - {"bench_cli.py"}:
        assert (_PATH.parent / script).exists(), script


def test_unknown_bench_name_is_refused(summary, monkeypatch, capsys):
    monkeypatch.setattr("sys.argv", ["summary.py", "--only", "nosuch"])
    assert summary.main() == 2
    assert "nosuch" in capsys.readouterr().err


def test_the_machine_line_names_the_cpu_and_the_compile_target(summary):
    # basin figures at the edge depend on the CPU (docs/stability_basins.md, "Known limits"): each bench prints it
    line = summary.describe()
    assert line.startswith("machine: ") and f"{os.cpu_count()} cores" in line
    assert "numba target " in line and "numpy SIMD " in line
