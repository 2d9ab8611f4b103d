"""Find the package's own files (config, launch, bags) wherever it is installed.

One helper, three places, in order: the ament index (a colcon install or a
sourced ROS workspace), ``sys.prefix/share/watercraft`` (``pip install .``), then the source
tree (``pip install -e .`` installs no data files).
"""

import os
from pathlib import Path
import sys

PACKAGE = 'watercraft'
SOURCE_ROOT = Path(__file__).resolve().parent.parent


def _ament_share():
    try:
        from ament_index_python.packages import get_package_share_directory
        from ament_index_python.packages import PackageNotFoundError
    except ImportError:
        return None
    try:
        return Path(get_package_share_directory(PACKAGE))
    except (PackageNotFoundError, ValueError, LookupError, OSError):
        return None


def share_candidates():
    """The share directories to look in, best first (existing ones only)."""
    candidates = [_ament_share(), Path(sys.prefix) / 'share' / PACKAGE, SOURCE_ROOT]
    seen = []
    for candidate in candidates:
        if candidate is not None and candidate.is_dir() and candidate not in seen:
            seen.append(candidate)
    return seen


def find_share_file(*parts):
    """Return the path of ``share/watercraft/<parts>``, e.g. ``('config', 'watercraft.yaml')``.

    Raises
    ------
    FileNotFoundError
        When no installed or source copy exists; the message lists where it looked.
    """
    relative = Path(*parts)
    looked = []
    for base in share_candidates():
        path = base / relative
        looked.append(str(path))
        if path.exists():
            return path
    raise FileNotFoundError(
        f'{relative} not found; looked in: {", ".join(looked) or "(no share directory)"}')


def default_fastdds_profile():
    """The Fast DDS profile with a large shared-memory segment for camera images."""
    return find_share_file('config', 'fastdds_profile.xml')


def shared_data_dir():
    """``../shared/data`` beside the repository (or $WATERCRAFT_DATA), or None if absent."""
    env = os.environ.get('WATERCRAFT_DATA')
    path = Path(env) if env else SOURCE_ROOT.parent / 'shared' / 'data'
    return path if path.is_dir() else None
