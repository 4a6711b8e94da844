"""`tubemesh batch --consistent` on the SynthAorta skeletons: wall time with 1 and 2 workers and
their ratio, cases per hour, the topology classes found, whether every mesh shares one cells
array (the SHA-1 of the summary rows and the connectivity read back from the .vtu files), and
certified validity and minimum scaled Jacobian per case (issue 17 item 3).

    OMP_NUM_THREADS=1 python benchmarks/batch.py                     # all 50, n = 2, p = 3, 1 and 2 workers
    OMP_NUM_THREADS=1 python benchmarks/batch.py --cases 1-6 --workers 1,2
    OMP_NUM_THREADS=1 python benchmarks/batch.py --rounds 2          # 1, 2, 1, 2 workers: drift averages out

The worker count is the whole machine's story only on an idle machine: other jobs on the same
cores slow the 2-worker run more than the 1-worker one. Results: benchmarks/README.md.
"""
import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")      # one BLAS thread per worker process

import numpy as np  # noqa: E402
from _common import SYNTHAORTA, parse_range  # noqa: E402


def cpu_seconds() -> float:
    """User + system CPU seconds of this process and of its finished children (the workers of a
    LocalCluster, once it is closed)."""
    t = os.times()
    return t.user + t.system + t.children_user + t.children_system


def run(files, outdir, workers, order, elements) -> tuple:
    """(rows, wall seconds, CPU seconds) of one consistent batch."""
    from tubemesh.batch import mesh_many, print_report
    start, cpu = time.perf_counter(), cpu_seconds()
    rows = mesh_many(files, outdir, workers=workers, consistent=True, order=order, elements=elements,
                     report=print_report)
    return rows, time.perf_counter() - start, cpu_seconds() - cpu


def written_cells(rows) -> set:
    """The distinct connectivity arrays (bytes) of the written meshes of the joined rows."""
    from vtkmodules.util.numpy_support import vtk_to_numpy

    from tubemesh.vtkio.hexmesh import read_vtu
    return {vtk_to_numpy(read_vtu(r["output"]).GetCells().GetConnectivityArray()).astype(np.int64).tobytes()
            for r in rows if r["status"] == "ok" and r.get("joined")}


def print_cases(rows):
    print(f"{'case':22s} {'class':>5s} {'joined':>6s} {'blocks':>6s} {'elements':>8s} {'certified':>9s} "
          f"{'min SJ':>7s} {'s':>6s}  note")
    for r in rows:
        ok = r["status"] == "ok"
        print(f"{r['case']:22s} {r.get('topology_class', ''):>5} {str(bool(r.get('joined'))):>6s} "
              f"{r.get('blocks', 0) or 0:6d} {r.get('elements', 0) or 0:8d} "
              f"{(r.get('certified_valid') or 0) if ok else 0:9d} "
              f"{r.get('min_scaled_jacobian', float('nan')) if ok else float('nan'):7.3f} {r['seconds']:6.1f}  "
              f"{r.get('cohort_note') or r.get('reason') or ''}")


def summarise(rows, seconds, cpu, workers) -> dict:
    ok = [r for r in rows if r["status"] == "ok"]
    joined = [r for r in ok if r.get("joined")]
    valid = [r for r in ok if r.get("certified_valid") == r.get("elements")]
    out = {"workers": workers, "seconds": seconds, "cases_per_hour": 3600.0 * len(rows) / seconds,
           "classes": sorted({r["topology_class"] for r in rows if r.get("topology_class") not in (None, "")}),
           "joined": len(joined), "ok": len(ok), "valid": len(valid),
           "cells": len({r["cells_sha1"] for r in joined}),
           "min_sj": min((r["min_scaled_jacobian"] for r in ok), default=float("nan")),
           "elements": sorted({r["elements"] for r in ok})}
    print(f"workers {workers}: {seconds:.1f} s wall, {cpu:.1f} s CPU (ours and the workers'), "
          f"{out['cases_per_hour']:.0f} cases/hour; classes {out['classes']}, "
          f"{len(joined)}/{len(rows)} joined, {len(out['elements'])} element count(s) {out['elements']}, "
          f"{out['cells']} distinct cells array(s) among the joined; {len(valid)}/{len(rows)} certified valid; "
          f"min scaled Jacobian {out['min_sj']:.3f}", flush=True)
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--cases", default="1-50", help="SynthAorta case numbers, e.g. 1-6 or 1,7,31")
    ap.add_argument("--workers", default="1,2", help="worker counts to time, e.g. 1,2")
    ap.add_argument("--order", type=int, default=3)
    ap.add_argument("--elements", type=int, default=2)
    ap.add_argument("--rounds", type=int, default=1,
                    help="repeat the worker counts in turn (1, 2, 1, 2, ...): the ratio of the sums")
    ap.add_argument("--out", help="output folder (default: a temporary one, removed)")
    args = ap.parse_args(argv)
    files = [SYNTHAORTA / f"aorta_{k:03d}_skeleton.vtp" for k in parse_range(args.cases)]
    files = [f for f in files if f.exists()]
    if not files:
        print(f"no SynthAorta skeletons in {SYNTHAORTA}: skipped")
        return 0
    print(f"{len(files)} SynthAorta skeletons, --consistent, p = {args.order}, n = {args.elements}, "
          f"OMP_NUM_THREADS={os.environ['OMP_NUM_THREADS']}, {os.cpu_count()} cores, load {os.getloadavg()[0]:.1f}")
    with tempfile.TemporaryDirectory() as tmp:
        base = Path(args.out or tmp)
        workers = parse_range(args.workers)
        seconds, cells, shas = {w: [] for w in workers}, set(), set()
        for rnd in range(args.rounds):
            for w in workers:
                rows, wall, cpu = run(files, base / f"round{rnd + 1}_workers{w}", w, args.order, args.elements)
                if rnd == 0 and w == workers[0]:
                    print_cases(rows)
                summary = summarise(rows, wall, cpu, w)
                seconds[w].append(summary["seconds"])
                cells |= written_cells(rows)
                shas |= {r["cells_sha1"] for r in rows if r.get("joined")}
        print(f"written .vtu connectivity: {len(cells)} distinct array(s) over all runs; cells SHA-1: {sorted(shas)}")
        for a, b in zip(workers, workers[1:]):
            per_round = ", ".join(f"{x / y:.2f}x" for x, y in zip(seconds[a], seconds[b]))
            print(f"{a} -> {b} workers: {sum(seconds[a]) / sum(seconds[b]):.2f}x faster over {args.rounds} "
                  f"round(s) (each: {per_round}; load average now {os.getloadavg()[0]:.1f}: other jobs on "
                  "these cores, and this machine's speed drifting between runs, pollute the ratio)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
