"""Seconds to extract a skeleton from a ~60k-triangle vessel surface, stage by stage.

The surface is the VMTK iliac bifurcation (aorta-surface.vtp, 12.9k triangles) subdivided
once (x4 = 51.7k) — or any surface given as argv[1]. Prints the time of each stage and the
ratio of decimated contraction (default TargetTriangles) to contraction of the full surface,
measured side by side in one run.

    python benchmarks/bench_skeleton.py [surface.stl] [target_triangles]
    python benchmarks/bench_skeleton.py --sweep   # topology vs TargetTriangles and rotation
"""
import sys
import time
from pathlib import Path

import numpy as np

from tubemesh.extraction import skeleton_from_triangles
from tubemesh.vtkio.surface_io import decimate, polydata_to_triangles, read_surface, triangles_to_polydata

CASE = Path(__file__).resolve().parents[2] / "shared" / "cases" / "iliac_bifurcation_vmtk" / "aorta-surface.vtp"


CASES = {  # case file -> expected (junctions, endpoints)
    "iliac_bifurcation_vmtk/aorta-surface.vtp": (1, 3),
    "carotid_bifurcation_gmsh/artery.stl": (1, 3),
    "carotid_bifurcation_gmsh/bifurcation.stl": (1, 3),
    "coronary_left_dfemtoolz/m1_fluid.stl": (5, 7),
    "synthaorta/aorta_001_reference_ref4.vtu": (3, 5),
}


def sweep():
    """Robustness table: topology of each case for several decimation targets, each also
    under a random rotation, with the seconds of the extraction."""
    from scipy.spatial.transform import Rotation

    from tubemesh.vtkio.surface_io import load_triangles
    root = CASE.parents[1]
    rng = np.random.default_rng(0)
    for name, want in CASES.items():
        full = load_triangles(root / name, 0)
        cells = []
        for tt in (5000, 8000, 10000, 15000, 20000):
            for rot in (False, True):
                m = Rotation.random(random_state=int(rng.integers(1 << 30))).as_matrix() if rot else np.eye(3)
                v, f = polydata_to_triangles(decimate(triangles_to_polydata(*full), tt))
                c = full[0].mean(0)
                t0 = time.perf_counter()
                sk = skeleton_from_triangles((v - c) @ m.T, f, distance_surface=((full[0] - c) @ m.T, full[1]))
                dt = time.perf_counter() - t0
                got = (len(sk.junctions), len(sk.endpoints))
                cells.append(f"{tt}{'R' if rot else ' '} {'ok ' if got == want else '%d/%d' % got} {dt:4.1f}s")
        print(f"{name:44s} " + " | ".join(cells), flush=True)


def main():
    if "--sweep" in sys.argv:
        return sweep()
    src = Path(sys.argv[1]) if len(sys.argv) > 1 else CASE
    target = int(sys.argv[2]) if len(sys.argv) > 2 else 10000
    surf = read_surface(src)
    if surf.GetNumberOfPolys() < 40000:
        from vtkmodules.vtkFiltersModeling import vtkLoopSubdivisionFilter
        sub = vtkLoopSubdivisionFilter()
        sub.SetInputData(surf)
        sub.SetNumberOfSubdivisions(1)
        sub.Update()
        surf = sub.GetOutput()
    full = polydata_to_triangles(surf)
    print(f"surface: {src.name}, {len(full[1])} triangles")
    rows = []
    for label, tt in ((f"decimated to {target}", target), ("full surface", 0)):
        t0 = time.perf_counter()
        v, f = polydata_to_triangles(decimate(triangles_to_polydata(*full), tt)) if tt else full
        t1 = time.perf_counter()
        info = {}
        sk = skeleton_from_triangles(v, f, info=info, distance_surface=full)
        t2 = time.perf_counter()
        rows.append((label, len(f), t1 - t0, t2 - t1, sk))
        print(f"{label:>22}: {len(f):6d} triangles  decimate {t1 - t0:6.2f} s  skeleton {t2 - t1:6.2f} s  "
              f"total {t2 - t0:6.2f} s  iterations {info['iterations']}  "
              f"junctions {len(sk.junctions)} endpoints {len(sk.endpoints)}")
    (_, _, d0, s0, a), (_, _, d1, s1, b) = rows
    print(f"ratio full / decimated: {(d1 + s1) / (d0 + s0):.2f}x")
    print(f"decimated vs full skeleton: mean distance {_polyline_distance(a, b):.3f} local radii")
    if src == CASE:
        from tubemesh.vtkio.skeleton_io import read_skeleton
        ref = read_skeleton(CASE.with_name("aorta-centerline.vtp"))
        for label, _, _, _, sk in rows:
            print(f"{label:>22}: mean distance to VMTK centerline {_polyline_distance(sk, ref):.3f} local radii")


def _polyline_distance(sk, ref, n=20):
    """Mean distance of sk's points to ref's edges (densely sampled), in ref's local radii."""
    from scipy.spatial import cKDTree
    t = np.linspace(0, 1, n)[:, None, None]
    a, b = ref.edges[:, 0], ref.edges[:, 1]
    pts = (ref.points[a][None] * (1 - t) + ref.points[b][None] * t).reshape(-1, 3)
    rad = (ref.radii[a][None] * (1 - t[..., 0]) + ref.radii[b][None] * t[..., 0]).reshape(-1)
    d, i = cKDTree(pts).query(sk.points)
    return float(np.mean(d / rad[i]))


if __name__ == "__main__":
    main()
