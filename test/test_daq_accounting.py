"""The DAQ accounts for every sample it does not deliver -- exactly.

Under load the emulated DAQ logged ``reader task buffer overflow (HIL error 111)`` and ``data gap (2633 samples
lost)``. Whether it keeps up or not, lost = expected - delivered must hold exactly, in the engine's counters, its
diagnostics and the sum of its ``data_gap`` events. The stalls are induced deterministically: the reader stops
(the virtual clock runs on) inside the listener, as a starved process would, for less or more than the task
buffer (2 s) and at arbitrary fractions of a sample period.
"""

import re

import numpy as np
import pytest
from test_daq_emulated import CFG, run_engine

from walker_daq.rig.acquisition import slot_index, unbroken_sample_counts

RATE = CFG.board.publish_rate
LOST = re.compile(r"\((\d+) samples lost\)")


def _stalls(durations, every=700):
    """An action for run_engine: the reader stalls for durations[i] s at its (every * (i + 1))-th sample."""
    seen, done = [0], []

    def action(engine, rig, clock):
        assert clock.wait_held()
        publish = engine.listener.on_samples

        def stalling(samples, base, mask):
            seen[0] += int(mask.sum())
            k = len(done)
            if k < len(durations) and seen[0] >= every * (k + 1):
                done.append((clock.now(), durations[k]))
                clock.advance(durations[k])
            publish(samples, base, mask)

        engine.listener.on_samples = stalling
        clock.release()

    return action, done


def _account(engine, rec):
    stamps = rec.table()[:, 2]
    delivered = stamps.size
    expected = slot_index(stamps[-1] - stamps[0], 1.0 / RATE) + 1  # an unbroken 1 kHz stream's samples
    gaps = [e for e in rec.events if e[0] == "data_gap"]
    reported = sum(int(LOST.search(d).group(1)) for _, d, _ in gaps)
    values = dict(engine.board_item().values)
    return stamps, delivered, expected, gaps, reported, values


@pytest.mark.slow
def test_lost_is_expected_minus_delivered_over_many_stalls():
    """Four stalls longer than the buffer (each an overflow, a task restart and a gap), each restart 0.375 of a
    period off the old grid, plus one shorter stall that the buffer absorbs (no loss). Rounding each gap on
    its own lost one sample in four gaps (10000 reported, 10001 missing)."""
    durations = [0.5, 2.5004, 2.0004, 3.0004, 2.2004]
    action, done = _stalls(durations)
    engine, rig, rec, errors, _ = run_engine(until=16.0, action=action, hold=0.5)
    assert not errors and len(done) == len(durations)
    stamps, delivered, expected, gaps, reported, values = _account(engine, rec)
    assert engine.overflows == 4 and engine.gaps == len(gaps) == 4
    assert delivered == engine.published
    assert engine.samples_lost == expected - delivered == reported
    assert values["samples_lost"] == str(expected - delivered) and values["gaps"] == "4"
    assert values["samples_published"] == str(delivered)
    # every gap is where the stamps jump, and only there; elsewhere the 1 kHz grid is intact
    steps = np.diff(stamps)
    jumps = np.nonzero(steps > 1.5 / RATE)[0]
    assert jumps.size == 4
    assert np.all(np.abs(np.delete(steps, jumps) - 1.0 / RATE) < 1e-9)
    # the short stall lost nothing: the stall began before the first jump and the jump came from the long one
    assert stamps[jumps[0]] > done[1][0] - 0.1


@pytest.mark.slow
def test_a_stall_shorter_than_the_buffer_loses_nothing():
    action, done = _stalls([1.5, 1.2])
    engine, rig, rec, errors, _ = run_engine(until=6.0, action=action, hold=0.5)
    assert not errors and len(done) == 2
    stamps, delivered, expected, gaps, reported, values = _account(engine, rec)
    assert engine.overflows == 0 and not gaps and engine.samples_lost == 0
    assert delivered == expected and values["samples_lost"] == "0"


def test_an_account_half_a_period_off_the_grid_can_have_either_count():
    """A fresh-clone CI run: 2310 published + 12 lost, printed stamps 2.321500 s apart. The engine put the restarted
    task's first sample (0.4997 of a period off, say) in the earlier slot; the printed stamps cannot say which.
    Off the half period the count is one number, so a sample lost without a report still shows."""
    period = 1.0 / RATE
    assert unbroken_sample_counts(2.3215, period) == {2322, 2323}
    assert unbroken_sample_counts(2.3215 + 1.5e-6, period) == {2322, 2323}
    assert unbroken_sample_counts(2.3215 + 3e-6, period) == {2323}
    assert unbroken_sample_counts(2.3215 - 3e-6, period) == {2322}
    assert unbroken_sample_counts(2.321, period) == {2322} and unbroken_sample_counts(2.3214, period) == {2322}
    assert unbroken_sample_counts(0.0, period) == {1}
