"""``kill -USR1`` on a node process: every thread's stack on stderr, and the process goes on.

The first version used ``faulthandler.register(SIGUSR1, all_threads=True)``, which reads the other threads'
frames from inside the signal handler without the GIL; a fresh-clone CI run segfaulted the sim node that way
while its warm-up thread was compiling. The child here stresses exactly that race: threads start and end and frames come
and go while the parent sends a burst of signals; the main thread sits in a C wait. (With faulthandler the
same child segfaulted in 5 runs out of 5.)
"""

import os
import signal
import subprocess
import sys
import textwrap
import time

import pytest

CHILD = textwrap.dedent('''
    import sys, threading
    from walker_ros.node import enable_stack_dumps
    enable_stack_dumps()

    def count(n):
        yield from range(n)

    def recurse(depth):
        return sum(count(3)) if depth == 0 else recurse(depth - 1)

    def short_lived():
        recurse(20)

    def churn_frames():             # threads that start and end, frames that come and go
        while True:
            threads = [threading.Thread(target=short_lived) for _ in range(4)]
            [thread.start() for thread in threads]
            [thread.join() for thread in threads]

    for _ in range(2):
        threading.Thread(target=churn_frames, name='churn', daemon=True).start()
    print('ready', flush=True)
    threading.Event().wait(30.0)        # the main thread stuck in a C-level wait
''')


@pytest.mark.slow
def test_a_burst_of_sigusr1_dumps_every_thread_and_the_process_survives():
    proc = subprocess.Popen(
        [sys.executable, '-c', CHILD],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=dict(os.environ, PYTHONFAULTHANDLER='1'),
    )
    try:
        assert proc.stdout.readline().strip() == 'ready'
        for _ in range(30):
            proc.send_signal(signal.SIGUSR1)
            time.sleep(0.05)
        time.sleep(0.5)
        alive = proc.poll() is None
    finally:
        proc.kill()
        _, err = proc.communicate(timeout=10)
    assert alive, 'the process died (rc=%s) under SIGUSR1:\n%s' % (proc.returncode, err[-3000:])
    assert err.count('(churn)') >= 10, err[-3000:]  # 5+ dumps of both (signals sent while one is pending merge)
    assert 'in churn_frames' in err, err[-3000:]
    assert 'Thread 0x' in err and '(MainThread)' in err and 'in <module>' in err, err[-3000:]
