"""How every node of the project runs: :func:`run_node` (help, refusal, init, spin, signals, shutdown, stack dumps).

One executor style for all nodes: rclpy's ``EventsExecutor`` driven by ``spin_once`` in a loop (see
docs/architecture.md, "Nodes", and ``bench/bench_executors.py`` for the measurement behind the choice: it
costs the least CPU per received message at 1 kHz, and with these Kilted wheels ``EventsExecutor.spin()``
never runs timer callbacks and hangs on shutdown, while ``spin_once`` loops work). Work that blocks (a
calibration that collects samples for seconds, the simulation loop, the acquisition loop) runs in the node's
own worker thread, never in a callback, so the single executor thread stays free for timers and services.

Signals: SIGINT and SIGTERM only ask the node to stop (rclpy's own handlers, which shut the context down at
once, are not installed). The spin loop ends within :data:`SPIN_PERIOD`, the node's ``finish`` and
``shutdown()`` run while the context is still valid (so their last messages and log lines go out, and no
"Failed to publish log message to rosout" or invalid-context error follows), then the node is destroyed and
rclpy shut down; the exit status is 0. A second signal during that stops the process at once, unless it
comes within :data:`SAME_SIGNAL_S` of the first: that is the same Ctrl-C delivered twice (a terminal signals
its whole foreground process group, and ``ros2 launch``, in that group, passes the signal on to its nodes).
``kill -USR1 <pid>`` prints every thread's Python stack (:func:`enable_stack_dumps`).

The process's DDS participant is not deleted: :func:`keep_participant` holds it with a hidden node of its own,
and it ends with the process. Destroying the node still deletes every publisher, subscription and service
(the other nodes unmatch them at once, and the graph loses the node); only the participant itself is left to
the others' discovery, which drops it after its lease. Deleting it hung nodes for good (2 of about 1300 stops
with every node of a graph stopping together, as ``ros2 launch`` on Ctrl-C does; ``gdb`` showed
``DomainParticipant::set_listener`` under ``rcl_node_fini``): Fast DDS 3.2 waits for a discovery callback in
flight (a remote endpoint going away) while spinning on the mutex that callback needs. The GIL is held there,
so no Python code runs, not even the stack dump; after a signal the teardown therefore runs with the default
SIGINT/SIGTERM action, and a second signal ends the process from the kernel. (Deleting a subscription can hang
in another Fast DDS deadlock, a receive thread that removes a remote writer against the event thread: once
in 1120 such stops. :func:`~walker_ros.process_exit.exit_deadline` bounds the teardown at
:data:`~walker_ros.process_exit.TEARDOWN_DEADLINE_S`: then the process ends with its status and one line
saying so, after everything the node owns was closed.)
"""

from __future__ import annotations

import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any

import rclpy
import rclpy.executors
import rclpy.logging
import rclpy.signals

from .param_table import parse_help_request
from .params import ParameterProblem, check_overrides, check_params_files, fill_unset, guard_undeclared, params_files
from .process_exit import exit_deadline, exit_now  # noqa: F401 - (exit_now: the nodes' __main__ ends with it)

if TYPE_CHECKING:
    from .param_table import NodeSpec

SPIN_PERIOD = 0.05  # s: spin_once timeout, how soon the loop notices `until` or a shutdown
SAME_SIGNAL_S = 0.3  # s: a second signal sooner than this after the first is the same Ctrl-C, delivered twice


def make_executor() -> Any:
    try:
        from rclpy.experimental import EventsExecutor

        return EventsExecutor()
    except ImportError:  # pragma: no cover - older rclpy
        return rclpy.executors.SingleThreadedExecutor()


def spin(node: Any, until: Callable[[], bool] | None = None, executor: Any = None, period: float = SPIN_PERIOD) -> None:
    """Spin ``node`` until rclpy shuts down (SIGINT/SIGTERM) or ``until()`` is true."""
    executor = executor or make_executor()
    executor.add_node(node)
    try:
        while rclpy.ok(context=node.context) and not (until is not None and until()):
            executor.spin_once(timeout_sec=period)
    except (KeyboardInterrupt, rclpy.executors.ExternalShutdownException):
        pass  # the context went down: the end of spinning, not an error
    finally:
        try:
            executor.remove_node(node)
        except Exception:  # noqa: BLE001 - the context is gone already
            pass


def wait_for_subscribers(
    publishers: Sequence[Any], wanted: int, timeout_s: float, stop: threading.Event, settle_s: float = 1.0
) -> bool:
    """Block until each of ``publishers`` has ``wanted`` matched subscriptions (then ``settle_s`` more, for the
    matching to finish in both directions), at most ``timeout_s``, or until ``stop`` is set. True when they came.

    How a trial source (the simulator, the DAQ) holds its start for its consumers: volatile samples published
    before a subscriber matched never reach it."""
    deadline = time.monotonic() + timeout_s
    while not stop.is_set():
        if min(pub.get_subscription_count() for pub in publishers) >= wanted:
            stop.wait(settle_s)
            return True
        if time.monotonic() >= deadline:
            return False
        stop.wait(0.05)
    return False


DELIVERY_TIMEOUT_S = 3.0  # s at most for a node that ends by itself to get its last messages acknowledged
BEST_EFFORT_GRACE_S = 0.1  # s more for best-effort subscribers, which acknowledge nothing


def wait_for_delivery(publishers: Sequence[Any], timeout_s: float = DELIVERY_TIMEOUT_S) -> None:
    """Block until every reliable subscriber of ``publishers`` has acknowledged what they published, at most
    ``timeout_s`` in all, then ``BEST_EFFORT_GRACE_S`` for the best-effort ones: how a node that ends by itself
    lets its last samples, events and diagnostics arrive (the samples a writer still holds are gone with its
    participant)."""
    from rclpy.duration import Duration

    deadline = time.monotonic() + timeout_s
    for pub in publishers:
        left = deadline - time.monotonic()
        if left <= 0:
            break
        pub.wait_for_all_acked(Duration(nanoseconds=int(left * 1e9)))
    time.sleep(BEST_EFFORT_GRACE_S)


_STACK_SIGNAL_THREAD: threading.Thread | None = None


def format_stacks() -> str:
    """Every thread's Python stack, most recent call last, as ``traceback`` prints it (under the GIL)."""
    import traceback

    names = {thread.ident: thread.name for thread in threading.enumerate()}
    current = threading.get_ident()
    parts = []
    for ident, frame in sys._current_frames().items():
        label = 'Current thread' if ident == current else 'Thread'
        parts.append(
            '%s 0x%016x (%s), most recent call last:\n%s'
            % (label, ident, names.get(ident, '?'), ''.join(traceback.format_stack(frame)))
        )
    return '\n'.join(parts)


def _dump_stacks_to_stderr() -> None:
    try:
        sys.stderr.write(format_stacks() + '\n')
        sys.stderr.flush()
    except (OSError, ValueError):  # pragma: no cover - stderr closed
        pass


def enable_stack_dumps() -> None:
    """``kill -USR1 <pid>`` prints every thread's Python stack to stderr: where a stuck node is stuck.

    The tests send it before killing a node that did not exit in time, so a CI failure shows the hang.
    Not ``faulthandler.register(all_threads=True)``: its handler walks the other threads' frames from the
    signal handler without the GIL, and a thread that changes its stack meanwhile (numba compiling in the
    sim's warm-up thread) made it segfault the node. Here Python's C-level handler, in whichever thread the
    kernel picks (OpenBLAS's threads too), writes the signal number to the ``signal.set_wakeup_fd`` pipe; a
    daemon thread blocked on that pipe formats ``sys._current_frames()`` holding the GIL. That works while
    the main thread is stuck in C code that released the GIL. The Python-level handler itself does nothing
    (it only has to exist for the C handler to run). A later ``set_wakeup_fd`` (asyncio's, a Qt plot window's)
    replaces the pipe while it holds.
    """
    global _STACK_SIGNAL_THREAD
    import os
    import signal

    if _STACK_SIGNAL_THREAD is not None or not hasattr(signal, 'SIGUSR1'):
        return  # pragma: no cover - Windows has no SIGUSR1
    read_end, write_end = os.pipe()
    os.set_blocking(write_end, False)  # set_wakeup_fd wants a write that never blocks
    try:
        signal.signal(signal.SIGUSR1, lambda *_: None)
        signal.set_wakeup_fd(write_end, warn_on_full_buffer=False)
    except ValueError:  # pragma: no cover - not the main thread
        os.close(read_end)
        os.close(write_end)
        return

    def dump_on_signal() -> None:
        while True:
            received = os.read(read_end, 64)
            if not received:  # pragma: no cover - the pipe was closed
                return
            if signal.SIGUSR1 in received:  # SIGINT/SIGTERM bytes land here as well
                _dump_stacks_to_stderr()

    _STACK_SIGNAL_THREAD = threading.Thread(target=dump_on_signal, name='stack-dumps', daemon=True)
    _STACK_SIGNAL_THREAD.start()


_KEEPERS: list[Any] = []  # the participant keepers (run_node), referenced to the process's end


def keep_participant(context: Any = None) -> Any:
    """A hidden node with nothing in it (no remaps, parameters, services or rosout), never destroyed: the
    context's DDS participant lives as long as the process (see the module docstring)."""
    from rclpy.parameter import Parameter

    return rclpy.create_node(
        f"_walker_participant_{os.getpid()}",
        context=context,
        use_global_arguments=False,
        enable_rosout=False,
        start_parameter_services=False,
        parameter_overrides=[Parameter("start_type_description_service", value=False)],
    )


class StopSignals:
    """SIGINT/SIGTERM set :attr:`stop` (the spin loop and the node's foreground work watch it); a second
    signal, SAME_SIGNAL_S or more after the first, ends the process at once (status 130 / 143)."""

    def __init__(self) -> None:
        self.stop = threading.Event()
        self.signal: int | None = None
        self._first = 0.0  # time.monotonic() of the first signal
        self._previous: dict[int, Any] = {}

    def install(self) -> None:
        """(Again after the node is built: a library that installed its own SIGINT handler meanwhile, such as
        the Foxglove server's runtime, must not swallow Ctrl-C.)"""
        for sig in (signal.SIGINT, signal.SIGTERM):
            try:
                previous = signal.signal(sig, self._on_signal)
                self._previous.setdefault(sig, previous)
            except ValueError:  # pragma: no cover - not the main thread (tests calling main())
                pass

    def restore(self) -> None:
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)
        self._previous.clear()

    def wait_out_duplicates(self) -> None:
        """Sleep until SAME_SIGNAL_S after the first signal (its duplicate is still ignored meanwhile)."""
        remaining = self._first + SAME_SIGNAL_S - time.monotonic()
        if self._first and remaining > 0:
            time.sleep(remaining)

    def default(self) -> None:
        """The default action for SIGINT and SIGTERM: the kernel ends the process (status 128 + signal)."""
        for sig in (signal.SIGINT, signal.SIGTERM):
            try:
                signal.signal(sig, signal.SIG_DFL)
            except ValueError:  # pragma: no cover - not the main thread
                pass

    def _on_signal(self, signum: int, _frame: Any) -> None:
        now = time.monotonic()
        if self.stop.is_set():
            if now - self._first < SAME_SIGNAL_S:
                return  # the terminal's Ctrl-C and ros2 launch's copy of it: one request to stop
            os._exit(128 + signum)  # the second Ctrl-C: do not wait for the clean stop
        self._first = now
        self.signal = signum
        self.stop.set()


def _remapped_name(args: Sequence[str], default_name: str) -> str:
    """The node's fully qualified name after the ``-r __node:=`` / ``-r __ns:=`` remaps of ``args``."""
    name, ns, in_ros, i = default_name, "/", False, 0
    while i < len(args):
        a = args[i]
        if a == "--ros-args":
            in_ros = True
        elif a == "--":
            in_ros = False
        elif in_ros and a in ("-r", "--remap") and i + 1 < len(args):
            rule = (
                args[i + 1].split(":", 1)[1]
                if args[i + 1].count(":=") == 1 and args[i + 1].index(":") < args[i + 1].index(":=")
                else args[i + 1]
            )
            key, _, value = rule.partition(":=")
            if key == "__node" or key == "__name":
                name = value
            elif key == "__ns":
                ns = value if value.startswith("/") else "/" + value
            i += 1
        i += 1
    return (ns.rstrip("/") or "") + "/" + name


def check_params_file_sections(args: Sequence[str], spec: NodeSpec) -> None:
    """ParameterProblem when a ``--params-file`` has no section that applies to this node (its name, after the
    remaps, or a wildcard): the node would silently run on its defaults."""
    import yaml

    fq = _remapped_name(args, spec.name)
    for path in params_files(args):
        with open(path, encoding="utf-8") as f:
            data = yaml.safe_load(f) or {}
        if not spec.applicable_sections(data, fq):
            names = ", ".join(repr(str(k)) for k in data) or "none"
            raise ParameterProblem(
                f"--params-file {path}: no section for the node {fq} (its sections: {names}; "
                f"use '{spec.name}:', '/**/{spec.name}:' or '/**:')"
            )


def run_node(
    factory: Callable[[], Any],
    name: str,
    argv: Sequence[str] | None = None,
    *,
    spec: NodeSpec | None = None,
    refuse: tuple[type[BaseException], ...] = (ValueError,),
    describe: Callable[[BaseException], str] = str,
    until: Callable[[Any], bool] | None = None,
    foreground: Callable[[Any], None] | None = None,
    finish: Callable[[Any], int | None] | None = None,
    executor: Callable[[], Any] = make_executor,
) -> int:
    """Run one node process; returns its exit status (for ``sys.exit``).

    * ``--help`` / ``-h`` (outside ``--ros-args``): the usage and the parameter table of ``spec``, status 0;
      nothing else happens (no rclpy, no node, no file).
    * ``factory()`` builds the node after ``rclpy.init``; an exception of a ``refuse`` type is bad input:
      ``refusing to start: <describe(exc)>`` (fatal, on the logger ``name``) and status 2. So is, for every
      node, a ``--params-file`` that is missing, not a parameter file, or has no section for this node, a
      parameter the node does not declare (named with the closest declared name;
      :mod:`walker_ros.params`), and a value of the wrong type or out of range (the node's table,
      :mod:`walker_ros.param_table`). Setting an undeclared parameter at run time is refused the same
      way, and parameters declared without a value get the empty value of their type, so that
      ``ros2 param dump`` -> ``--params-file`` round-trips.
    * The node spins on :func:`make_executor` until SIGINT/SIGTERM or ``until(node)``. ``executor``: another
      executor factory, for a node whose callbacks take the MessageInfo (the recorder: publication sequence
      numbers and publisher gids), which these Kilted wheels' EventsExecutor cannot pass (SystemError
      "null argument to internal routine"): ``rclpy.executors.SingleThreadedExecutor``.
    * ``foreground(node)``: the main thread's own work (e.g. the monitor's plot) while the node spins in a
      background thread; spinning stops when it returns. It should return once ``node.stopping`` (a
      threading.Event, set by SIGINT/SIGTERM) is set.
    * ``finish(node)`` runs after spinning, before the node is destroyed; its result is the exit status
      (None: 0). Without it the status is ``node.exit_code`` when the node has one, else 0.
      ``node.stopped_by_signal`` says whether SIGINT/SIGTERM ended the spinning.
    * ``node.shutdown()`` (when defined) runs before ``destroy_node`` in every case, with the context valid.
    """
    args = list(argv) if argv is not None else list(sys.argv)
    if spec is not None and parse_help_request(args):
        sys.stdout.write(spec.help_text(os.path.basename(args[0]) if args else spec.name))
        sys.stdout.flush()
        return 0
    enable_stack_dumps()
    signals = StopSignals()
    try:
        check_params_files(args)
        if spec is not None:
            check_params_file_sections(args, spec)
        rclpy.init(args=args, signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
        _KEEPERS.append(keep_participant())
    except (ParameterProblem, RuntimeError) as exc:  # rclpy's RCLError is a RuntimeError
        text = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        rclpy.logging.get_logger(name).fatal(f"refusing to start: {text}")
        rclpy.try_shutdown()
        return 2
    signals.install()
    try:
        node = factory()
        try:
            fill_unset(node)
            check_overrides(node)
            guard_undeclared(node)
        except ParameterProblem:
            node.destroy_node()
            raise
    except ParameterProblem as exc:
        rclpy.logging.get_logger(name).fatal(f"refusing to start: {exc}")
        rclpy.try_shutdown()
        signals.restore()
        return 2
    except refuse as exc:
        rclpy.logging.get_logger(name).fatal(f"refusing to start: {describe(exc)}")
        rclpy.try_shutdown()
        signals.restore()
        return 2
    signals.install()
    node._walker_started = True  # start-only parameters are refused from now on
    node.stopping = signals.stop
    node.stopped_by_signal = False
    code: int | None = 0
    stop = threading.Event()
    done = (
        (lambda: stop.is_set() or signals.stop.is_set() or until(node))
        if until is not None
        else (lambda: stop.is_set() or signals.stop.is_set())
    )
    try:
        try:
            if foreground is None:
                spin(node, done, executor())
            else:
                spinner = threading.Thread(target=spin, args=(node, done, executor()), name=f"{name}_spin", daemon=True)
                spinner.start()
                try:
                    foreground(node)
                finally:
                    stop.set()
                    spinner.join(timeout=2.0)
        except (KeyboardInterrupt, rclpy.executors.ExternalShutdownException):
            signals.stop.set()
        stop.set()
        node.stopped_by_signal = signals.stop.is_set()
        code = finish(node) if finish is not None else getattr(node, "exit_code", 0)
    finally:
        stop.set()
        try:
            if callable(getattr(node, "shutdown", None)):
                node.shutdown()
        finally:
            if signals.stop.is_set():  # a second signal ends the process from C now, even inside a DDS call
                signals.wait_out_duplicates()  # (but not the first one's duplicate, ms behind it)
                signals.default()  # that holds the GIL (the Python handler could not run there)
            failing = sys.exc_info()[0] is not None
            with exit_deadline(1 if failing else int(code or 0), f"[{name}] DDS teardown"):
                node.destroy_node()
                rclpy.try_shutdown()
            # (else the handlers stay: a signal while the interpreter exits must not turn a clean end into -15)
    return int(code or 0)
