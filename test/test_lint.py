"""The ROS 2 linters' settings are the house style (ruff): 99 columns, single quotes, the
Google import order with one import per line, pycodestyle's blank-line rules."""

from pathlib import Path
import subprocess
import sys

ROOT = Path(__file__).resolve().parent.parent


def test_ruff_passes_on_the_whole_tree():
    result = subprocess.run(
        [sys.executable, '-m', 'ruff', 'check', '--no-cache', str(ROOT)],
        capture_output=True, text=True, cwd=ROOT)
    assert result.returncode == 0, f'ruff found style errors:\n{result.stdout}{result.stderr}'


def test_ruff_config_is_the_ros_style():
    config = (ROOT / 'pyproject.toml').read_text()
    assert 'line-length = 99' in config
    assert 'inline-quotes = "single"' in config


def test_ruff_config_checks_import_order_and_blank_lines():
    config = (ROOT / 'pyproject.toml').read_text()
    for rule in ('"I"', '"E301"', '"E302"', '"E303"', '"E304"', '"E305"', '"E306"'):
        assert rule in config, rule
    assert 'force-single-line = true' in config
    assert 'force-sort-within-sections = true' in config
