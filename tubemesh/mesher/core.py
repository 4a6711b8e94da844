"""mesh_blocks: BlockStructure + ImplicitSurface -> conforming graded Lagrange HexMesh.

Stages (paper Sec. 3.2-3.4), all vectorised over edges / faces / blocks:

1. counts    element counts per class of parallel block edges, graded edge parameters (Sec. 3.2)
2. numbering global node ids, topological (no coordinate merging), see numbering.py
3. geometry  geometry-order G wall edges and wall faces (Sec. 3.3). An edge is refined by
             bisection (each midpoint projected onto the surface), then its G + 1 nodes are
             placed at equal arc length and projected. Projections of edge points stay in a
             plane: the cap plane for cap-boundary edges, the planar section through the chord
             and the mean end normal for gently turning edges, the plane normal to the local
             tangent otherwise (with a free projection as fallback, and for cap points a ray
             from the cap centre). Wall faces: start guess from the quad transfinite map (eq. 12)
             of their 4 curved edges, then projected.
4. edges     mesh nodes on block edges: G-curves evaluated at the graded parameters and
             projected (wall edges); parabolas bending towards the wall edge they face
             (core_turn) or straight lines (others)
5. faces     mesh nodes inside block faces: G-patches evaluated + projected (wall faces) or the
             quad transfinite map of the face's 4 node rows (eq. 12), once per unique face
6. volume    block interiors from the hex transfinite map of the 6 face grids (eq. 13)
7. cells     element connectivity, cell data, tagged boundary quads.
8. optimise  where curved elements are not certified valid (tubemesh.validity: Bernstein bounds
             of det J) or their scaled Jacobian is below optimise_below, the nodes of a patch
             around them move (optimise.py): interior nodes freely, wall nodes on the surface,
             cap nodes in their plane; the patch grows and the samples get denser while any
             element stays not valid (PATCH_LAYERS, ROUND_SAMPLES; those elements then get a
             barrier on their Bernstein coefficients), and ValidityError names the block if one
             still is. The outcome at a hard port depends on the start, so starts are tried in
             turn: with several elements per block the coarse starts (coarse.py: the same
             blocks with half the elements, down to one, optimised, the fine nodes placed on
             them, the wall put back on the surface: from order-2 coarse elements first when
             p > 2, then from order-p ones in one step or in two; a coarse start certified
             below RETRY_BELOW tries the next and keeps the best; with one element per block
             and p > 2 the order-2 mesh of the same blocks), then the fill
             with bent interior edges, then with straight ones (core_turn 0).
             Once all are valid, up to QUALITY_ROUNDS rounds raise the worst scaled
             Jacobian, each kept only if the minimum rises (rounds.py). The typical case is a thin branch
             whose first blocks after a junction port span the crease where it meets the trunk: the curved wall edge dips
             below the straight one, beyond the opposite block face.
             Optional instead (fallback="always", or "if-needed" when the optimisation
             fails; by default, "never", that is a ValidityError naming the block): the failing
             block's most strongly bending wall edges (and its wall faces) keep only a share of
             their curvature, straight + share
             (curved - straight), lowered in steps of 0.1 and refilled by the same transfinite
             maps until every element is valid; those wall nodes leave the surface (report:
             max_wall_offset, moved_wall_nodes).

Modules: build.py (MeshBuild: steps 1-3 and 7), fill.py (steps 4-6), projection.py (the
projections of steps 3-5), rounds.py + optimise.py + coarse.py (step 8), softening.py (the fallback),
errors.py; this module runs them (mesh_blocks).
"""
from __future__ import annotations

import time

import numpy as np

from ..hexmesh import HexMesh
from ..options import (
    CORE_TURN,
    FALLBACK_MODES,
    OPTIMISE_BELOW,
    QUALITY_FLOOR,
    WALL_NODES,
    MeshOptions,
    automatic_elements,
)
from ..quality import sampled_extremes
from ..surface import project_in_plane
from .build import MeshBuild
from .coarse import STEPPED, coarse_elements, coarse_level, start_from_coarse
from .errors import MeshingError, ValidityError, block_name
from .fill import fill, place_nodes
from .numbering import parse_elements
from .projection import REL_TOL, project_along_rays
from .rounds import element_checks, needs_optimising, optimise_rounds
from .softening import soften

__all__ = ["mesh_blocks", "MeshingError", "ValidityError", "REL_TOL", "project_along_rays", "project_in_plane"]


def mesh_blocks(blocks, surface, order: int = MeshOptions.order, elements=MeshOptions.elements,
                grading: float = MeshOptions.grading, grading_kind: str = MeshOptions.grading_kind,
                geometry_order: int | None = None,
                progress=None, timings: dict | None = None, fallback: bool | str = FALLBACK_MODES[0],
                quality_floor: float = QUALITY_FLOOR, report: dict | None = None,
                wall_nodes: str = WALL_NODES[0], optimise: bool = True,
                optimise_below: float = OPTIMISE_BELOW, core_turn: float = CORE_TURN, guide=None) -> HexMesh:
    """Build the conforming order-p hex mesh of a block structure on an implicit surface.

    blocks: BlockStructure (wall vertices on the surface, faces tagged 0 wall / 1 inlet / 1+k).
    surface: ImplicitSurface (value_and_gradient, iso, project_to_surface).
    order: element order p, 1..10.
    elements: int n, or (radial, circumferential, axial) elements per block edge class; None:
        automatic (options.AUTOMATIC_ELEMENTS: 1, and two around the circumference when the wall
        is another surface than the blocks', guide given: the patient's lumen).
    grading: m in (-1, 1) on edges with exactly one wall vertex; positive m thins the layers at
        the wall (grading.py documents the convention). grading_kind: "quadratic" | "cubic".
    geometry_order: order G of the surface representation (default max(order, 4)).
    progress: optional callable(stage: str, fraction: float) called after each stage.
    timings: optional dict, filled with seconds per stage.
    optimise: (default) where curved elements are not certified valid (Bernstein bounds of det J)
        or their scaled Jacobian is below optimise_below, the nodes of a patch around them move
        (tubemesh.mesher.optimise: interior nodes freely, wall nodes on the surface, cap nodes in
        their plane) until every element is certified valid, from the coarse start first when a
        block has several elements (module docstring, step 8); MeshingError naming the block if
        that fails. The whole wall stays on the surface.
    optimise_below: scaled Jacobian below which an element seeds an optimisation patch
        (OPTIMISE_BELOW).
    core_turn: degrees (0..30, CORE_TURN): interior block edges facing a curved wall edge bend
        towards it (MeshBuild.interior_curves); 0: straight, as in the paper.
    guide: None, or the ImplicitSurface the blocks were built on when `surface` is another (the
        patient's lumen): the wall vertices and edges are placed on the guide, then moved onto
        `surface` from there (MeshBuild.wall_geometry).
    fallback: "never" (default, False), "if-needed" or "always" (True). The softening fallback:
        where curved elements are not certified valid or their scaled Jacobian is below
        quality_floor, the block keeps only a share (FALLBACK_SHARES) of its wall's curvature,
        the largest that works, so its wall nodes leave the surface there. "always": instead of
        optimising; "if-needed": only when the optimisation cannot certify every element (the
        whole mesh is then built the softening way; report["optimisation_failed"] says why);
        "never": ValidityError naming the block instead, so a mesh has its whole wall on the
        surface. optimise=False (with "if-needed" or "never"): the plain
        curved mesh (may be invalid at junctions).
    quality_floor: scaled Jacobian below which a block's curvature is reduced (default
        QUALITY_FLOOR = 0.05; 0: validity only;
        a block whose straight version is below the floor is softened only down to that value).
    wall_nodes: "gauss-lobatto" (default): each element's wall edges and faces interpolate the
        surface at their Gauss-Lobatto points (the nodes, equispaced in the element, lie within
        the geometric error of it); "equispaced": the nodes themselves are projected. Same mesh
        for order <= 2. See WALL_NODES.
    report: optional dict, filled with elements_per_block (the (radial, circumferential, axial)
        counts used), optimise_rounds, optimised_elements (in the patches),
        optimise_moved_nodes, optimise_max_move (length), optimise_iterations, optimise_start (the start
        that certified every element: "coarse-quadratic", "coarse", "coarse-stepped", "quadratic" (n = 1, p > 2: from
        the optimised order-2 mesh), "bent" or "straight"), optimise_restarts (the
        starts tried before it), optimise_coarse (the coarse level's rounds, elements in its
        patches, moved nodes and iterations, when a coarse start won) and worst_element
        (element, scaled_jacobian, block, skeleton_point) when optimising, optimisation_failed
        (the reason) when "if-needed" took over; fallback_blocks (count; fallback_block_ids: their ids),
        fallback_rounds, straight_edges (wall edges left straight because a node could not be
        placed on the surface; only with fallback, otherwise that raises), min_wall_share and
        moved_wall_nodes (wall nodes the fallback moved, of wall_nodes), max_wall_offset and
        mean_wall_offset (their distance from their projection onto the surface, an upper bound
        of their distance from it: the fidelity traded for validity, length units).
    Returns HexMesh (cells (nc, (p+1)^3) tubemesh order, cell_data BlockId / BranchId /
    WallCurvatureShare (float32: 1 where the wall follows the surface, else the share of its
    curvature the fallback kept in the element's block), boundary_faces (nq, (p+1)^2) outward, boundary_ids, boundary_names).
    Raises MeshingError naming the block where a surface node cannot be placed, ValidityError
    (a MeshingError) naming the block of an element the optimisation could not make valid.
    """
    p = int(order)
    if not 1 <= p <= 10:
        raise ValueError(f"order {order} is outside 1..10")
    mode = {True: "always", False: "never"}.get(fallback, fallback)
    if mode not in FALLBACK_MODES:
        raise ValueError(f"fallback {fallback!r} is not one of {FALLBACK_MODES} (or True / False)")
    if not optimise and mode == "if-needed":
        mode = "never"                                   # nothing can fail: the plain curved mesh
    if wall_nodes not in WALL_NODES:
        raise ValueError(f"wall_nodes {wall_nodes!r} is not one of {WALL_NODES}")
    G = max(p, 4) if geometry_order is None else int(geometry_order)
    if G < 1:
        raise ValueError(f"geometry order {geometry_order} must be >= 1")
    lobatto = wall_nodes == "gauss-lobatto" and p >= 3
    elements = automatic_elements(elements, on_lumen=guide is not None)
    b = place_nodes(MeshBuild(blocks, surface, p, elements, grading, grading_kind, G, lobatto=lobatto,
                              soft_ok=mode != "never", progress=progress, timings=timings, guide=guide),
                    float(core_turn))
    full_curvature = b.points.copy()
    cells, block_id, qf, qi = b.cells_and_boundary()
    starts, restart, coarse_info = [], None, None
    memo = {}

    def fill_checks():
        """element_checks of the fill (full_curvature), computed once."""
        if "fill" not in memo:
            memo["fill"] = element_checks(full_curvature, cells, p)
        return memo["fill"]

    def fill_needs_optimising():
        """needs_optimising of the fill, computed once: from its samples alone when one is below
        optimise_below (the certified minimum is at most theirs; a fifth of the certificate's
        time, which a coarse start then never needs), else from fill_checks()."""
        if "needs" not in memo:
            memo["needs"] = bool((sampled_extremes(full_curvature, cells, p)[2] < optimise_below).any()) \
                or needs_optimising(fill_checks(), optimise_below)
        return memo["needs"]
    if optimise and mode != "always":
        coarse_starts, coarse_info = _coarse_starts(b, cells, qf, qi, optimise_below, float(core_turn),
                                                    fill_needs_optimising)
        starts += coarse_starts

        def first_fill():
            b.points[:] = full_curvature
            return memo.get("fill", True)
        starts.append(("bent" if core_turn > 0 else "straight", first_fill))
        if core_turn > 0:
            restart = _straight_restart(b)
            starts.append(("straight", restart))
    info, soft = _valid_wall(b, mode, optimise, optimise_below, cells, block_id, qf, qi, full_curvature, starts)
    if str(info.get("optimise_start", "")).startswith("coarse"):
        c = coarse_info(info["optimise_start"])
        info["optimise_coarse"] = {k.removeprefix("optimise_"): c[k] for k in
                                   ("optimise_rounds", "optimised_elements", "optimise_moved_nodes",
                                    "optimise_iterations")}
    if soft and restart is not None:
        restart(False)            # the first fill's interior edges, for the fallback's refills
    info.update({"fallback_blocks": 0, "fallback_rounds": 0, "straight_edges": 0, "min_wall_share": 1.0,
                 "max_wall_offset": 0.0, "mean_wall_offset": 0.0, "moved_wall_nodes": 0, "wall_nodes": 0})
    # per block, the smallest share of wall curvature the fallback left on its edges and faces
    # (1: the wall follows the surface; straight wall edges count as 0), for users to see where
    share = np.ones(b.nb)
    if soft and b.nb:
        share = soften(b, cells, block_id, qf[qi == 0], quality_floor, full_curvature, info)
    if report is not None:
        report.update(info, elements_per_block=list(parse_elements(elements)))
    order_q = np.argsort(qi, kind="stable")
    branch = np.asarray(blocks.block_branch)
    mesh = HexMesh(points=b.points, cells=cells, order=p,
                   cell_data={"BlockId": block_id.astype(np.int32),
                              "BranchId": branch[block_id].astype(np.int32),
                              "WallCurvatureShare": share[block_id].astype(np.float32)},
                   boundary_faces=qf[order_q], boundary_ids=qi[order_q],
                   boundary_names=tuple(blocks.boundary_names))
    b.done("cells")
    return mesh


def _coarse_starts(b, cells, qf, qi, optimise_below, core_turn, fill_needs_optimising):
    """The coarse starts (coarse.py) of a mesh with several elements per block: [(name,
    callable)] in the order they are tried, each placing b's nodes on the same blocks optimised
    with half the elements (coarse_level: computed once per element order, by the first start
    that needs it) and putting the wall back on the surface: "coarse-quadratic" from order-2
    coarse elements when b's order is higher (COARSE_QUADRATIC), then "coarse" and
    "coarse-stepped" from coarse elements of b's order, the wall put back in one step and in
    coarse.STEPPED steps; with one element per block (p > 2) only "quadratic", from the order-2
    mesh of the same blocks (SynthAorta 9 / 16 at n = 1, p = 3: min SJ 0.255 / 0.301 from the
    fill, 0.518 / 0.521 from it). Each returns False when it is no start (an optimisation or the wall's
    projection failed, or the fill needs no optimisation at all: fill_needs_optimising() says). Also a
    callable(start name) -> the report entries of that start's coarse level."""
    levels = {}
    coarser = coarse_elements(b.elements)

    def level(order):
        if order not in levels:
            levels[order] = {"grids": None}
            if fill_needs_optimising():
                t = time.perf_counter()
                done = coarse_level(b, coarser or b.elements, optimise_below, core_turn, order)
                if done is not None:
                    levels[order]["grids"], levels[order]["info"] = done
                b.T["coarse"] = b.T.get("coarse", 0.0) + time.perf_counter() - t
        return levels[order]

    def start(order, steps):
        grids = level(order)["grids"]
        return grids is not None and start_from_coarse(b, cells, qf, qi, grids, steps)
    if coarser is None:                 # one element per block: the order-2 mesh only, if any
        plan = [("quadratic", 2, 1)] if COARSE_QUADRATIC and b.p > 2 else []
    else:
        plan = ([("coarse-quadratic", 2, 1)] if COARSE_QUADRATIC and b.p > 2 else []) + \
            [("coarse", b.p, 1), ("coarse-stepped", b.p, STEPPED)]
    starts = [(name, (lambda o=order, k=steps: start(o, k))) for name, order, steps in plan]
    order_of = {name: order for name, order, _ in plan}
    return starts, (lambda name: levels[order_of[name]]["info"])


#: with order p > 2 and several elements per block, the first coarse start is the mesh of
#: order-2 elements with half as many per block edge (its optimisation costs ~1/3 of the
#: order-p one's): SynthAorta 3 / 14 / 35 at n = 2, p = 3 certified at min SJ 0.516 / 0.364 /
#: 0.417 in 3 / 15 / 26 s from it, against 0.552 / 0.237 / 0.073 in 9 / 155 / 51 s from the
#: order-3 coarse level; where it stays below RETRY_BELOW (7, 16, 42) the order-p starts follow
COARSE_QUADRATIC = True


def _straight_restart(b):
    """The start from straight interior edges (the paper's mesh, whose softened cases the bent
    one's then never add to): a callable(on). on: refill the mesh from its first vertices with
    straight interior edges; off: bend them again as the first fill did (for the softening
    fallback's refills, which start from the first fill's nodes)."""
    vertices = b.points[:b.nv].copy()
    bent = (b.interior_facing, b.interior_bend, b.interior_cap)

    def restart(on: bool = True):
        if on:
            b.interior_curves(0.0)
            b.points[:b.nv] = vertices
            fill(b, b.a_edge0, np.ones(b.nF), False)
            return True
        b.interior_facing, b.interior_bend, b.interior_cap = bent
    return restart


#: a mesh certified from a coarse start whose min scaled Jacobian stays below this tries the
#: next coarse start too and keeps the better (the outcome at a hard port depends on the start)
RETRY_BELOW = 0.3


def _valid_wall(b, mode, optimise, optimise_below, cells, block_id, qf, qi, full_curvature, starts):
    """The node optimisation (unless mode is "always"), and whether the softening fallback
    follows: returns (report entries, soften?). starts: (name, prepare) in order, prepare() puts
    b.points at that start and returns True, or the start's element_checks when already known
    (False: no start there): the coarse starts (coarse.py: the wall put
    back in one step, then in steps) for several elements per block, the fill with bent interior
    edges (core_turn), straight ones (the core_turn 0 mesh). The outcome at a hard port depends
    on the start, so each is tried until one certifies every element; a coarse start certified
    below RETRY_BELOW tries the next coarse one and keeps the best (report: optimise_start,
    optimise_restarts = the starts tried before it).
    "if-needed": when all fail, the whole mesh goes the softening way from the full-curvature
    nodes (a mesh, not a refusal; the report and the CLI say so); "never": the ValidityError of
    the last start propagates."""
    if mode == "always" or not optimise or not b.nb:
        return {}, mode == "always"
    # wall edges left straight (only possible when the fallback may follow) keep the wall off
    # the surface whatever the optimisation does: the softening way from the start
    straight = np.flatnonzero(b.a_edge0 < 1)
    failed = None
    if straight.size:
        failed = (f"{straight.size} wall edge(s) could not be placed on the surface; the first in "
                  f"{block_name(b.bs, int(b.edge_owner[straight[0]]))}")
        starts = []
    tried, best = 0, None
    for name, prepare in starts:
        if best is not None and not name.startswith("coarse") and best[2]["optimise_start"].startswith("coarse"):
            break                      # a certified coarser level's start: the fill's starts are no better
        got = prepare()
        if got is False:
            continue
        try:
            info = optimise_rounds(b.points, cells, b.p, qf, qi, b.surface, b.tol, b.lobatto, optimise_below,
                                   b.bs, block_id, b.progress, got if isinstance(got, tuple) else None)
        except ValidityError as exc:
            tried += 1
            if mode == "never" and name == starts[-1][0]:
                raise
            failed = str(exc)
            continue
        info.update(optimise_start=name, optimise_restarts=tried)
        tried += 1
        worst = info.get("worst_element", {}).get("scaled_jacobian", 1.0)
        if best is None or worst > best[0]:
            best = (worst, b.points.copy(), info)
        if worst >= RETRY_BELOW:
            break
    if best is not None:
        b.points[:] = best[1]
        return best[2], False
    b.points[:] = full_curvature
    return {"optimisation_failed": failed}, True
