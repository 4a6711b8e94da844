"""tubemesh against what users would otherwise use, on the same vessels, measured in one run.

    pip install -e .[gmsh]           # Gmsh's python package `gmsh`
    python benchmarks/vs_peers.py [--cases aorta1 iliac] [--orders 2 3] [--elements 1 2]
        [--stl-subdivisions 2 3 4 6] [--iso-stl-spacing 0.25] [--quick]

For SynthAorta case 1 (../shared/cases/synthaorta/aorta_001_skeleton.vtp) and the VMTK iliac
centerline (../shared/cases/iliac_bifurcation_vmtk/aorta-centerline.vtp):

1. Reference volume V_ref of the convolution domain (skeleton with extended ends, iso 0.1, cut
   by the cap planes): tubemesh order 4 at --ref-elements per block, Gauss volume
   (tubemesh.quality.element_volumes); its validity is printed.
2. tubemesh: skeleton -> VTU (convolution surface, block structure, order-p mesh, write_vtu):
   wall-clock seconds, elements, nodes, invalid elements, volume error |V - V_ref| / V_ref, for
   each --orders x --elements.
3. Gmsh: an STL of the same domain, filled with linear tets (Delaunay; the STL triangles are
   the boundary mesh, interior sizes grow from it), one run per --stl-subdivisions s: the STL
   is the boundary of the reference mesh with every face evaluated on an s x s grid (2 s^2
   triangles per face), i.e. points on the convolution surface and on our cap planes,
   watertight. Its chord error is the tet mesh's geometric error. Seconds (STL export and Gmsh
   separately), tets, nodes, volume error. Gmsh's own surface remeshing (classifySurfaces +
   createGeometry at MeshSizeMax, --gmsh-remesh-sizes) is tried too and only its status is
   printed: on SynthAorta it fails ("overlapping facets") at every size tried.
   The iso-surface route (ConvolutionSurfaceSource of the extended skeleton, contour points
   projected, tails beyond the caps clipped, holes filled) is measured as well
   (--iso-stl-spacing, 0 = skip); only its volume error is printed: ~1 % at 0.25 r_min
   (marching-cubes chords, ~(h/r)^2/6), and its filled caps are not clean enough for Gmsh.
4. Matched geometric error: for every tubemesh mesh, the coarsest Gmsh run whose volume error
   is <= ours ("not reached" when none is); ratios Gmsh / tubemesh of seconds, elements, nodes.
5. Authors' linear hex meshes aorta_001_reference_ref{1,2,4}.vtu (case 1 only) against our
   order-1 (and order-2) mesh at the same refinement K (K^3 elements per block): elements,
   nodes, scaled Jacobian (tubemesh.quality; = VTK's HexScaledJacobian at p = 1) min / p5 /
   median, invalid elements, volume error against V_ref (their wall is not our surface: see
   benchmarks/surface_vs_authors.py).
"""
from __future__ import annotations

import argparse
import math
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import (  # noqa: E402
    SYNTHAORTA,
    boundary_triangles,
    fallback_text,
    fmt,
    have,
    mesh_with_report,
    print_table,
    segment_distance,
    skeleton_of,
    warn,
)

CASES = ("aorta1", "iliac")
ISO = 0.1


# ------------------------------------------------------------------ tubemesh
def ours(skeleton, order, elements, workdir):
    """skeleton -> VTU with timing. Returns dict (never raises)."""
    from tubemesh import pipeline
    from tubemesh.quality import element_quality, element_volumes
    from tubemesh.vtkio.hexmesh import write_vtu
    row = {"order": order, "elements_per_block": elements}
    t = time.perf_counter()
    try:                                   # = pipeline.mesh_skeleton, plus the mesher's report
        skeleton.validate()
        surf = pipeline.convolution_surface(skeleton, ISO)
        bs = pipeline.block_structure(skeleton, surf)
        mesh, rep = mesh_with_report(bs, surf, order, elements)
        path = os.path.join(workdir, f"ours_p{order}_n{elements}.vtu")
        write_vtu(mesh, path)
    except Exception as e:  # noqa: BLE001
        row["status"] = f"FAILED ({type(e).__name__}: {str(e)[:120]})"
        return row
    row["seconds"] = time.perf_counter() - t
    q = element_quality(mesh)
    row.update(mesh=mesh, blocks=bs.n_blocks, fallback=fallback_text(rep), elements=mesh.n_cells, nodes=mesh.n_points,
               invalid=q.n_invalid, volume=float(element_volumes(mesh).sum()),
               sj=q.scaled_jacobian, file_mb=os.path.getsize(path) / 1e6,
               status="valid" if q.n_invalid == 0 else f"INVALID ({q.n_invalid})")
    os.remove(path)
    return row


def cap_planes(mesh):
    """[(centre (3,), outward unit normal (3,), radius)] of the cap faces (boundary id >= 1)."""
    out = []
    ids = np.asarray(mesh.boundary_ids)
    F = np.asarray(mesh.boundary_faces)
    p = mesh.order
    for k in np.unique(ids[ids >= 1]):
        f = F[ids == k]
        P = mesh.points[np.unique(f)]
        c = P.mean(0)
        nrm = np.linalg.svd(P - c)[2][2]
        # ij order, normal i x j outward: corners 0, p (i), p (p+1) (j)
        a, b, d = mesh.points[f[:, 0]], mesh.points[f[:, p]], mesh.points[f[:, p * (p + 1)]]
        if np.cross(b - a, d - a).sum(0) @ nrm < 0:
            nrm = -nrm
        out.append((c, nrm, float(np.linalg.norm(P - c, axis=1).max())))
    return out


# ------------------------------------------------------------------ surface for Gmsh
def capped_surface(skeleton, caps, spacing, stl_path):
    """Convolution iso-surface (extended ends) cut at the cap planes and closed; written as STL.

    A contour point is in the tail of cap k when it is beyond the cap plane and closer to the
    segment leaving cap k along its normal (extension + kernel support long) (or to the last skeleton edge of that end) than to any other
    skeleton edge; tails are clipped, the largest region kept, the cap holes filled.
    Returns (vtkPolyData, seconds, volume by vtkMassProperties, triangles).
    """
    from vtkmodules.vtkFiltersCore import (
        vtkCleanPolyData,
        vtkClipPolyData,
        vtkMassProperties,
        vtkPolyDataConnectivityFilter,
        vtkPolyDataNormals,
        vtkTriangleFilter,
    )
    from vtkmodules.vtkFiltersModeling import vtkFillHolesFilter

    from tubemesh.convolution import rho_star
    from tubemesh.filters.convolution_source import ConvolutionSurfaceSource
    from tubemesh.pipeline import END_EXTENSION
    from tubemesh.vtkio.arrays import points_of, to_vtk_array
    from tubemesh.vtkio.skeleton_io import skeleton_to_polydata, write_polydata
    t = time.perf_counter()
    ext = skeleton.extended_ends(END_EXTENSION / rho_star(ISO))
    src = ConvolutionSurfaceSource()
    src.SetInputDataObject(0, skeleton_to_polydata(ext))
    src.SetIsoValue(ISO)
    src.SetSampleSpacing(spacing)
    src.SetProjectPoints(True)
    src.Update()
    poly = src.GetOutputDataObject(0)
    x = points_of(poly)
    E = skeleton.edges
    d_edges = segment_distance(x[:, None], skeleton.points[E[:, 0]][None], skeleton.points[E[:, 1]][None])  # (n, m)
    ends = skeleton.endpoints
    far = 1e3 * float(skeleton.radii.max())
    tail = np.full(len(x), -far)
    for c, nrm, rad in caps:
        e = ends[np.argmin(np.linalg.norm(skeleton.points[ends] - c, axis=1))]
        own = np.flatnonzero((E == e).any(1))
        tail_len = (END_EXTENSION / rho_star(ISO) + 2.0) * float(skeleton.radii[e])   # extension + kernel support
        d_half = segment_distance(x, c, c + tail_len * nrm)
        others = np.delete(d_edges, own, axis=1).min(axis=1) if len(E) > len(own) else np.full(len(x), np.inf)
        mine = np.minimum(d_half, d_edges[:, own].min(axis=1)) < others
        s = (x - c) @ nrm
        tail = np.where(mine, np.maximum(tail, s), tail)
    poly.GetPointData().SetScalars(to_vtk_array(tail, "Tail"))
    clip = vtkClipPolyData()
    clip.SetInputData(poly)
    clip.SetValue(0.0)
    clip.InsideOutOn()                                 # keep Tail < 0
    conn = vtkPolyDataConnectivityFilter()
    conn.SetInputConnection(clip.GetOutputPort())
    conn.SetExtractionModeToLargestRegion()
    fill = vtkFillHolesFilter()
    fill.SetInputConnection(conn.GetOutputPort())
    fill.SetHoleSize(1e9)
    clean = vtkCleanPolyData()
    clean.SetInputConnection(fill.GetOutputPort())
    tri = vtkTriangleFilter()
    tri.SetInputConnection(clean.GetOutputPort())
    nrm_f = vtkPolyDataNormals()
    nrm_f.SetInputConnection(tri.GetOutputPort())
    nrm_f.ConsistencyOn()
    nrm_f.AutoOrientNormalsOn()
    nrm_f.SplittingOff()
    nrm_f.Update()
    out = nrm_f.GetOutput()
    write_polydata(out, str(stl_path))
    seconds = time.perf_counter() - t
    mp = vtkMassProperties()
    mp.SetInputData(out)
    mp.Update()
    return out, seconds, float(mp.GetVolume()), int(out.GetNumberOfCells())


def boundary_stl(mesh, subdivisions, stl_path):
    """Closed triangulation of the boundary of an order-p HexMesh, written as STL.

    Each boundary face (wall and caps) is evaluated with its Lagrange map at
    (subdivisions + 1)^2 equispaced points and split into 2 subdivisions^2 triangles (normal
    i x j, outward); points shared between faces are merged. On the order-4 reference mesh
    this is the convolution domain to ~1e-5 of its volume, so the STL's own (chord) error is the
    only geometric floor. Returns (seconds, volume by vtkMassProperties, triangles, open edges).
    """
    from vtkmodules.vtkFiltersCore import vtkMassProperties

    from tubemesh.vtkio.skeleton_io import write_polydata
    from tubemesh.vtkio.surface_io import triangles_to_polydata
    t0 = time.perf_counter()
    verts, tris, _, _ = boundary_triangles(mesh, subdivisions)
    e = np.sort(np.r_[tris[:, [0, 1]], tris[:, [1, 2]], tris[:, [2, 0]]], axis=1)
    _, cnt = np.unique(e, axis=0, return_counts=True)
    poly = triangles_to_polydata(verts, tris)
    write_polydata(poly, str(stl_path))
    seconds = time.perf_counter() - t0
    mp = vtkMassProperties()
    mp.SetInputData(poly)
    mp.Update()
    return seconds, float(mp.GetVolume()), len(tris), int((cnt != 2).sum())


def gmsh_tets(stl_path, curvature_n=0, size_max=None, threads=1, remesh=False):
    """Gmsh: STL -> volume -> linear tets (Delaunay).

    remesh=False: the STL triangles are the boundary mesh (Surface Loop of the discrete surface;
    interior sizes grow from the boundary). remesh=True: classifySurfaces(40 deg) +
    createGeometry, the surface is remeshed at Mesh.MeshSizeMax = size_max (absolute);
    curvature_n > 0 also sets Mesh.MeshSizeFromCurvature (elements per 2 pi).
    Returns dict with seconds_geometry, seconds_mesh, elements (tets), nodes, volume, inverted,
    status (never raises).
    """
    import gmsh
    row = {"curvature_n": curvature_n, "size": size_max}
    gmsh.initialize()
    try:
        gmsh.option.setNumber("General.Terminal", 0)
        gmsh.option.setNumber("General.NumThreads", threads)
        t = time.perf_counter()
        gmsh.merge(str(stl_path))
        if remesh:
            gmsh.model.mesh.classifySurfaces(40 * math.pi / 180, True, True, math.pi)
            gmsh.model.mesh.createGeometry()
        surfaces = [s[1] for s in gmsh.model.getEntities(2)]
        loop = gmsh.model.geo.addSurfaceLoop(surfaces)
        gmsh.model.geo.addVolume([loop])
        gmsh.model.geo.synchronize()
        t_geo = time.perf_counter() - t
        if curvature_n:
            gmsh.option.setNumber("Mesh.MeshSizeFromCurvature", curvature_n)
        if size_max:
            gmsh.option.setNumber("Mesh.MeshSizeMax", size_max)
        gmsh.option.setNumber("Mesh.MeshSizeExtendFromBoundary", 1)
        gmsh.option.setNumber("Mesh.Algorithm3D", 1)
        t = time.perf_counter()
        gmsh.model.mesh.generate(3)
        t_mesh = time.perf_counter() - t
        tags, xyz, _ = gmsh.model.mesh.getNodes()
        X = xyz.reshape(-1, 3)
        pos = np.empty(int(tags.max()) + 1, np.int64)
        pos[tags.astype(np.int64)] = np.arange(len(tags))
        etypes, _, enodes = gmsh.model.mesh.getElements(3)
        tets = np.concatenate([en for et, en in zip(etypes, enodes) if et == 4]).astype(np.int64).reshape(-1, 4)
        T = X[pos[tets]]
        vol6 = np.einsum("ij,ij->i", np.cross(T[:, 1] - T[:, 0], T[:, 2] - T[:, 0]), T[:, 3] - T[:, 0])
        row.update(seconds_geometry=t_geo, seconds_mesh=t_mesh, seconds=t_geo + t_mesh,
                   elements=len(tets), nodes=len(tags), volume=float(np.abs(vol6).sum() / 6.0),
                   inverted=int(min((vol6 <= 0).sum(), (vol6 >= 0).sum())),
                   surfaces=len(surfaces), status="ok")
    except Exception as e:  # noqa: BLE001
        row["status"] = f"FAILED ({type(e).__name__}: {str(e)[:120]})"
    finally:
        gmsh.finalize()
    return row


# ------------------------------------------------------------------ authors
def authors(k):
    """Authors' SynthAorta case-1 mesh at refinement k as a HexMesh (None when absent)."""
    path = SYNTHAORTA / f"aorta_001_reference_ref{k}.vtu"
    if not path.exists():
        return None
    from tubemesh.vtkio.hexmesh import read_vtu, vtk_to_hexmesh
    return vtk_to_hexmesh(read_vtu(str(path)))


def sj_summary(sj):
    sj = np.asarray(sj, float)
    return float(sj.min()), float(np.percentile(sj, 5)), float(np.median(sj))


# ------------------------------------------------------------------ one case
def run_case(case, args, workdir):
    from tubemesh.quality import element_quality, element_volumes
    sk = skeleton_of(case)
    if sk is None:
        warn(f"{case}: case data not found; skipped")
        return
    print(f"\n# {case}: {sk.n_points} skeleton points, radii {sk.radii.min():.3g}-{sk.radii.max():.3g}", flush=True)
    # 1. reference volume
    ref = ours(sk, 4, args.ref_elements, workdir)
    if "volume" not in ref:
        warn(f"{case}: reference mesh failed: {ref['status']}")
        return
    V = ref["volume"]
    print(f"reference: order 4, n = {args.ref_elements}: {ref['elements']} elements, {ref['status']}, "
          f"fallback {ref['fallback']}, "
          f"V_ref = {V:.8g} ({ref['seconds']:.1f} s)")
    caps = cap_planes(ref["mesh"])
    # 2. ours
    rows = []
    for p in args.orders:
        for n in args.elements:
            r = ours(sk, p, n, workdir)
            if "volume" in r:
                r["volume_error"] = abs(r["volume"] - V) / V
            rows.append(r)
    if args.iso_stl_spacing > 0:
        try:
            _, t_iso, v_iso, n_iso = capped_surface(sk, caps, args.iso_stl_spacing * float(sk.radii.min()),
                                                     Path(workdir) / f"{case}_iso.stl")
            print(f"iso-surface STL (spacing {args.iso_stl_spacing:g} r_min): {n_iso} triangles, {t_iso:.1f} s, "
                  f"volume error {abs(v_iso - V) / V:.2e} (not used for Gmsh)", flush=True)
        except Exception as e:  # noqa: BLE001
            warn(f"{case}: iso-surface STL failed: {type(e).__name__}: {e}")
    # 3. gmsh
    grows = []
    if have("gmsh"):
        for sub in args.stl_subdivisions:
            stl = Path(workdir) / f"{case}_s{sub}.stl"
            t_stl, v_stl, ntri, open_edges = boundary_stl(ref["mesh"], sub, stl)
            g = gmsh_tets(stl)
            g.update(subdivisions=sub, triangles=ntri, open_edges=open_edges, seconds_surface=t_stl,
                     stl_error=abs(v_stl - V) / V)
            if "volume" in g:
                g["volume_error"] = abs(g["volume"] - V) / V
            grows.append(g)
            print(f"  gmsh STL s={sub}: {ntri} triangles ({open_edges} open edges, volume error {g['stl_error']:.2e}): "
                  f"{g.get('status')} {g.get('elements', '-')} tets {fmt(g.get('seconds', float('nan')), '.1f')} s "
                  f"err {fmt(g.get('volume_error', float('nan')), '.2e')}", flush=True)
        for h in args.gmsh_remesh_sizes:
            g = gmsh_tets(Path(workdir) / f"{case}_s{max(args.stl_subdivisions)}.stl", 0,
                          h * float(sk.radii.min()), remesh=True)
            print(f"  gmsh remeshed surface (classifySurfaces + createGeometry), h = {h:g} r_min: {g['status']} "
                  f"{g.get('elements', '-')} tets {fmt(g.get('seconds', float('nan')), '.1f')} s", flush=True)
    else:
        warn("gmsh not importable (pip install -e .[gmsh]); Gmsh columns skipped")

    print(f"\n## {case}: tubemesh (skeleton -> VTU), V_ref = {V:.8g}")
    print_table(["p", "n", "blocks", "elements", "nodes", "seconds", "vol err", "min SJ", "fallback", "status"],
                [[r["order"], r["elements_per_block"], r.get("blocks", "-"), r.get("elements", "-"), r.get("nodes", "-"),
                  fmt(r.get("seconds", float("nan")), ".2f"), r.get("volume_error", float("nan")),
                  fmt(float(np.min(r["sj"])) if "sj" in r else float("nan"), ".3f"), r.get("fallback", "-"),
                  r.get("status", "")]
                 for r in rows])
    if grows:
        print(f"\n## {case}: Gmsh linear tets (Delaunay) filling an STL of the same domain (boundary of the "
              f"reference mesh, s x s x 2 triangles per face; the STL is Gmsh's boundary mesh)")
        print_table(["s", "triangles", "STL vol err", "tets", "nodes", "seconds", "vol err", "status"],
                    [[g["subdivisions"], g["triangles"], g["stl_error"], g.get("elements", "-"), g.get("nodes", "-"),
                      fmt(g.get("seconds", float("nan")), ".2f"), g.get("volume_error", float("nan")),
                      g.get("status", "")] for g in grows])
        print(f"\n## {case}: matched volume error (coarsest Gmsh run with error <= ours); ratios Gmsh / tubemesh")
        mrows = []
        ok_g = sorted([g for g in grows if "volume_error" in g], key=lambda g: g["elements"])
        for r in rows:
            if "volume_error" not in r:
                continue
            hit = next((g for g in ok_g if g["volume_error"] <= r["volume_error"]), None)
            if hit is None:
                mrows.append([r["order"], r["elements_per_block"], r["volume_error"], "not reached", "-", "-", "-",
                              r["status"]])
                continue
            g_time = hit["seconds"]
            mrows.append([r["order"], r["elements_per_block"], r["volume_error"],
                          f"s={hit['subdivisions']} ({hit['volume_error']:.2e})",
                          f"{g_time:.1f} / {r['seconds']:.1f} = {g_time / r['seconds']:.2f}",
                          f"{hit['elements']} / {r['elements']} = {hit['elements'] / r['elements']:.1f}",
                          f"{hit['nodes']} / {r['nodes']} = {hit['nodes'] / r['nodes']:.2f}", r["status"]])
        print_table(["p", "n", "our vol err", "Gmsh run", "seconds", "elements", "nodes",
                     "our status"], mrows)
    # 5. authors
    if case == "aorta1":
        arows = []
        for k in (1, 2, 4):
            A = authors(k)
            if A is None:
                continue
            qa = element_quality(A)
            va = float(element_volumes(A).sum())
            arows.append([f"authors ref{k}", 1, A.n_cells, A.n_points, *sj_summary(qa.scaled_jacobian), qa.n_invalid,
                          abs(va - V) / V])
            for p in (1, 2):
                r = next((x for x in rows if x["order"] == p and x["elements_per_block"] == k and "sj" in x), None)
                if r is None and k <= args.max_authors_n:
                    r = ours(sk, p, k, workdir)
                    if "volume" in r:
                        r["volume_error"] = abs(r["volume"] - V) / V
                if r is not None and "sj" in r:
                    arows.append([f"tubemesh n={k}", p, r["elements"], r["nodes"], *sj_summary(r["sj"]), r["invalid"],
                                  r["volume_error"]])
        if arows:
            print("\n## aorta1: authors' linear hex meshes vs tubemesh at equal refinement "
                  "(scaled Jacobian = tubemesh.quality; vol err vs V_ref of our domain)")
            print_table(["mesh", "p", "elements", "nodes", "SJ min", "SJ p5", "SJ median", "invalid", "vol err"],
                        [[a[0], a[1], a[2], a[3], fmt(a[4], ".3f"), fmt(a[5], ".3f"), fmt(a[6], ".3f"), a[7], a[8]]
                         for a in arows])
            byk = {}
            for a in arows:
                byk.setdefault(a[0].split("ref")[-1].split("=")[-1], []).append(a)
            for k, group in byk.items():
                au = next((a for a in group if a[0].startswith("authors")), None)
                us = next((a for a in group if a[0].startswith("tubemesh") and a[1] == 1), None)
                if au and us:
                    print(f"  K={k}: elements ours/authors = {us[2] / au[2]:.3f}, SJ median ours/authors = "
                          f"{us[6] / au[6]:.3f}, SJ min ours - authors = {us[4] - au[4]:+.3f}")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", nargs="+", default=list(CASES), choices=CASES)
    ap.add_argument("--orders", nargs="+", type=int, default=[2, 3])
    ap.add_argument("--elements", nargs="+", type=int, default=[1, 2])
    ap.add_argument("--ref-elements", type=int, default=3, help="elements per block of the order-4 reference")
    ap.add_argument("--stl-subdivisions", nargs="+", type=int, default=[2, 3, 4, 6],
                    help="STL resolutions for Gmsh: 2 s^2 triangles per boundary face of the reference mesh")
    ap.add_argument("--gmsh-remesh-sizes", nargs="*", type=float, default=[1.0],
                    help="also try Gmsh's own surface remeshing at MeshSizeMax = value * r_min (status only)")
    ap.add_argument("--iso-stl-spacing", type=float, default=0.25,
                    help="also build the clipped iso-surface STL at this spacing / r_min and print its volume error")
    ap.add_argument("--max-authors-n", type=int, default=4, help="largest n meshed extra for the authors' table")
    ap.add_argument("--keep", default=None, help="keep the STL files in this directory")
    ap.add_argument("--quick", action="store_true", help="smallest configuration (smoke test)")
    args = ap.parse_args(argv)
    if args.quick:
        args.cases, args.orders, args.elements, args.ref_elements = args.cases[:1], [2], [1], 1
        args.stl_subdivisions, args.gmsh_remesh_sizes, args.max_authors_n = [2], [], 1
        args.iso_stl_spacing = 0.0
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        work = args.keep or tmp
        os.makedirs(work, exist_ok=True)
        for c in args.cases:
            run_case(c, args, work)
    print(f"\ntotal {time.perf_counter() - t0:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
