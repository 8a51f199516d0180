"""Shared fixtures of the workspace tests.

Run the tests with ``./maglev test [pytest args]``: it builds what changed and
sets the ROS environment (AMENT_PREFIX_PATH, PYTHONPATH, LD_LIBRARY_PATH,
ROS_DOMAIN_ID, ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST) before pytest starts.

Fixtures:

``repo_root``
    the repository root (a ``Path``).
``config_dir``
    ``repo_root / 'config'``.
``ros_env``
    a copy of ``os.environ`` to pass to child processes; fails the test with a
    clear message when pytest was not started through ``./maglev test``.
``ros_process``
    a factory that starts a child process (a node, an installed executable,
    a launch script) with the ROS environment and guarantees it and everything
    it started are stopped at the end of the test::

        def test_controller_starts(ros_process, repo_root):
            node = ros_process([repo_root / 'install/maglev_control/lib/maglev_control/controller',
                                '--ros-args', '--params-file', repo_root / 'config/controller.yaml'])
            assert node.wait_for_output('<a line the node logs>', timeout=10), node.output()

    Installed executables live in ``install/<pkg>/lib/<pkg>/<name>``; a module
    can also be run as ``[sys.executable, '-m', 'maglev_sim.sim_node']``.
"""

import itertools
import os
import signal
import subprocess
import time
from pathlib import Path

import pytest

REPO_ROOT = Path(__file__).resolve().parent.parent

# DDS discovery stays on this host whatever started pytest (a hard rule for
# this machine); in-process rclpy reads these at rclpy.init().
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.pop('ROS_STATIC_PEERS', None)


class ManagedProcess:
    """A child process in a process group of its own, whose output goes to a log file.

    ``stop()`` ends the whole group: SIGINT (a ROS node's clean shutdown), then
    SIGTERM, then SIGKILL, each after a timeout, and reaps the child. It is
    idempotent and also used as the context manager's exit.
    """

    def __init__(self, args, env, log_path: Path, cwd=None,
                 sigint_timeout: float = 5.0, sigterm_timeout: float = 3.0):
        self.args = [str(a) for a in args]
        self.log_path = Path(log_path)
        self.sigint_timeout = sigint_timeout
        self.sigterm_timeout = sigterm_timeout
        with open(self.log_path, 'wb') as log:
            self.popen = subprocess.Popen(self.args, env=env, cwd=cwd, stdin=subprocess.DEVNULL,
                                          stdout=log, stderr=subprocess.STDOUT,
                                          start_new_session=True)
        self.pgid = self.popen.pid  # start_new_session: the child leads its own group

    def __enter__(self):
        return self

    def __exit__(self, *exc_info):
        self.stop()

    @property
    def returncode(self):
        """Exit status of the child (None while it runs; -N when killed by signal N)."""
        return self.popen.poll()

    def output(self) -> str:
        """Everything the process printed so far (stdout and stderr)."""
        return self.log_path.read_text(errors='replace')

    def wait_for_output(self, text: str, timeout: float) -> bool:
        """Wait until `text` appears in the output; False on timeout or if the process exits."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if text in self.output():
                return True
            if self.popen.poll() is not None:
                return text in self.output()
            time.sleep(0.05)
        return False

    def group_members(self) -> list:
        """Pids of the live (not zombie) processes of the group."""
        members = []
        for entry in Path('/proc').iterdir():
            if not entry.name.isdigit():
                continue
            try:
                stat = (entry / 'stat').read_text()
            except OSError:  # the process ended meanwhile
                continue
            # Fields after the parenthesised command name: state, ppid, pgrp, ...
            state, _, pgrp = stat.rpartition(')')[2].split()[:3]
            if int(pgrp) == self.pgid and state != 'Z':
                members.append(int(entry.name))
        return members

    def stop(self):
        """Stop the whole process group (SIGINT, SIGTERM, SIGKILL) and reap the child.

        Returns the child's exit status.
        """
        for sig, timeout in ((signal.SIGINT, self.sigint_timeout),
                             (signal.SIGTERM, self.sigterm_timeout),
                             (signal.SIGKILL, 5.0)):
            self.popen.poll()
            if not self.group_members():
                break
            try:
                os.killpg(self.pgid, sig)
            except ProcessLookupError:
                break
            deadline = time.monotonic() + timeout
            while time.monotonic() < deadline:
                self.popen.poll()
                if not self.group_members():
                    break
                time.sleep(0.05)
        return self.popen.wait()


@pytest.fixture(scope='session')
def repo_root() -> Path:
    return REPO_ROOT


@pytest.fixture(scope='session')
def config_dir(repo_root) -> Path:
    return repo_root / 'config'


@pytest.fixture
def ros_env(repo_root) -> dict:
    """A copy of the environment that ./maglev test set up, for child processes."""
    prefixes = os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep)
    if str(repo_root / 'install' / 'maglev_msgs') not in prefixes:
        pytest.fail('the ROS environment is not set: run the tests with ./maglev test')
    return dict(os.environ)


#: executables of the simulated graph: the nodes, and the process hosting them composed
GRAPH_EXECUTABLES = (("maglev_sim", "sim"), ("maglev_estimator", "estimator"),
                     ("maglev_control", "controller"), ("maglev_bringup", "composed"))


@pytest.fixture
def graph_nodes(repo_root):
    """Skip the test unless every executable of the simulated graph is installed."""
    from maglev_bringup import graph as G

    missing = []
    for pkg, exe in GRAPH_EXECUTABLES:
        try:
            G.find_executable(pkg, exe, repo_root)
        except G.GraphError:
            missing.append(f"{pkg}/{exe}")
    if missing:
        pytest.skip("node executables not installed yet: " + ", ".join(missing))


_SESSIONS = itertools.count()


@pytest.fixture
def lockstep_session(repo_root, ros_env, tmp_path, graph_nodes):
    """A lockstep graph (one process per node) in a namespace of its own, a RigClient and a
    demo ``Session`` on it, as ``(graph, client, session)``; the client is closed and the
    graph stopped after the test (``graph.stop()`` is idempotent: a test may call it)."""
    from maglev_bringup import graph as G
    from maglev_bringup.commands.demo import Session

    graph = G.Graph(G.sim_graph("lockstep", "sim", root=repo_root),
                    namespace=f"lockstep_{os.getpid()}_{next(_SESSIONS)}",
                    env=ros_env, root=repo_root, log_dir=tmp_path / "logs")
    client = None
    try:
        graph.start()
        client = G.RigClient(graph.namespace, use_sim_time=True)
        yield graph, client, Session(client, graph, timeout=850.0)
    finally:
        if client is not None:
            client.close()
        graph.stop()


@pytest.fixture
def ros_process(ros_env, tmp_path):
    """Factory ``ros_process(args, env=None, cwd=None, **timeouts) -> ManagedProcess``.

    `env` defaults to `ros_env`. Every process started through it is stopped
    (whole process group: SIGINT, SIGTERM, SIGKILL) and reaped when the test
    ends, pass or fail. Its output is in ``process.output()`` (and in the
    test's tmp_path).
    """
    started = []

    def start(args, env=None, cwd=None, **timeouts) -> ManagedProcess:
        log_path = tmp_path / f'{len(started):02d}-{Path(str(args[0])).name}.log'
        process = ManagedProcess(args, ros_env if env is None else env, log_path, cwd=cwd,
                                 **timeouts)
        started.append(process)
        return process

    yield start
    for process in reversed(started):
        process.stop()
