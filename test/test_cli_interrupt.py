"""Long commands are bounded, show progress on stderr and end cleanly on Ctrl-C (exit 130,
the results so far, no traceback) -- one helper, walker_sim.longrun, for every long CLI."""

import signal
import subprocess
import sys
import time

import pytest

from walker_sim.longrun import INTERRUPTED, run_cli

pytestmark = pytest.mark.slow  # a numerical study or CLI runs of several seconds each


def test_simulate_duration_is_bounded_like_the_node():
    """`walker simulate --duration 1e9` ran for ever; the node caps its duration at 1e7 s."""
    r = subprocess.run(
        [sys.executable, "-m", "walker_sim.cli", "simulate", "--duration", "1e9"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert (
        r.stderr.strip().splitlines()[-1]
        == "walker simulate: error: argument --duration: must be in (0, 1e+07] s, got 1e9"
    )
    for bad in ("nan", "-1", "0", "inf"):
        r = subprocess.run(
            [sys.executable, "-m", "walker_sim.cli", "simulate", "--duration", bad],
            capture_output=True,
            text=True,
            timeout=60,
        )
        assert r.returncode == 2 and "argument --duration" in r.stderr


def test_simulate_shows_progress_and_ctrl_c_prints_the_steps_so_far(tmp_path):
    log = tmp_path / "stderr.txt"
    with open(log, "w") as stderr:
        proc = subprocess.Popen(
            [sys.executable, "-m", "walker_sim.cli", "simulate", "--duration", "1e6"],
            stdout=subprocess.PIPE,
            stderr=stderr,
            text=True,
        )
        try:
            deadline = time.monotonic() + 60
            while "walker simulate [" not in log.read_text():  # the progress line, once past 3 s
                assert proc.poll() is None and time.monotonic() < deadline, log.read_text()
                time.sleep(0.1)
            proc.send_signal(signal.SIGINT)
            out, _ = proc.communicate(timeout=60)
        finally:
            if proc.poll() is None:
                proc.kill()
    err = log.read_text()
    assert proc.returncode == INTERRUPTED, err
    assert "Traceback" not in err and "KeyboardInterrupt" not in err
    assert "walker simulate: interrupted (Ctrl-C)" in err
    lines = out.strip().splitlines()
    assert lines[0].startswith("model hunt_crossley") and " steps; ended: interrupted at t = " in lines[-1]
    n = int(lines[-1].split()[0])
    assert n > 10 and len(lines) == n + 3  # header, column names, one line per step, the total


def _sigint_soon(delay=0.2):
    """Ctrl-C in ``delay`` s, to the main thread itself (a process-directed signal may be taken by another
    thread, and then the main thread's sleep is not cut short)."""
    import threading

    threading.Timer(delay, signal.pthread_kill, (threading.main_thread().ident, signal.SIGINT)).start()


def test_run_cli_polled_interrupt_keeps_the_partial_result(capsys):
    done = []

    def body(interrupt):
        _sigint_soon()
        for k in range(200):  # 10 s unless interrupted
            if interrupt.requested:
                break
            time.sleep(0.05)
            done.append(k)
        print(f"{len(done)} pieces done")
        return 0

    assert run_cli("walker test", body) == INTERRUPTED
    out, err = capsys.readouterr()
    assert 0 < len(done) < 200 and f"{len(done)} pieces done" in out
    assert "walker test: interrupted (Ctrl-C)" in err


def test_run_cli_unpolled_interrupt_is_one_line(capsys):
    # an unpolled body relies on Python's own Ctrl-C handler (KeyboardInterrupt): test/conftest.py makes sure the
    # test process has it, as a command started from a terminal does
    def body(interrupt):
        _sigint_soon()
        time.sleep(10)
        return 0

    assert run_cli("walker-stability lyapunov", body, polls=False) == INTERRUPTED
    err = capsys.readouterr().err
    assert err.strip().splitlines() == [
        "walker-stability lyapunov: interrupted (Ctrl-C); results so far, if any, are above"
    ]


def test_postprocess_batch_stops_between_trials(tmp_path):
    from walker_analysis.postprocess.batch import process_batch

    batch = process_batch([tmp_path / "a", tmp_path / "b"], tmp_path / "out", stop=lambda: True)
    assert not batch.results and [n for n, _ in batch.failures] == ["a", "b"]
    assert all("interrupted" in m for _, m in batch.failures)


def test_trials_stop_between_trials():
    from walker_sim.continuation import trial_gaits

    assert trial_gaits("hunt_crossley", stop=lambda: True) == {}
