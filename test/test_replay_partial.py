"""Replay of a bag with only the camera image and a heading, and re-runs into an output."""

from pathlib import Path
import shutil
import subprocess

import pytest

from watercraft_msgs_py.bag import bag_info
from watercraft_msgs_py.bag import BagWriter
from watercraft_msgs_py.bag import read_messages
from watercraft_msgs_py.cli import CommandError
from watercraft_msgs_py.ros_env import isolated_ros_env
from watercraft_vision.tools.replay import _prepare_out

ROOT = Path(__file__).resolve().parent.parent
KEEP = ('/watercraft/camera/image_raw', '/watercraft/compass/heading_deg')


@pytest.fixture
def image_only_bag(tmp_path):
    source = ROOT / 'bags' / 'turn_crossing'
    types = {t.name: t.msgtype for t in bag_info(source).topics}
    bag = tmp_path / 'image_only'
    with BagWriter(bag) as writer:
        for name in KEEP:
            writer.add_topic(name, types[name])
        for topic, _, stamp, msg in read_messages(source, topics=list(KEEP)):
            writer.write(topic, stamp, msg)
    return bag


def _replay(bag, out, *extra):
    return subprocess.run([shutil.which('watercraft'), 'replay', str(bag), '--out', str(out),
                           *extra], capture_output=True, text=True, env=isolated_ros_env(),
                          timeout=300)


def test_a_bag_without_camera_info_replays_to_its_summary(image_only_bag, tmp_path):
    out = tmp_path / 'out'
    result = _replay(image_only_bag, out)
    assert result.returncode == 0, result.stdout + result.stderr
    assert 'replay: 10 camera frames in' in result.stdout
    assert (out / 'replay_summary.json').is_file()
    traces = sorted((out / 'pictures').glob('otsu_trace_*.png'))
    assert traces, 'the Otsu traces are drawn with the default field of view'
    # a second run into the same output is refused with the way out; --force replaces it
    again = _replay(image_only_bag, out)
    assert again.returncode == 2
    assert again.stderr.strip().splitlines() == [
        f'watercraft: error: {out} holds a previous replay; add --force to replace it, or '
        'choose another --out']
    forced = _replay(image_only_bag, out, '--force')
    assert forced.returncode == 0, forced.stdout + forced.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ['image_only', 'out']


def test_force_never_removes_a_folder_that_is_not_a_replay(tmp_path):
    precious = tmp_path / 'notes'
    precious.mkdir()
    (precious / 'todo.txt').write_text('keep me')
    with pytest.raises(CommandError, match='not a previous replay'):
        _prepare_out(precious, force=True)
    assert (precious / 'todo.txt').read_text() == 'keep me'
    empty = tmp_path / 'empty'
    empty.mkdir()
    assert _prepare_out(empty) == empty and not empty.exists()
