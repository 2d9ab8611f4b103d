"""Commands stopped by a key, a script's quit, Ctrl-C or SIGTERM exit 0, close what they
write and leave no Fast DDS shared-memory segment behind."""

from pathlib import Path
import shutil
import signal

import pytest

from exit_probe import ExitProbe

ROOT = Path(__file__).resolve().parent.parent


def _watercraft():
    return shutil.which('watercraft')


@pytest.mark.parametrize('how', ['q', 'script quit', 'SIGINT', 'SIGTERM'])
def test_teleop_exits_cleanly(how):
    command = [_watercraft(), 'teleop']
    if how == 'script quit':
        command += ['--script', '0 faster; 0.3 quit']
    probe = ExitProbe(command)
    if how != 'script quit':
        probe.wait_output('Keys:')
    if how == 'q':
        probe.send('wq')
    elif how != 'script quit':
        probe.stop(getattr(signal, how))
    code, text, left = probe.finish()
    assert code == 0, text
    assert 'terminate called' not in text
    assert left == [], f'shared-memory segments left: {left}'


def test_replay_interrupted_closes_its_bag_and_leaves_nothing_beside_it(tmp_path):
    out = tmp_path / 'interrupted'
    # a tenth of the recorded rate: the replay is surely still playing when interrupted
    probe = ExitProbe([_watercraft(), 'replay', str(ROOT / 'bags' / 'turn_crossing'),
                       '--out', str(out), '--rate', '0.1'])
    probe.wait_output('replay: playing', timeout_s=120)
    probe.stop(signal.SIGINT)
    code, text, left = probe.finish(timeout_s=120)
    assert code == 0, text
    assert 'terminate called' not in text
    assert 'INTERRUPTED' in text
    assert (out / 'metadata.yaml').is_file() and (out / 'replay_summary.json').is_file()
    assert sorted(p.name for p in tmp_path.iterdir()) == ['interrupted'], 'nothing beside'
    assert (out / 'logs' / 'psi_node.stderr.log').is_file()
    assert left == [], f'shared-memory segments left: {left}'
