"""Node processes for tests, replays and demos: start console scripts, stop them by PID.

``NodeProcess`` runs a command such as ``['psi_node', '--ros-args', '-r',
'__ns:=/watercraft']`` as a child in its own process group (a Ctrl-C in the terminal reaches
only the parent, which then stops its children in order), with the isolated ROS environment
of ``ros_env`` (localhost discovery, this run's domain), and its stderr (where ROS logs go)
captured to a file. ``stop()`` sends SIGINT to the child's own PID, then SIGTERM: never
SIGKILL, which would leave Fast DDS shared-memory files behind.

The ``wait_for_*`` helpers poll rclpy's graph API with a deadline; they need a node but no
spinning (the graph cache is filled by the middleware's own threads).
"""

import os
from pathlib import Path
import shutil
import signal
import subprocess
import sys
import tempfile
import time

from watercraft_msgs_py.ros_env import isolated_ros_env


class NodeProcessError(RuntimeError):
    """A node process that would not start or stop; the message includes its stderr tail."""


def resolve_command(command):
    """Resolve ``command[0]`` on PATH or beside the running interpreter (the venv's bin)."""
    command = [str(c) for c in command]
    if not command:
        raise ValueError('empty command')
    exe = command[0]
    if os.sep in exe:
        return command
    search = os.pathsep.join([os.path.dirname(sys.executable),
                              os.path.join(sys.prefix, 'bin'),
                              os.path.join(sys.prefix, 'lib', 'watercraft'),
                              os.environ.get('PATH', '')])
    found = shutil.which(exe, path=search)
    if found is None:
        raise NodeProcessError(f'command {exe!r} not found (is the package installed in this '
                               'environment?)')
    return [found] + command[1:]


class NodeProcess:
    """A child process (typically a node's console script), stopped by its PID.

    Parameters
    ----------
    command : list of str
        Program and arguments; the program is looked up on PATH and in the venv's bin.
    env : dict, optional
        Variables added to (or overriding) the isolated ROS environment.
    name : str, optional
        Label for messages and log file names (default: the program name).
    log_dir : str or Path, optional
        Where ``<name>.stderr.log`` and ``<name>.stdout.log`` go (default: a temp folder).
    cwd : str or Path, optional
        Working directory of the child.
    inherit_output : bool
        The child writes to this process's stdout and stderr (a terminal shows its log)
        instead of the log files; ``tail()`` then has nothing to show.
    inherit_stdin : bool
        The child reads this process's stdin (keys in a terminal) instead of /dev/null.

    Examples
    --------
    >>> with NodeProcess(['psi_node', '--ros-args', '-r', '__ns:=/watercraft']) as proc:
    ...     wait_for_topic(node, '/watercraft/vision/psi', timeout_s=10)  # doctest: +SKIP
    """

    def __init__(self, command, env=None, name=None, log_dir=None, cwd=None,
                 inherit_output=False, inherit_stdin=False):
        self.command = [str(c) for c in command]
        self.name = name or Path(self.command[0]).name
        self.extra_env = dict(env or {})
        self.cwd = cwd
        self.inherit_output = inherit_output
        self.stdin = None if inherit_stdin else subprocess.DEVNULL
        self.log_dir = Path(log_dir) if log_dir else Path(
            tempfile.mkdtemp(prefix=f'watercraft_{self.name}_'))
        self.stderr_path = self.log_dir / f'{self.name}.stderr.log'
        self.stdout_path = self.log_dir / f'{self.name}.stdout.log'
        self.process = None
        self.returncode = None

    def start(self):
        """Start the child in a new session (own process group); return self."""
        if self.process is not None:
            raise NodeProcessError(f'{self.name} already started')
        env = isolated_ros_env()
        env.update(self.extra_env)
        env.setdefault('PYTHONUNBUFFERED', '1')
        command = resolve_command(self.command)
        if self.inherit_output:
            self.process = subprocess.Popen(command, env=env, cwd=self.cwd, stdin=self.stdin,
                                            start_new_session=True)
            return self
        self.log_dir.mkdir(parents=True, exist_ok=True)
        with open(self.stderr_path, 'wb') as err, open(self.stdout_path, 'wb') as out:
            self.process = subprocess.Popen(
                command, env=env, cwd=self.cwd, stdin=self.stdin, stdout=out,
                stderr=err, start_new_session=True)
        return self

    @property
    def pid(self):
        return None if self.process is None else self.process.pid

    def poll(self):
        """Exit status, or None while running."""
        if self.process is None:
            return None
        self.returncode = self.process.poll()
        return self.returncode

    @property
    def running(self):
        return self.process is not None and self.poll() is None

    def stderr_text(self):
        try:
            return self.stderr_path.read_text(errors='replace')
        except OSError:
            return ''

    def stdout_text(self):
        try:
            return self.stdout_path.read_text(errors='replace')
        except OSError:
            return ''

    def tail(self, lines=20):
        """The last lines of the child's stderr, for error messages."""
        return '\n'.join(self.stderr_text().splitlines()[-lines:])

    def wait(self, timeout=None):
        """Wait for the child to exit; return its status (TimeoutExpired after timeout)."""
        self.returncode = self.process.wait(timeout)
        return self.returncode

    def send_signal(self, sig):
        """Send ``sig`` to the child's own PID (not its group), if it still runs."""
        if self.running:
            os.kill(self.process.pid, sig)

    def stop(self, timeout=10.0):
        """Stop the child: SIGINT, then SIGTERM after ``timeout`` s; return its exit status.

        Raises
        ------
        NodeProcessError
            It still runs ``timeout`` s after SIGTERM (it is left running: never SIGKILL).
        """
        if self.process is None:
            return None
        for sig in (signal.SIGINT, signal.SIGTERM):
            if self.poll() is not None:
                return self.returncode
            os.kill(self.process.pid, sig)
            try:
                return self.wait(timeout)
            except subprocess.TimeoutExpired:
                continue
        raise NodeProcessError(f'{self.name} (pid {self.process.pid}) did not stop after '
                               f'SIGINT and SIGTERM; stderr:\n{self.tail()}')

    def check_running(self):
        """Raise NodeProcessError with the stderr tail if the child has exited."""
        if self.process is None:
            raise NodeProcessError(f'{self.name} was not started')
        if self.poll() is not None:
            raise NodeProcessError(f'{self.name} exited with status {self.returncode}; '
                                   f'stderr:\n{self.tail()}')

    def __enter__(self):
        if self.process is None:
            self.start()
        return self

    def __exit__(self, *exc):
        self.stop()
        return False

    def __repr__(self):
        state = 'not started' if self.process is None else (
            'running' if self.running else f'exited {self.returncode}')
        return f'NodeProcess({self.name!r}, pid={self.pid}, {state})'


# -- graph waits ---------------------------------------------------------------------------


def _wait(predicate, timeout_s, what, interval_s=0.02, processes=()):
    deadline = time.monotonic() + timeout_s
    while True:
        value = predicate()
        if value:
            return value
        for proc in processes:
            proc.check_running()
        if time.monotonic() >= deadline:
            raise TimeoutError(f'{what} not seen within {timeout_s:.1f} s')
        time.sleep(interval_s)


def wait_for_topic(node, topic, timeout_s=10.0, msgtype=None, publishers=1, processes=()):
    """Wait until ``topic`` has at least ``publishers`` publishers (of ``msgtype`` if given).

    Parameters
    ----------
    node : rclpy Node
        Any node on the context whose graph is watched.
    topic : str
        Absolute topic name.
    msgtype : str, optional
        ``'pkg/msg/Name'`` the topic must have.
    processes : iterable of NodeProcess
        Fail at once (with its stderr) if one of them has died meanwhile.

    Returns
    -------
    list of str
        The topic's types.

    Raises
    ------
    TimeoutError, NodeProcessError
    """

    def ready():
        types = dict(node.get_topic_names_and_types()).get(topic)
        if not types or (msgtype is not None and msgtype not in types):
            return None
        return types if node.count_publishers(topic) >= publishers else None

    return _wait(ready, timeout_s, f'{publishers} publisher(s) on {topic}',
                 processes=processes)


def wait_for_subscribers(node, topic, count=1, timeout_s=10.0, processes=()):
    """Wait until ``topic`` has at least ``count`` subscriptions in the graph."""
    return _wait(lambda: node.count_subscribers(topic) >= count, timeout_s,
                 f'{count} subscriber(s) on {topic}', processes=processes)


def wait_for_node(node, name, namespace='/', timeout_s=10.0, processes=()):
    """Wait until a node ``namespace/name`` is in the graph."""
    namespace = namespace if namespace.startswith('/') else '/' + namespace

    def ready():
        return (name, namespace) in node.get_node_names_and_namespaces()

    return _wait(ready, timeout_s, f'node {namespace.rstrip("/")}/{name}',
                 processes=processes)


def wait_for_matched(endpoint, count=1, timeout_s=10.0, processes=()):
    """Wait until an rclpy publisher (subscription) has ``count`` matched peers."""
    if hasattr(endpoint, 'get_subscription_count'):
        def ready():
            return endpoint.get_subscription_count() >= count
        what = f'{count} subscriber(s) matched on {endpoint.topic_name}'
    else:
        def ready():
            return endpoint.get_publisher_count() >= count
        what = f'{count} publisher(s) matched on {endpoint.topic_name}'
    return _wait(ready, timeout_s, what, processes=processes)
