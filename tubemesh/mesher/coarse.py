"""The coarse start of the node optimisation: optimise one element per block, then refine.

At a junction port the curved blocks fold when they are meshed with several elements per block
edge: the fine wall follows the crease where a thin branch meets the trunk, and the node
optimisation, started from that folded mesh, ends in poor local minima (SynthAorta at n = 2,
p = 3: 18 of 50 cases below scaled Jacobian 0.2, four not certified at all). The same blocks
with one element each optimise well (n = 1, p = 3: 0.27-0.63 on those cases), because every
node of a block moves at once. So the fine mesh starts from the optimised coarse one:

1. the one-element-per-block mesh of the same order, optimised (the caller builds it);
2. every fine node placed on its block's coarse element, at its own blending parameters
   (evaluate_block_grids): the fine mesh is then the coarse geometry exactly, with the coarse
   scaled Jacobians (a sub-element's Jacobian is the parent's times a diagonal scaling);
3. the fine wall put back on the surface at its interpolation points (the coarse wall meets it
   only at the coarse Gauss-Lobatto points), and that correction spread into the blocks by the
   fill's own transfinite maps, so the wall layer is not folded by a move of its outer face
   alone.

The fine optimisation then starts from this mesh (core.py tries it first).
"""
from __future__ import annotations

import numpy as np

from ..lagrange import equispaced_nodes, lagrange_basis
from .errors import ValidityError
from .fill import block_alphas, spread_into_blocks
from .optimise import (
    MOVE_BOX,
    RIM,
    WALL,
    boundary_constraints,
    from_interpolation_nodes,
    node_sizes,
    put_on_surface,
    to_interpolation_nodes,
)
from .rounds import optimise_rounds


def coarse_block_grids(b1, cells, qf, qi, optimise_below, block_id):
    """Optimise the one-element-per-block MeshBuild b1 (its cells, tagged boundary quads qf /
    qi and block ids from cells_and_boundary) and return its blocks' node grids (nb, p+1, p+1,
    p+1, 3) and node parameters (nb, 3, p+1) per block axis; None when the optimisation cannot
    certify every element (the fine mesh then starts as it would without it)."""
    try:
        optimise_rounds(b1.points, cells, b1.p, qf, qi, b1.surface, b1.tol, b1.lobatto, optimise_below,
                        b1.bs, block_id, None)
    except ValidityError:
        return None
    q = b1.p + 1
    grids = np.empty((b1.nb, q, q, q, 3))
    params = np.empty((b1.nb, 3, q))
    for grp in b1.num.groups:
        grids[grp.blocks] = b1.points[grp.ids]
        params[grp.blocks] = np.stack(block_alphas(b1, grp.blocks, grp.shape), axis=1)
    return grids, params


def evaluate_block_grids(grids, params, alphas):
    """Positions of a block's fine nodes on its coarse element.

    grids: (k, p+1, p+1, p+1, 3) the coarse elements' equispaced nodes in block axis order;
    params: (k, 3, p+1) their node parameters per axis (the blending parameters of the coarse
    fill, k/p without grading); alphas: 3 arrays (k, N_a), the fine nodes' parameters per axis.
    A fine parameter is mapped to the coarse element's reference coordinate by the piecewise
    linear inverse of its node parameters (exact without grading). Returns (k, N0, N1, N2, 3)."""
    p = grids.shape[1] - 1
    xi_nodes = equispaced_nodes(p)
    L = []
    for ax, al in enumerate(alphas):
        c = params[:, ax]                                                # (k, p+1) increasing
        seg = np.clip((c[:, None, :] <= al[:, :, None]).sum(-1) - 1, 0, p - 1)     # (k, Na)
        c0 = np.take_along_axis(c, seg, 1)
        c1 = np.take_along_axis(c, seg + 1, 1)
        xi = (seg + (al - c0) / np.maximum(c1 - c0, 1e-300)) / p
        L.append(lagrange_basis(xi_nodes, xi.ravel()).reshape(al.shape + (p + 1,)))
    return np.einsum("gia,gjb,gkc,gabcx->gijkx", L[0], L[1], L[2], grids, optimize=True)


def start_from_coarse(b, cells, qf, qi, coarse) -> bool:
    """Place every node of the fine MeshBuild b on its block's optimised coarse element
    (coarse: from coarse_block_grids), put the wall back on the surface and spread that
    correction into the blocks (module docstring). b.points is changed in place. Returns False
    when a wall node could not be put on the surface (b.points is then not a start)."""
    grids, params = coarse
    for grp in b.num.groups:
        b.points[grp.ids] = evaluate_block_grids(grids[grp.blocks], params[grp.blocks],
                                                 block_alphas(b, grp.blocks, grp.shape))
    con = boundary_constraints(len(b.points), qf, qi, b.points)
    ids = np.flatnonzero(np.isin(con.kind, (WALL, RIM)))
    Y = to_interpolation_nodes(b.points, cells, b.p, b.lobatto)
    h = MOVE_BOX * node_sizes(b.points, cells, b.p)
    Y, ok = put_on_surface(Y, ids, con.kind[ids], con.normal[ids], h[ids], b.surface, b.tol)
    if not ok.all():
        return False
    D = np.zeros_like(b.points)
    D[ids] = from_interpolation_nodes(Y, cells, b.p, b.lobatto, ids) - b.points[ids]
    b.points += spread_into_blocks(b, D)
    return True
