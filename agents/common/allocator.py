"""glibc malloc kept from handing freed memory back to the kernel, for CPU training processes.

By default glibc serves large blocks (a layer's output at a batch of 1024: 3 MB) by mmap, or trims
them off the heap once freed, so the next step's tensors of the same size page-fault on every 4 KB
page they touch: a sixth of an update at model size 1. With these settings freed blocks stay in the
heap for the next step. Tensors above the mmap ceiling (32 MB: replay buffers) are unaffected.
"""
from __future__ import annotations

import ctypes
import ctypes.util

M_TRIM_THRESHOLD, M_MMAP_THRESHOLD = -1, -3  # glibc's malloc.h
MMAP_THRESHOLD = 32 << 20   # glibc's largest
TRIM_THRESHOLD = 512 << 20  # free memory atop the heap kept, at most


def keep_freed_memory() -> bool:
    """Applies the settings to this process; False where the C library is not glibc."""
    try:
        mallopt = ctypes.CDLL(ctypes.util.find_library("c")).mallopt
    except (OSError, AttributeError, TypeError):
        return False
    return bool(mallopt(M_MMAP_THRESHOLD, MMAP_THRESHOLD)) and bool(mallopt(M_TRIM_THRESHOLD, TRIM_THRESHOLD))
