"""Boundary self-intersections (tubemesh.intersections): walls that cross between nodes."""
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

import tubemesh
from tests.conftest import case_path
from tests.core.blockcases import y_bifurcation
from tubemesh.hexmesh import HexMesh
from tubemesh.intersections import boundary_quads, boundary_triangles, self_intersections, triangles_intersect
from tubemesh.pipeline import mesh_skeleton
from tubemesh.skeleton import read_csv, straight_tube

TRI = np.array([[0.0, 0.0, 0.0], [2.0, 0.0, 0.0], [0.0, 2.0, 0.0]])


# ------------------------------------------------------------------ triangle pairs
def test_crossing_and_touching_triangles():
    crossing = np.array([[0.5, 0.5, -1.0], [0.5, 0.5, 1.0], [3.0, 3.0, 0.0]])       # pierces TRI's interior
    vertex_on_face = np.array([[0.5, 0.5, 0.0], [0.5, 0.5, 1.0], [1.0, -1.0, 1.0]])  # touches TRI at one point
    shared_edge = np.array([[2.0, 0.0, 0.0], [0.0, 2.0, 0.0], [2.0, 2.0, 1.0]])     # touches along an edge
    above = vertex_on_face + [0.0, 0.0, 1e-9]                                       # 1e-9 above: apart
    coplanar_overlap = TRI + [1.0, 0.2, 0.0]
    coplanar_apart = TRI + [1.6, 1.6, 0.0]                                         # beyond the hypotenuse
    edge_crossing = np.array([[1.0, -1.0, -1.0], [1.0, 1.0, 1.0], [1.0, -1.0, 1.0]])  # cuts through an edge
    B = np.stack([crossing, vertex_on_face, shared_edge, above, coplanar_overlap, coplanar_apart, edge_crossing])
    got = triangles_intersect(np.broadcast_to(TRI, B.shape), B)
    assert got.tolist() == [True, True, True, False, True, False, True]
    assert triangles_intersect(B, np.broadcast_to(TRI, B.shape)).tolist() == got.tolist()   # symmetric


def test_exact_test_on_random_pairs_matches_segment_piercing():
    # B crosses TRI's plane z = 0 along a segment from x straight away from TRI's centroid: the
    # pair intersects iff x is in TRI (a convex set, seen from its centroid)
    rng = np.random.default_rng(3)
    x = rng.uniform(-1.0, 3.0, size=(2000, 2))
    inside = (x[:, 0] >= 0) & (x[:, 1] >= 0) & (x.sum(1) <= 2.0)
    margin = np.minimum(np.minimum(x[:, 0], x[:, 1]), 2.0 - x.sum(1))
    x, inside = x[np.abs(margin) > 1e-6], inside[np.abs(margin) > 1e-6]
    m = len(x)
    u = x - 2.0 / 3.0
    u *= 5.0 / np.linalg.norm(u, axis=1, keepdims=True)
    B = np.stack([np.c_[x, -np.ones(m)], np.c_[x, np.ones(m)], np.c_[x + u, np.ones(m)]], axis=1)
    assert triangles_intersect(np.broadcast_to(TRI, B.shape), B).tolist() == inside.tolist()
    assert 0.1 < inside.mean() < 0.9


# ------------------------------------------------------------------ meshes
def _tube(n_segments=25, length=25.0):
    mesh, bs, _, _ = mesh_skeleton(straight_tube(n_segments, length), order=2, elements=1)
    return mesh, bs


def _two_tubes(shift, n_segments=25, length=25.0):
    """Two copies of one straight-tube mesh in one HexMesh, the second moved by `shift`.

    The pipeline cannot make this mesh (one convolution surface merges overlapping tubes and
    the mesher refuses it), so the second tube is a translated copy: its nodes, elements,
    boundary quads and blocks (BlockId + n blocks of the first) come after the first tube's.
    """
    m, bs = _tube(n_segments, length)
    nb = bs.n_blocks
    mesh = HexMesh(points=np.vstack([m.points, m.points + shift]), cells=np.vstack([m.cells, m.cells + m.n_points]),
                   order=m.order, cell_data={"BlockId": np.concatenate([m.cell_data["BlockId"],
                                                                        m.cell_data["BlockId"] + nb])},
                   boundary_faces=np.vstack([m.boundary_faces, m.boundary_faces + m.n_points]),
                   boundary_ids=np.concatenate([m.boundary_ids, m.boundary_ids]), boundary_names=m.boundary_names)
    blocks = SimpleNamespace(block_point=np.concatenate([bs.block_point, bs.block_point]))
    return mesh, bs, blocks


def test_straight_tube_has_none():
    mesh, bs = _tube()
    r = self_intersections(mesh, blocks=bs)
    assert r.count == 0 and not r and r.quad_pairs.shape == (0, 2)
    assert r.message() == "boundary: no self-intersections"
    bt = boundary_triangles(mesh, samples=4)
    assert bt.vertices.shape == (len(mesh.boundary_faces) * 32, 3, 3) and bt.per_quad == 32
    # every sample lies on the cylinder r = 1 up to the mesh's own wall error; caps at z = 0, 25
    wall = mesh.boundary_ids[bt.quad] == 0
    rad = np.hypot(bt.vertices[wall, :, 0], bt.vertices[wall, :, 1])
    assert np.abs(rad - 1.0).max() < 0.02
    assert set(np.round(bt.vertices[~wall, :, 2], 9).ravel().tolist()) == {0.0, 25.0}
    assert 0 < bt.chord_error < 0.05


def test_overlapping_tubes_are_found_with_their_blocks():
    # second tube moved by 1.5 in x (radii 1: the tubes overlap) and 20 in z: they overlap only
    # for z in [20, 25], i.e. the last five segments of the first tube and the first five of the second
    mesh, bs, blocks = _two_tubes([1.5, 0.0, 20.0])
    r = self_intersections(mesh, blocks=blocks)
    nb = bs.n_blocks
    assert r.count >= 8
    assert (r.block_ids[:, 0] < nb).all() and (r.block_ids[:, 1] >= nb).all()   # always first vs second
    first, second = r.skeleton_points[:, 0], r.skeleton_points[:, 1]
    assert first.min() >= 19 and second.max() <= 6
    assert ((r.points[:, 2] > 19.9) & (r.points[:, 2] < 25.1)).all()
    assert ((r.points[:, 0] > 0.4) & (r.points[:, 0] < 1.1)).all()               # the lens between the axes
    # caps count: the first tube's outlet cap (z = 25, x in [-1, 1]) is cut by the second tube's
    # wall (x >= 0.5), the second tube's inlet cap (z = 20) by the first tube's wall
    names = {mesh.boundary_names[i] for i in r.boundary_ids.ravel()}
    assert names == {"wall", "inlet", "outlet_1"}
    assert (r.boundary_ids == [2, 0]).all(1).any() and (r.boundary_ids == [0, 1]).all(1).any()
    # the owning element of each quad is the one whose nodes contain the quad's nodes
    for (qa, qb), (ea, eb) in zip(r.quad_pairs, r.elements):
        assert set(mesh.boundary_faces[qa]) <= set(mesh.cells[ea]) and set(mesh.boundary_faces[qb]) <= set(mesh.cells[eb])
    msg = r.message()
    assert msg.startswith(f"boundary self-intersections: {r.count} pairs of boundary quads cross")
    a, b, n, x = r.block_pairs()[0]
    assert f"blocks {a}/{b}" in msg and "skeleton points" in msg and n >= 1
    # moved apart by 2.2 > 1 + 1: nothing
    assert self_intersections(_two_tubes([2.2, 0.0, 20.0])[0]).count == 0


def test_broad_phase_equals_brute_force():
    mesh, _, _ = _two_tubes([1.4, 0.3, 3.0], n_segments=3, length=4.0)
    for s in (1, 2):
        fast = self_intersections(mesh, samples=s)
        slow = self_intersections(mesh, samples=s, brute_force=True)
        assert fast.count > 0
        assert np.array_equal(fast.triangle_pairs[np.lexsort(fast.triangle_pairs.T[::-1])],
                              slow.triangle_pairs[np.lexsort(slow.triangle_pairs.T[::-1])])
        assert np.array_equal(fast.quad_pairs, slow.quad_pairs)


def test_boundary_quads_from_cells_match_the_mesh_boundary():
    mesh, _ = _tube(4, 4.0)
    bq = boundary_quads(mesh.cells, mesh.order)
    assert sorted(map(sorted, bq.tolist())) == sorted(map(sorted, mesh.boundary_faces.tolist()))
    bare = HexMesh(points=mesh.points, cells=mesh.cells, order=mesh.order)   # no boundary, no BlockId
    r = self_intersections(bare)
    assert r.count == 0 and r.boundary_ids.shape == (0, 2)


def test_bare_mesh_names_elements():
    mesh, _, _ = _two_tubes([1.5, 0.0, 3.0], n_segments=4, length=4.0)
    bare = HexMesh(points=mesh.points, cells=mesh.cells, order=mesh.order)
    r = self_intersections(bare)
    assert r.count > 0 and (r.block_ids == -1).all() and (r.boundary_ids == -1).all()
    assert "elements" in r.message() and "boundary" in r.message()


@pytest.mark.slow
@pytest.mark.parametrize("name", ["Y60", "Y90", "demo"])
def test_bifurcations_have_none_at_order_2(name):
    sk = read_csv(Path(tubemesh.__file__).parent / "data" / "bifurcation_demo.csv") if name == "demo" \
        else y_bifurcation(float(name[1:]))
    mesh, bs, _, _ = mesh_skeleton(sk, order=2, elements=2)
    r = self_intersections(mesh, blocks=bs)
    assert r.count == 0, r.message()


# ------------------------------------------------------------------ case data
@pytest.mark.slow
def test_synthaorta_042_crossing_is_named():
    """SynthAorta case 42 at n = 2: the first blocks of the branches 25-1-2 and 26-4-5 (leaving the
    neighbouring junctions 25 and 26) crossed between nodes when this test was written (blocks 55/136,
    skeleton points 1/5, ~0.1 mm deep: still there at s = 32). The plain curved mesh (no node
    optimisation: 2 s instead of ~60) still has them; a crossing reported must be between those
    branches and be confirmed by the finer sampling at the same quad."""
    from tubemesh.vtkio.skeleton_io import read_skeleton
    sk = read_skeleton(case_path("synthaorta", "aorta_042_skeleton.vtp"))
    mesh, bs, _, _ = mesh_skeleton(sk, order=2, elements=2, optimise=False)
    r = self_intersections(mesh, samples=4, blocks=bs)
    fine = self_intersections(mesh, samples=8, blocks=bs)
    branch_points = {1, 2, 4, 5, 25, 26}
    assert set(r.skeleton_points.ravel().tolist()) <= branch_points
    assert set(fine.skeleton_points.ravel().tolist()) <= branch_points
    # confirmed by the finer sampling at the same place: every coarse pair shares a quad with a
    # fine pair (a crossing ~0.1 mm deep can move to the neighbouring quad: (43, 302) -> (43, 303))
    fine_quads = set(fine.quad_pairs.ravel().tolist())
    assert all(a in fine_quads or b in fine_quads for a, b in r.quad_pairs.tolist())
    assert r.count > 0 and "skeleton points" in r.message()      # 8 crossings when written
