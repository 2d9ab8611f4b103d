"""The process heap: freed image-sized buffers kept for the next frame.

Each vision frame allocates and frees some megabytes of image-sized numpy arrays.  By
default glibc maps a block above its mmap threshold afresh and returns the heap's free top
to the system, so each such array costs page faults on its first write: measured 2,000 to
3,500 faults, about a quarter of the obstacle stage's CPU time, per 640x480 frame.  With
both thresholds raised the freed pages stay in the process and the next frame reuses them.
"""

import ctypes
import ctypes.util

M_TRIM_THRESHOLD = -1
M_MMAP_THRESHOLD = -3
MMAP_THRESHOLD_BYTES = 32 << 20   # glibc's largest accepted value on 64-bit systems
TRIM_THRESHOLD_BYTES = 64 << 20

_kept = False


def keep_freed_memory() -> bool:
    """Raise glibc's mmap and trim thresholds for this process (once; idempotent).

    Blocks up to 32 MiB then come from the heap, and up to 64 MiB of freed heap stay in
    the process instead of being returned.  No effect on values computed.

    Returns
    -------
    bool
        True when the C library took both settings; False where it has no ``mallopt``
        (not glibc), in which case nothing changes.
    """
    global _kept
    if _kept:
        return True
    try:
        mallopt = ctypes.CDLL(ctypes.util.find_library('c')).mallopt
    except (OSError, AttributeError, TypeError):
        return False
    mallopt.argtypes = (ctypes.c_int, ctypes.c_int)
    _kept = (mallopt(M_MMAP_THRESHOLD, MMAP_THRESHOLD_BYTES) == 1 and
             mallopt(M_TRIM_THRESHOLD, TRIM_THRESHOLD_BYTES) == 1)
    return _kept
