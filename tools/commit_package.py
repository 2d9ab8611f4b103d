"""``watercraft_vision`` as it was at another commit, importable beside this tree's.

The speed tools time this tree and another commit in one process, alternating frame by
frame, so that a loaded or throttled machine slows both alike: ``git archive`` unpacks the
other commit's ``watercraft_vision`` under a name of its own, with its imports renamed.
"""

import importlib
from pathlib import Path
import subprocess
import sys

ROOT = Path(__file__).resolve().parents[1]


def package_at(commit, where, module):
    """The module ``watercraft_vision.<module>`` of ``commit``, unpacked under ``where``."""
    name = 'watercraft_vision_' + commit[:10].replace('/', '_').replace('.', '_')
    target = Path(where) / name
    if not target.exists():
        archive = subprocess.run(['git', '-C', str(ROOT), 'archive', commit,
                                  'watercraft_vision'], check=True, capture_output=True).stdout
        subprocess.run(['tar', '-x', '-C', str(where)], input=archive, check=True)
        (Path(where) / 'watercraft_vision').rename(target)
        for path in target.rglob('*.py'):
            path.write_text(path.read_text().replace('watercraft_vision', name))
    if str(where) not in sys.path:
        sys.path.insert(0, str(where))
    return importlib.import_module(f'{name}.{module}')
