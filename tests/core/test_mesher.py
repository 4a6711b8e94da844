import numpy as np
import pytest
from scipy.spatial import cKDTree

from tubemesh.hexmesh import HexMesh
from tubemesh.lagrange import gauss_lobatto_nodes
from tubemesh.mesher import MeshingError, mesh_blocks, project_in_plane
from tubemesh.mesher.core import project_along_rays
from tubemesh.mesher.numbering import edge_counts
from tubemesh.quality import element_quality
from tubemesh.surface import SphereSurface

from .blockfixtures import cube_block, straight_tube, torus_tube
from .meshcheck import boundary_samples, jacobian_dets, torus_distance, volume


def _merged_count(points, scale):
    pairs = cKDTree(points).query_pairs(1e-9 * scale, output_type="ndarray")
    if len(pairs) == 0:
        return len(points)
    # union of coincident points
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    g = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(len(points),) * 2)
    return connected_components(g, directed=False)[0]


def test_golden_count_straight_tube_table1a():
    bs, surf = straight_tube(25)
    assert bs.n_blocks == 125
    mesh = mesh_blocks(bs, surf, order=2, elements=1)
    assert isinstance(mesh, HexMesh)
    mesh.validate()
    assert (mesh.n_cells, mesh.n_points) == (125, 1275)
    assert _merged_count(mesh.points, 50.0) == 1275


@pytest.mark.parametrize("n", [1, 2, 4])
@pytest.mark.parametrize("p", [1, 2, 3, 4])
@pytest.mark.parametrize("grading", [0.0, 0.5])
@pytest.mark.parametrize("fixture", ["straight", "torus"])
@pytest.mark.slow
def test_counts_conformity_validity(fixture, n, p, grading):
    if fixture == "straight":
        bs, surf = straight_tube(3)
    else:
        bs, surf, _ = torus_tube(3)
    mesh = mesh_blocks(bs, surf, order=p, elements=n, grading=grading).validate()
    assert mesh.n_cells == bs.n_blocks * n ** 3
    assert mesh.cells.shape == (mesh.n_cells, (p + 1) ** 3)
    # node count = count after merging coincident points (no duplicates, nothing missing)
    assert _merged_count(mesh.points, 10.0) == mesh.n_points
    # expected count for the 5-block section: (n p + 1)^2 nodes per block-face grid, shared
    ne = n * p
    per_section = 8 + 12 * (ne - 1) + 5 * (ne - 1) ** 2
    assert mesh.n_points == per_section * (3 * ne + 1)
    detJ = jacobian_dets(mesh)
    assert detJ.min() > 0, f"min det J {detJ.min()}"
    q = element_quality(mesh)
    assert q.valid.all() and q.scaled_jacobian.min() > 0.3, q.scaled_jacobian.min()
    # the wall interpolates the surface at each element's Gauss-Lobatto points (= the nodes for
    # p <= 2); the nodes stay within the geometric error of it
    f, g = surf.value_and_gradient(boundary_samples(mesh, (0,), t=gauss_lobatto_nodes(p)))
    assert np.abs(f / np.linalg.norm(g, axis=1)).max() < 1e-10
    wall = np.unique(mesh.boundary_faces[mesh.boundary_ids == 0])
    f, g = surf.value_and_gradient(mesh.points[wall])
    assert np.abs(f / np.linalg.norm(g, axis=1)).max() < (1e-10 if p <= 2 else 1e-2 / n ** 3)
    # boundary tags: n^2 quads per tagged block face, each once
    assert np.bincount(mesh.boundary_ids).tolist() == [12 * n * n, 5 * n * n, 5 * n * n]
    key = np.sort(mesh.boundary_faces, axis=1)
    assert len(np.unique(key, axis=0)) == len(key)


def test_boundary_faces_are_exactly_the_unshared_element_faces_and_outward():
    bs, surf, _ = torus_tube(2)
    p, n = 2, 2
    mesh = mesh_blocks(bs, surf, order=p, elements=n)
    # element faces from corners
    C = mesh.corner_cells()
    F = np.array([[0, 4, 7, 3], [1, 2, 6, 5], [0, 1, 5, 4], [3, 7, 6, 2], [0, 3, 2, 1], [4, 5, 6, 7]])
    ef = np.sort(C[:, F].reshape(-1, 4), axis=1)
    u, c = np.unique(ef, axis=0, return_counts=True)
    outer = u[c == 1]
    corners = mesh.boundary_faces[:, [0, p, (p + 1) ** 2 - 1, (p + 1) * p]]
    bk = np.unique(np.sort(corners, axis=1), axis=0)
    assert len(bk) == len(mesh.boundary_faces) == len(outer)
    assert (bk == outer).all()
    # outward: normal i x j points away from the element centre
    P = mesh.points
    q = mesh.boundary_faces
    du = P[q[:, 1]] - P[q[:, 0]]
    dv = P[q[:, p + 1]] - P[q[:, 0]]
    nrm = np.cross(du, dv)
    # element containing each quad: centre of all cells sharing its first node
    centre = P.mean(0)
    cells_of = {}
    cen = P[mesh.cells].mean(1)
    node2cell = np.full(mesh.n_points, -1)
    node2cell[mesh.cells[:, (p + 1) ** 3 // 2]] = np.arange(mesh.n_cells)
    # use the mid node of the quad and the nearest element centre
    mid = P[q[:, (p + 1) ** 2 // 2]]
    _, nearest = cKDTree(cen).query(mid)
    assert (np.einsum("ij,ij->i", nrm, mid - cen[nearest]) > 0).all()
    del centre, cells_of, node2cell


def _torus_rates(p, wall_nodes):
    major, minor = 4.0, 1.0
    bs, surf, exact = torus_tube(1, major, minor, angle=np.pi / 6)
    ns = [2, 4, 8]
    verr, derr = [], []
    for n in ns:
        mesh = mesh_blocks(bs, surf, order=p, elements=n, geometry_order=max(2 * p, 6),
                           wall_nodes=wall_nodes)
        verr.append(abs(volume(mesh, p + 3) - exact) / exact)
        derr.append(torus_distance(boundary_samples(mesh, (0,), 3), major, minor).max())
    h = 1.0 / np.array(ns)
    return (np.polyfit(np.log(h), np.log(verr), 1)[0], np.polyfit(np.log(h), np.log(derr), 1)[0],
            verr, derr)


@pytest.mark.parametrize("p", [1, 2, 3, 4])
@pytest.mark.slow
def test_geometric_convergence_torus_section(p):
    """Wall distance sampled between nodes falls like h^(p+1) (h = 1 / n); the volume like
    h^(2p): the Gauss-Lobatto wall integrates like the Gauss-Lobatto rule (exact to degree 2p-1)."""
    rv, rd, verr, derr = _torus_rates(p, "gauss-lobatto")
    assert rd >= p + 0.5, (derr, rd)
    assert rv >= 2 * p - 0.3, (verr, rv)
    assert derr[-1] < [1e-2, 1e-4, 1e-5, 1e-6][p - 1]


@pytest.mark.slow
def test_equispaced_wall_nodes_lose_the_volume_superconvergence_at_odd_order():
    """The paper's placement (nodes projected) at p = 3: volume only h^4, 40x the error at n = 8."""
    rv, rd, verr, _ = _torus_rates(3, "equispaced")
    rv_l, _, verr_l, _ = _torus_rates(3, "gauss-lobatto")
    assert 3.5 < rv < 4.5 and rv_l > 5.5, (rv, rv_l)
    assert verr[-1] > 40 * verr_l[-1], (verr, verr_l)
    assert rd >= 3.5


def test_per_direction_counts():
    bs, surf = straight_tube(2)
    mesh = mesh_blocks(bs, surf, order=2, elements=(3, 2, 4))
    # each block: 3 radial x 2 circ x 4 axial outer; centre 2 x 2 x 4
    assert mesh.n_cells == 2 * (4 * 3 * 2 * 4 + 2 * 2 * 4)
    assert jacobian_dets(mesh).min() > 0
    assert _merged_count(mesh.points, 10.0) == mesh.n_points
    # without axis kinds: non-radial classes take the circumferential count
    bs.info.pop("block_axis_kind")
    edges, be = bs.edge_topology
    n = edge_counts(edges, be, bs.wall_vertex, (3, 2, 4))
    assert sorted(np.unique(n).tolist()) == [2, 3]


def test_cube_mixed_counts_numbering():
    bs = cube_block()
    mesh = mesh_blocks(bs, SphereSurface(10.0), order=3, elements=2)
    assert mesh.n_points == 7 ** 3 and mesh.n_cells == 8
    assert _merged_count(mesh.points, 1.0) == 7 ** 3
    assert volume(mesh) == pytest.approx(1.0, rel=1e-13)


def test_cap_edges_stay_in_cap_plane():
    bs, surf, _ = torus_tube(2)
    mesh = mesh_blocks(bs, surf, order=4, elements=2, geometry_order=6)
    # inlet is the plane y = 0
    inlet = np.unique(mesh.boundary_faces[mesh.boundary_ids == 1])
    assert np.abs(mesh.points[inlet, 1]).max() < 1e-13
    # outlet plane x = 0 (phi = pi/2)
    outlet = np.unique(mesh.boundary_faces[mesh.boundary_ids == 2])
    assert np.abs(mesh.points[outlet, 0]).max() < 1e-12


def test_project_in_plane():
    s = SphereSurface(1.0)
    x = np.array([[0.3, 0.2, 0.1], [2.0, 0.5, -0.4]])
    n = np.array([[0, 0, 1.0], [0, 0, 1.0]])
    y, ok, res = project_in_plane(s, x, n, 1e-13)
    assert ok.all()
    np.testing.assert_allclose(y[:, 2], x[:, 2], atol=0)
    np.testing.assert_allclose(np.linalg.norm(y, axis=1), 1.0, atol=1e-12)


def test_projection_failure_names_block():
    bs, _ = straight_tube(2)

    class Flat(SphereSurface):
        def value_and_gradient(self, points):
            f, g = super().value_and_gradient(points)
            return f, 0.0 * g                                  # gradient vanishes: cannot converge
    with pytest.raises(MeshingError, match=r"block \d+ \(skeleton point \d+\)"):
        mesh_blocks(bs, Flat(2.0), order=2)


def test_progress_and_timings():
    bs, surf = straight_tube(2)
    seen, t = [], {}
    mesh_blocks(bs, surf, order=2, progress=lambda s, f: seen.append((s, f)), timings=t)
    assert seen[-1] == ("cells", 1.0)
    assert set(t) == {"counts", "numbering", "geometry", "edges", "faces", "volume", "cells"}


def test_project_along_rays_first_crossing():
    s = SphereSurface(2.0)
    o = np.zeros((3, 3))
    p = np.array([[0.8, 0, 0], [0, 3.0, 0], [1.0, 1.0, 1.0]])
    x, ok, res = project_along_rays(s, o, p, 1e-12)
    assert ok.all()
    np.testing.assert_allclose(np.linalg.norm(x, axis=1), 2.0, rtol=1e-12)
    np.testing.assert_allclose(x / np.linalg.norm(x, axis=1, keepdims=True), p / np.linalg.norm(p, axis=1, keepdims=True), atol=1e-12)


def test_project_in_plane_backtracks_instead_of_oscillating():
    # |x|^4-type field with a strongly varying gradient: undamped Newton in the plane would
    # overshoot; the damped iteration converges
    class Quartic(SphereSurface):
        def value_and_gradient(self, points):
            d = np.asarray(points, float).reshape(-1, 3)
            r2 = np.einsum("ij,ij->i", d, d)
            return 1.0 - r2 ** 4, -8.0 * r2[:, None] ** 3 * d
    x0 = np.array([[0.05, 0.02, 0.0], [3.0, -2.0, 0.0]])
    y, ok, _ = project_in_plane(Quartic(), x0, np.array([[0, 0, 1.0]] * 2), 1e-12, max_iter=60)
    assert ok.all()
    np.testing.assert_allclose(np.linalg.norm(y, axis=1), 1.0, rtol=1e-10)


@pytest.mark.slow
@pytest.mark.parametrize("case", [1, 2])
def test_synthaorta_mesh_properties(case):
    """Real block structures: counts, conformity, wall nodes on the surface, boundary tags."""
    from tests.conftest import case_path
    from tubemesh import pipeline
    from tubemesh.vtkio.skeleton_io import read_skeleton
    sk = read_skeleton(case_path("synthaorta", f"aorta_{case:03d}_skeleton.vtp"))
    surf = pipeline.convolution_surface(sk)
    bs = pipeline.block_structure(sk, surf)
    n, p = 2, 2
    mesh = mesh_blocks(bs, surf, order=p, elements=n, grading=0.5, optimise=False).validate()
    assert mesh.n_cells == bs.n_blocks * n ** 3
    scale = float(np.ptp(mesh.points, axis=0).max())
    assert _merged_count(mesh.points, scale) == mesh.n_points
    wall = np.unique(mesh.boundary_faces[mesh.boundary_ids == 0])
    f, g = surf.value_and_gradient(mesh.points[wall])
    assert np.abs((f - surf.iso) / np.linalg.norm(g, axis=1)).max() < 1e-10 * scale
    ids = np.bincount(mesh.boundary_ids, minlength=len(mesh.boundary_names))
    assert ids[1] == 5 * n * n                                  # one inlet (a 5-block cap)
    assert len(mesh.boundary_names) - 2 == len(sk.endpoints) - 1  # outlets = endpoints - 1
    assert (ids[2:] == 5 * n * n).all()
    key = np.sort(mesh.boundary_faces, axis=1)
    assert len(np.unique(key, axis=0)) == len(key)
    # every boundary quad is a face of exactly one element
    C = mesh.corner_cells()
    F = np.array([[0, 4, 7, 3], [1, 2, 6, 5], [0, 1, 5, 4], [3, 7, 6, 2], [0, 3, 2, 1], [4, 5, 6, 7]])
    u, c = np.unique(np.sort(C[:, F].reshape(-1, 4), axis=1), axis=0, return_counts=True)
    corners = mesh.boundary_faces[:, [0, p, (p + 1) ** 2 - 1, (p + 1) * p]]
    assert (np.unique(np.sort(corners, axis=1), axis=0) == u[c == 1]).all()
    # elements of blocks away from junctions are valid (junction port blocks: see the report)
    q = element_quality(mesh)
    seg = bs.block_segment[mesh.cell_data["BlockId"]] >= 0
    assert q.valid[seg].mean() > 0.99
    # with the validity fallback every element is valid; blocks left alone keep their
    # wall nodes on the surface, the softened ones (junction ports) move by a bounded amount
    rep = {}
    fb = mesh_blocks(bs, surf, order=p, elements=n, grading=0.5, report=rep, fallback="always").validate()
    qf = element_quality(fb)
    assert qf.n_invalid == 0 and q.n_invalid > 0
    assert 0 < rep["fallback_blocks"] < 0.35 * bs.n_blocks
    assert 0 < rep["max_wall_offset"] < sk.radii.max()
    alone = ~np.isin(fb.cell_data["BlockId"], rep["fallback_block_ids"])
    keep = np.zeros(fb.n_points, bool)
    keep[fb.cells[alone].ravel()] = True
    near = np.zeros(fb.n_points, bool)
    near[fb.cells[~alone].ravel()] = True
    w = np.intersect1d(wall, np.flatnonzero(keep & ~near))
    f, g = surf.value_and_gradient(fb.points[w])
    assert len(w) > 0.7 * len(wall)
    assert np.abs((f - surf.iso) / np.linalg.norm(g, axis=1)).max() < 1e-10 * scale
    np.testing.assert_array_equal(fb.points[w], mesh.points[w])


def test_diagnostics_straight_tube():
    from tubemesh.mesher.diagnostics import curved_block_report, wall_face_alignment
    bs, surf = straight_tube(2)
    wall, c = wall_face_alignment(bs, surf)
    assert len(wall) == 8
    np.testing.assert_allclose(c, np.cos(np.pi / 4), atol=1e-12)   # chord face vs radial normal
    r = curved_block_report(bs, surf, order=2, elements=2)
    assert len(r["invalid"]) == 0 and r["scaled_jacobian"].min() > 0.5
    np.testing.assert_allclose(r["wall_alignment"][[0, 5]], 1.0)           # centre blocks: no wall
    assert r["wall_alignment"][1] == pytest.approx(np.cos(np.pi / 4))
    sag = 1 - np.cos(np.pi / 4)                                              # arc sagitta, r = 1
    short = np.linalg.norm(bs.vertices[4] - bs.vertices[0])                  # radial edge
    assert r["wall_shift"][1] == pytest.approx(sag / short, rel=1e-6)


@pytest.mark.slow
def test_validity_fallback_and_quality_floor_y_bifurcation():
    """Y60 (tests/core/blockcases.py): the plain curved mesh folds at the junction (n = 2,
    p = 3); the fallback makes every element valid, the floor lifts the min scaled Jacobian,
    and the tubes away from the junction keep their nodes (wall nodes on the surface)."""
    from tubemesh import pipeline

    from .blockcases import CASES
    sk = CASES["Y60"]()
    surf = pipeline.convolution_surface(sk)
    bs = pipeline.block_structure(sk, surf)
    raw = mesh_blocks(bs, surf, order=3, elements=2, optimise=False)
    assert element_quality(raw).n_invalid > 0
    rep = {}
    fb = mesh_blocks(bs, surf, order=3, elements=2, report=rep, fallback="always")
    q = element_quality(fb)
    assert q.n_invalid == 0 and q.scaled_jacobian.min() > 0
    assert rep["fallback_blocks"] > 0 and 0 < rep["min_wall_share"] < 1
    assert 0 < rep["max_wall_offset"] < 0.5 * sk.radii.max()
    hi = {}
    fq = mesh_blocks(bs, surf, order=3, elements=2, quality_floor=0.2, report=hi, fallback="always")
    assert element_quality(fq).scaled_jacobian.min() >= 0.2
    assert hi["fallback_blocks"] >= rep["fallback_blocks"]
    # blocks away from those the fallback touched are identical to the plain mesh (a neighbour
    # sharing an interior edge that faces a softened wall edge loses that edge's bend with it)
    touched = np.asarray(rep["fallback_block_ids"])
    near = np.isin(bs.blocks, bs.blocks[touched]).any(1)
    alone = ~near[fb.cell_data["BlockId"]]
    assert alone.sum() > 0.3 * len(alone)
    np.testing.assert_array_equal(fb.points[fb.cells[alone]], raw.points[raw.cells[alone]])


def test_wall_curvature_share_marks_the_softened_blocks():
    """WallCurvatureShare is 1 on a straight tube; on a 3:1 side branch the softened blocks (and
    only they) carry a share below 1, the same blocks the report names."""
    bs, surf = straight_tube(3)
    assert (mesh_blocks(bs, surf, order=3, elements=2, fallback="always").cell_data["WallCurvatureShare"] == 1).all()
    from tests.core.blockcases import side_branch
    from tubemesh import pipeline
    sk = side_branch(3.0)
    surf = pipeline.convolution_surface(sk)
    bs = pipeline.block_structure(sk, surf)
    rep = {}
    mesh = mesh_blocks(bs, surf, order=2, elements=2, report=rep, fallback="always")
    share = mesh.cell_data["WallCurvatureShare"]
    soft = np.unique(mesh.cell_data["BlockId"][share < 1])
    assert rep["fallback_blocks"] > 0 and soft.tolist() == np.asarray(rep["fallback_block_ids"]).tolist()
    assert 0 <= share.min() < 1


@pytest.mark.parametrize("elements", [1, 2])
def test_core_turn_meets_the_five_blocks_at_120_degrees(elements):
    """A straight tube's cross-section: with the interior edges straight (the paper) the ring
    blocks' inner corners are 135 degrees (scaled Jacobian sin 135 = 0.707 in every ring element
    at its corner); core_turn 15 bends the centre square's edges towards the wall so all three
    blocks meet at 120 degrees: every element's minimum is sin 120 = 0.866."""
    from tubemesh.pipeline import mesh_skeleton
    from tubemesh.quality import element_quality
    from tubemesh.skeleton import straight_tube
    sk = straight_tube(5, 5.0, 1.0)
    straight = element_quality(mesh_skeleton(sk, order=3, elements=elements, core_turn=0.0).mesh).scaled_jacobian
    bent = element_quality(mesh_skeleton(sk, order=3, elements=elements).mesh).scaled_jacobian
    assert np.isclose(straight.min(), np.sin(np.radians(135)), atol=1e-3)
    assert np.isclose(bent.min(), np.sin(np.radians(120)), atol=1e-3)
    # the ring elements at an inner corner: 4 of 5 per section at n = 1, 8 of 20 at n = 2
    assert (straight <= 0.7072).mean() >= (0.8 if elements == 1 else 0.4) - 1e-9
    assert np.median(bent) >= 0.866 - 1e-3


def test_interior_bends_follow_the_share_of_wall_curvature_they_face():
    """The softening fallback straightens wall edges; the interior edges facing them must lose
    their bend with them (a bend kept towards a straightened wall crossed it: the five-outlet SV
    tree on its lumen meshed with min SJ -0.32). interior_sag is linear in the wall's share."""
    from tubemesh import pipeline
    from tubemesh.mesher.build import MeshBuild
    from tubemesh.skeleton import straight_tube
    sk = straight_tube(3, 3.0, 1.0)
    surf = pipeline.convolution_surface(sk)
    b = MeshBuild(pipeline.block_structure(sk, surf), surf, 2, 1, 0.0, "quadratic", 4, False, True, None, None)
    b.counts()
    b.numbering()
    b.wall_geometry()
    b.interior_curves(15.0)
    full = b.interior_sag(np.ones(b.nE))
    bent = np.linalg.norm(full, axis=1) > 0
    assert bent.sum() == 4 * 4 and not bent[b.wall_edges].any()     # 4 sections x 4 core edges (straight tube)
    np.testing.assert_allclose(b.interior_sag(np.full(b.nE, 0.3)), 0.3 * full)
    assert not b.interior_sag(np.zeros(b.nE)).any()
    # a core edge of length L bends by L tan(15 deg) / 4 towards the wall
    e = np.flatnonzero(bent)[0]
    L = np.linalg.norm(np.subtract(*b.points[b.edges[e]]))
    assert np.linalg.norm(full[e]) == pytest.approx(L * np.tan(np.radians(15.0)) / 4, rel=0.02)
    # a bend ten times that (an edge facing a crease) is capped at a 45 degree turn: h = L / 4
    b.interior_bend = 10.0 * b.interior_bend
    assert np.linalg.norm(b.interior_sag(np.ones(b.nE))[e]) == pytest.approx(L / 4, rel=1e-9)


def test_softening_refills_the_blocks_whose_interior_bends_it_changes():
    """SynthAorta 6, n = 2, p = 3, softening everywhere (fallback="always"): a softened wall edge
    straightens the interior edges facing it, and those are shared with blocks the fallback did
    not soften; refilling only the softened blocks left 12 elements certified invalid (min SJ
    -0.59). Every block with a changed edge is refilled now: all certified valid."""
    from tubemesh.pipeline import mesh_skeleton
    from tubemesh.vtkio.skeleton_io import read_skeleton

    from ..conftest import case_path
    sk = read_skeleton(case_path("synthaorta", "aorta_006_skeleton.vtp"))
    r = mesh_skeleton(sk, order=3, elements=2, fallback="always")
    q = element_quality(r.mesh)
    assert r.report["fallback_blocks"] > 0
    assert q.n_certified_invalid == 0 and q.n_uncertain == 0 and q.scaled_jacobian.min() > 0.05
