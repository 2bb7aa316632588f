"""Keep freed memory inside the training process (glibc's malloc), so an iteration reuses the previous one's pages.

A training step allocates and frees the same large tensors every iteration (a 64 x 320 x 576 float map is 47 MB).
glibc serves each block above its mmap threshold (at most 32 MiB) with a fresh ``mmap`` and returns it with
``munmap`` when freed, so every iteration pays the kernel to fault in and zero those pages again; at the rc
recipe's input on CPU that was 5-10 % of an iteration. ``M_MMAP_MAX = 0`` serves every block from the heap and a
high ``M_TRIM_THRESHOLD`` keeps freed heap memory for the next iteration. It moves no number (placement only);
the process's resident memory stays at its peak instead of shrinking between iterations.
"""

from __future__ import annotations

import ctypes
import sys

M_TRIM_THRESHOLD, M_MMAP_MAX = -1, -4  # glibc malloc.h
TRIM_THRESHOLD = 2 ** 31 - 1  # bytes of free memory at the heap's top before glibc gives them back (int maximum)


def keep_freed_memory() -> bool:
    """Ask glibc (Linux) to keep freed memory for reuse; returns whether it took the settings (False elsewhere,
    e.g. musl or macOS, where nothing changes). Affects the whole process from now on, once is enough."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        mallopt = ctypes.CDLL("libc.so.6").mallopt
    except (OSError, AttributeError):
        return False
    return bool(mallopt(M_MMAP_MAX, 0)) and bool(mallopt(M_TRIM_THRESHOLD, TRIM_THRESHOLD))
