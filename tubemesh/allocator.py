"""glibc's malloc thresholds for a meshing process: keep freed memory for the next temporaries.

The mesher allocates and frees numpy temporaries of 0.1-100 MB many times a second. With
glibc's dynamic defaults, memory freed at the top of the heap goes back to the system once more
than twice the mmap threshold is free (at most 64 MiB), and arrays above the mmap threshold are
mapped afresh each time, so the kernel faults the same pages in again and again: a quarter of a
`tubemesh mesh` process's time on SynthAorta at n = 2, p = 3 (benchmarks/README, "Cohorts").
Dask's worker processes are worse: their nanny sets MALLOC_TRIM_THRESHOLD_=65536. Keeping up to
TRIM_BYTES of freed heap and mapping only arrays above MMAP_BYTES (glibc's largest dynamic
value) removes that; the price is that a process's resident memory stays at its peak until it
exits.

Called by the CLI and by every batch task (a Dask worker started by the user gets it too), not on
import: a library must not retune its host's allocator (ParaView, a user's notebook) unasked.
numpy-free, VTK-free.
"""
from __future__ import annotations

import ctypes
import sys

#: mallopt parameter numbers of glibc's malloc.h
M_TRIM_THRESHOLD, M_MMAP_THRESHOLD = -1, -3
#: freed heap kept for reuse (bytes) and the size above which an allocation is its own mapping
TRIM_BYTES, MMAP_BYTES = 1 << 30, 1 << 25


def keep_freed_memory() -> bool:
    """Set this process's glibc trim threshold to TRIM_BYTES and mmap threshold to MMAP_BYTES.

    Returns True when both were set; False off glibc (macOS, Windows, musl: nothing changes).
    Idempotent and cheap (two C calls), so each task may call it."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        mallopt = ctypes.CDLL(None).mallopt
    except (OSError, AttributeError):
        return False
    mallopt.argtypes, mallopt.restype = [ctypes.c_int, ctypes.c_int], ctypes.c_int
    return bool(mallopt(M_TRIM_THRESHOLD, TRIM_BYTES)) & bool(mallopt(M_MMAP_THRESHOLD, MMAP_BYTES))
