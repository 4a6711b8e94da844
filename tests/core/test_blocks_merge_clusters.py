"""Clusters of close junctions are merged into one junction (paper Fig. 10) instead of refused."""
import numpy as np
import pytest

from tubemesh.blocks import BlockStructureError
from tubemesh.blocks.topology import merge_junction_clusters, short_links
from tubemesh.pipeline import block_structure, convolution_surface
from tubemesh.skeleton import Skeleton

from .blockcases import close_junctions

A = 8  # the parent junction of close_children


def close_children(n_children=2, link=1.0, r=1.0, rc=0.5, spread=60.0):
    """A trunk along +z (radius r, points 0..7) ends at junction A = point 8; n_children branches
    of arc length link * r leave A (x, y, then -x-y directions, tilted up) and end, after two
    points, at junctions of radius rc, each splitting into two branches of 6 points that leave
    spread degrees off their parent's direction. The child junctions sit within A's cube on
    neighbouring faces: the builder can glue A to one of them, not to two."""
    dirs = np.array([[1, 0, 0.6], [0, 1, 0.6], [-1, -1, 0.6]], float)[:n_children]
    pts = [np.c_[np.zeros(8), np.zeros(8), np.linspace(-8, -1, 8)] * r, np.zeros((1, 3))]
    rad = [np.full(8, r), [r]]
    e = [[i, i + 1] for i in range(8)]

    def chain(start, d, length, k, radius):
        p0 = np.concatenate(pts)[start]
        n = sum(len(p) for p in pts)
        pts.append(p0 + np.linspace(length / k, length, k)[:, None] * d)
        rad.append(np.full(k, radius))
        e.extend([[start, n]] + [[n + i, n + i + 1] for i in range(k - 1)])
        return n + k - 1

    t = np.radians(spread)
    for d in dirs:
        d /= np.linalg.norm(d)
        child = chain(A, d, link * r, 2, rc)
        w = np.cross(d, np.eye(3)[np.argmin(np.abs(d))])
        w /= np.linalg.norm(w)
        for side in (w, -w):
            chain(child, np.cos(t) * d + np.sin(t) * side, 8 * rc, 6, 0.8 * rc)
    return Skeleton(np.concatenate(pts), np.concatenate(rad), np.array(e), name="close_children")


def trunk_with_side_branches(gap=0.5, r=1.0, rs=0.6):
    """A trunk along x (radius r) with side branches (+y, +z, -y, radius rs) at three junctions
    gap * r apart: glued along the trunk, on opposite faces of each cube."""
    xs = np.r_[np.arange(-8.0, 0.0), gap * r * np.arange(3), 2 * gap * r + np.arange(1.0, 9.0)]
    pts, rad = [np.c_[xs, 0 * xs, 0 * xs]], [np.full(len(xs), r)]
    e = [[i, i + 1] for i in range(len(xs) - 1)]
    n = len(xs)
    for k, d in enumerate(np.array([[0, 1, 0], [0, 0, 1], [0, -1, 0]], float)):
        pts.append(pts[0][8 + k] + np.linspace(6 / 7, 6, 7)[:, None] * d)
        rad.append(np.full(7, rs))
        e += [[8 + k, n]] + [[n + i, n + i + 1] for i in range(6)]
        n += 7
    return Skeleton(np.concatenate(pts), np.concatenate(rad), np.array(e), name="three_side_branches")


def test_merge_makes_one_junction_of_five_branches():
    sk = close_children().validate()
    assert sk.junctions.tolist() == [8, 10, 24]
    new, origin = merge_junction_clusters(sk)
    assert new.junctions.size == 1 and new.degree[new.junctions[0]] == 5
    j = int(new.junctions[0])
    assert origin[j] == A                           # the member of largest radius
    r = sk.radii[[8, 10, 24]]
    assert np.allclose(new.points[j], (r[:, None] * sk.points[[8, 10, 24]]).sum(0) / r.sum())
    assert np.isclose(new.radii[j], (r * r).sum() / r.sum())
    others = np.arange(new.n_points) != j            # every other point is an input point
    assert np.allclose(new.points[others], sk.points[origin[others]])
    assert np.allclose(new.radii[others], sk.radii[origin[others]])
    assert sorted(origin[new.endpoints].tolist()) == sorted(sk.endpoints.tolist())
    assert not {9, 10, 23, 24} & set(origin.tolist())   # the short branches and child junctions go
    big, _ = merge_junction_clusters(sk, radius="max")
    assert np.isclose(big.radii[big.junctions[0]], 1.0)


@pytest.mark.slow
def test_close_child_bifurcations_build_after_merging():
    sk = close_children().validate()
    with pytest.raises(BlockStructureError, match="neighbouring sides"):
        block_structure(sk, merge_clusters=False)
    bs = block_structure(sk)
    bs.validate()
    assert (bs.block_volumes() > 0).all()
    assert bs.corner_scaled_jacobian().min() > 0.15          # measured 0.201
    # every endpoint keeps its cap: inlet (the trunk's end, largest radius) + 4 outlets
    assert bs.boundary_names == ("wall", "inlet") + tuple(f"outlet_{k}" for k in range(1, 5))
    assert bs.endpoint_of_boundary[1] == 0
    assert sorted(bs.endpoint_of_boundary[1:].tolist()) == sorted(sk.endpoints.tolist())
    assert set(np.unique(bs.boundary_ids).tolist()) == set(range(6))
    # block_point names input skeleton points; the merged cube is named by the parent junction
    assert ((bs.block_point >= 0) & (bs.block_point < sk.n_points)).all()
    assert A in bs.block_point and 10 not in bs.block_point and 24 not in bs.block_point


def test_cluster_of_seven_branches_is_merged_then_split():
    """Three close child bifurcations: merged, the cluster is one junction of 7 branches (the
    trunk and six grandchildren), which the builder splits into two glued junctions (measured
    min corner SJ 0.194; the previous attempt at a split folded here)."""
    sk = close_children(n_children=3).validate()
    merged, origin = merge_junction_clusters(sk)
    (j,) = merged.junctions
    assert merged.degree[j] == 7 and origin[j] == A
    with pytest.raises(BlockStructureError, match=r"skeleton points \[8, 10, 24, 38\].*7 branches"):
        merge_junction_clusters(sk, max_degree=6)
    bs = block_structure(sk)
    assert bs.corner_scaled_jacobian().min() > 0.15
    assert bs.info["split_junctions"] == {A: 7}
    assert A in bs.block_point and not {10, 24, 38} & set(bs.block_point.tolist())
    assert bs.boundary_names == ("wall", "inlet") + tuple(f"outlet_{k}" for k in range(1, 7))
    with pytest.raises(BlockStructureError, match="neighbouring sides"):
        block_structure(sk, merge_clusters=False)


@pytest.mark.slow
def test_cluster_of_seven_branches_meshes_certified_valid():
    """Order 2, one element per block: every element certified valid with the softening fallback
    (fallback="if-needed"; measured min SJ 0.050, 53 of 277 blocks softened, 7.7 s; by default
    refused, naming the block)."""
    from tubemesh.pipeline import mesh_skeleton
    from tubemesh.quality import element_quality
    res = mesh_skeleton(close_children(n_children=3).validate(), order=2, elements=1, fallback="if-needed")
    q = element_quality(res.mesh)
    assert q.n_elements == res.blocks.n_blocks and q.n_invalid == 0
    assert q.scaled_jacobian.min() > 0.04


@pytest.mark.slow
def test_chain_glued_on_opposite_faces_is_left_to_the_builder():
    """Three junctions 0.5 r apart along a trunk: glued pairwise on opposite cube faces, which
    the builder handles (as SynthAorta's arch: merging those fails all 50 cases), so they stay."""
    sk = trunk_with_side_branches().validate()
    _, short = short_links(sk)
    assert short.sum() == 2
    new, origin = merge_junction_clusters(sk)
    assert new.n_points == sk.n_points and np.array_equal(origin, np.arange(sk.n_points))
    bs = block_structure(sk)
    assert bs.corner_scaled_jacobian().min() > 0.15          # measured 0.218
    assert len(bs.boundary_names) == 1 + len(sk.endpoints)


def test_pair_is_glued_not_merged():
    sk = close_junctions(1.5).validate()
    _, short = short_links(sk)
    assert short.tolist() == [True]
    new, _ = merge_junction_clusters(sk)
    assert new.n_points == sk.n_points


@pytest.mark.slow
def test_merged_cluster_meshes_end_to_end():
    """Order 2, one element per block: valid with the softening fallback (fallback="if-needed";
    measured min SJ 0.060; 43 blocks softened, as the glued three-junction trunk needs 26).
    Without the fallback 13 of 202 curved elements fold (the glued trunk: 6 of 212)."""
    from tubemesh.mesher import mesh_blocks
    from tubemesh.quality import element_quality
    sk = close_children().validate()
    surf = convolution_surface(sk)
    bs = block_structure(sk, surf)
    mesh = mesh_blocks(bs, surf, order=2, elements=1, fallback="if-needed")
    q = element_quality(mesh)
    assert q.n_elements == bs.n_blocks == 202
    assert q.n_invalid == 0
    assert q.scaled_jacobian.min() > 0.03


def test_cluster_closing_a_loop_is_left_to_the_builder():
    """A long branch between two members would become a loop at the merged junction: the
    cluster stays and the builder names it."""
    sk = close_children()
    t = np.linspace(0, 1, 12)[1:-1, None]
    arc = (1 - t) * sk.points[10] + t * sk.points[24] + 4.0 * np.sin(np.pi * t) * np.ones(3) / np.sqrt(3)
    n = sk.n_points
    e = np.r_[sk.edges, [[10, n]], [[n + i, n + i + 1] for i in range(len(arc) - 1)], [[n + len(arc) - 1, 24]]]
    loop = Skeleton(np.r_[sk.points, arc], np.r_[sk.radii, np.full(len(arc), 0.3)], e).validate()
    new, origin = merge_junction_clusters(loop)
    assert new.n_points == loop.n_points and np.array_equal(origin, np.arange(loop.n_points))
    with pytest.raises(BlockStructureError, match="skeleton point 8 .*neighbouring sides"):
        block_structure(loop)
