"""The coarse start of the node optimisation (tubemesh.mesher.coarse)."""
import numpy as np

from tubemesh.lagrange import equispaced_nodes
from tubemesh.mesher.build import MeshBuild
from tubemesh.mesher.coarse import coarse_elements, evaluate_block_grids
from tubemesh.mesher.fill import place_nodes, spread_into_blocks

from .blockfixtures import straight_tube


def _poly(u, v, w):
    """A map of degree <= 3 per axis: (..., 3)."""
    return np.stack([u + 0.3 * u ** 3 * v, v - 0.2 * w ** 2 * u, w + 0.1 * u * v * w ** 3], axis=-1)


def test_fine_nodes_lie_on_the_coarse_element_polynomial():
    """Without grading the fine nodes are the coarse elements' own polynomial at their
    parameters (exactly, for a map of the elements' degree, with one or two coarse elements per
    block axis); with graded coarse parameters a fine node at a coarse node's parameter is that
    node."""
    p = 3
    f = np.linspace(0.0, 1.0, 13)
    Fu, Fv, Fw = np.meshgrid(f, f, f, indexing="ij")
    for n in (1, 2):
        t = np.linspace(0.0, 1.0, n * p + 1)
        U, V, W = np.meshgrid(t, t, t, indexing="ij")
        grids = np.stack([_poly(U, V, W), 2.0 * _poly(U, V, W)])           # two blocks
        params = [np.tile(t, (2, 1))] * 3
        X = evaluate_block_grids(grids, params, [np.tile(f, (2, 1))] * 3, p)
        np.testing.assert_allclose(X[0], _poly(Fu, Fv, Fw), atol=1e-12)
        np.testing.assert_allclose(X[1], 2.0 * _poly(Fu, Fv, Fw), atol=1e-12)
    t = equispaced_nodes(p)
    U, V, W = np.meshgrid(t, t, t, indexing="ij")
    grids = _poly(U, V, W)[None]
    graded = np.array([[0.0, 0.15, 0.45, 1.0]])
    X = evaluate_block_grids(grids, [graded, t[None], t[None]], [graded, t[None], t[None]], p)
    np.testing.assert_allclose(X, grids, atol=1e-12)


def test_coarse_levels_halve_the_elements_down_to_one():
    assert coarse_elements(1) is None and coarse_elements((1, 1, 1)) is None
    assert coarse_elements(2) == (1, 1, 1) and coarse_elements(3) == (1, 1, 1)
    assert coarse_elements(4) == (2, 2, 2) and coarse_elements((1, 6, 2)) == (1, 3, 1)


def test_a_wall_displacement_spreads_into_the_blocks_by_the_transfinite_maps():
    """A displacement given on the wall nodes alone (not the block vertices: those the coarse
    start leaves on the surface) reaches inner nodes as a blend: unchanged on the wall, zero on
    the centre blocks (which touch no wall), between the two elsewhere."""
    bs, surf = straight_tube(3)
    b = place_nodes(MeshBuild(bs, surf, 2, 2, 0.0, "quadratic", 4, lobatto=False, soft_ok=False, progress=None,
                              timings=None), 15.0)
    cells, block_id, qf, qi = b.cells_and_boundary()
    wall = np.unique(qf[qi == 0])
    wall = wall[wall >= b.nv]
    D = np.zeros_like(b.points)
    D[wall] = (0.0, 0.0, 1.0)
    spread_into_blocks(b, D)
    np.testing.assert_array_equal(D[wall, 2], 1.0)
    assert np.abs(D[:, :2]).max() == 0.0
    assert D[:, 2].min() >= -1e-12 and D[:, 2].max() <= 1.0 + 1e-12
    no_wall = [k for k in range(bs.n_blocks) if not np.isin(cells[block_id == k], wall).any()]
    assert len(no_wall) == 3                                    # the centre block of each section
    assert np.abs(D[np.unique(cells[np.isin(block_id, no_wall)]), 2]).max() < 1e-12
    between = (D[:, 2] > 1e-6) & (D[:, 2] < 1.0 - 1e-6)
    assert between.sum() > 0.1 * len(D)
