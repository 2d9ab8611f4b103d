"""``./bootstrap run``: its temporary ROS log folder goes away with it; the child's status
and a SIGTERM pass through."""

import os
from pathlib import Path
import signal
import subprocess
import sys

from watercraft_msgs_py.testing import wait_for

ROOT = Path(__file__).resolve().parent.parent
PRINT_LOG_DIR = 'import os; print(os.environ["ROS_LOG_DIR"], flush=True)'


def _env(**extra):
    env = {k: v for k, v in os.environ.items() if k != 'ROS_LOG_DIR'}
    env.update(extra)
    return env


def test_the_temporary_log_folder_is_removed_and_the_status_kept():
    result = subprocess.run([str(ROOT / 'bootstrap'), 'run', sys.executable, '-c',
                             PRINT_LOG_DIR + '; raise SystemExit(3)'],
                            capture_output=True, text=True, env=_env(), timeout=300)
    assert result.returncode == 3, result.stderr
    log_dir = Path(result.stdout.strip())
    assert log_dir.name.startswith('watercraft_roslog.')
    assert not log_dir.exists()


def test_a_log_folder_of_the_user_is_kept(tmp_path):
    mine = tmp_path / 'my_logs'
    mine.mkdir()
    result = subprocess.run([str(ROOT / 'bootstrap'), 'run', sys.executable, '-c',
                             PRINT_LOG_DIR], capture_output=True, text=True,
                            env=_env(ROS_LOG_DIR=str(mine)), timeout=300)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == str(mine) and mine.is_dir()


def test_sigterm_reaches_the_command_and_the_folder_goes(tmp_path):
    out = tmp_path / 'out.txt'
    child = ('import signal, sys, threading; ' + PRINT_LOG_DIR + '; '
             'signal.signal(signal.SIGTERM, lambda *a: sys.exit(7)); threading.Event().wait()')
    with open(out, 'w') as stream:
        proc = subprocess.Popen([str(ROOT / 'bootstrap'), 'run', sys.executable, '-c', child],
                                stdout=stream, stderr=subprocess.DEVNULL, env=_env())
    try:
        wait_for(lambda: out.read_text().strip() or proc.poll() is not None, 120,
                 description='the command started')
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(60) == 7
    finally:
        if proc.poll() is None:
            proc.terminate()
            proc.wait(30)
    assert not Path(out.read_text().strip()).exists()


def test_ctrl_c_reaches_the_command():
    # a terminal's Ctrl-C: SIGINT to the whole foreground process group
    child = ('import signal, sys, threading; print(signal.getsignal(signal.SIGINT), '
             'flush=True); threading.Event().wait()')
    proc = subprocess.Popen([str(ROOT / 'bootstrap'), 'run', sys.executable, '-c', child],
                            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True,
                            env=_env(), start_new_session=True)
    try:
        first = proc.stdout.readline()
        assert 'default_int_handler' in first, f'SIGINT not handled by the command: {first}'
        os.killpg(proc.pid, signal.SIGINT)
        assert proc.wait(60) == 130   # the command died of its KeyboardInterrupt
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGTERM)
            proc.wait(30)
