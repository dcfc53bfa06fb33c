"""Keep freed memory for the next big body instead of handing it back to the system.

A big write's body arrives as 256 KB pieces (uvloop's reads) that uvicorn copies and the
server holds until the write process has it. With glibc's defaults the freed pieces went back
to the system after each write (the heap's top is trimmed past twice the last freed chunk),
so the next body touched fresh pages again: about 420 minor page faults a 1.8 MB body, on the
event loop that answers the reads. Keeping up to `TRIM_BYTES` of freed memory in the process
makes the next body reuse it (no faults). Elsewhere than glibc this does nothing.
"""

import ctypes

M_TRIM_THRESHOLD = -1  # glibc's mallopt parameters (malloc.h)
M_MMAP_THRESHOLD = -3
MMAP_BYTES = 16 * 1024 * 1024  # allocations below this come from the heap, so they can be reused
TRIM_BYTES = 64 * 1024 * 1024  # free memory the heap's top keeps before it is handed back


def keep() -> None:
    """Tune this process's allocator (once at start-up: the server's workers, the write process)."""
    try:
        mallopt = ctypes.CDLL(None).mallopt  # the C library the interpreter runs on
    except (OSError, AttributeError):  # not one with mallopt
        return
    mallopt(M_MMAP_THRESHOLD, MMAP_BYTES)
    mallopt(M_TRIM_THRESHOLD, TRIM_BYTES)
