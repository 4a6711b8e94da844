"""A junction of more than six branches is split into a row of glued junctions (issue 14, item 3)."""
import numpy as np
import pytest

from tubemesh.blocks.topology import SPLIT_OFFSET, cube_row_split, split_crowded_junctions
from tubemesh.pipeline import block_structure, mesh_skeleton
from tubemesh.quality import element_quality
from tubemesh.skeleton import MAX_JUNCTION_DEGREE

from .blockcases import crowded_star, random_directions, spread_directions


@pytest.mark.parametrize("k,cubes", [(7, 2), (10, 2), (11, 3), (14, 3)])
def test_split_makes_a_row_of_glued_junctions(k, cubes):
    sk = crowded_star(spread_directions(k)).validate()
    new, origin, frames = split_crowded_junctions(sk)
    J = new.junctions
    assert len(J) == cubes and new.degree[J].max() <= MAX_JUNCTION_DEGREE and new.degree[J].min() >= 3
    assert new.degree[J].sum() == k + 2 * (cubes - 1)            # each branch once, and the links
    assert new.n_edges == sk.n_edges + cubes - 1
    assert (origin[J] == 0).all() and np.array_equal(origin[:sk.n_points], np.arange(sk.n_points))
    assert np.allclose(new.points[1:sk.n_points], sk.points[1:]) and np.allclose(new.radii[J], 1.0)
    # the cubes share one frame and sit on its axis, 2 * SPLIT_OFFSET radii apart around the old junction
    assert set(frames) == set(J.tolist())
    n = frames[0][:, 2]
    assert all(np.array_equal(frames[j], frames[0]) for j in J)
    along = new.points[J] @ n
    assert np.allclose(np.sort(along), (2 * np.arange(cubes) - cubes + 1) * SPLIT_OFFSET)
    assert np.allclose(new.points[J] - along[:, None] * n, 0.0, atol=1e-12)
    order = J[np.argsort(along)]
    links = {tuple(sorted(e)) for e in new.edges.tolist()}
    assert all(tuple(sorted((int(a), int(b)))) in links for a, b in zip(order[:-1], order[1:]))


def test_row_split_shares_two_clusters_of_directions():
    """Five branches around +z (one along it, four 60 degrees off) and five around -z: the two
    cubes are glued along z and each takes one cluster, whatever the rings' turn."""
    t = np.radians(60.0)
    az = np.radians([0, 90, 180, 270])
    up = np.r_[[[0, 0, 1]], np.c_[np.sin(t) * np.cos(az), np.sin(t) * np.sin(az), np.full(4, np.cos(t))]]
    down = up * [1, 1, -1]
    turn = np.radians(25.0)
    down[:, :2] = down[:, :2] @ np.array([[np.cos(turn), np.sin(turn)], [-np.sin(turn), np.cos(turn)]])
    frame, cube = cube_row_split(1.5 * np.r_[up, down], np.ones(10))
    n = frame[:, 2]
    assert abs(n[2]) > np.cos(np.radians(10))                # measured: within the frames' ~9 deg grid
    top = 1 if n[2] > 0 else 0
    assert (cube == top).tolist() == [True] * 5 + [False] * 5


# measured (order 2, one element per block, default options; none softened), after the ring
# frames' rotation transport: min corner SJ of the blocks 0.334 / 0.353 / 0.323 / 0.209 and of
# the certified mesh 0.276 / 0.299 / 0.096 / 0.031 for 7 / 8 / 9 / 10 branches (0.9 / 0.9 / 3.7 /
# 2.9 s; before the transport the meshes had 0.285 / 0.307 / 0.223 / 0.028: the optimised minimum
# moves with small changes of the start); branch radius 1 : 0.5 alternating, 7 branches: 0.300 /
# 0.185
@pytest.mark.parametrize("k,radii,block_floor,mesh_floor", [
    (7, 1.0, 0.3, 0.25),
    (8, 1.0, 0.3, 0.25),
    pytest.param(9, 1.0, 0.3, 0.05, marks=pytest.mark.slow),
    pytest.param(10, 1.0, 0.2, 0.02, marks=pytest.mark.slow),
    (7, "unequal", 0.25, 0.12),
])
def test_crowded_stars_mesh_certified_valid(k, radii, block_floor, mesh_floor):
    radii = np.r_[1.0, np.where(np.arange(k) % 2, 0.5, 1.0)] if radii == "unequal" else radii
    sk = crowded_star(spread_directions(k), radii=radii)
    res = mesh_skeleton(sk, order=2, elements=1)
    q = element_quality(res.mesh)
    assert q.n_certified_invalid == 0 and q.n_uncertain == 0
    assert res.report["fallback_blocks"] == 0                 # the whole wall on the surface
    assert res.blocks.corner_scaled_jacobian().min() > block_floor
    assert q.scaled_jacobian.min() > mesh_floor
    assert res.blocks.boundary_names == ("wall", "inlet") + tuple(f"outlet_{i}" for i in range(1, k))
    assert set(res.blocks.block_point[res.blocks.info["provenance"][:, 0] == 0].tolist()) == {0}   # cubes: point 0


@pytest.mark.slow
@pytest.mark.parametrize("k", [7, 8, 9, 10])
def test_random_crowded_junctions_build_valid_blocks(k):
    """Random directions at least 35 degrees apart, three seeds each: measured min corner SJ
    0.17-0.32 (7), 0.17-0.27 (8), 0.19-0.22 (9), 0.15-0.21 (10) after the builder's adaptations."""
    for seed in range(3):
        bs = block_structure(crowded_star(random_directions(k, seed)))
        assert bs.corner_scaled_jacobian().min() > 0.14, seed


@pytest.mark.slow
def test_random_crowded_junction_meshes_with_the_softening_fallback():
    """7 branches at random directions (seed 0): the node optimisation cannot certify every
    element, and the softening fallback straightens the wall of 25 blocks (measured min SJ 0.057,
    10 s); one of them, in a cube, folded with its wall straight until the interior edges bent
    towards a neighbour's wall went straight too."""
    res = mesh_skeleton(crowded_star(random_directions(7, 0)), order=2, elements=1, fallback="if-needed")
    q = element_quality(res.mesh)
    assert q.n_invalid == 0
    assert q.scaled_jacobian.min() > 0.05                       # the fallback's quality floor
