"""Every real vessel case in ../shared/cases through the default pipeline, as a user runs it.

For each input (surfaces, centerlines, segmentation images): `tubemesh skeleton` then
`tubemesh mesh` with default options (subprocesses: the user's path, local frame included),
and from the files they write:

* topology: ends / junctions / cycles found vs expected (the anatomy each case's README or
  SOURCE gives; ``None`` where it does not say);
* the skeleton's self-check: points or chords outside the surface, share of the surface > 1
  local radius from the skeleton's tube (tubemesh.skeleton_check);
* the mesh: elements, certified valid (Bernstein certificate: 0 invalid, 0 uncertain), min
  scaled Jacobian, blocks that needed the softening fallback, pairs of boundary quads that cross
  between their nodes (tubemesh.intersections: the certificate proves each element, not that two
  distant ones keep apart);
* wall distance, relative to the local radius (local_radii: the radius of the vessel a point
  lies on, i.e. of the nearby skeleton point whose sphere is nearest; before 2026-12-24 the
  nearest skeleton point's, which near a thin branch measured the trunk in its radii): mesh
  wall -> input surface (each wall quad evaluated at 5 x 5 points; exact distance to the
  input's triangles) and input surface -> mesh
  boundary (face centroids, area-weighted, exact distance to the wall and cap quads triangulated
  at 17 x 17 points, so the sampling adds < 0.001 r):
  median, p95, share > 1 r;
* seconds of each command.

Issue 14's acceptance: the right topology, certified valid, input -> mesh < 1 % beyond 1 r,
mesh -> input p95 <= 0.15 r.

Each case with a surface is meshed twice, side by side: the wall on the convolution surface
(default) and on the input (`tubemesh mesh --lumen INPUT`, tubemesh.lumen).

    python benchmarks/real_cases.py [--only NAME ...] [--order 2] [--elements N | R C A] [--keep DIR]
                                    [--walls convolution lumen]
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
CASES = ROOT.parent / "shared" / "cases"
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))
from _common import print_table, segment_distance  # noqa: E402

#: (name, input file, kind, (ends, junctions, cycles) expected, surface to measure against)
REAL_CASES = (
    ("iliac surface", "iliac_bifurcation_vmtk/aorta-surface.vtp", "surface", (3, 1, 0), None),
    ("iliac open-ended STL", "iliac_bifurcation_vmtk/aorta-surface-open-ends.stl", "surface", (3, 1, 0), None),
    ("iliac centerline", "iliac_bifurcation_vmtk/aorta-centerline.vtp", "centerline", (3, 1, 0),
     "iliac_bifurcation_vmtk/aorta-surface.vtp"),
    ("iliac label mask", "iliac_bifurcation_vmtk/aorta-binary-mask.mha", "image", (3, 1, 0), None),
    ("iliac level set", "iliac_bifurcation_vmtk/aorta-final-levelset.mha", "image", (3, 1, 0), None),
    ("coronary 227A centerline", "coronary_centerline_dbihar/227A_Centreline.vtk", "centerline", (5, 3, 0), None),
    ("coronary 721A centerline", "coronary_centerline_dbihar/721A_Centreline.vtk", "centerline", (3, 1, 0), None),
    ("carotid artery.stl", "carotid_bifurcation_gmsh/artery.stl", "surface", (3, 1, 0), None),
    ("carotid bifurcation.stl", "carotid_bifurcation_gmsh/bifurcation.stl", "surface", (3, 1, 0), None),
    ("left coronary tree", "coronary_left_dfemtoolz/m1_fluid.stl", "surface", (7, None, 0), None),
    ("side branch (SV)", "vessel_side_branch_sv/model-2-70-deg.vtp", "surface", (3, 1, 0), None),
    ("five-outlet tree (SV)", "tree_five_outlets_sv/model_surface.vtp", "surface", (6, 4, 0), None),
    ("tortuous coronary (SV)", "tortuous_coronary_sv/mesh-complete.exterior.vtp", "surface", (4, 2, 0), None),
)


def run(cmd) -> tuple:
    """(exit code, parsed JSON summary or None, stderr, seconds) of a tubemesh command."""
    t = time.perf_counter()
    p = subprocess.run([sys.executable, "-m", "tubemesh", *cmd, "--json", "-q"], capture_output=True, text=True)
    seconds = time.perf_counter() - t
    try:
        summary = json.loads(p.stdout)
    except json.JSONDecodeError:
        summary = None
    return p.returncode, summary, p.stderr.strip(), seconds


def surface_triangles(path: Path, kind: str):
    """(vertices, faces) of the surface to measure against: the input surface, or for an image
    the iso-surface the extraction contours (default threshold)."""
    from tubemesh.vtkio.surface_io import image_to_surface, polydata_to_triangles, read_image, read_surface
    if kind == "image":
        return polydata_to_triangles(image_to_surface(read_image(path)))
    return polydata_to_triangles(read_surface(path))


def face_samples(mesh, faces, m: int) -> np.ndarray:
    """(len(faces) (m+1)^2, 3) points of the order-p boundary quads faces (nf, (p+1)^2),
    evaluated with their Lagrange map at (m+1)^2 equispaced parameters."""
    from tubemesh.lagrange import equispaced_nodes, lagrange_basis
    p = int(mesh.order)
    phi = lagrange_basis(equispaced_nodes(p), np.linspace(0.0, 1.0, m + 1))
    x = mesh.points[np.asarray(faces)].reshape(-1, p + 1, p + 1, 3)
    return np.einsum("ai,bj,fjix->fbax", phi, phi, x, optimize=True).reshape(-1, 3)


def face_triangles(mesh, faces, m: int) -> np.ndarray:
    """(len(faces) 2 m^2, 3, 3) corners of the triangles of the (m+1) x (m+1) sample grid of each
    boundary quad (face_samples): distances to them are exact to the grid's chord error
    (~(r / m)^2 / 8r, below 1e-3 r at m = 16), where distances to the sample points themselves
    would add up to half the grid's diagonal (~0.03 r on one-element-per-block quads)."""
    x = face_samples(mesh, faces, m).reshape(-1, m + 1, m + 1, 3)
    a, b, c, d = x[:, :-1, :-1], x[:, 1:, :-1], x[:, 1:, 1:], x[:, :-1, 1:]
    return np.concatenate([np.stack([a, b, c], axis=-2).reshape(-1, 3, 3),
                           np.stack([a, c, d], axis=-2).reshape(-1, 3, 3)])


def distance_to_triangles(points, corners, tree, k: int = 12, chunk: int = 20000) -> np.ndarray:
    """_distance_to_triangles over chunks of points (bounded memory)."""
    return np.concatenate([_distance_to_triangles(points[s:s + chunk], corners, tree, k)
                           for s in range(0, len(points), chunk)] or [np.zeros(0)])


def _distance_to_triangles(points, corners, tree, k: int = 12) -> np.ndarray:
    """(n,) exact distance of points (n, 3) to the nearest of the k triangles corners (m, 3, 3)
    whose centroids (KD-tree tree) are nearest: the plane distance where the foot lies in the
    triangle, else the nearest edge. (Distances to sample points instead would add up to half
    the sample spacing: 0.15 r on the coarse left coronary STL.)"""
    _, idx = tree.query(points, k=k)
    t = corners[idx]                                                   # (n, k, 3, 3)
    x = points[:, None]
    a, b, c = t[:, :, 0], t[:, :, 1], t[:, :, 2]
    n = np.cross(b - a, c - a)
    n /= np.maximum(np.linalg.norm(n, axis=2, keepdims=True), 1e-300)
    h = np.einsum("nkd,nkd->nk", x - a, n)
    foot = x - h[..., None] * n
    inside = np.ones(h.shape, bool)
    for p, q in ((a, b), (b, c), (c, a)):                              # the three edges
        inside &= np.einsum("nkd,nkd->nk", np.cross(q - p, foot - p), n) >= 0
    edge = np.minimum(np.minimum(segment_distance(x, a, b), segment_distance(x, b, c)), segment_distance(x, c, a))
    return np.where(inside, np.abs(h), edge).min(axis=1)


def local_radii(sk, tree, points, k: int = 16) -> np.ndarray:
    """(n,) the radius of the vessel each of points (n, 3) lies on: of its k nearest skeleton
    points, the one whose sphere's surface is nearest (|distance - radius| smallest). The nearest
    skeleton point alone is often a thin branch's where the trunk's wall passes it: on the side-
    branch SV case that measured the trunk's wall in radii of its 2.7 mm branch (up to 4.5 of
    them away) and doubled input -> mesh p95 (0.32 instead of 0.16)."""
    d, i = tree.query(points, k=min(k, sk.n_points))
    d, i = d.reshape(len(points), -1), i.reshape(len(points), -1)
    best = np.argmin(np.abs(d - sk.radii[i]), axis=1)
    return sk.radii[i[np.arange(len(points)), best]]


def wall_distances(mesh_path: Path, skeleton_path: Path, surface: tuple) -> dict:
    """mesh wall -> surface and surface -> mesh boundary distances over the local radius."""
    from scipy.spatial import cKDTree

    from tubemesh.extraction import triangle_areas
    from tubemesh.hexmesh import WALL
    from tubemesh.vtkio.hexmesh import read_vtu, vtk_to_hexmesh
    from tubemesh.vtkio.skeleton_io import read_skeleton
    mesh = vtk_to_hexmesh(read_vtu(mesh_path), read_vtu(mesh_path.with_name(mesh_path.stem + "_boundary.vtu")))
    sk = read_skeleton(skeleton_path)
    v, f = surface
    corners = v[f]
    centroid, area = corners.mean(1), triangle_areas(v, f)
    skeleton_tree = cKDTree(sk.points)
    wall = face_samples(mesh, mesh.boundary_faces[mesh.boundary_ids == WALL], 4)
    d_out = distance_to_triangles(wall, corners, cKDTree(centroid)) / local_radii(sk, skeleton_tree, wall)
    boundary = face_triangles(mesh, mesh.boundary_faces, 16)
    d_in = (distance_to_triangles(centroid, boundary, cKDTree(boundary.mean(axis=1)))
            / local_radii(sk, skeleton_tree, centroid))
    order = np.argsort(d_in)
    cum = np.cumsum(area[order]) / area.sum()
    weighted = lambda q: float(d_in[order][np.searchsorted(cum, q)])  # noqa: E731
    return dict(out_median=float(np.median(d_out)), out_p95=float(np.percentile(d_out, 95)),
                out_beyond=float((d_out > 1).mean()), in_median=weighted(0.5), in_p95=weighted(0.95),
                in_beyond=float(area[d_in > 1].sum() / area.sum()))


def run_case(case, args, work: Path, wall: str = "convolution") -> dict:
    """One case's row; wall "lumen" meshes with --lumen (the input surface, image or the
    surface a centerline is measured against), "convolution" without."""
    name, rel, kind, expected, measure_against = case
    path = CASES / rel
    stem = Path(rel).stem.replace(".", "_")
    sk_path, mesh_path = work / f"{stem}_skeleton.vtp", work / f"{stem}_{wall}.vtu"
    row = dict(name=name + (" [lumen]" if wall == "lumen" else ""), kind=kind, expected=expected)
    code, sk_sum, err, row["t_skeleton"] = run(["skeleton", str(path), "-o", str(sk_path)])
    if code != 0 or sk_sum is None:
        row["error"] = "skeleton: " + (err.splitlines()[-1] if err else f"exit {code}")
        return row
    row["found"] = (sk_sum["endpoints"], sk_sum["junctions"], sk_sum["cycles"])
    row["method"] = sk_sum.get("method", kind)
    row["check"] = sk_sum.get("check_passed")
    row["uncovered"] = sk_sum.get("uncovered_share")
    row["outside"] = (sk_sum.get("points_outside", 0) or 0) + (sk_sum.get("chords_outside", 0) or 0)
    against = CASES / measure_against if measure_against else (path if kind != "centerline" else None)
    lumen = ["--lumen", str(against)] if wall == "lumen" else []
    elements = ["--elements", *map(str, args.elements)] if args.elements else []      # default: automatic
    code, m_sum, err, row["t_mesh"] = run(["mesh", str(sk_path), "-o", str(mesh_path), "--order", str(args.order),
                                           *elements, *lumen])
    if code != 0 or m_sum is None or m_sum.get("output") is None:
        row["error"] = "mesh: " + (err.splitlines()[-1] if err else f"exit {code}")
        return row
    row.update(elements=m_sum["elements"], min_sj=m_sum["min_scaled_jacobian"],
               certified=m_sum["certified_invalid"] == 0 and m_sum["uncertain"] == 0,
               fallback=m_sum.get("fallback", {}).get("fallback_blocks", 0),
               crossings=m_sum.get("wall_self_intersections", 0))
    if against is not None:
        row.update(wall_distances(mesh_path, sk_path, surface_triangles(against, kind)))
    return row


def fmt_row(r) -> list:
    def topo(t):
        return "/".join("-" if x is None else str(x) for x in t) if t else "-"
    ok_topo = "found" in r and all(e is None or e == f for e, f in zip(r["expected"], r["found"]))
    cells = [r["name"], topo(r["expected"]), topo(r.get("found")) + ("" if ok_topo else " ✗"), r.get("method", "-")]
    if "error" in r:
        return cells + [r["error"][:90]] + [""] * 7
    cells += [f"{100 * r['uncovered']:.1f} %" if r.get("uncovered") is not None else "-", str(r.get("outside", "-")),
              f"{r['elements']}", ("yes" if r["certified"] else "NO") + (f", {r['fallback']} softened" if r["fallback"] else "")
              + (f", {r['crossings']} wall crossing(s)" if r.get("crossings") else ""),
              f"{r['min_sj']:.3f}"]
    if "in_beyond" in r:
        cells += [f"{r['out_median']:.3f} / {r['out_p95']:.3f} / {100 * r['out_beyond']:.1f} %",
                  f"{r['in_median']:.3f} / {r['in_p95']:.3f} / {100 * r['in_beyond']:.1f} %"]
    else:
        cells += ["-", "-"]
    cells.append(f"{r['t_skeleton']:.1f} + {r['t_mesh']:.1f}")
    return cells


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", nargs="*", help="case names containing these words")
    ap.add_argument("--order", type=int, default=2)
    ap.add_argument("--elements", type=int, nargs="+",
                    help="elements per block edge: N, or radial circumferential axial (default: tubemesh's automatic)")
    ap.add_argument("--keep", type=Path, help="keep the skeletons and meshes in this folder")
    ap.add_argument("--walls", nargs="+", default=["convolution", "lumen"], choices=["convolution", "lumen"],
                    help="mesh each case with the wall on the convolution surface, on the input (--lumen), or both")
    args = ap.parse_args(argv)
    if not CASES.is_dir():
        print(f"{CASES} not found: nothing to measure")
        return 0
    cases = [c for c in REAL_CASES if not args.only or any(w.lower() in c[0].lower() for w in args.only)]
    with tempfile.TemporaryDirectory() as tmp:
        work = args.keep or Path(tmp)
        work.mkdir(parents=True, exist_ok=True)
        rows = []
        for c in cases:
            for wall in args.walls:
                if wall == "lumen" and c[2] == "centerline" and c[4] is None:
                    continue                                   # no surface to put the wall on
                rows.append(fmt_row(run_case(c, args, work, wall)))
    print_table(["case", "expected e/j/c", "found", "method", "uncovered", "outside", "elements",
                 "certified valid", "min SJ", "mesh→input med/p95/>1r", "input→mesh med/p95/>1r (area)",
                 "seconds skel + mesh"], rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())
