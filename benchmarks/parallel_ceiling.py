"""How much faster can two workers be than one on this machine? The ceiling of any batch speed-up.

The same work (a SynthAorta case meshed at n = 2, p = 3 by `mesh_blocks`, or a pure-numpy
kernel: a dense matrix product, memory-light) is timed alone, then twice at once in two
processes (one BLAS thread each). With two real cores the pair takes as long as one run and two
workers are 2x as fast as one; where the two vCPUs share a core (hyper-threads) or memory
bandwidth, each run of the pair is slower, and the ratio 2 * alone / pair is the most any
2-worker batch can reach here (issue 17's acceptance asks 1.7x).

    OMP_NUM_THREADS=1 python benchmarks/parallel_ceiling.py [--repeats 3] [--case 1]

Run it on an idle machine: other jobs' load counts against the pair. Results:
benchmarks/README.md, "Cohorts".
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")

ROOT = Path(__file__).resolve().parents[1]


def work(kind: str, case: int) -> float:
    """Seconds of one unit of work in this process (after its set-up)."""
    import numpy as np
    if kind == "matmul":
        a = np.random.default_rng(0).standard_normal((600, 600))
        t = time.perf_counter()
        for _ in range(40):
            a = np.tanh(a @ a / 600.0)
        return time.perf_counter() - t
    sys.path.insert(0, str(ROOT))
    from tubemesh.mesher import mesh_blocks
    from tubemesh.pipeline import local_surface_and_blocks
    from tubemesh.vtkio.skeleton_io import read_skeleton
    sk = read_skeleton(ROOT.parent / "shared" / "cases" / "synthaorta" / f"aorta_{case:03d}_skeleton.vtp")
    _, surf, bs = local_surface_and_blocks(sk)
    t = time.perf_counter()
    mesh_blocks(bs, surf, order=3, elements=2)
    return time.perf_counter() - t


def timed(kind: str, case: int, copies: int) -> list:
    """Seconds of the work in each of `copies` processes started at once."""
    cmd = [sys.executable, __file__, "--child", kind, "--case", str(case)]
    procs = [subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True) for _ in range(copies)]
    return [float(p.communicate()[0].split()[-1]) for p in procs]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--case", type=int, default=1, help="SynthAorta case for the mesher work")
    ap.add_argument("--kinds", default="matmul,mesher")
    ap.add_argument("--child", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child:
        print(work(args.child, args.case))
        return 0
    print(f"os.cpu_count() = {os.cpu_count()}, load average at start {os.getloadavg()[0]:.2f}")
    for kind in args.kinds.split(","):
        alone, pair = [], []
        for _ in range(args.repeats):          # interleaved, so a load change hits both
            alone += timed(kind, args.case, 1)
            pair.append(max(timed(kind, args.case, 2)))    # the pair is done when both are
        a, p = min(alone), min(pair)
        print(f"{kind:7s} alone {a:6.2f} s (best of {len(alone)}), two at once {p:6.2f} s (best of {len(pair)}, "
              f"the slower of each pair): 2-worker ceiling {2 * a / p:.2f}x")
    return 0


if __name__ == "__main__":
    sys.exit(main())
