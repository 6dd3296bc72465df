"""Give freed heap memory back to the operating system (glibc's ``malloc_trim``).

Why: reading a log and the filter passes free many mid-sized buffers (decompressed chunks,
payload rows, per-pass arrays). glibc keeps freed heap memory for reuse, but the next large
arrays are mapped fresh, so that memory stays resident unused: after reading a 1 h log
~190 MB, after an 8 h log over 1 GB. A no-op where glibc is not the allocator.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import functools


@functools.lru_cache(maxsize=1)
def _libc():
    try:
        lib = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        return lib if hasattr(lib, "malloc_trim") else None
    except OSError:
        return None


def trim() -> None:
    """Return the free heap to the OS (cheap: milliseconds)."""
    lib = _libc()
    if lib is not None:
        lib.malloc_trim(0)
