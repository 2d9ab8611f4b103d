"""Node and CLI processes run OpenBLAS on one thread unless told otherwise."""

import os
import subprocess
import sys

import pytest

CHECK = ('import sys, os; import {module}; '
         'print(os.environ.get("OPENBLAS_NUM_THREADS"))')


def _run(code, **env_changes):
    env = {k: v for k, v in os.environ.items() if k != 'OPENBLAS_NUM_THREADS'}
    env.update(env_changes)
    return subprocess.run([sys.executable, '-c', code], env=env, capture_output=True,
                          text=True, timeout=60, check=True).stdout.strip()


@pytest.mark.parametrize('module', ['watercraft_vision.nodes', 'watercraft_control.nodes',
                                    'watercraft_vision.tools'])
def test_one_thread_unless_the_environment_says_otherwise(module):
    assert _run(CHECK.format(module=module)) == '1'
    assert _run(CHECK.format(module=module), OPENBLAS_NUM_THREADS='3') == '3'


def test_set_before_numpy_loads_openblas():
    # OpenBLAS reads the variable once, when numpy loads it: the packages a node process
    # imports before its node module must not import numpy.
    code = ('import sys; import watercraft_vision.nodes, watercraft_control.nodes, '
            'watercraft_vision.tools; print("numpy" in sys.modules, "cv2" in sys.modules)')
    assert _run(code) == 'False False'
