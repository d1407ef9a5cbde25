"""Ctrl-C on a long stability study leaves a checkpoint in --out and prints the exact command that continues it;
the continued study ends with the numbers of one that was never stopped."""

import json
import shlex
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from walker_analysis.stability.basin import EdgeSettings, find_edge
from walker_analysis.stability.basin.journal import JournaledOracle, JournalMismatch
from walker_analysis.testing.basin_shapes import InsideCurve
from walker_analysis.testing.basin_shapes import test_curve as thesis_curve

STUDY = [sys.executable, "-m", "walker_analysis.stability.cli"]


def _interrupt(cmd, ready, delay):
    """Run ``cmd``, wait for a stderr line starting with ``ready``, SIGINT it ``delay`` s later."""
    proc = subprocess.Popen(cmd, stderr=subprocess.PIPE, text=True)
    lines = []
    try:
        for line in proc.stderr:
            lines.append(line)
            if line.startswith(ready):
                break
        time.sleep(delay)
        proc.send_signal(signal.SIGINT)
        lines.append(proc.stderr.read())
        proc.wait(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    return proc.returncode, "".join(lines)


@pytest.mark.slow
def test_an_interrupted_lyapunov_run_resumes_to_the_same_exponents(tmp_path):
    args = ["lyapunov", "--params", "table5_1", "--duration", "150", "--settle-steps", "5"]
    rc, err = _interrupt([*STUDY, *args, "--out", str(tmp_path / "a")], "integrating", 2.0)
    assert rc == 130 and "Traceback" not in err, err
    assert (tmp_path / "a" / "lyapunov_checkpoint.npz").is_file()
    resume = err.strip().splitlines()[-1].strip()
    assert resume == shlex.join(["walker-stability", *args, "--out", str(tmp_path / "a"), "--resume"])
    done = subprocess.run([*STUDY, *shlex.split(resume)[1:]], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    whole = subprocess.run([*STUDY, *args, "--out", str(tmp_path / "b")], capture_output=True, text=True, timeout=300)
    assert whole.returncode == 0, whole.stderr
    a = json.loads((tmp_path / "a" / "lyapunov.json").read_text())
    b = json.loads((tmp_path / "b" / "lyapunov.json").read_text())
    assert a["status"] == b["status"] == "done"
    assert a["exponents_per_s"] == b["exponents_per_s"] and a["tail_mean_per_s"] == b["tail_mean_per_s"]


@pytest.mark.slow
def test_an_interrupted_basin_resumes_to_the_same_edge(tmp_path):
    """The verdicts journal: the resumed trace replays them and goes on to the very edge of an unbroken one."""
    args = ["basin", "--params", "table5_5", "--com", "0.1422", "--poi", "1", "--resolution", "1e-1"]
    out = tmp_path / "a"
    proc = subprocess.Popen(
        [*STUDY, *args, "--out", str(out)], stderr=subprocess.PIPE, stdout=subprocess.PIPE, text=True
    )
    journal = out / "basin_journal.jsonl"
    try:
        deadline = time.monotonic() + 240
        while not (journal.is_file() and len(journal.read_text().splitlines()) > 30):
            assert proc.poll() is None and time.monotonic() < deadline
            time.sleep(0.05)
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130 and "Traceback" not in err, err
    resume = err.strip().splitlines()[-1].strip()
    assert resume == shlex.join(["walker-stability", *args, "--out", str(out), "--resume"])
    done = subprocess.run([*STUDY, *shlex.split(resume)[1:]], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert not journal.exists()  # the result is in basin.json now
    whole = subprocess.run([*STUDY, *args, "--out", str(tmp_path / "b")], capture_output=True, text=True, timeout=300)
    assert whole.returncode == 0, whole.stderr
    (a,) = json.loads((out / "basin.json").read_text())["results"].values()
    (b,) = json.loads((tmp_path / "b" / "basin.json").read_text())["results"].values()
    assert a["outcome"] == b["outcome"] == "ok"
    assert a["edge"] == b["edge"] and a["evaluations"] == b["evaluations"] and a["outcomes"] == b["outcomes"]


class _Counted:
    """InsideCurve with an outcome counter, like the walker's SectionOracle."""

    def __init__(self, limit=None):
        from collections import Counter

        self.inside, self.outcomes, self.calls, self.limit = InsideCurve(thesis_curve()), Counter(), 0, limit

    def __call__(self, point):
        self.calls += 1
        if self.limit is not None and self.calls > self.limit:
            raise KeyboardInterrupt
        stable = self.inside(point)
        self.outcomes["stable" if stable else "fell"] += 1
        return stable


def test_the_journal_replays_a_trace_to_the_same_edge_and_refuses_another(tmp_path):
    settings = EdgeSettings(resolution=3e-2)
    unbroken = _Counted()
    whole = find_edge(unbroken, (0.0, 0.0), settings)
    path, payload = tmp_path / "j.jsonl", {"shape": "thesis curve (4.20)"}
    first = _Counted(limit=150)
    with pytest.raises(KeyboardInterrupt):  # Ctrl-C in the 151st evaluation
        find_edge(JournaledOracle(first, path, payload), (0.0, 0.0), settings)
    again = _Counted()
    journaled = JournaledOracle(again, path, payload)
    assert journaled.recorded == 150
    resumed = find_edge(journaled, (0.0, 0.0), settings)
    journaled.close()
    assert journaled.replayed == 150 and again.calls == whole.evaluations - 150
    assert np.array_equal(resumed.edge, whole.edge) and resumed.evaluations == whole.evaluations
    assert again.outcomes == unbroken.outcomes  # replayed verdicts count their outcome
    with pytest.raises(JournalMismatch, match="another basin"):
        JournaledOracle(_Counted(), path, {"shape": "another"})
