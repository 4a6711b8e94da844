"""Benchmark: quality of 20,000 order-3 Lagrange hexes vs vtkMeshQuality on their linear corners,
and the throughput of the validity certificate at p = 2, 3, 4.

    python benchmarks/bench_quality.py [--elements-per-axis 25 25 32] [--order 3] [--repeat 3]
                                       [--certify-elements 50000] [--certify-orders 2 3 4]

Prints seconds (best of --repeat) for
  - tubemesh.quality.element_quality (all metrics with the Bernstein certificate, skewness) at order p
    (the jittered grid makes every element wavy, so the certificate refines far more than on meshes),
  - the same at p = 1 on the linearised mesh (corners only),
  - vtkMeshQuality HexScaledJacobian on the linearised mesh (VTK_HEXAHEDRON),
  - the QualityMetrics filter on the order-p VTK grid (conversion included),
and the ratios, measured side by side in this run; then, for each of --certify-orders, the
SynthAorta 1 mesh (or a bent grid) of about --certify-elements elements: seconds and elements/s of
tubemesh.validity.certify alone and of element_quality, with the verdict counts and the mean
number of sub-cubes the certificate examined per element.
"""
from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

from tubemesh.hexmesh import HexMesh  # noqa: E402
from tubemesh.lagrange import hex_ijk  # noqa: E402
from tubemesh.quality import element_quality, quality_report  # noqa: E402


def perturbed_grid(n, p, seed=0, jitter=0.015):
    """n = (nx, ny, nz) order-p elements on a smoothly bent, jittered structured grid."""
    m = np.array(n) * p + 1
    g = np.stack(np.meshgrid(*[np.arange(k) for k in m], indexing="ij"), -1).reshape(-1, 3) / float(p)
    rng = np.random.default_rng(seed)
    x, y, z = g.T
    g = np.c_[x + 0.15 * np.sin(0.3 * y), y + 0.15 * np.sin(0.25 * z), z + 0.1 * np.sin(0.2 * x)]
    g += rng.uniform(-jitter, jitter, g.shape)
    e = np.stack(np.meshgrid(*[np.arange(k) for k in n], indexing="ij"), -1).reshape(-1, 3) * p
    c = e[:, None, :] + hex_ijk(p)[None]
    cells = (c[..., 0] * m[1] + c[..., 1]) * m[2] + c[..., 2]
    return HexMesh(points=g, cells=cells, order=p)


def best(fn, repeat):
    ts, out = [], None
    for _ in range(repeat):
        t = time.perf_counter()
        out = fn()
        ts.append(time.perf_counter() - t)
    return min(ts), out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--elements-per-axis", type=int, nargs=3, default=[25, 25, 32])
    ap.add_argument("--order", type=int, default=3)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--certify-elements", type=int, default=50000)
    ap.add_argument("--certify-orders", type=int, nargs="*", default=[2, 3, 4])
    a = ap.parse_args(argv)

    from vtkmodules.vtkFiltersVerdict import vtkMeshQuality

    from tubemesh.filters.quality_metrics import QualityMetrics
    from tubemesh.vtkio.arrays import from_vtk_array
    from tubemesh.vtkio.hexmesh import hexmesh_to_vtk

    mesh = perturbed_grid(a.elements_per_axis, a.order)
    corners = mesh.corner_cells()[:, [0, 1, 3, 2, 4, 5, 7, 6]]   # VTK corner order -> tubemesh order
    lin = HexMesh(points=mesh.points, cells=corners, order=1)
    lin_grid = hexmesh_to_vtk(lin)
    grid = hexmesh_to_vtk(mesh)
    print(f"elements: {mesh.n_cells}, order {mesh.order}, nodes {mesh.n_points}, threads: "
          f"OMP_NUM_THREADS={os.environ.get('OMP_NUM_THREADS', 'unset')}, cpus {os.cpu_count()}")

    t_p, q = best(lambda: element_quality(mesh), a.repeat)
    t_1, q1 = best(lambda: element_quality(lin), a.repeat)

    def vtk_sj():
        mq = vtkMeshQuality()
        mq.SetInputData(lin_grid)
        mq.SetHexQualityMeasureToScaledJacobian()
        mq.Update()
        return from_vtk_array(mq.GetOutput().GetCellData().GetArray("Quality"))

    t_vtk, sj_vtk = best(vtk_sj, a.repeat)

    def filt():
        f = QualityMetrics()
        f.SetInputData(grid)
        f.Update()
        return f

    t_f, _ = best(filt, a.repeat)
    rep = quality_report(q)
    print(f"tubemesh element_quality p={mesh.order}: {t_p:8.3f} s  (all metrics; "
          f"min SJ {rep['scaled_jacobian']['min']:.4f}, median {rep['scaled_jacobian']['median']:.4f}, "
          f"invalid {rep['invalid']})")
    print(f"tubemesh element_quality p=1 linear: {t_1:8.3f} s")
    print(f"vtkMeshQuality SJ p=1 linear:        {t_vtk:8.3f} s  (max |ours - VTK| = "
          f"{np.abs(q1.scaled_jacobian - sj_vtk).max():.2e})")
    print(f"QualityMetrics filter p={mesh.order}:          {t_f:8.3f} s")
    print(f"ratio ours(p={mesh.order}) / vtk(p=1):  {t_p / t_vtk:8.2f}")
    print(f"ratio ours(p=1) / vtk(p=1):      {t_1 / t_vtk:8.2f}")
    certify_throughput(a.certify_elements, a.certify_orders, a.repeat)


def certify_throughput(n_elements, orders, repeat):
    """Seconds and elements/s of the certificate per order on a real curved mesh: SynthAorta 1
    (default options) at the element count nearest n_elements, or, without ../shared/cases, the
    smoothly bent grid without jitter (jitter makes every element wavy: not what meshes are)."""
    from tubemesh.validity import certify
    case = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "shared", "cases", "synthaorta",
                        "aorta_001_skeleton.vtp")
    bs = surf = None
    if os.path.exists(case):
        from tubemesh import pipeline
        from tubemesh.mesher import mesh_blocks
        from tubemesh.vtkio.skeleton_io import read_skeleton
        sk = read_skeleton(case)
        surf = pipeline.convolution_surface(sk)
        bs = pipeline.block_structure(sk, surf)
        n = max(1, round((n_elements / bs.n_blocks) ** (1 / 3)))
    k = max(1, round(n_elements ** (1 / 3)))
    for p in orders:
        if bs is not None:
            mesh = mesh_blocks(bs, surf, order=p, elements=n)
            what = f"SynthAorta 1, n = {n}"
        else:
            mesh = perturbed_grid((k, k, k), p, seed=p, jitter=0.0)
            what = "bent grid"
        t_c, b = best(lambda: certify(mesh.points, mesh.cells, p), repeat)
        t_q, _ = best(lambda: element_quality(mesh), repeat)
        counts = np.bincount(b.validity + 1, minlength=3)           # uncertain, invalid, valid
        print(f"certify p={p} ({what}): {mesh.n_cells} elements  {t_c:7.3f} s = {mesh.n_cells / t_c:8.0f} el/s  "
              f"(element_quality {t_q:7.3f} s = {mesh.n_cells / t_q:8.0f} el/s)  valid {counts[2]} invalid "
              f"{counts[1]} uncertain {counts[0]}  sub-cubes/element {b.boxes.mean():.2f}", flush=True)


if __name__ == "__main__":
    main()
