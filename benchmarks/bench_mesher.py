"""Benchmark: mesh_blocks stage by stage, and time versus element count.

    python benchmarks/bench_mesher.py [--case synthaorta-1 | straight-tube | torus] [--order 2]
                                      [--elements 6] [--sweep 1 2 3 4 6] [--vtu out.vtu]

For the chosen block structure (default: SynthAorta case 1 through tubemesh.pipeline when the
case data are present, else the 25-segment straight tube fixture on an analytic cylinder) prints
  - seconds per mesher stage (best of --repeat) at --order / --elements,
  - peak memory: tracemalloc peak of one mesh_blocks call and process max RSS,
  - elements / s and nodes / s,
  - the sweep over --sweep element counts: seconds, us per element and the ratio to the first
    entry (linear time = constant us per element), all measured side by side in this run,
  - optionally conversion to VTK and the VTU write (--vtu PATH) for skeleton -> VTU totals.
"""
from __future__ import annotations

import argparse
import os
import resource
import sys
import time
import tracemalloc

import numpy as np

ROOT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..")
sys.path.insert(0, ROOT)

from tubemesh.mesher import mesh_blocks  # noqa: E402


def load_case(name):
    """(BlockStructure, surface, seconds of surface + blocks, label)."""
    t = time.perf_counter()
    if name.startswith("synthaorta"):
        k = int(name.split("-")[1]) if "-" in name else 1
        path = os.path.join(ROOT, "..", "shared", "cases", "synthaorta", f"aorta_{k:03d}_skeleton.vtp")
        if os.path.exists(path):
            from tubemesh import pipeline
            from tubemesh.vtkio.skeleton_io import read_skeleton
            sk = read_skeleton(path)
            surf = pipeline.convolution_surface(sk)
            t1 = time.perf_counter()
            bs = pipeline.block_structure(sk, surf)
            t2 = time.perf_counter()
            return bs, surf, {"surface": t1 - t, "blocks": t2 - t1}, f"SynthAorta case {k}"
        print(f"[bench] {path} not found; using the straight tube fixture", file=sys.stderr)
        name = "straight-tube"
    from tests.core.blockfixtures import straight_tube, torus_tube
    if name == "torus":
        bs, surf, _ = torus_tube(24, angle=1.5 * np.pi)
    else:
        bs, surf = straight_tube(25)
    return bs, surf, {"blocks": time.perf_counter() - t}, name


def run(bs, surf, order, n, m, repeat, **opts):
    best, mesh = None, None
    for _ in range(repeat):
        T = {}
        t = time.perf_counter()
        mesh = mesh_blocks(bs, surf, order=order, elements=n, grading=m, timings=T, **opts)
        T["total"] = time.perf_counter() - t
        if best is None or T["total"] < best["total"]:
            best = T
    return mesh, best


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--case", default="synthaorta-1")
    ap.add_argument("--order", type=int, default=2)
    ap.add_argument("--elements", type=int, default=6)
    ap.add_argument("--grading", type=float, default=0.5)
    ap.add_argument("--sweep", type=int, nargs="*", default=[1, 2, 3, 4, 6])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--vtu", default=None, help="also convert to VTK and write this VTU")
    ap.add_argument("--core-turn", type=float, default=None, help="mesh_blocks core_turn (default: its default)")
    a = ap.parse_args(argv)
    opts = {} if a.core_turn is None else {"core_turn": a.core_turn}

    bs, surf, pre, label = load_case(a.case)
    print(f"case: {label}: {bs.n_blocks} blocks, {bs.n_vertices} vertices; " +
          ", ".join(f"{k} {v:.3f} s" for k, v in pre.items()))
    mesh_blocks(bs, surf, order=a.order, elements=1)          # warm up caches / imports

    mesh, T = run(bs, surf, a.order, a.elements, a.grading, a.repeat, **opts)
    print(f"\norder {a.order}, {a.elements} elements per block edge, grading {a.grading}: "
          f"{mesh.n_cells} elements, {mesh.n_points} nodes")
    print(f"{'stage':<12}{'seconds':>10}{'share':>8}")
    for k, v in T.items():
        if k != "total":
            print(f"{k:<12}{v:>10.4f}{v / T['total']:>8.1%}")
    print(f"{'total':<12}{T['total']:>10.4f}")
    print(f"elements / s: {mesh.n_cells / T['total']:,.0f}   nodes / s: {mesh.n_points / T['total']:,.0f}")

    tracemalloc.start()
    mesh_blocks(bs, surf, order=a.order, elements=a.elements, grading=a.grading, **opts)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    out_mb = (mesh.points.nbytes + mesh.cells.nbytes + mesh.boundary_faces.nbytes) / 2 ** 20
    print(f"peak traced memory of mesh_blocks: {peak / 2 ** 20:.1f} MB (output arrays {out_mb:.1f} MB, "
          f"ratio {peak / 2 ** 20 / out_mb:.1f}); process max RSS {rss:.0f} MB")

    if a.vtu:
        from tubemesh.vtkio.hexmesh import hexmesh_to_vtk, write_vtu
        t = time.perf_counter()
        grid = hexmesh_to_vtk(mesh)
        t1 = time.perf_counter()
        write_vtu(grid, a.vtu)
        t2 = time.perf_counter()
        tot = sum(pre.values()) + T["total"] + (t2 - t)
        print(f"to VTK {t1 - t:.3f} s, VTU write {t2 - t1:.3f} s; skeleton -> VTU {tot:.2f} s "
              f"(surface+blocks {sum(pre.values()):.2f}, mesh {T['total']:.2f}, VTK+VTU {t2 - t:.2f})")

    print(f"\nsweep (order {a.order}, grading {a.grading}):")
    print(f"{'n':>3}{'elements':>10}{'nodes':>10}{'seconds':>10}{'us/elem':>10}{'vs first':>10}")
    first = None
    for n in a.sweep:
        m, T = run(bs, surf, a.order, n, a.grading, a.repeat, **opts)
        us = 1e6 * T["total"] / m.n_cells
        first = first or us
        print(f"{n:>3}{m.n_cells:>10}{m.n_points:>10}{T['total']:>10.4f}{us:>10.2f}{us / first:>10.2f}")


if __name__ == "__main__":
    main()
