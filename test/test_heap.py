"""The heap setting: safe to call again, and it leaves computed values alone."""

import numpy as np

from watercraft_vision.core.heap import keep_freed_memory


def test_keep_freed_memory_is_idempotent():
    first = keep_freed_memory()
    assert isinstance(first, bool)
    assert keep_freed_memory() == first


def test_large_arrays_still_work_after_it():
    keep_freed_memory()
    a = np.arange(4 << 20, dtype=np.float32)
    assert float(a[-1]) == float((4 << 20) - 1)
