"""Helpers for tests that run ROS 2 nodes in subprocesses.

Every node process gets the test's environment (os.environ, where the
``ros_domain_id`` fixture of conftest.py has set ROS_DOMAIN_ID and conftest
has set ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST), runs in its own process
group, and writes stdout/stderr to temporary files so that a failing test can
show what the node printed. ``stop()`` sends SIGINT (the way a user stops a
node with Ctrl-C), waits, and only then kills.
"""

import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

TEST_DIR = Path(__file__).resolve().parent
REPO_ROOT = TEST_DIR.parent
NODES_DIR = TEST_DIR / 'nodes'

#: Variables a node process needs from the environment (for failure messages).
ROS_ENV_VARS = (
    'ROS_DOMAIN_ID',
    'ROS_AUTOMATIC_DISCOVERY_RANGE',
    'ROS_STATIC_PEERS',
    'RMW_IMPLEMENTATION',
    'AMENT_PREFIX_PATH',
    'LD_LIBRARY_PATH',
    'PYTHONPATH',
)


def node_env(extra=None):
    """Environment for a node subprocess: os.environ plus ``extra``.

    Discovery is always kept on localhost. PYTHONUNBUFFERED makes the output of
    Python nodes visible in the capture files without delay.
    """
    env = dict(os.environ)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    env.pop('ROS_STATIC_PEERS', None)
    env['PYTHONUNBUFFERED'] = '1'
    if extra:
        env.update({k: str(v) for k, v in extra.items()})
    return env


class NodeProcess:
    """A node running in a subprocess, with captured stdout and stderr."""

    def __init__(self, cmd, *, name=None, env=None, cwd=None):
        self.cmd = [str(c) for c in cmd]
        self.name = name or Path(self.cmd[0]).name
        self.env = node_env() if env is None else env
        self._out = tempfile.TemporaryFile(mode='w+b', prefix='node-out-')
        self._err = tempfile.TemporaryFile(mode='w+b', prefix='node-err-')
        self.returncode = None
        self.killed = False
        self.proc = subprocess.Popen(
            self.cmd,
            env=self.env,
            cwd=str(cwd or REPO_ROOT),
            stdin=subprocess.DEVNULL,
            stdout=self._out,
            stderr=self._err,
            start_new_session=True,
        )

    @property
    def pid(self):
        return self.proc.pid

    def running(self):
        return self.proc.poll() is None

    @staticmethod
    def _read(f):
        f.flush()
        f.seek(0)
        return f.read().decode('utf-8', 'replace')

    def stdout_text(self):
        return self._read(self._out)

    def stderr_text(self):
        return self._read(self._err)

    def wait_for_output(self, text, timeout=20.0, stream='stdout'):
        """Wait until ``text`` appears in the node's stdout (or stderr); fail if it exits."""
        reader = self.stdout_text if stream == 'stdout' else self.stderr_text
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if text in reader():
                return True
            if not self.running():
                if text in reader():
                    return True
                raise AssertionError(
                    '%s exited (rc=%s) before printing %r\n%s'
                    % (self.name, self.proc.returncode, text, self.describe())
                )
            time.sleep(0.05)
        raise AssertionError('%s did not print %r within %.0f s\n%s' % (self.name, text, timeout, self.describe()))

    def dump_stacks(self, settle=1.0):
        """Ask a running node for its threads' Python stacks (SIGUSR1, walker_ros.node.enable_stack_dumps).

        They land in the node's stderr, so describe() shows where a node that did not exit was stuck.
        """
        if self.proc.poll() is None:
            self._signal(signal.SIGUSR1)
            time.sleep(settle)

    def wait(self, timeout):
        """Wait for the node to exit; on timeout dump its stacks, stop it and fail with what it printed."""
        try:
            return self.proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.dump_stacks()
            self.stop(timeout=5.0)
            raise AssertionError('%s did not exit within %.0f s\n%s' % (self.name, timeout, self.describe())) from None

    def stop(self, timeout=10.0):
        """SIGINT, wait ``timeout`` s, then SIGTERM/SIGKILL the group. Returns the exit code."""
        if self.proc.poll() is None:
            self._signal(signal.SIGINT)
            try:
                self.proc.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                self.dump_stacks()
                self._signal(signal.SIGTERM, group=True)
                try:
                    self.proc.wait(timeout=3.0)
                except subprocess.TimeoutExpired:
                    self._signal(signal.SIGKILL, group=True)
                    self.proc.wait(timeout=5.0)
                self.killed = True
        self.returncode = self.proc.returncode
        return self.returncode

    def _signal(self, sig, group=False):
        try:
            if group:
                os.killpg(self.proc.pid, sig)
            else:
                self.proc.send_signal(sig)
        except ProcessLookupError:
            pass

    def describe(self, tail=4000):
        """Text for failure messages: command, exit code, ROS env, stdout/stderr tails."""
        rc = self.proc.poll()
        env = ' '.join('%s=%s' % (k, self.env[k]) for k in ROS_ENV_VARS[:4] if k in self.env)
        return (
            '--- node %s (pid %s, rc=%s%s)\n    cmd: %s\n    env: %s\n'
            '--- stdout (tail)\n%s\n--- stderr (tail)\n%s'
            % (
                self.name,
                self.proc.pid,
                rc,
                ', killed after SIGINT timeout' if self.killed else '',
                ' '.join(self.cmd),
                env,
                self.stdout_text()[-tail:],
                self.stderr_text()[-tail:],
            )
        )

    def close(self):
        self.stop()
        self._out.close()
        self._err.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False


def start_node(cmd, *, name=None, env=None, extra_env=None, cwd=None):
    """Start ``cmd`` (list) as a node subprocess with the test's ROS environment.

    Returns a :class:`NodeProcess`; call ``stop()``/``close()`` or use it as a
    context manager (the ``ros_node`` fixture of conftest.py does that for you).
    """
    if env is None:
        env = node_env(extra_env)
    elif extra_env:
        env = dict(env, **{k: str(v) for k, v in extra_env.items()})
    return NodeProcess(cmd, name=name, env=env, cwd=cwd)


def python_node(script, *args, **kwargs):
    """Start a Python script (path, or a file name in test/nodes/) with this interpreter."""
    script = Path(script)
    if not script.is_absolute() and not script.exists():
        script = NODES_DIR / script
    kwargs.setdefault('name', script.stem)
    return start_node([sys.executable, str(script), *map(str, args)], **kwargs)


# --------------------------------------------------------------------------- in-process subscribers


def spin_until(executor, predicate, timeout, process=None, what='condition'):
    """Spin ``executor`` until ``predicate()`` is true; fail after ``timeout`` s or when ``process`` exits.
    ``what``: the text of the failure, or a callable giving it then (the state that was waited on)."""
    deadline = time.monotonic() + timeout
    text = lambda: what() if callable(what) else what  # noqa: E731
    while not predicate():
        if time.monotonic() > deadline:
            raise AssertionError(
                'timed out after %.1f s waiting for %s%s'
                % (timeout, text(), '\n' + process.describe() if process is not None else '')
            )
        if process is not None and not process.running():
            raise AssertionError(
                '%s exited (rc=%s) while waiting for %s\n%s'
                % (process.name, process.proc.returncode, text(), process.describe())
            )
        executor.spin_once(timeout_sec=0.02)


def make_executor(context):
    """An executor for ``context``: rclpy's EventsExecutor (about half the CPU per message of
    SingleThreadedExecutor, which matters for 1 kHz topics on a small machine) where it exists;
    WALKER_TEST_EXECUTOR=single picks the SingleThreadedExecutor. With these Kilted wheels the
    EventsExecutor fails (SystemError) on subscription callbacks that take a MessageInfo."""
    try:
        from rclpy.experimental import EventsExecutor
    except ImportError:  # pragma: no cover - older rclpy
        EventsExecutor = None
    if EventsExecutor is not None and os.environ.get('WALKER_TEST_EXECUTOR', 'events') == 'events':
        return EventsExecutor(context=context)
    from rclpy.executors import SingleThreadedExecutor

    return SingleThreadedExecutor(context=context)


class TopicCollector:
    """An rclpy node of the test's own that records what arrives on some topics.

    ``subscribe(key, type, topic, qos)`` keeps every message under ``key`` as a
    (monotonic arrival time, message) pair; ``spin_for``/``spin_until`` spin the
    node (and anything else added to ``executor``) while watching a node process.
    """

    def __init__(self, context, name, parameter_overrides=None, remaps=()):
        import rclpy

        self.context = context
        cli_args = ['--ros-args'] + [a for r in remaps for a in ('-r', r)] if remaps else None
        self.node = rclpy.create_node(
            name, context=context, parameter_overrides=parameter_overrides or [], cli_args=cli_args
        )
        self.executor = make_executor(context)
        self.executor.add_node(self.node)
        self.records = {}

    def subscribe(self, key, msg_type, topic, qos, raw=False):
        records = self.records.setdefault(key, [])

        def callback(msg):
            records.append((time.monotonic(), msg))

        return self.node.create_subscription(msg_type, topic, callback, qos, raw=raw)

    def messages(self, key):
        return [m for _, m in self.records.get(key, [])]

    def arrivals(self, key):
        return [t for t, _ in self.records.get(key, [])]

    def count(self, key):
        return len(self.records.get(key, []))

    def spin_until(self, predicate, timeout, process=None, what='condition'):
        spin_until(self.executor, predicate, timeout, process, what)

    def spin_for(self, seconds, process=None):
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            if process is not None and not process.running():
                raise AssertionError(
                    '%s exited (rc=%s)\n%s' % (process.name, process.proc.returncode, process.describe())
                )
            self.executor.spin_once(timeout_sec=min(0.02, max(0.0, end - time.monotonic())))

    def wait_future(self, future, timeout, process=None, what='a response'):
        self.spin_until(future.done, timeout, process, what)
        return future.result()

    def close(self):
        try:
            self.executor.shutdown()
        finally:
            self.node.destroy_node()
