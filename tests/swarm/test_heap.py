from __future__ import annotations

import platform

from swarm.heap import keep_large_blocks


def test_the_heap_thresholds_are_set_where_the_c_library_is_glibc() -> None:
    glibc = platform.libc_ver()[0] == "glibc"
    assert keep_large_blocks() is glibc
    assert keep_large_blocks() is glibc  # again: the same settings, accepted again
