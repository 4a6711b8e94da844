"""The coarse start of the node optimisation: optimise one element per block, then refine.

At a junction port the curved blocks fold when they are meshed with several elements per block
edge: the fine wall follows the crease where a thin branch meets the trunk, and the node
optimisation, started from that folded mesh, ends in poor local minima (SynthAorta at n = 2,
p = 3: 18 of 50 cases below scaled Jacobian 0.2, four not certified at all). The same blocks
with one element each optimise well (n = 1, p = 3: 0.27-0.63 on those cases), because every
node of a block moves at once. So the fine mesh starts from the optimised coarse one:

1. the mesh of the same blocks with half the elements per block edge (coarse_elements: down to
   one), of the same order or of order 2 (core.py tries that first for p > 2), itself started
   this way, optimised (coarse_level);
2. every fine node placed on its block's coarse elements, at its own blending parameters
   (evaluate_block_grids): the fine mesh is then the coarse geometry exactly, with the coarse
   scaled Jacobians (a sub-element's Jacobian is the parent's times a diagonal scaling);
3. the fine wall put back on the surface at its interpolation points (the coarse wall meets it
   only at the coarse Gauss-Lobatto points), and that correction spread into the blocks by the
   fill's own transfinite maps, so the wall layer is not folded by a move of its outer face
   alone (a second start does it in STEPPED steps, the inner nodes of the elements around
   large moves optimised with the wall held between two).

The fine optimisation then starts from this mesh (core.py tries it first).
"""
from __future__ import annotations

import numpy as np

from ..lagrange import equispaced_nodes, lagrange_basis
from .build import MeshBuild
from .errors import MeshingError, ValidityError
from .fill import block_alphas, place_nodes, spread_into_blocks
from .numbering import parse_elements
from .optimise import (
    FIXED,
    MOVE_BOX,
    RIM,
    WALL,
    NodeConstraints,
    boundary_constraints,
    from_interpolation_nodes,
    node_sizes,
    optimise_nodes,
    patch_of,
    put_on_surface,
    to_interpolation_nodes,
)
from .rounds import element_checks, needs_optimising, optimise_rounds


def coarse_elements(elements):
    """Elements per block edge of the coarse level of a mesh with `elements` (int or (radial,
    circumferential, axial)): half of each, at least one; None when every count is already 1."""
    n = parse_elements(elements)
    return None if max(n) == 1 else tuple(max(1, e // 2) for e in n)


def coarse_level(b, elements, optimise_below, core_turn, order=None):
    """The optimised mesh of MeshBuild b's blocks (surface, geometry order, wall nodes as b's; no
    grading) with `elements` per block edge and elements of `order` (default b's), itself
    started from its own coarse level when it has one and its fill needs optimising. Returns
    (grids, report) for a finer level, or None when a wall node cannot be placed or the
    optimisation cannot certify every element (the finer mesh then starts as it would without
    it). grids: per block group (blocks (k,), node grids (k, N0, N1, N2, 3), node parameters: 3
    arrays (k, N_a), one per block axis, the order of its elements); report: optimise_rounds'
    entries."""
    order = b.p if order is None else int(order)
    try:
        c = place_nodes(MeshBuild(b.bs, b.surface, order, elements, 0.0, "quadratic", b.G,
                                  lobatto=b.lobatto and order >= 3, soft_ok=False, progress=None, timings=None,
                                  guide=b.guide), core_turn)
    except MeshingError:
        return None
    cells, block_id, qf, qi = c.cells_and_boundary()
    checks = element_checks(c.points, cells, c.p)
    coarser = coarse_elements(elements)
    if coarser is not None and needs_optimising(checks, optimise_below):
        plain = c.points.copy()
        sub = coarse_level(b, coarser, optimise_below, core_turn, order)
        if sub is not None and start_from_coarse(c, cells, qf, qi, sub[0]):
            checks = None                                   # new nodes: optimise_rounds checks them
        else:
            c.points[:] = plain
    progress = None if b.progress is None else (lambda stage, f: b.progress("coarse", f))
    try:
        info = optimise_rounds(c.points, cells, c.p, qf, qi, c.surface, c.tol, c.lobatto, optimise_below,
                               c.bs, block_id, progress, checks)
    except ValidityError:
        return None
    grids = [(grp.blocks, c.points[grp.ids], block_alphas(c, grp.blocks, grp.shape), c.p) for grp in c.num.groups]
    return grids, info


def axis_weights(params, alphas, p):
    """(k, Na, Nc) interpolation weights along one block axis: the values at the fine parameters
    alphas (k, Na) of the order-p Lagrange basis of the coarse element (of Nc = n p + 1 nodes
    with node parameters params (k, Nc), increasing) that holds each. A fine parameter is mapped
    to the element's reference coordinate by the piecewise linear inverse of its node
    parameters (exact without grading)."""
    k, Nc = params.shape
    n = (Nc - 1) // p
    ends = params[:, ::p]                                              # (k, n + 1) element ends
    e = np.clip((ends[:, None, 1:-1] <= alphas[:, :, None]).sum(-1), 0, n - 1)   # (k, Na)
    local = np.take_along_axis(params[:, None, :], (e * p)[..., None] + np.arange(p + 1), 2)  # (k, Na, p+1)
    seg = np.clip((local[..., 1:-1] <= alphas[..., None]).sum(-1), 0, p - 1)
    c0 = np.take_along_axis(local, seg[..., None], 2)[..., 0]
    c1 = np.take_along_axis(local, seg[..., None] + 1, 2)[..., 0]
    xi = (seg + (alphas - c0) / np.maximum(c1 - c0, 1e-300)) / p
    W = np.zeros((k, alphas.shape[1], Nc))
    np.put_along_axis(W, (e * p)[..., None] + np.arange(p + 1),
                      lagrange_basis(equispaced_nodes(p), xi.ravel()).reshape(xi.shape + (p + 1,)), 2)
    return W


def evaluate_block_grids(grids, params, alphas, p):
    """Positions of blocks' fine nodes on their coarse elements.

    grids: (k, Nc0, Nc1, Nc2, 3) the coarse blocks' node grids (order-p elements, equispaced
    nodes, block axis order); params: 3 arrays (k, Nc_a), their node parameters per axis (the
    blending parameters of the coarse fill); alphas: 3 arrays (k, N_a), the fine nodes'
    parameters per axis. Returns (k, N0, N1, N2, 3)."""
    W = [axis_weights(c, a, p) for c, a in zip(params, alphas)]
    return np.einsum("gia,gjb,gkc,gabcx->gijkx", W[0], W[1], W[2], grids, optimize=True)


#: the second coarse start moves the wall in this many steps; between two, the inner nodes of
#: the elements (and one layer around them) with a wall node moving by more than RELAX_ABOVE of
#: its element's size are optimised with the wall held. Where the coarse wall misses a crease by
#: 1.2-1.7 fine element sizes, one step folds the wall layer again; neither is better everywhere
#: (SynthAorta, n = 2: at p = 3 two steps soften no case where one step softens one, at p = 2
#: one step gives 49 of 50 cases >= 0.3, two steps 46), so core.py tries two steps where one
#: leaves the mesh poor (benchmarks/README.md, issue 13)
STEPPED = 2
RELAX_ABOVE = 0.1


def start_from_coarse(b, cells, qf, qi, coarse, steps: int = 1) -> bool:
    """Place every node of the fine MeshBuild b on its block's optimised coarse elements
    (coarse: coarse_level's grids), put the wall back on the surface and spread that correction
    into the blocks (module docstring), in `steps` steps (STEPPED). b.points is changed in
    place. Returns False when a wall node could not be put on the surface (b.points is then not
    a start)."""
    level = np.full(b.nb, -1)
    row = np.zeros(b.nb, np.int64)
    for j, (blocks, _, _, _) in enumerate(coarse):
        level[blocks] = j
        row[blocks] = np.arange(len(blocks))
    for grp in b.num.groups:
        alphas = block_alphas(b, grp.blocks, grp.shape)
        for j, (_, grids, params, pc) in enumerate(coarse):
            on = np.flatnonzero(level[grp.blocks] == j)
            if on.size:
                r = row[grp.blocks[on]]
                b.points[grp.ids[on]] = evaluate_block_grids(grids[r], [c[r] for c in params],
                                                             [a[on] for a in alphas], pc)
    return _wall_back_on_the_surface(b, cells, qf, qi, steps)


def _wall_back_on_the_surface(b, cells, qf, qi, steps) -> bool:
    """Project b's wall nodes (at their interpolation points) onto the surface and move them
    there in `steps` steps, each spread into the blocks, the inner nodes near large
    moves optimised with the wall held between two steps. False when a node could not be
    projected."""
    con = boundary_constraints(len(b.points), qf, qi, b.points)
    ids = np.flatnonzero(np.isin(con.kind, (WALL, RIM)))
    Y = to_interpolation_nodes(b.points, cells, b.p, b.lobatto)
    h = MOVE_BOX * node_sizes(b.points, cells, b.p)
    Y, ok = put_on_surface(Y, ids, con.kind[ids], con.normal[ids], h[ids], b.surface, b.tol)
    if not ok.all():
        return False
    target = from_interpolation_nodes(Y, cells, b.p, b.lobatto, ids)
    total = target - b.points[ids]
    big = np.zeros(len(b.points), bool)
    big[ids] = np.linalg.norm(total, axis=1) > RELAX_ABOVE * h[ids] / MOVE_BOX * b.p
    seeds = np.flatnonzero(big[cells].any(1))
    steps = steps if seeds.size else 1
    if steps > 1:
        relax = np.flatnonzero(patch_of(cells, len(b.points), seeds, 1))
        held = con.kind.copy()
        held[ids] = FIXED
        held = NodeConstraints(kind=held, normal=con.normal)
    for step in range(steps):
        D = np.zeros_like(b.points)
        D[ids] = total / steps
        b.points += spread_into_blocks(b, D)
        if step < steps - 1:
            b.points[:] = optimise_nodes(b.points, cells, b.p, held, b.surface, relax, b.tol, lobatto=b.lobatto)[0]
    b.points[ids] = target            # exactly (the steps' sum may differ by rounding)
    return True
