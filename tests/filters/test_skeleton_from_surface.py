"""SkeletonFromSurface on real vessel cases: topology, distance to VMTK's centerline, radii."""
import json
import subprocess
import sys

import numpy as np
import pytest
from scipy.spatial import cKDTree

from tests.conftest import case_path
from tubemesh.filters.skeleton_from_surface import SkeletonFromSurface, extract_skeleton
from tubemesh.vtkio.skeleton_io import polydata_to_skeleton, read_skeleton
from tubemesh.vtkio.surface_io import read_image, read_surface


def dense(ref, n=20):
    """Points and radii sampled densely along a reference skeleton's edges."""
    t = np.linspace(0, 1, n)[:, None, None]
    a, b = ref.edges[:, 0], ref.edges[:, 1]
    pts = (ref.points[a][None] * (1 - t) + ref.points[b][None] * t).reshape(-1, 3)
    rad = (ref.radii[a][None] * (1 - t[..., 0]) + ref.radii[b][None] * t[..., 0]).reshape(-1)
    return pts, rad


def compare(sk, ref):
    """(mean distance / local radius, mean relative radius error) of sk's points to ref. The
    endpoints are left out: ours reach the flat caps, VMTK's stop about a radius before them,
    where the inscribed sphere touches the cap."""
    pts, rad = dense(ref)
    inner = sk.degree != 1
    d, i = cKDTree(pts).query(sk.points[inner])
    return float(np.mean(d / rad[i])), float(np.mean(np.abs(sk.radii[inner] - rad[i]) / rad[i]))


def run_filter(data, **props):
    f = SkeletonFromSurface()
    for k, v in props.items():
        getattr(f, "Set" + k)(v)
    f.SetInputDataObject(data)
    f.Update()
    out = f.GetOutputDataObject(0)
    assert out.GetPointData().GetArray("Radius") is not None
    return polydata_to_skeleton(out, merge_tol=0.0), f.info  # one 2-point line per edge: no merging


@pytest.fixture(scope="module")
def iliac():
    surf = read_surface(case_path("iliac_bifurcation_vmtk", "aorta-surface.vtp"))
    ref = read_skeleton(case_path("iliac_bifurcation_vmtk", "aorta-centerline.vtp"))
    return surf, ref


def test_iliac_surface_matches_vmtk(iliac):
    surf, ref = iliac
    sk, info = run_filter(surf)
    assert len(sk.junctions) == 1 and len(sk.endpoints) == 3 and sk.n_cycles == 0
    dist, rad_err = compare(sk, ref)
    assert dist < 0.10, dist
    assert rad_err < 0.15, rad_err


@pytest.mark.slow
def test_iliac_scale_invariance(iliac):
    surf, _ = iliac
    from tubemesh.vtkio.surface_io import polydata_to_triangles, triangles_to_polydata
    v, f = polydata_to_triangles(surf)
    base = extract_skeleton(surf)
    for s in (10.0, 1e-3):
        sk = extract_skeleton(triangles_to_polydata(v * s, f))
        assert len(sk.junctions) == len(base.junctions) and len(sk.endpoints) == len(base.endpoints)
        d, _ = cKDTree(dense(base)[0] * s).query(sk.points)  # distance to base's polyline
        r = np.median(base.radii) * s
        assert np.mean(d) < 0.05 * r
        assert abs(np.median(sk.radii) / r - 1) < 0.03


def test_iliac_open_ends_are_capped_and_endpoints_at_caps():
    surf = read_surface(case_path("iliac_bifurcation_vmtk", "aorta-surface-open-ends.stl"))
    sk, info = run_filter(surf)
    assert info["caps"] == 3 and info["caps_attached"] == 3
    assert len(sk.junctions) == 1 and len(sk.endpoints) == 3


@pytest.mark.slow
def test_iliac_levelset_image_same_topology():
    img = read_image(case_path("iliac_bifurcation_vmtk", "aorta-final-levelset.mha"))
    sk, _ = run_filter(img, Threshold=0.0)
    assert len(sk.junctions) == 1 and len(sk.endpoints) == 3
    # as read by VTK the image frame is the surfaces' frame with x and y negated (LPS vs RAS)
    # up to a small shift: fit the shift, then compare with VMTK's centerline
    ref = read_skeleton(case_path("iliac_bifurcation_vmtk", "aorta-centerline.vtp"))
    pts, rad = dense(ref)
    tree = cKDTree(pts)
    p = sk.points[sk.degree != 1] * np.array([-1.0, -1.0, 1.0])   # ends: see compare()
    shift = np.zeros(3)
    for _ in range(30):
        _, i = tree.query(p + shift)
        shift += (pts[i] - (p + shift)).mean(0)
    d, i = tree.query(p + shift)
    assert np.linalg.norm(shift) < 3.0
    assert np.mean(d / rad[i]) < 0.10
    assert np.mean(np.abs(sk.radii[sk.degree != 1] - rad[i]) / rad[i]) < 0.15


@pytest.mark.parametrize("name", ["artery.stl", "bifurcation.stl"])
@pytest.mark.slow
def test_carotid_open_surfaces(name):
    surf = read_surface(case_path("carotid_bifurcation_gmsh", name))
    sk, info = run_filter(surf)
    assert info["caps"] == 3
    assert len(sk.junctions) == 1 and len(sk.endpoints) == 3


@pytest.mark.slow
def test_coronary_tree_has_inlet_and_six_outlets():
    surf = read_surface(case_path("coronary_left_dfemtoolz", "m1_fluid.stl"))
    sk, _ = run_filter(surf)
    assert len(sk.endpoints) == 7
    assert sk.n_components == 1 and sk.n_cycles == 0
    # each of the inlet/outlet cap patches BC0..BC6 has its own endpoint about one cap radius
    # inside (where the inscribed sphere touches the cap, as in VMTK)
    from tubemesh.vtkio.surface_io import load_triangles
    ends = sk.points[sk.endpoints]
    nearest = []
    for k in range(7):
        v, _ = load_triangles(case_path("coronary_left_dfemtoolz", f"BC{k}.stl"), target_triangles=0)
        c = v.mean(0)
        d = np.linalg.norm(ends - c, axis=1) / np.linalg.norm(v - c, axis=1).max()
        assert d.min() < 2.0, (k, d.min())
        nearest.append(int(np.argmin(d)))
    assert len(set(nearest)) == 7


@pytest.mark.parametrize("case", ["001", "002", "003"])
def test_synthaorta_boundary_surface(case):
    surf = read_surface(case_path("synthaorta", f"aorta_{case}_reference_ref4.vtu"))
    ref = read_skeleton(case_path("synthaorta", f"aorta_{case}_skeleton.vtp"))
    sk, _ = run_filter(surf)
    assert len(sk.junctions) == 3 and len(sk.endpoints) == 5 and sk.n_cycles == 0
    dist, rad_err = compare(sk, ref)
    assert dist < 0.10, dist
    assert rad_err < 0.20, rad_err


def test_centerline_passes_through(iliac):
    from tubemesh.vtkio.skeleton_io import read_polydata
    poly = read_polydata(case_path("iliac_bifurcation_vmtk", "aorta-centerline.vtp"))
    sk, _ = run_filter(poly)
    ref = iliac[1]
    assert len(sk.junctions) == len(ref.junctions) == 1 and len(sk.endpoints) == 3
    assert np.isclose(sk.radii.max(), ref.radii.max()) and np.isclose(sk.radii.min(), ref.radii.min())


@pytest.mark.slow
def test_cli_skeleton(tmp_path):
    out = tmp_path / "sk.vtp"
    src = case_path("carotid_bifurcation_gmsh", "bifurcation.stl")
    r = subprocess.run([sys.executable, "-m", "tubemesh", "skeleton", str(src), "-o", str(out), "--json", "-q"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    summary = json.loads(r.stdout)
    assert summary["junctions"] == 1 and summary["endpoints"] == 3 and summary["kind"] == "surface"
    sk = read_skeleton(out)
    assert sk.n_points == summary["points"]
    bad = subprocess.run([sys.executable, "-m", "tubemesh", "skeleton", str(tmp_path / "none.stl"), "-o", str(out)],
                         capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and "no such file" in bad.stderr


@pytest.mark.slow
def test_degenerate_triangles_and_duplicates_give_same_skeleton(iliac):
    """Slivers, repeated faces and duplicated vertices must not produce NaNs or change topology."""
    from tubemesh.extraction import skeleton_from_triangles
    from tubemesh.vtkio.surface_io import polydata_to_triangles
    v, f = polydata_to_triangles(iliac[0])
    rng = np.random.default_rng(1)
    # duplicate 200 vertices (faces referencing the copies), add zero-area and repeated faces
    dup = rng.choice(len(v), 200, replace=False)
    v2 = np.vstack([v, v[dup] + 1e-9])
    f2 = f.copy()
    remap = np.arange(len(v))
    remap[dup] = len(v) + np.arange(200)
    f2[: len(f) // 2] = remap[f2[: len(f) // 2]]
    slivers = np.c_[f[:50, 0], f[:50, 1], f[:50, 0]]
    f2 = np.vstack([f2, slivers, f[:30]])
    sk = skeleton_from_triangles(v2, f2)
    assert np.isfinite(sk.points).all() and np.isfinite(sk.radii).all()
    assert len(sk.junctions) == 1 and len(sk.endpoints) == 3


@pytest.mark.slow
def test_end_to_end_iliac_mesh_is_valid(iliac):
    """surface -> skeleton -> block structure -> order-2 mesh without inverted elements."""
    pipeline = pytest.importorskip("tubemesh.pipeline")
    quality = pytest.importorskip("tubemesh.quality")
    sk = extract_skeleton(iliac[0])
    mesh, blocks, _, _ = pipeline.mesh_skeleton(sk, order=2)
    sj = quality.scaled_jacobian(mesh)
    assert len(mesh.cells) > 50
    assert sj.min() > 0.1, sj.min()


@pytest.mark.slow
def test_binary_mask_label_and_ct_threshold_message():
    mask = read_image(case_path("iliac_bifurcation_vmtk", "aorta-binary-mask.mha"))
    sk, info = run_filter(mask, Label=1)
    assert len(sk.junctions) == 1 and len(sk.endpoints) == 3
    assert 6.5 < sk.radii.max() < 8.5  # VMTK's largest inscribed radius is 7.58 mm
    ct = read_image(case_path("iliac_bifurcation_vmtk", "aorta.mha"))  # raw CT: needs a threshold
    with pytest.raises(ValueError, match="outside the image range"):
        extract_skeleton(ct, threshold=-5000.0)


def _flip_quad_diagonals(v, f, fraction, seed):
    """Split a seeded `fraction` of the quads (pairs of nearly coplanar triangles sharing their
    longest edge, the quad's diagonal) along the other diagonal, orientation kept."""
    f = np.array(f, np.int64)
    he = np.stack([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]], 1)
    longest = np.sort(he[np.arange(len(f)), np.argmax(np.linalg.norm(v[he[..., 1]] - v[he[..., 0]], axis=2), 1)], 1)
    _, inv, counts = np.unique(longest, axis=0, return_inverse=True, return_counts=True)
    inv = inv.reshape(-1)
    two = np.flatnonzero(counts[inv] == 2)
    pairs = two[np.argsort(inv[two], kind="stable")].reshape(-1, 2)
    n = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    pairs = pairs[np.einsum("ij,ij->i", n[pairs[:, 0]], n[pairs[:, 1]]) > np.cos(np.radians(20))]
    rng = np.random.default_rng(seed)
    for t1, t2 in pairs[rng.choice(len(pairs), int(fraction * len(pairs)), replace=False)]:
        k = int(np.flatnonzero(~np.isin(f[t1], f[t2]))[0])  # t1 = (c, a, b) with a -> b shared
        c, a, b = f[t1][[k, (k + 1) % 3, (k + 2) % 3]]
        d = int(np.setdiff1d(f[t2], [a, b])[0])
        f[t1], f[t2] = (a, d, c), (d, b, c)
    return f


@pytest.fixture(scope="module")
def synthaorta_001():
    from tubemesh.vtkio.surface_io import load_triangles
    v, f = load_triangles(case_path("synthaorta", "aorta_001_reference_ref4.vtu"), target_triangles=0)
    return v, f, read_skeleton(case_path("synthaorta", "aorta_001_skeleton.vtp"))


@pytest.mark.slow
def test_synthaorta_diagonal_flips_do_not_matter(synthaorta_001):
    """The surface's quads split the other way (20 %, as Debian's VTK 9.2 splits some of them)
    must give the same topology and stay as close to the authors' skeleton (this seed gave a
    3/6 topology and 0.15 local radii when the tree surgery and the re-centring decided)."""
    from tubemesh.extraction import skeleton_from_triangles
    v, f, ref = synthaorta_001
    f2 = _flip_quad_diagonals(v, f, 0.20, seed=2007)
    assert (np.sort(f2, 1) != np.sort(f, 1)).any(1).sum() > 500  # the flip really happened
    for faces in (f, f2):
        sk = skeleton_from_triangles(v, faces)
        assert len(sk.junctions) == 3 and len(sk.endpoints) == 5 and sk.n_cycles == 0
        dist, rad_err = compare(sk, ref)
        assert dist < 0.10, dist
        assert rad_err < 0.15, rad_err


def test_synthaorta_vertex_and_face_order_do_not_matter(synthaorta_001):
    """Permuting vertices, faces and the corners inside each face gives the same skeleton
    (clean_triangles puts both in a canonical order)."""
    from tubemesh.extraction import skeleton_from_triangles
    v, f, _ = synthaorta_001
    rng = np.random.default_rng(5)
    pv = rng.permutation(len(v))
    inv = np.argsort(pv)
    f2 = inv[f][rng.permutation(len(f))]
    f2 = np.take_along_axis(f2, (np.arange(3)[None] + rng.integers(0, 3, len(f2))[:, None]) % 3, 1)
    a = skeleton_from_triangles(v, f)
    b = skeleton_from_triangles(v[pv], f2)
    assert (len(a.junctions), len(a.endpoints)) == (len(b.junctions), len(b.endpoints))
    pts, _ = dense(a)
    d, _ = cKDTree(pts).query(b.points)
    assert len(a.points) == len(b.points)
    assert d.max() < 1e-6 * np.median(a.radii), d.max() / np.median(a.radii)


def test_progress_events_on_the_demo_bifurcation_surface():
    """ParaView's progress bar: the filter reports rising progress up to 1 (no case data: the
    boundary of our own mesh of the bundled bifurcation)."""
    from vtkmodules.vtkCommonCore import vtkCommand

    from tubemesh.cli.demo import example_path
    from tubemesh.pipeline import mesh_skeleton
    from tubemesh.skeleton import read_csv
    from tubemesh.vtkio.hexmesh import boundary_to_vtk
    mesh, *_ = mesh_skeleton(read_csv(example_path("bifurcation_demo")), order=2, elements=1)
    f = SkeletonFromSurface()
    f.SetInputDataObject(boundary_to_vtk(mesh))
    seen = []
    f.AddObserver(vtkCommand.ProgressEvent, lambda obj, ev: seen.append(obj.GetProgress()))
    f.Update()
    sk = polydata_to_skeleton(f.GetOutputDataObject(0), merge_tol=0.0)
    assert len(sk.junctions) == 1 and len(sk.endpoints) == 3
    assert len(seen) >= 4 and seen == sorted(seen) and seen[-1] == pytest.approx(1.0), seen


# ------------------------------------------------------------------ short, fat tubes (no case data)
def vtk_tube(length, capped=True, radius=1.0, sides=32):
    """vtkTubeFilter cylinder along z, triangulated (the surfaces users make in ParaView)."""
    from vtkmodules.vtkFiltersCore import vtkTriangleFilter, vtkTubeFilter
    from vtkmodules.vtkFiltersSources import vtkLineSource
    ls = vtkLineSource()
    ls.SetPoint1(0, 0, 0)
    ls.SetPoint2(0, 0, length)
    ls.SetResolution(int(4 * length))
    tf = vtkTubeFilter()
    tf.SetInputConnection(ls.GetOutputPort())
    tf.SetRadius(radius)
    tf.SetNumberOfSides(sides)
    tf.SetCapping(capped)
    tr = vtkTriangleFilter()
    tr.SetInputConnection(tf.GetOutputPort())
    tr.Update()
    return tr.GetOutput()


# (length in radii, TargetTriangles): the filter subdivides small surfaces and decimates them
# back, which leaves obtuse slivers up to 8 radii long on the wall; every case here raised
# "fell into a single cluster" before (aspect 12 at 3000 gave a skeleton 0.14 radii off axis)
@pytest.mark.parametrize("length,target", [
    (2, 3000),
    # machine-dependent: passed in CI on 2026-12-16; on the 2026-12-18 machine (same package
    # versions at that commit) the clamped contraction stalls at 8 % of the area and gives a
    # skeleton 0.12 radii off axis. A stall test (> 1 % area left -> exact cotangents) fixed it
    # but broke SynthAorta 3 and the short bifurcation: the extraction issue (14) owns it
    pytest.param(4, 3000, marks=pytest.mark.xfail(reason="contraction stalls on some machines (issue 14)",
                                                   strict=False)),
    (6, 10000), (12, 3000)])
def test_short_capped_tube_has_one_branch_on_its_axis(length, target):
    info = {}
    sk = extract_skeleton(vtk_tube(length), target_triangles=target, info=info)
    assert (len(sk.junctions), len(sk.endpoints), sk.n_components) == (0, 2, 1)
    assert np.abs(sk.points[:, :2]).max() < 0.02  # on the axis (radius 1)
    # the 32-gon's inscribed radius is cos(pi/32) = 0.995
    assert np.abs(sk.radii / np.cos(np.pi / 32) - 1).max() < 0.02, sk.radii
    # closed ends reach the flat caps (to the 0.05-radius step of the search), so the mesh
    # fills the tube to its ends; VMTK's stop about a radius in
    lo, hi = np.sort(sk.points[sk.endpoints, 2])
    assert 0.0 <= lo <= 0.06 and length - 0.06 <= hi <= length, (lo, hi)


def test_short_open_tube_ends_at_its_rims():
    sk = extract_skeleton(vtk_tube(4, capped=False), target_triangles=3000)  # raised before
    assert (len(sk.junctions), len(sk.endpoints)) == (0, 2)
    assert np.allclose(np.sort(sk.points[sk.endpoints, 2]), [0.0, 4.0], atol=1e-6)
    assert np.abs(sk.points[:, :2]).max() < 0.02
    assert np.abs(sk.radii / np.cos(np.pi / 32) - 1).max() < 0.02, sk.radii


@pytest.mark.parametrize("length", [4, 6])
@pytest.mark.slow
def test_short_tube_skeleton_does_not_depend_on_the_unit(length):
    """The same decimated surface in mm and in m (x 1000, x 0.001) gives the same skeleton up
    to the scale (aspect 4 takes the re-contraction with scaled cotangents, aspect 6 not).
    Scaled after VTK: VTK keeps the tube in float32 and its decimation of a scaled tube
    differs at round-off, which moves the ends by up to 0.1 radii."""
    from vtkmodules.vtkFiltersCore import vtkQuadricDecimation
    from vtkmodules.vtkFiltersModeling import vtkLinearSubdivisionFilter

    from tubemesh.extraction import skeleton_from_triangles
    from tubemesh.vtkio.surface_io import polydata_to_triangles, triangulate
    surf = vtk_tube(length)
    full = polydata_to_triangles(surf)
    # subdivided past 3000 triangles and decimated back: the obtuse slivers the re-contraction
    # is for (surface_io.decimate no longer makes them, a user's decimated surface may)
    sub = vtkLinearSubdivisionFilter()
    sub.SetInputData(surf)
    sub.SetNumberOfSubdivisions(int(np.ceil(np.log(3000 / surf.GetNumberOfPolys()) / np.log(4))))
    sub.Update()
    dec = vtkQuadricDecimation()
    dec.SetInputData(triangulate(sub.GetOutput()))
    dec.SetTargetReduction(1.0 - 3000 / sub.GetOutput().GetNumberOfPolys())
    dec.VolumePreservationOn()
    dec.Update()
    v, f = polydata_to_triangles(triangulate(dec.GetOutput()))
    ref = skeleton_from_triangles(v, f, distance_surface=full)
    assert (len(ref.junctions), len(ref.endpoints)) == (0, 2)
    for scale in (1e3, 1e-3):
        sk = skeleton_from_triangles(v * scale, f, distance_surface=(full[0] * scale, full[1]))
        assert len(sk.points) == len(ref.points)
        d, i = cKDTree(ref.points).query(sk.points / scale)
        assert d.max() < 2e-3, (scale, d.max())
        assert np.abs(sk.radii / scale - ref.radii[i]).max() < 1e-4, scale


def _short_y():
    from tubemesh.cli.demo import example_path
    from tubemesh.skeleton import Skeleton, read_csv
    y = read_csv(example_path("bifurcation_demo"))
    jn = y.points[y.junctions[0]]
    return Skeleton(jn + 0.25 * (y.points - jn), y.radii, y.edges)


@pytest.mark.slow
def test_short_bifurcation_keeps_its_three_branches():
    """The bundled Y with its branches shortened to 2.4-2.8 radii (0.25 x their length), as the
    boundary of our own plain (not optimised) n = 2 mesh: 1 junction / 3 ends (0 / 2 before:
    1.5-radius clusters swallowed the branches whole)."""
    from tubemesh.pipeline import mesh_skeleton
    from tubemesh.vtkio.hexmesh import boundary_to_vtk
    short = _short_y()
    mesh, *_ = mesh_skeleton(short, order=2, elements=2, optimise=False)
    sk = extract_skeleton(boundary_to_vtk(mesh))
    assert (len(sk.junctions), len(sk.endpoints)) == (1, 3)
    pts, rad = dense(short, 40)
    d, i = cKDTree(pts).query(sk.points[sk.degree != 1])   # ends: see compare()
    # measured: mean 0.060, max 0.149 of the radius (mean 0.037 before the ring frames were
    # transported by rotation: the same surface, other wall nodes, another triangulation)
    assert np.mean(d / rad[i]) < 0.08 and np.max(d / rad[i]) < 0.16
    jn = short.junctions[0]
    assert np.linalg.norm(sk.points[sk.junctions[0]] - short.points[jn]) < 0.3 * short.radii[jn]


@pytest.mark.slow
@pytest.mark.parametrize("elements", [1, 2])
def test_short_bifurcation_lost_on_another_triangulation_is_reported(elements):
    """The same short Y as the boundary of the default (node-optimised) meshes at n = 1 and 2:
    the same surface, other triangles, and both extraction methods lose a branch there (a known
    limit, issue 14: the topology depends on the triangulation). It is never silent: the
    self-check fails with a warning that names the uncovered share."""
    from tubemesh.pipeline import mesh_skeleton
    from tubemesh.vtkio.hexmesh import boundary_to_vtk
    mesh, *_ = mesh_skeleton(_short_y(), order=2, elements=elements)
    info = {}
    sk = extract_skeleton(boundary_to_vtk(mesh), info=info)
    if (len(sk.junctions), len(sk.endpoints)) == (1, 3):
        pytest.xfail("kept its branches: this limit is gone, make it part of the test above")
    assert not info["check_passed"] and info["uncovered_share"] > 0.02
    # the stub left of a 2.4-radius branch is mostly its flat cap: a one-sided patch, which the
    # warning says may be a short lost branch
    assert any("short lost branch" in w or "a lost branch" in w for w in info["warnings"])
