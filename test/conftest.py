"""Shared pytest set-up of the walker testbed tests.

* ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST is forced for the whole session (and
  ROS_STATIC_PEERS removed), so no test ever talks DDS beyond this host.
* ``ros_domain_id``: a ROS_DOMAIN_ID for one test, distinct from the ids of the
  tests running at the same time in other pytest-xdist workers, also written to
  os.environ so that node subprocesses inherit it.
* ``ros_node``: start a node subprocess (see ros_helpers.start_node) that is
  stopped with SIGINT at teardown; when the test fails, the nodes' stdout and
  stderr are added to the report.
* ``rclpy_context``: an rclpy Context of the test's own, on its domain id.
* Markers (pytest.ini): every test is ``unit``, ``dds`` or ``slow``. ``dds``: it uses one of the DDS
  fixtures (``ros_node``, ``rclpy_context``, ``ros_domain_id``) or says ``@pytest.mark.dds``; ``slow``: it says
  ``@pytest.mark.slow`` (or its module's ``pytestmark``); the rest is ``unit``, and a unit test whose set-up or
  call takes over 2 s (UNIT_LIMIT_S) fails. ``make test-unit`` runs ``-m unit``, ``make test`` everything.

Domain ids: the pool 0..101 without 0 (everybody's default) and 17 (the
default of `make run`) is cut into one slice per xdist worker
(PYTEST_XDIST_WORKER / PYTEST_XDIST_WORKER_COUNT); a worker cycles through its
slice. The slices are rotated by an offset derived from the xdist test-run id
(the same in all workers of one run; random without xdist, or set
WALKER_TEST_DOMAIN_OFFSET), so two test runs on one host rarely share ids.
Tests should still use unique topic names (``unique_name``) so that a clash
with another run cannot make them pass or fail.
"""

import itertools
import os
import random
import resource
import signal
import sys
import uuid
import zlib
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))

import ros_helpers  # noqa: E402

# Before anything in the test modules can initialise rclpy.
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.pop('ROS_STATIC_PEERS', None)

# Ctrl-C as a terminal gives it. A run started in the background by a non-interactive shell inherits SIGINT
# ignored (bash does that to asynchronous commands without job control); the commands a test starts inherit
# SIG_IGN too, Python keeps it, and a test that stops one with SIGINT waits for a process that never stops.
if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)

DOMAIN_ID_MAX = 101
DOMAIN_POOL = [d for d in range(DOMAIN_ID_MAX + 1) if d not in (0, 17)]


def _worker_index_and_count():
    worker = os.environ.get('PYTEST_XDIST_WORKER', '')
    index = int(worker[2:]) if worker.startswith('gw') and worker[2:].isdigit() else 0
    count = int(os.environ.get('PYTEST_XDIST_WORKER_COUNT') or 1)
    return index, count


def _pool_offset():
    explicit = os.environ.get('WALKER_TEST_DOMAIN_OFFSET')
    if explicit:
        return int(explicit) % len(DOMAIN_POOL)
    run_id = os.environ.get('PYTEST_XDIST_TESTRUNUID')
    if run_id:
        return zlib.crc32(run_id.encode()) % len(DOMAIN_POOL)
    return random.SystemRandom().randrange(len(DOMAIN_POOL))


def domain_slice(index, count, offset=0):
    """Domain ids of xdist worker ``index`` of ``count``: disjoint slices of DOMAIN_POOL."""
    size = len(DOMAIN_POOL) // count
    if size < 2:
        raise pytest.UsageError(
            'too many xdist workers (%d) for distinct ROS domain ids; use -n %d or less'
            % (count, len(DOMAIN_POOL) // 2)
        )
    return [DOMAIN_POOL[(offset + index * size + j) % len(DOMAIN_POOL)] for j in range(size)]


_POOL_OFFSET = _pool_offset()


def worker_domain_ids():
    """The domain ids this process (xdist worker) may use; disjoint between workers."""
    index, count = _worker_index_and_count()
    return domain_slice(index, count, _POOL_OFFSET)


_WORKER_DOMAINS = worker_domain_ids()
# First id of the slice: session default for tests that do not ask for one.
SESSION_DOMAIN_ID = _WORKER_DOMAINS[0]
_domain_cycle = itertools.cycle(_WORKER_DOMAINS[1:])
os.environ['ROS_DOMAIN_ID'] = str(SESSION_DOMAIN_ID)


@pytest.fixture(scope='session', autouse=True)
def _ros_localhost_only():
    """Keep DDS discovery on localhost for the whole session."""
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    os.environ.pop('ROS_STATIC_PEERS', None)
    os.environ.setdefault('ROS_DOMAIN_ID', str(SESSION_DOMAIN_ID))
    yield


@pytest.fixture
def ros_domain_id():
    """A ROS_DOMAIN_ID of this test's own (int), also set in os.environ."""
    domain_id = next(_domain_cycle)
    previous = os.environ.get('ROS_DOMAIN_ID')
    os.environ['ROS_DOMAIN_ID'] = str(domain_id)
    try:
        yield domain_id
    finally:
        if previous is None:
            os.environ.pop('ROS_DOMAIN_ID', None)
        else:
            os.environ['ROS_DOMAIN_ID'] = previous


@pytest.fixture
def another_domain_id(ros_domain_id):
    """Factory: ``another_domain_id()`` -> a further ROS_DOMAIN_ID of this worker's, free while the test runs.
    Nodes that have no business with each other run on different domains, so that none of them spends CPU on
    discovering the others (every participant of a domain processes every other's endpoints)."""
    return lambda: next(_domain_cycle)


@pytest.fixture
def unique_name(request):
    """A name unique to this test run, usable as a ROS topic/node name component."""
    return 't%s_%s' % (os.getpid(), uuid.uuid4().hex[:10])


@pytest.fixture
def ros_node(request, ros_domain_id):
    """Factory: ``ros_node(cmd_list, name=None, extra_env=None)`` -> ros_helpers.NodeProcess.

    The process runs on the test's domain id and is stopped with SIGINT (then
    killed after a timeout) at teardown.
    """
    nodes = []
    request.node._walker_nodes = nodes

    def start(cmd, name=None, extra_env=None, cwd=None):
        node = ros_helpers.start_node(cmd, name=name, extra_env=extra_env, cwd=cwd)
        nodes.append(node)
        return node

    yield start
    for node in reversed(nodes):
        node.stop()


@pytest.fixture
def rclpy_context(ros_domain_id):
    """An initialised rclpy Context of the test's own, on the test's domain id."""
    import rclpy
    from rclpy.signals import SignalHandlerOptions

    context = rclpy.Context()
    rclpy.init(
        context=context, domain_id=ros_domain_id, signal_handler_options=SignalHandlerOptions.NO
    )  # leave pytest's Ctrl-C alone
    try:
        yield context
    finally:
        context.try_shutdown()


DDS_FIXTURES = frozenset({'ros_node', 'rclpy_context', 'ros_domain_id'})
# A unit test (and its set-up) must take at most this long; over it, the test fails and says to mark it slow or
# make it faster. Wall time when the unit layer runs on its own (`make test-unit`, -m unit); in a full run the
# DDS tests beside it take the cores, so there it is the CPU time of the test process and the commands it ran.
# WALKER_UNIT_LIMIT_S overrides it (e.g. on a much slower machine).
UNIT_LIMIT_S = float(os.environ.get('WALKER_UNIT_LIMIT_S', '2.0'))
_CPU_S = pytest.StashKey[dict]()


def _cpu_s():
    """CPU seconds of this process and of its children that have ended."""
    own, children = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + children.ru_utime + children.ru_stime


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_setup(item):
    start = _cpu_s()
    yield
    item.stash.setdefault(_CPU_S, {})['setup'] = _cpu_s() - start


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_call(item):
    start = _cpu_s()
    yield
    item.stash.setdefault(_CPU_S, {})['call'] = _cpu_s() - start


def pytest_collection_modifyitems(config, items):
    for item in items:
        if DDS_FIXTURES & set(getattr(item, 'fixturenames', ())) or item.get_closest_marker('dds'):
            item.add_marker(pytest.mark.dds)
        elif not item.get_closest_marker('slow'):
            item.add_marker(pytest.mark.unit)


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    outcome = yield
    report = outcome.get_result()
    if call.when in ('setup', 'call') and report.passed and item.get_closest_marker('unit'):
        alone = item.config.getoption('markexpr', '') == 'unit'
        spent = call.duration if alone else item.stash.get(_CPU_S, {}).get(call.when, 0.0)
        if spent > UNIT_LIMIT_S:
            report.outcome = 'failed'
            report.longrepr = (
                f'unit test {call.when} took {spent:.2f} s{"" if alone else " of CPU"}, over the unit layer\'s '
                f'{UNIT_LIMIT_S:g} s (WALKER_UNIT_LIMIT_S): make it faster, or mark it @pytest.mark.slow '
                '(pytestmark for a module)'
            )
    nodes = getattr(item, '_walker_nodes', None)
    if nodes and report.failed:
        for node in nodes:
            report.sections.append(('node %s (%s)' % (node.name, report.when), node.describe()))
