"""Run a command, stop it (a key, Ctrl-C, SIGTERM) and count the shared memory it left.

Fast DDS keeps its shared-memory segments in /dev/shm and removes them only when the
participant is destroyed; a process that aborts at exit leaves them.  Other programs on the
machine use /dev/shm too, so as root the command runs in a mount namespace of its own with a
private /dev/shm (a tmpfs), counted after the command ends; elsewhere the count is of the
segments that appeared during the run and are still there.
"""

import os
from pathlib import Path
import shutil
import signal
import subprocess
import sys
import tempfile

from watercraft_msgs_py.ros_env import isolated_ros_env
from watercraft_msgs_py.testing import wait_for

# Runs inside the private mount namespace: mount the tmpfs, run the command as a child,
# pass SIGINT / SIGTERM on to it, then count the segments it left.
_WRAPPER = r"""
import os, signal, subprocess, sys
subprocess.run(['mount', '-t', 'tmpfs', 'tmpfs', '/dev/shm'], check=True)
child = subprocess.Popen(sys.argv[2:])
for sig in (signal.SIGINT, signal.SIGTERM):
    signal.signal(sig, lambda s, f: child.send_signal(s))
code = child.wait()
left = [n for n in os.listdir('/dev/shm') if 'fastrtps' in n]
with open(sys.argv[1], 'w') as f:
    f.write('\n'.join(left))
sys.exit(code if code >= 0 else 128 - code)
"""


def _private_shm_available():
    if os.geteuid() != 0 or shutil.which('unshare') is None:
        return False
    probe = subprocess.run(['unshare', '-m', '--propagation', 'private', 'true'],
                           capture_output=True)
    return probe.returncode == 0


def _segments():
    return {n for n in os.listdir('/dev/shm') if 'fastrtps' in n}


class ExitProbe:
    """``command`` started with a pipe on stdin and its output in a file.

    ``wait_output(text)`` waits for ``text`` in the output; ``stop(signal)`` or
    ``send(keys)`` ends it; ``finish()`` returns (exit status, output, segments left).
    """

    def __init__(self, command, cwd=None, env=None):
        self.dir = Path(tempfile.mkdtemp(prefix='exit_probe_'))
        self.output = self.dir / 'output.txt'
        self.count_file = self.dir / 'segments.txt'
        self.private = _private_shm_available()
        self.before = _segments()
        full_env = isolated_ros_env()
        full_env.update(env or {})
        full_env.setdefault('PYTHONUNBUFFERED', '1')
        argv = [str(c) for c in command]
        if self.private:
            argv = ['unshare', '-m', '--propagation', 'private', sys.executable, '-c',
                    _WRAPPER, str(self.count_file)] + argv
        with open(self.output, 'wb') as out:
            self.process = subprocess.Popen(argv, stdin=subprocess.PIPE, stdout=out,
                                            stderr=subprocess.STDOUT, cwd=cwd, env=full_env)

    def text(self):
        return self.output.read_text(errors='replace')

    def wait_output(self, text, timeout_s=60.0):
        wait_for(lambda: text in self.text() or self.process.poll() is not None, timeout_s,
                 description=f'{text!r} in the output')
        assert text in self.text(), f'exited {self.process.poll()} before {text!r}:\n' \
            + self.text()

    def send(self, keys):
        self.process.stdin.write(keys.encode())
        self.process.stdin.flush()

    def stop(self, sig=signal.SIGINT):
        self.process.send_signal(sig)

    def finish(self, timeout_s=60.0):
        try:
            code = self.process.wait(timeout_s)
        except subprocess.TimeoutExpired:
            self.process.terminate()
            self.process.wait(15)
            raise AssertionError('did not exit in time:\n' + self.text()) from None
        self.process.stdin.close()
        if self.private:
            left = [n for n in self.count_file.read_text().split('\n') if n]
        else:
            left = sorted(_segments() - self.before)
        text = self.text()
        shutil.rmtree(self.dir, ignore_errors=True)
        return code, text, left
