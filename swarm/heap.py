"""The C heap of processes that refit: large arrays reused instead of mapped afresh each time.

A refit allocates and frees arrays of a few megabytes (one row per grid candidate and sample) by
the dozen. glibc maps each from the kernel and unmaps it when freed (its threshold adapts only
up to the largest block freed so far, and the heap's top is trimmed back), so every refit pays
page faults for memory it just gave back: a fifth of a posterior update's time here (RESULTS 0,
session 30). Keeping blocks up to MMAP_THRESHOLD_B in the heap, and the heap untrimmed up to
TRIM_THRESHOLD_B, lets the next refit reuse them. The cost is resident memory: an agent's peak
grew from 160 to 166-193 MB at 3 robots (30 Hz, its refits the largest), from 93-97 to 99-104 MB
at 10 and from 86-96 to 101-117 MB at 50 (RESULTS 0, session 30; a trim threshold of 8 MB lost
the speed).
"""

from __future__ import annotations

import ctypes
import ctypes.util
import logging

M_TRIM_THRESHOLD = -1  # glibc <malloc.h>
M_MMAP_THRESHOLD = -3
MMAP_THRESHOLD_B = 32 * 1024 * 1024  # glibc's upper limit on 64-bit systems
TRIM_THRESHOLD_B = 32 * 1024 * 1024


def keep_large_blocks() -> bool:
    """Tune glibc's malloc as above; False where it is not glibc (nothing changes, all is correct)."""
    name = ctypes.util.find_library("c")
    try:
        libc = ctypes.CDLL(name or "libc.so.6")
        mallopt = libc.mallopt
    except (OSError, AttributeError):
        return False
    ok = bool(mallopt(M_MMAP_THRESHOLD, MMAP_THRESHOLD_B)) and bool(mallopt(M_TRIM_THRESHOLD, TRIM_THRESHOLD_B))
    if not ok:
        logging.getLogger("swarm").debug("mallopt refused the heap thresholds: glibc defaults kept")
    return ok
