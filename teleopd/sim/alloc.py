"""Keep large numpy temporaries on the heap: rendering allocates many 1 MB arrays per frame, and
glibc's default of mmap-ing them costs a page fault per 4 KB on every use (about 2× slower)."""

from __future__ import annotations

import ctypes
import ctypes.util

_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3


def tune_allocator(threshold_bytes: int = 256 << 20) -> bool:
    """Raise glibc's mmap/trim thresholds for this process (call once in tools and the sensor host)."""
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        ok = libc.mallopt(_M_MMAP_THRESHOLD, threshold_bytes) == 1
        return ok and libc.mallopt(_M_TRIM_THRESHOLD, 2 * threshold_bytes) == 1
    except (OSError, AttributeError):  # not glibc: nothing to tune
        return False
