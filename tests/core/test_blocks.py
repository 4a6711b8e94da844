"""Block structure: conformity, golden counts, validity on synthetic and real skeletons."""
import glob

import numpy as np
import pytest

from tests.conftest import case_path
from tests.core.blockcases import CASES
from tubemesh.blocks import BlockStructureError
from tubemesh.blocks.builder import build_block_structure
from tubemesh.blocks.smoothing import corner_quality
from tubemesh.pipeline import block_structure, convolution_surface
from tubemesh.skeleton import straight_tube
from tubemesh.surface import CylinderSurface

MIN_SJ = 0.2  # the issue's bar for the linear blocks (the authors' linear meshes reach 0.27-0.36)


def check_conforming(bs):
    bs.validate()
    faces, _, owners = bs.face_topology
    inner = owners[:, 1] >= 0
    # every interior face has exactly two blocks, the boundary is exactly the one-block faces
    assert inner.sum() + len(bs.boundary_faces) == len(faces)
    # closed, consistently oriented boundary: each directed edge once, each edge twice
    he = np.stack([bs.boundary_faces, np.roll(bs.boundary_faces, -1, axis=1)], -1).reshape(-1, 2)
    assert len(np.unique(he, axis=0)) == len(he)
    assert (np.unique(np.sort(he, axis=1), axis=0, return_counts=True)[1] == 2).all()
    # outward: the divergence theorem gives the block volume from the boundary
    V = bs.vertices
    f = bs.boundary_faces
    c = V[f].mean(1)
    n = 0.5 * np.cross(V[f[:, 2]] - V[f[:, 0]], V[f[:, 3]] - V[f[:, 1]])
    assert np.isclose(np.einsum("ij,ij->", c, n) / 3, bs.block_volumes().sum(), rtol=0.05)


def test_plain_tube_has_125_blocks():
    bs = build_block_structure(straight_tube(25), CylinderSurface(1.0))
    check_conforming(bs)
    assert bs.n_blocks == 125 and bs.n_vertices == 26 * 8
    assert bs.summary()["boundary"] == {"wall": 100, "inlet": 5, "outlet_1": 5}
    assert np.isclose(bs.corner_scaled_jacobian().min(), np.sqrt(0.5))
    # wall vertices on the cylinder
    r = np.hypot(*bs.vertices[bs.wall_vertex][:, :2].T)
    assert np.allclose(r, 1.0, atol=1e-9)


@pytest.mark.parametrize("name", sorted(CASES))
def test_synthetic_skeletons_give_valid_blocks(name):
    sk = CASES[name]()
    bs = block_structure(sk)
    check_conforming(bs)
    assert bs.corner_scaled_jacobian().min() >= MIN_SJ
    ends = sk.endpoints
    assert len(bs.boundary_names) == 1 + len(ends)
    # the inlet is the endpoint with the largest radius; every cap has its 5 faces
    assert bs.endpoint_of_boundary[1] == ends[np.argmax(sk.radii[ends])]
    assert (np.bincount(bs.boundary_ids)[1:] == 5).all()
    surf = convolution_surface(sk)
    f = surf.value(bs.vertices[bs.wall_vertex])
    assert np.abs(f - surf.iso).max() < 1e-8


@pytest.mark.slow
def test_deterministic():
    sk = CASES["trifurcation"]()
    a, b = block_structure(sk), block_structure(sk)
    assert np.array_equal(a.blocks, b.blocks) and np.array_equal(a.vertices, b.vertices)


def test_named_inlet():
    sk = CASES["Y60"]()
    bs = block_structure(sk, inlet=int(sk.endpoints[-1]))
    assert bs.endpoint_of_boundary[1] == sk.endpoints[-1]
    with pytest.raises(BlockStructureError, match="inlet must be a skeleton endpoint"):
        block_structure(sk, inlet=0)


def test_disconnected_skeleton_is_meshed_per_part():
    from tubemesh.skeleton import Skeleton
    a, b = straight_tube(4), straight_tube(3)
    s = Skeleton(np.r_[a.points, b.points + 10], np.r_[a.radii, b.radii], np.r_[a.edges, b.edges + 5])
    bs = block_structure(s)
    check_conforming(bs)
    assert bs.n_blocks == 5 * (4 + 3) and bs.info["components"] == 2
    assert bs.boundary_names == ("wall", "inlet", "outlet_1", "part2_inlet", "part2_outlet_1")
    assert sorted(bs.endpoint_of_boundary[1:].tolist()) == [0, 4, 5, 8]
    assert set(bs.block_point.tolist()) <= set(range(9))


def test_corner_quality_gradient_matches_finite_differences():
    bs = block_structure(CASES["Y90"]())
    V = bs.vertices.copy()
    rng = np.random.default_rng(0)
    V += 0.05 * rng.standard_normal(V.shape)
    blocks = bs.blocks[:20]
    sj, g = corner_quality(V, blocks, gradient=True)
    b, c, k, ax = 3, 5, 2, 1
    from tubemesh.blocks.smoothing import _C
    v = blocks[b, _C[c, k]]
    h = 1e-6
    Vp, Vm = V.copy(), V.copy()
    Vp[v, ax] += h
    Vm[v, ax] -= h
    fd = (corner_quality(Vp, blocks)[b, c] - corner_quality(Vm, blocks)[b, c]) / (2 * h)
    assert np.isclose(g[b, c, k, ax], fd, rtol=1e-5, atol=1e-8)


@pytest.mark.slow
def test_synthaorta_skeletons():
    """All 50 SynthAorta cases: the linear block structure has min corner scaled Jacobian
    >= 0.3 (issue 13 item 2; it was 0.198 and case 21 refused, two corners of a port block
    meeting, before the vertex optimiser kept vertex pairs apart)."""
    from tubemesh.vtkio.skeleton_io import read_skeleton
    files = sorted(glob.glob(str(case_path("synthaorta") / "aorta_*_skeleton.vtp")))
    assert len(files) == 50
    worst = []
    for f in files:
        bs = block_structure(read_skeleton(f))
        check_conforming(bs)
        worst.append(bs.corner_scaled_jacobian().min())
        assert bs.summary()["boundary"]["inlet"] == 5 and len(bs.boundary_names) == 6
    assert min(worst) >= 0.3, sorted(worst)[:5]   # measured 0.347 (benchmarks/blocks_all_cases.py)


def test_pair_shrink_penalty_gradient_and_barrier():
    """The vertex-pair barrier: exact gradient, and it grows as a pair closes."""
    from tubemesh.blocks.smoothing import PAIR_FLOOR, pair_shrink_penalty
    rng = np.random.default_rng(3)
    V = rng.normal(size=(6, 3))
    pairs = np.array([[0, 1], [2, 3], [1, 4], [0, 5]])
    L0 = np.linalg.norm(V[pairs[:, 1]] - V[pairs[:, 0]], axis=1) * 1.3
    f, g = pair_shrink_penalty(V, L0, pairs, 12.0)
    h = 1e-6
    for k, end, ax in [(0, 0, 0), (1, 1, 2), (3, 1, 1)]:
        v = pairs[k, end]
        Vp, Vm = V.copy(), V.copy()
        Vp[v, ax] += h
        Vm[v, ax] -= h
        fd = (pair_shrink_penalty(Vp, L0, pairs, 12.0)[0] - pair_shrink_penalty(Vm, L0, pairs, 12.0)[0]) / (2 * h)
        grad = sum(g[i, e, ax] for i in range(len(pairs)) for e in range(2) if pairs[i, e] == v)
        assert np.isclose(grad, fd, rtol=1e-5, atol=1e-9)
    far = pair_shrink_penalty(np.array([[0, 0, 0], [1.0, 0, 0]]), np.array([1.0]), np.array([[0, 1]]), 12.0)[0]
    near = pair_shrink_penalty(np.array([[0, 0, 0], [0.1, 0, 0]]), np.array([1.0]), np.array([[0, 1]]), 12.0)[0]
    assert near > 50 * far and np.isclose(far, np.exp(-12.0 * (1 - PAIR_FLOOR)) / 12.0)


@pytest.mark.parametrize("path", [("iliac_bifurcation_vmtk", "aorta-centerline.vtp"),
                                  ("coronary_centerline_dbihar", "227A_Centreline.vtk"),
                                  ("coronary_centerline_dbihar", "721A_Centreline.vtk")])
@pytest.mark.slow
def test_real_centerlines(path):
    from tubemesh.vtkio.skeleton_io import read_skeleton
    sk = read_skeleton(case_path(*path))
    bs = block_structure(sk)
    check_conforming(bs)
    assert bs.corner_scaled_jacobian().min() >= MIN_SJ


@pytest.mark.slow
def test_curved_placement_makes_the_3to1_side_branch_valid_without_the_fallback():
    """The opt-in curved placement re-places interior vertices for the curved order-2 blocks:
    the 3:1 side branch goes from 8 invalid curved elements (p = 2, n = 2, no fallback) to none,
    min scaled Jacobian -0.10 -> 0.34 (measured); deterministic; the default stays untouched."""
    from tubemesh import pipeline
    from tubemesh.mesher import mesh_blocks
    from tubemesh.quality import element_quality

    from .blockcases import side_branch
    sk = side_branch(3.0)
    surf = pipeline.convolution_surface(sk)
    plain = pipeline.block_structure(sk, surf)
    q0 = element_quality(mesh_blocks(plain, surf, order=2, elements=2, optimise=False))
    bs = pipeline.block_structure(sk, surf, curved_placement={})
    assert "curved_placement" not in plain.info and bs.info["curved_placement"]["kept"]
    q = element_quality(mesh_blocks(bs, surf, order=2, elements=2, optimise=False))
    assert q0.n_invalid > 0 and q.n_invalid == 0 and q.scaled_jacobian.min() > 0.25, q.scaled_jacobian.min()
    assert bs.corner_scaled_jacobian().min() > 0.15
    again = pipeline.block_structure(sk, surf, curved_placement={})
    assert np.array_equal(again.vertices, bs.vertices)
