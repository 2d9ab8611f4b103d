"""One OpenBLAS thread for this process, unless the environment says otherwise.

Imports nothing but ``os``: it must run before numpy loads OpenBLAS, which reads
``OPENBLAS_NUM_THREADS`` once, at that moment (later it changes nothing).  Why the nodes
want one thread: ``watercraft_vision.nodes``.
"""

import os

VARIABLE = 'OPENBLAS_NUM_THREADS'


def one_blas_thread():
    """Set ``OPENBLAS_NUM_THREADS=1`` unless it is set (True when this call set it)."""
    if VARIABLE in os.environ:
        return False
    os.environ[VARIABLE] = '1'
    return True
