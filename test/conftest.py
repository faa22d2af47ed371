"""Shared pytest conventions of dftc_ros: markers, ROS isolation, rclpy fixtures, processes.

Markers (registered here):

* ``linter``: ament's flake8 / pep257 checks over the whole package.
* ``ros``: needs rclpy and the standard messages (in-process nodes).
* ``integration``: starts real executables as subprocesses.

ROS isolation, for the whole session (set before any test runs, inherited by subprocesses):

* ``ROS_DOMAIN_ID`` is a domain no other dftc_ros test session on this machine holds (a lock
  file per domain in the temp folder), so runs on a shared machine never hear each other;
  ``DFTC_TEST_DOMAIN_ID`` forces one.
* ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``: nothing leaves the machine.
* ``ROS_LOG_DIR`` points into the session's temp folder, not ``~/.ros/log``.

Missing ROS: test modules that need rclpy start with ``pytest.importorskip('rclpy')`` and skip
where it is not installed. With ``DFTC_REQUIRE_ROS=1`` (CI sets it) the session refuses to
start unless rclpy, the message packages, ament's linters and colcon are all importable, so
nothing that CI must run can be skipped silently.

Fixtures: ``ros_domain_id``, ``ros_context`` (a private, initialized ``rclpy.Context`` per
test), ``ros`` (a :class:`RosHarness`: context, SingleThreadedExecutor, nodes, deadline spin
loops, everything destroyed at the end) and ``ros_process`` (a :class:`ProcessLauncher` that
runs executables with ``--ros-args`` in this session's domain, keeps their logs and stops them
at the end, printing the logs of a failed test).
"""

import contextlib
import fcntl
import importlib
import os
from pathlib import Path
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from typing import Callable, Dict, IO, Iterable, List, Mapping, Optional, Sequence, Union

import pytest

TEST_ROOT = Path(__file__).resolve().parent
REPO_ROOT = TEST_ROOT.parent

# Make test/reference importable as ``reference.*`` whatever pytest's import mode.
if str(TEST_ROOT) not in sys.path:
    sys.path.insert(0, str(TEST_ROOT))

#: Modules CI must have when DFTC_REQUIRE_ROS=1.
REQUIRED_ROS_MODULES = (
    'rclpy', 'rcl_interfaces', 'builtin_interfaces', 'std_msgs', 'sensor_msgs',
    'geometry_msgs', 'shape_msgs', 'visualization_msgs', 'diagnostic_msgs', 'rosgraph_msgs',
    'ament_flake8', 'ament_pep257',
)

#: Executables of setup.py and the modules that implement them (run from the source tree).
EXECUTABLE_MODULES = {
    'physics_node': 'dftc_ros.nodes.physics_node',
    'collision_node': 'dftc_ros.nodes.collision_node',
    'simulation': 'dftc_ros.nodes.simulation',
    'dftc': 'dftc_ros.cli',
}

_DOMAIN_RANGE = range(10, 101)  # Fast DDS / Cyclone port arithmetic is safe up to 101
_session: Dict[str, object] = {}


def ros_required() -> bool:
    """Return True when DFTC_REQUIRE_ROS=1: missing ROS pieces are failures, not skips."""
    return os.environ.get('DFTC_REQUIRE_ROS', '') == '1'


def find_colcon() -> Optional[str]:
    """Return the colcon executable next to ``sys.executable``, else on PATH, else None."""
    beside = Path(sys.executable).parent / 'colcon'
    if beside.is_file() and os.access(beside, os.X_OK):
        return str(beside)
    return shutil.which('colcon')


def _missing_ros_pieces() -> List[str]:
    missing = []
    for name in REQUIRED_ROS_MODULES:
        try:
            importlib.import_module(name)
        except Exception as error:  # ImportError, or a broken C extension
            missing.append(f'{name} ({type(error).__name__}: {error})')
    if find_colcon() is None:
        missing.append(f'colcon (not next to {sys.executable} nor on PATH)')
    return missing


def _claim_domain() -> int:
    """Lock a ROS domain id no other session holds; the lock lives until the process ends."""
    forced = os.environ.get('DFTC_TEST_DOMAIN_ID')
    if forced:
        return int(forced)
    lock_dir = Path(tempfile.gettempdir())
    count = len(_DOMAIN_RANGE)
    start = os.getpid() % count
    for step in range(count):
        domain = _DOMAIN_RANGE[(start + step) % count]
        handle = open(lock_dir / f'dftc_ros_test_domain_{domain}.lock', 'a')
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            handle.close()
            continue
        _session['domain_lock'] = handle
        return domain
    raise pytest.UsageError(
        f'no free ROS domain id in {_DOMAIN_RANGE.start}..{_DOMAIN_RANGE.stop - 1}: '
        f'{count} dftc_ros test sessions hold them; set DFTC_TEST_DOMAIN_ID')


def pytest_configure(config):
    """Register markers, isolate ROS traffic and enforce DFTC_REQUIRE_ROS."""
    config.addinivalue_line('markers', 'linter: ament flake8 / pep257 checks of the package')
    config.addinivalue_line('markers', 'flake8: the ament_flake8 check')
    config.addinivalue_line('markers', 'pep257: the ament_pep257 check')
    config.addinivalue_line('markers', 'ros: needs rclpy and the standard message packages')
    config.addinivalue_line('markers', 'integration: starts dftc_ros executables')
    if ros_required():
        missing = _missing_ros_pieces()
        if missing:
            raise pytest.UsageError(
                'DFTC_REQUIRE_ROS=1 but these cannot be used, so ROS tests would be skipped: '
                + '; '.join(missing))
    domain = _claim_domain()
    log_dir = Path(tempfile.mkdtemp(prefix='dftc_ros_test_logs_'))
    _session['saved_env'] = {key: os.environ.get(key) for key in
                             ('ROS_DOMAIN_ID', 'ROS_AUTOMATIC_DISCOVERY_RANGE', 'ROS_LOG_DIR')}
    _session['domain'] = domain
    _session['log_dir'] = log_dir
    os.environ['ROS_DOMAIN_ID'] = str(domain)
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    os.environ['ROS_LOG_DIR'] = str(log_dir)


def pytest_unconfigure(config):
    """Restore the environment and release the domain lock."""
    for key, value in dict(_session.get('saved_env', {})).items():
        if value is None:
            os.environ.pop(key, None)
        else:
            os.environ[key] = value
    handle = _session.pop('domain_lock', None)
    if handle is not None:
        handle.close()
    log_dir = _session.pop('log_dir', None)
    if log_dir is not None:
        shutil.rmtree(log_dir, ignore_errors=True)


def pytest_report_header(config):
    """Show the isolation settings at the top of the run."""
    return (f'dftc_ros: ROS_DOMAIN_ID={_session.get("domain")} (discovery LOCALHOST), '
            f'DFTC_REQUIRE_ROS={"1" if ros_required() else "0"}')


@pytest.fixture(scope='session')
def ros_domain_id() -> int:
    """Return the ROS domain id of this session (also in ``os.environ['ROS_DOMAIN_ID']``)."""
    return int(_session['domain'])


# ---------------------------------------------------------------------------------------------
# In-process rclpy


@pytest.fixture
def ros_context(ros_domain_id):
    """Yield a private, initialized ``rclpy.context.Context``; shut down afterwards."""
    rclpy = pytest.importorskip('rclpy')
    from rclpy.context import Context

    context = Context()
    rclpy.init(context=context, domain_id=ros_domain_id)
    try:
        yield context
    finally:
        rclpy.try_shutdown(context=context)


class RosHarness:
    """Nodes on one private context and one SingleThreadedExecutor, with deadline spin loops.

    Every node made by :meth:`node` or given to :meth:`add` is destroyed by :meth:`close`
    (the ``ros`` fixture calls it), then the executor is shut down.
    """

    def __init__(self, context, domain_id: int):
        from rclpy.executors import SingleThreadedExecutor

        self.context = context
        self.domain_id = domain_id
        self.executor = SingleThreadedExecutor(context=context)
        self._nodes: List[object] = []

    def node(self, name: str, **kwargs):
        """Create a node on the private context, add it to the executor and return it."""
        from rclpy.node import Node

        return self.add(Node(name, context=self.context, **kwargs))

    def add(self, node):
        """Add an existing node (created with ``context=harness.context``); return it."""
        self.executor.add_node(node)
        self._nodes.append(node)
        return node

    def spin_until(self, predicate: Callable[[], bool], timeout_sec: float = 5.0,
                   step_sec: float = 0.02) -> bool:
        """Spin until ``predicate()`` is true or ``timeout_sec`` passed; return predicate()."""
        deadline = time.monotonic() + timeout_sec
        while not predicate():
            remaining = deadline - time.monotonic()
            if remaining <= 0.0:
                return bool(predicate())
            self.executor.spin_once(timeout_sec=min(step_sec, remaining))
        return True

    def spin_for(self, seconds: float, step_sec: float = 0.02) -> None:
        """Spin for ``seconds`` (to let discovery or late messages happen)."""
        deadline = time.monotonic() + seconds
        while True:
            remaining = deadline - time.monotonic()
            if remaining <= 0.0:
                return
            self.executor.spin_once(timeout_sec=min(step_sec, remaining))

    def wait_for_subscribers(self, publisher, count: int = 1, timeout_sec: float = 5.0) -> bool:
        """Spin until ``publisher`` has matched ``count`` subscriptions (discovery done)."""
        return self.spin_until(lambda: publisher.get_subscription_count() >= count,
                               timeout_sec)

    def close(self) -> None:
        """Destroy every node, then shut the executor down."""
        for node in reversed(self._nodes):
            with contextlib.suppress(Exception):
                self.executor.remove_node(node)
            node.destroy_node()
        self._nodes.clear()
        self.executor.shutdown(timeout_sec=1.0)


@pytest.fixture
def ros(ros_context, ros_domain_id):
    """Yield a :class:`RosHarness` on a private context; destroy everything afterwards."""
    harness = RosHarness(ros_context, ros_domain_id)
    try:
        yield harness
    finally:
        harness.close()


# ---------------------------------------------------------------------------------------------
# Executables as subprocesses


def format_parameter_value(value) -> str:
    """Format a value for ``-p name:=value`` (rcl parses it as YAML)."""
    import yaml

    text = yaml.safe_dump(value, default_flow_style=True).strip()
    if text.endswith('...'):
        text = text[:-3].strip()
    return text


def ros_arguments(parameters: Optional[Mapping[str, object]] = None,
                  params_files: Iterable[Union[str, Path]] = (),
                  remappings: Optional[Mapping[str, str]] = None,
                  log_level: Optional[str] = None) -> List[str]:
    """Return the ``--ros-args ...`` part of a command line (empty list if nothing to say)."""
    args: List[str] = []
    for path in params_files:
        args += ['--params-file', str(path)]
    for name, value in (parameters or {}).items():
        args += ['-p', f'{name}:={format_parameter_value(value)}']
    for source, target in (remappings or {}).items():
        args += ['-r', f'{source}:={target}']
    if log_level:
        args += ['--log-level', log_level]
    return ['--ros-args'] + args if args else []


class RosProcess:
    """One running executable: its command, its log file, and a way to stop it."""

    def __init__(self, name: str, argv: Sequence[str], env: Mapping[str, str], log_path: Path,
                 cwd: Union[str, Path]):
        self.name = name
        self.argv = list(argv)
        self.log_path = log_path
        self._log: IO[bytes] = open(log_path, 'wb')
        self.process = subprocess.Popen(
            self.argv, stdin=subprocess.DEVNULL, stdout=self._log, stderr=subprocess.STDOUT,
            env=dict(env), cwd=str(cwd), start_new_session=True)

    @property
    def pid(self) -> int:
        """Process id (also the id of its process group)."""
        return self.process.pid

    @property
    def returncode(self) -> Optional[int]:
        """Exit status once it ended, else None."""
        return self.process.poll()

    def running(self) -> bool:
        """Whether the process is still alive."""
        return self.process.poll() is None

    def log(self) -> str:
        """Everything the process printed so far (stdout and stderr)."""
        if not self._log.closed:  # stop() closes it; the file stays readable
            self._log.flush()
        return self.log_path.read_text(errors='replace')

    def wait_for_log(self, pattern: str, timeout_sec: float = 10.0) -> Optional['re.Match']:
        """Wait until the log matches regex ``pattern``; None on timeout or early exit."""
        regex = re.compile(pattern)
        deadline = time.monotonic() + timeout_sec
        while True:
            match = regex.search(self.log())
            if match or not self.running() or time.monotonic() >= deadline:
                return match or regex.search(self.log())
            time.sleep(0.05)

    def stop(self, timeout_sec: float = 5.0) -> int:
        """SIGINT its process group (a node's clean shutdown), then SIGTERM, then SIGKILL.

        Returns:
            The exit status.

        """
        for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGKILL):
            if not self.running():
                break
            with contextlib.suppress(ProcessLookupError):
                os.killpg(self.process.pid, sig)
            with contextlib.suppress(subprocess.TimeoutExpired):
                self.process.wait(timeout=timeout_sec)
        code = self.process.wait()
        self._log.close()
        return code


class ProcessLauncher:
    """Start dftc_ros executables (or any command) with ``--ros-args`` in the test domain."""

    def __init__(self, log_dir: Path, domain_id: int):
        self.log_dir = log_dir
        self.domain_id = domain_id
        self.processes: List[RosProcess] = []

    def environment(self, extra: Optional[Mapping[str, str]] = None) -> Dict[str, str]:
        """Return the environment children get: this session's ROS isolation, unbuffered logs.

        The repository root is put first on PYTHONPATH so ``python -m dftc_ros...`` runs the
        source tree.
        """
        env = dict(os.environ)
        env['ROS_DOMAIN_ID'] = str(self.domain_id)
        env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
        env['PYTHONUNBUFFERED'] = '1'
        env['RCUTILS_LOGGING_BUFFERED_STREAM'] = '0'
        env['RCUTILS_COLORIZED_OUTPUT'] = '0'
        path = [str(REPO_ROOT)] + [p for p in env.get('PYTHONPATH', '').split(os.pathsep) if p]
        env['PYTHONPATH'] = os.pathsep.join(path)
        env.update(extra or {})
        return env

    def command(self, executable: str, arguments: Sequence[str] = ()) -> List[str]:
        """Return the argv for an executable name of setup.py, a path, or a module ``-m``."""
        if executable in EXECUTABLE_MODULES:
            return [sys.executable, '-m', EXECUTABLE_MODULES[executable]] + list(arguments)
        return [executable] + list(arguments)

    def start(self, executable: str, arguments: Sequence[str] = (),
              parameters: Optional[Mapping[str, object]] = None,
              params_files: Iterable[Union[str, Path]] = (),
              remappings: Optional[Mapping[str, str]] = None,
              env: Optional[Mapping[str, str]] = None, name: Optional[str] = None,
              cwd: Union[str, Path, None] = None) -> RosProcess:
        """Start ``executable`` with ``arguments`` then ``--ros-args`` and return it.

        ``executable`` is a name from setup.py (``physics_node``, ``collision_node``,
        ``simulation``, ``dftc``: run as ``python -m`` from the source tree) or a command path.
        """
        argv = self.command(executable, list(arguments) + ros_arguments(
            parameters, params_files, remappings))
        label = name or Path(executable).name
        log_path = self.log_dir / f'{len(self.processes):02d}_{label}.log'
        process = RosProcess(label, argv, self.environment(env), log_path,
                             cwd if cwd is not None else REPO_ROOT)
        self.processes.append(process)
        return process

    def stop_all(self) -> Dict[str, int]:
        """Stop every process still running (last started first); return exit codes by name."""
        codes = {}
        for process in reversed(self.processes):
            codes[f'{process.name}[{process.pid}]'] = process.stop()
        return codes

    def logs(self) -> str:
        """All logs, each under a header line with its command."""
        parts = []
        for process in self.processes:
            parts.append(f'----- {process.name} (pid {process.pid}, exit {process.returncode})'
                         f': {" ".join(process.argv)}\n{process.log()}')
        return '\n'.join(parts)


@pytest.hookimpl(tryfirst=True, hookwrapper=True)
def pytest_runtest_makereport(item, call):
    """Keep each phase's report on the item so fixtures can see whether the test failed."""
    outcome = yield
    report = outcome.get_result()
    setattr(item, f'report_{report.when}', report)


@pytest.fixture
def ros_process(request, tmp_path, ros_domain_id):
    """Yield a :class:`ProcessLauncher`; stop its processes and print their logs on failure."""
    launcher = ProcessLauncher(tmp_path, ros_domain_id)
    try:
        yield launcher
    finally:
        launcher.stop_all()
        report = getattr(request.node, 'report_call', None)
        if report is None or report.failed:
            print(launcher.logs())
