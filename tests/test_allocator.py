"""tubemesh.allocator: the freed-memory thresholds the CLI and batch tasks set (glibc only)."""
import subprocess
import sys

import pytest

SCRIPT = """
import resource, numpy as np
from tubemesh.allocator import keep_freed_memory

def faults(repeats=40, n=1_000_000):           # 8 MB arrays, touched, then freed
    before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    for _ in range(repeats):
        np.ones(n).sum()
    return resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before

dask_like = faults()
ok = keep_freed_memory()
faults()                                         # the first round grows the heap once
print(ok, dask_like, faults())
"""


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's mallopt")
def test_keep_freed_memory_stops_refaulting_freed_arrays():
    # Dask's nanny starts workers with MALLOC_TRIM_THRESHOLD_=65536: every 8 MB temporary is a
    # fresh mapping (~420 page faults each here); after keep_freed_memory() they reuse the heap
    env = {"MALLOC_TRIM_THRESHOLD_": "65536", "PATH": ""}
    out = subprocess.run([sys.executable, "-c", SCRIPT], capture_output=True, text=True, env=env, check=True)
    ok, dask_like, kept = out.stdout.split()
    assert ok == "True"
    assert int(dask_like) > 40 * 200
    assert int(kept) < int(dask_like) / 20
