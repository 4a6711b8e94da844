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
             projected (wall edges) or straight lines (others)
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
             still is. Once all are valid, up to QUALITY_ROUNDS rounds raise the worst scaled
             Jacobian, each kept only if the minimum rises. The typical case is a thin branch
             whose first blocks after a junction port span the crease where it meets the trunk: the curved wall edge dips
             below the straight one, beyond the opposite block face.
             Optional instead (fallback="always"; "if-needed", the default, when the optimisation fails): the failing block's most strongly bending wall
             edges (and its wall faces) keep only a share of their curvature, straight + share
             (curved - straight), lowered in steps of 0.1 and refilled by the same transfinite
             maps until every element is valid; those wall nodes leave the surface (report:
             max_wall_offset, moved_wall_nodes).
"""
from __future__ import annotations

import time

import numpy as np

from ..hexmesh import HexMesh, MeshError
from ..hexref import EDGES
from ..lagrange import equispaced_nodes, gauss_lobatto_nodes, lagrange_basis
from ..options import FALLBACK_MODES, OPTIMISE_BELOW, QUALITY_FLOOR, WALL_NODES, MeshOptions
from ..surface import ProjectionError, project_in_plane, ray_to_surface
from .grading import check_grading, edge_parameters
from .numbering import (
    AXIS_EDGES,
    EdgeLookup,
    edge_counts,
    edge_grid_ids,
    element_template,
    face_grid_ids,
    face_template,
    number_nodes,
)
from .transfinite import eval_curve, eval_patch, quad_tfi, tfi_fill

#: Relative surface tolerance: |f - iso| <= REL_TOL * L * median|grad f| (L = bounding-box
#: diagonal of the block vertices), i.e. a distance of about REL_TOL * L.
REL_TOL = 1e-12
MAX_ITER = 40
#: in-plane projection steps allowed to the few points that did not converge in MAX_ITER
SLOW_MAX_ITER = 400
#: cos of the largest turn of the surface normal along a wall edge for which the edge is a
#: planar section (chord x mean normal); beyond it the projection is normal to the local tangent.
GENTLE_TURN = 0.35
#: shares of the wall curvature tried, in turn, by the validity fallback of a block
FALLBACK_SHARES = (1.0, 0.9, 0.8, 0.7, 0.6, 0.5, 0.4, 0.3, 0.2, 0.1, 0.0)
MAX_FALLBACK_ROUNDS = 4 * len(FALLBACK_SHARES)
#: QUALITY_FLOOR, WALL_NODES, FALLBACK_MODES and OPTIMISE_BELOW, mesh_blocks' user-option
#: defaults and choices, are defined with the other options in tubemesh.options (imported above)
#: per optimisation round (while any element is still not certified valid): node-neighbour layers
#: of the patches and sample points per axis of the objective as p + this (a fold that hides
#: between the samples of one round, e.g. on a wall edge between two nodes, is seen by a later one)
PATCH_LAYERS = (1, 2, 2, 3)
ROUND_SAMPLES = (1, 2, 2, 2)
#: once every element is certified valid, up to QUALITY_ROUNDS rounds only raise the worst
#: scaled Jacobian (below OPTIMISE_BELOW): one layer around those elements and p + 1 samples per
#: axis (SynthAorta 11, n = 2, p = 3: min SJ 0.083 -> 0.420 in 4 s; with 2 layers and p + 2
#: samples 0.206 in 23 s, the patch objective trading its worst element for the many others);
#: a round must raise the minimum by QUALITY_GAIN to be kept and to go on
QUALITY_LAYERS = 1
QUALITY_ROUNDS = 3
QUALITY_GAIN = 0.005


def _element_checks(points, cells, p):
    """(certified valid (nc,) bool, min scaled Jacobian (nc,)) per element, as tubemesh.quality
    defines them: validity by the Bernstein certificate of det J (uncertain counts as not valid).
    Sub-cubes are split only to settle the sign (rtol = inf): the floor test needs no tight
    minimum, and the final quality check refines anyway. Beyond the certified orders
    (tubemesh.validity.MAX_CERTIFIED_ORDER) every element is uncertain, so the fallback goes by
    the sign of det J at the samples there (Gauss points, nodes, the (3p)^3 grid): not a proof."""
    from ..quality import VALID, jacobian_metrics
    from ..validity import MAX_CERTIFIED_ORDER
    m = jacobian_metrics(points, cells, p, rtol=np.inf)
    ok = m["validity"] == VALID if p <= MAX_CERTIFIED_ORDER else m["min_det_j"] > 0
    return ok, m["scaled_jacobian"]


class MeshingError(MeshError):
    """The mesher failed; the message names the block (and its skeleton point)."""


class ValidityError(MeshingError):
    """The node optimisation could not make every element certified valid (names the block)."""


def _block_name(bs, b) -> str:
    sp = int(bs.block_point[b]) if bs.block_point is not None else -1
    return f"block {int(b)} (skeleton point {sp})"


def project_along_rays(surface, origins, points, tol):
    """Move each point along the ray from its origin through it to the first crossing of f = iso
    (t in (0, 3]; tubemesh.surface.ray_to_surface). Returns (x, converged, residual)."""
    o = np.asarray(origins, float).reshape(-1, 3)
    x, hit = ray_to_surface(surface, o, np.asarray(points, float).reshape(-1, 3) - o, 3.0)
    res = np.abs(surface.value(x) - surface.iso)
    return x, hit & (res <= tol), res


class _Projector:
    """Projects batches of points; unconstrained via surface.project_to_surface, cap points in
    their plane; failures raise MeshingError naming a block."""

    def __init__(self, surface, bs, tol):
        self.surface, self.bs, self.tol = surface, bs, tol
        self.points = 0
        self.fallbacks = 0

    def __call__(self, X, normals, owner_block, what, max_step=None, free_ok=None, centre=None, soft=None):
        """X: (n, 3); normals: (n, 3), zero rows = unconstrained; owner_block: (n,) block ids;
        max_step: None, scalar or (n,) step clamp of the constrained points; free_ok: None or
        (n,) bool, constrained points that may fall back to the unconstrained projection;
        centre: None or (n, 3), finite rows: constrained points that may fall back to the ray
        from that centre (cap points: the ray stays in the cap plane); soft: None or (n,) bool
        output: constrained points that fail are marked there (and kept at their best position)
        instead of raising."""
        X = np.asarray(X, float).reshape(-1, 3)
        out = X.copy()
        if len(X) == 0:
            return out
        self.points += len(X)
        con = np.einsum("ij,ij->i", normals, normals) > 0
        free = np.flatnonzero(~con)
        if free.size:
            try:
                # the surface's own step safeguard (e.g. ConvolutionSurface: half the local radius)
                pr = self.surface.project_to_surface(X[free], tol=self.tol, max_iter=MAX_ITER, strict=True)
            except ProjectionError as err:
                bad = free[np.asarray(err.indices, int)]
                self._fail(X, bad, owner_block, what, str(err))
            out[free] = pr.points
        cidx = np.flatnonzero(con)
        if cidx.size:
            ms = None if max_step is None else np.broadcast_to(np.asarray(max_step, float), (len(X),))[cidx]
            x, ok, res = project_in_plane(self.surface, X[cidx], normals[cidx], self.tol, max_step=ms)
            if not ok.all():
                # slow convergence where the plane runs along a saddle of the field (between two
                # branches that merge): more damped steps for those few points
                sub = np.flatnonzero(~ok)
                y, good, r = project_in_plane(self.surface, X[cidx[sub]], normals[cidx[sub]], self.tol,
                                              max_iter=SLOW_MAX_ITER, max_step=None if ms is None else ms[sub])
                x[sub[good]], ok[sub[good]], res[sub[good]] = y[good], True, r[good]
            if free_ok is not None and not ok.all():
                # the plane is nearly tangent to the surface there, or leads out of the field:
                # project those points without the plane (allowed only where free_ok)
                sub = np.flatnonzero(~ok & np.asarray(free_ok, bool)[cidx])
                if sub.size:
                    pr = self.surface.project_to_surface(X[cidx[sub]], tol=self.tol, max_iter=MAX_ITER,
                                                         strict=False)
                    g = sub[pr.converged]
                    x[g], ok[g], res[g] = pr.points[pr.converged], True, pr.residual[pr.converged]
                    self.fallbacks += int(g.size)
            if free_ok is not None and max_step is not None and not ok.all():
                # last resort of free points: bisect along the line of the surface gradient
                # through the start point (within +-2 step lengths)
                sub = np.flatnonzero(~ok & np.asarray(free_ok, bool)[cidx])
                if sub.size:
                    x0 = X[cidx[sub]]
                    _, g0 = self.surface.value_and_gradient(x0)
                    g0 /= np.maximum(np.linalg.norm(g0, axis=1, keepdims=True), 1e-300)
                    h = 2.0 * ms[sub][:, None]
                    y, good, r = project_along_rays(self.surface, x0 + h * g0, x0, self.tol)
                    g = sub[good]
                    x[g], ok[g], res[g] = y[good], True, r[good]
                    self.fallbacks += int(g.size)
            if centre is not None and not ok.all():
                cen = np.asarray(centre, float)[cidx]
                sub = np.flatnonzero(~ok & np.isfinite(cen).all(1))
                if sub.size:
                    y, good, r = project_along_rays(self.surface, cen[sub], X[cidx[sub]], self.tol)
                    g = sub[good]
                    x[g], ok[g], res[g] = y[good], True, r[good]
                    self.fallbacks += int(g.size)
            if soft is not None and not ok.all():
                soft[cidx[~ok]] = True
                ok[:] = True
            if not ok.all():
                bad = cidx[~ok]
                self._fail(X, bad, owner_block, what, f"|f - C| = {res[~ok][0]:.3g}, projected within a plane")
            out[cidx] = x
        if not np.isfinite(out).all():
            bad = np.flatnonzero(~np.isfinite(out).all(1))
            self._fail(X, bad, owner_block, what, "non-finite position")
        return out

    def _fail(self, X, bad, owner_block, what, detail):
        b = int(owner_block[bad[0]])
        raise MeshingError(
            f"{len(bad)} {what} node(s) did not reach the surface; first in {_block_name(self.bs, b)} "
            f"starting at {X[bad[0]].tolist()} ({detail}). Likely causes: the block is too coarse or "
            f"too far from the surface there, or (cap points, projected within the cap plane) the "
            f"surface does not cross the cap plane near that point, e.g. where the surfaces of two "
            f"branches merge.")


def _first_index(ids, n):
    """(n,) position of the first occurrence of each value 0..n-1 in ids (flat), -1 if absent."""
    out = np.full(n, -1, dtype=np.int64)
    pos = np.arange(ids.size)[::-1]
    out[ids.ravel()[::-1]] = pos
    return out


def _match_rows(a, b):
    """For rows of b (m, k) int, index of the equal row in a (n, k) (rows unique), -1 if none."""
    allr = np.concatenate([a, b])
    _, inv = np.unique(allr, axis=0, return_inverse=True)
    inv = inv.reshape(-1)
    where = np.full(inv.max() + 1 if inv.size else 0, -1, dtype=np.int64)
    where[inv[:len(a)]] = np.arange(len(a))
    return where[inv[len(a):]]


def _arc_inverse(X, target):
    """Batched inverse of the normalised arc length of polylines.

    X: (nc, M, 3) polyline vertices; target: (k,) values in [0, 1]. Returns idx (nc, k) int in
    1..M-1 and w (nc, k) in [0, 1]: the point at arc fraction target lies on segment idx - 1 -> idx
    at fraction w.
    """
    nc, M = X.shape[:2]
    seg = np.linalg.norm(np.diff(X, axis=1), axis=2)
    cum = np.concatenate([np.zeros((nc, 1)), np.cumsum(seg, axis=1)], axis=1)
    cum /= np.maximum(cum[:, -1:], 1e-300)
    # rows shifted apart so one searchsorted serves all
    shift = 2.0 * np.arange(nc)[:, None]
    q = target[None] + shift
    idx = np.searchsorted((cum + shift).ravel(), q.ravel()).reshape(q.shape) - np.arange(nc)[:, None] * M
    idx = np.clip(idx, 1, M - 1)
    rows = np.arange(nc)[:, None]
    c0, c1 = cum[rows, idx - 1], cum[rows, idx]
    w = np.clip((target[None] - c0) / np.maximum(c1 - c0, 1e-300), 0.0, 1.0)
    return idx, w


def _local_plane(cap_plane, tangent):
    """(n, 3) constraint normals: the given plane (cap, or the planar section of a gently turning
    edge) where nonzero, else the unit tangent (zero if none)."""
    t = np.asarray(tangent, float)
    ln = np.linalg.norm(t, axis=1, keepdims=True)
    out = np.where(ln > 0, t / np.maximum(ln, 1e-300), 0.0)
    cap = np.einsum("ij,ij->i", cap_plane, cap_plane) > 0
    out[cap] = cap_plane[cap]
    return out


def _per_element(A: np.ndarray, mat: np.ndarray, axis: int) -> np.ndarray:
    """Apply mat (p+1, p+1) to each element's p + 1 values along `axis` of A (length n p + 1).

    Rows 0 and p of mat are unit vectors (interpolation matrices between node sets that share
    the end points), so the values shared by neighbouring elements stay single-valued.
    """
    q = mat.shape[0]
    B = np.moveaxis(A, axis, 0)
    n = (B.shape[0] - 1) // (q - 1)
    idx = np.arange(n)[:, None] * (q - 1) + np.arange(q)[None]     # (n, p+1)
    out = np.empty_like(B)
    out[idx] = np.einsum("jk,ek...->ej...", mat, B[idx])
    return np.moveaxis(out, 0, axis)


def _geometry_edges(P0, P1, G, project, plane, owner, step, levels, free_ok, centre, soft=None):
    """(nW, G+1, 3) geometry-order wall edges from end points P0, P1 (nW, 3) on the surface.

    The edge is refined by bisection `levels` times (each new midpoint projected from the
    midpoint of its already projected neighbours, so every start point is close to the surface
    even on a strongly curved tube), then G + 1 nodes are placed at equal arc length along the
    fine polyline and projected. Each projection is restricted to the plane normal to the local
    tangent (the segment being split), so points cannot slide along the curve or jump across a
    strongly turning edge; cap edges and gently turning edges use their fixed plane instead.
    plane: (nW, 3) fixed plane normals (zero rows: use the local tangent); owner: (nW,) blocks;
    step: (nW,) step clamp; free_ok: (nW,) bool, may fall back to unconstrained projection;
    centre: (nW, 3) cap centre (NaN: none) for the ray fallback; soft: None or (nW,) bool
    output, edges with a node that did not reach the surface (instead of raising).
    """
    nW = len(P0)
    X = np.stack([P0, P1], 1)
    for lev in range(levels):
        k = X.shape[1] - 1
        mid = 0.5 * (X[:, :-1] + X[:, 1:]).reshape(-1, 3)
        fl = None if soft is None else np.zeros(nW * k, bool)
        mid = project(mid, _local_plane(np.repeat(plane, k, 0), (X[:, 1:] - X[:, :-1]).reshape(-1, 3)),
                      np.repeat(owner, k), "geometry edge",
                      np.repeat(step / 2 ** lev, k), np.repeat(free_ok, k),
                      np.repeat(centre, k, 0), soft=fl).reshape(nW, k, 3)
        if soft is not None:
            soft |= fl.reshape(nW, k).any(1)
        Y = np.empty((nW, 2 * k + 1, 3))
        Y[:, 0::2] = X
        Y[:, 1::2] = mid
        X = Y
    idx, w = _arc_inverse(X, np.linspace(0.0, 1.0, G + 1))
    rows = np.arange(nW)[:, None]
    Ge = (1 - w)[..., None] * X[rows, idx - 1] + w[..., None] * X[rows, idx]
    Ge[:, 0], Ge[:, -1] = P0, P1
    if G > 1:
        rep = G - 1
        tan = (X[rows, idx] - X[rows, idx - 1])[:, 1:-1].reshape(-1, 3)
        fl = None if soft is None else np.zeros(nW * rep, bool)
        Ge[:, 1:-1] = project(Ge[:, 1:-1].reshape(-1, 3), _local_plane(np.repeat(plane, rep, 0), tan),
                              np.repeat(owner, rep),
                              "geometry edge", np.repeat(step / 2 ** levels, rep),
                              np.repeat(free_ok, rep), np.repeat(centre, rep, 0), soft=fl).reshape(nW, rep, 3)
        if soft is not None:
            soft |= fl.reshape(nW, rep).any(1)
    return Ge


def _optimise(points, cells, p, qf, qi, surface, tol, lobatto, below, bs, block_id, progress) -> dict:
    """Optimise the nodes around elements that are not certified valid or below `below` (in
    place in points): validity rounds growing the patch (PATCH_LAYERS) while any element stays
    not valid, then quality rounds (QUALITY_ROUNDS). Returns the report entries; raises
    ValidityError naming the block of an element that stays not valid."""
    from .optimise import boundary_constraints
    ok, sj = _element_checks(points, cells, p)
    seeds = ~ok | (sj < below)
    info = {"optimise_rounds": 0, "optimised_elements": 0, "optimise_moved_nodes": 0,
            "optimise_max_move": 0.0, "optimise_iterations": 0}
    if not seeds.any():
        return info
    run = _Rounds(points, cells, p, boundary_constraints(len(points), qf, qi, points), surface, tol, lobatto,
                  info, progress)
    dense = np.empty(0, np.int64)
    for rnd, layers in enumerate(PATCH_LAYERS):
        if ok.all():
            break
        start = points.copy()
        run.commit(start, *run(seeds, layers, ROUND_SAMPLES[rnd], dense, ok, sj))
        # elements still not valid get the coefficient barrier from now on (a fold between the
        # samples of one round cannot hide there again)
        dense = np.union1d(dense, np.flatnonzero(~ok))
        seeds = ~ok
    if not ok.all():
        e = int(np.flatnonzero(~ok)[np.argmin(sj[~ok])])
        raise ValidityError(
            f"{int((~ok).sum())} element(s) stay not certified valid after {len(PATCH_LAYERS)} optimisation "
            f"rounds; the worst (element {e}, scaled Jacobian {sj[e]:.3g}) is in "
            f"{_block_name(bs, block_id[e])}. Try more elements per block there, or the softening "
            f"fallback (its wall leaves the surface there).")
    # every element is valid: rounds that only raise the worst scaled Jacobian, each kept if the
    # mesh stays valid and its minimum rises by QUALITY_GAIN (the patch objective is a sum: it
    # may trade one element's quality for its neighbours'), else undone and the last
    for _ in range(QUALITY_ROUNDS):
        if not (sj < below).any():
            break
        start, before = points.copy(), (ok.copy(), sj.copy())
        done = run(sj < below, QUALITY_LAYERS, 1, dense, ok, sj)
        if not ok.all() or sj.min() < before[1].min() + QUALITY_GAIN:
            points[:] = start
            ok[:], sj[:] = before
            break
        run.commit(start, *done)
    run.finish()
    w = int(np.argmin(sj))
    info["worst_element"] = {"element": w, "scaled_jacobian": float(sj[w]), "block": int(block_id[w]),
                             "skeleton_point": int(bs.block_point[block_id[w]]) if bs.block_point is not None else -1}
    return info


class _Rounds:
    """Optimisation rounds over the mesh (points changed in place) and the report's totals of
    the rounds kept."""

    def __init__(self, points, cells, p, con, surface, tol, lobatto, info, progress):
        self.points, self.cells, self.p, self.con = points, cells, p, con
        self.surface, self.tol, self.lobatto, self.info, self.progress = surface, tol, lobatto, info, progress
        self.touched = np.zeros(len(cells), bool)
        self.moved = np.zeros(len(points), bool)

    def __call__(self, seeds, layers, extra_samples, dense, ok, sj):
        """Optimise the patch of `layers` node layers around the seed elements with p +
        extra_samples samples per axis (and the coefficient barrier in `dense`); ok, sj updated
        in place. Returns (patch, OptimisationReport) for commit()."""
        from .optimise import optimise_nodes, patch_of
        patch = np.flatnonzero(patch_of(self.cells, len(self.points), np.flatnonzero(seeds), layers))
        new, rep = optimise_nodes(self.points, self.cells, self.p, self.con, self.surface, patch, self.tol,
                                  lobatto=self.lobatto, samples=self.p + extra_samples, dense=dense)
        self.points[:] = new
        ok[patch], sj[patch] = _element_checks(self.points, self.cells[patch], self.p)
        if self.progress is not None:
            self.progress("optimise", min(1.0, (self.info["optimise_rounds"] + 1) / len(PATCH_LAYERS)))
        return patch, rep

    def commit(self, start, patch, rep):
        """Count a kept round in the report (its nodes moved from `start`)."""
        self.moved |= np.linalg.norm(self.points - start, axis=1) > 0
        self.touched[patch] = True
        self.info["optimise_max_move"] = max(self.info["optimise_max_move"], rep.max_move)
        self.info["optimise_iterations"] += rep.iterations
        self.info["optimise_rounds"] += 1

    def finish(self):
        self.info["optimised_elements"] = int(self.touched.sum())
        self.info["optimise_moved_nodes"] = int(self.moved.sum())


def mesh_blocks(blocks, surface, order: int = MeshOptions.order, elements=MeshOptions.elements,
                grading: float = MeshOptions.grading, grading_kind: str = MeshOptions.grading_kind,
                geometry_order: int | None = None,
                progress=None, timings: dict | None = None, fallback: bool | str = FALLBACK_MODES[0],
                quality_floor: float = QUALITY_FLOOR, report: dict | None = None,
                wall_nodes: str = WALL_NODES[0], optimise: bool = True,
                optimise_below: float = OPTIMISE_BELOW) -> HexMesh:
    """Build the conforming order-p hex mesh of a block structure on an implicit surface.

    blocks: BlockStructure (wall vertices on the surface, faces tagged 0 wall / 1 inlet / 1+k).
    surface: ImplicitSurface (value_and_gradient, iso, project_to_surface).
    order: element order p, 1..10.
    elements: int n, or (radial, circumferential, axial) elements per block edge class.
    grading: m in (-1, 1) on edges with exactly one wall vertex; positive m thins the layers at
        the wall (grading.py documents the convention). grading_kind: "quadratic" | "cubic".
    geometry_order: order G of the surface representation (default max(order, 4)).
    progress: optional callable(stage: str, fraction: float) called after each stage.
    timings: optional dict, filled with seconds per stage.
    optimise: (default) where curved elements are not certified valid (Bernstein bounds of det J)
        or their scaled Jacobian is below optimise_below, the nodes of a patch around them move
        (tubemesh.mesher.optimise: interior nodes freely, wall nodes on the surface, cap nodes in
        their plane) until every element is certified valid; MeshingError naming the block if
        that fails. The whole wall stays on the surface.
    optimise_below: scaled Jacobian below which an element seeds an optimisation patch
        (OPTIMISE_BELOW).
    fallback: "if-needed" (default), "always" (True) or "never" (False). The softening fallback:
        where curved elements are not certified valid or their scaled Jacobian is below
        quality_floor, the block keeps only a share (FALLBACK_SHARES) of its wall's curvature,
        the largest that works, so its wall nodes leave the surface there. "always": instead of
        optimising; "if-needed": only when the optimisation cannot certify every element (the
        whole mesh is then built the softening way; report["optimisation_failed"] says why);
        "never": ValidityError instead. optimise=False (with "if-needed" or "never"): the plain
        curved mesh (may be invalid at junctions).
    quality_floor: scaled Jacobian below which a block's curvature is reduced (default
        QUALITY_FLOOR = 0.05; 0: validity only;
        a block whose straight version is below the floor is softened only down to that value).
    wall_nodes: "gauss-lobatto" (default): each element's wall edges and faces interpolate the
        surface at their Gauss-Lobatto points (the nodes, equispaced in the element, lie within
        the geometric error of it); "equispaced": the nodes themselves are projected. Same mesh
        for order <= 2. See WALL_NODES.
    report: optional dict, filled with optimise_rounds, optimised_elements (in the patches),
        optimise_moved_nodes, optimise_max_move (length), optimise_iterations and worst_element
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
    fallback = mode != "never"                           # softened edges / curvature kept for it
    if wall_nodes not in WALL_NODES:
        raise ValueError(f"wall_nodes {wall_nodes!r} is not one of {WALL_NODES}")
    lobatto = wall_nodes == "gauss-lobatto" and p >= 3
    if lobatto:
        # to_lob: nodal values -> values at the Gauss-Lobatto points; from_lob: back
        to_lob = lagrange_basis(equispaced_nodes(p), gauss_lobatto_nodes(p))
        from_lob = lagrange_basis(gauss_lobatto_nodes(p), equispaced_nodes(p))
    G = max(p, 4) if geometry_order is None else int(geometry_order)
    if G < 1:
        raise ValueError(f"geometry order {geometry_order} must be >= 1")
    m, kind = check_grading(grading, grading_kind)
    bs = blocks
    T = {} if timings is None else timings
    stages = ["counts", "numbering", "geometry", "edges", "faces", "volume", "cells"]
    clock = [time.perf_counter()]

    def done(name):
        t = time.perf_counter()
        T[name] = T.get(name, 0.0) + t - clock[0]
        clock[0] = t
        if progress is not None:
            progress(name, (stages.index(name) + 1) / len(stages))

    # ------------------------------------------------------------ 1. counts + parameters
    edges, block_edge = bs.edge_topology
    faces, block_face, owners = bs.face_topology
    nv, nb, nE, nF = bs.n_vertices, bs.n_blocks, len(edges), len(faces)
    V = np.asarray(bs.vertices, float)
    wall_v = bs.wall_vertex
    edge_n = edge_counts(edges, block_edge, wall_v, elements, bs.info.get("block_axis_kind"))
    edge_N = edge_n * p + 1
    Nmax = int(edge_N.max())
    S = np.full((nE, Nmax), np.nan)                        # canonical-direction node parameters
    nw = wall_v[edges]
    graded = (nw.sum(1) == 1) & (m != 0.0)
    to_end = graded & nw[:, 1]                             # wall vertex is the canonical end
    for n_e in np.unique(edge_n):
        base = edge_parameters(int(n_e), p, 0.0, kind)
        sel = edge_n == n_e
        S[sel, :len(base)] = base
        gb = edge_parameters(int(n_e), p, m, kind)
        S[sel & graded & ~to_end, :len(gb)] = gb
        S[sel & to_end, :len(gb)] = 1.0 - gb[::-1]
    done("counts")

    # ------------------------------------------------------------ 2. numbering
    num = number_nodes(bs, edge_n, p)
    lookup = EdgeLookup(edges, nv)
    edge_owner = _first_index(block_edge, nE) // 12
    face_owner = owners[:, 0]
    done("numbering")

    # ------------------------------------------------------------ 3. high-order geometry
    bf = np.asarray(bs.boundary_faces)
    bid = np.asarray(bs.boundary_ids)
    face_key = np.sort(faces, axis=1)
    bface = _match_rows(face_key, np.sort(bf, axis=1))      # unique face of each boundary face
    if (bface < 0).any():
        raise MeshingError(f"boundary face {bf[bface < 0][0].tolist()} is not a block face")
    face_tag = np.full(nF, -1, dtype=np.int64)
    face_tag[bface] = bid
    wall_faces = np.flatnonzero(face_tag == 0)
    cap_faces = np.flatnonzero(face_tag > 0)

    def face_sides(c):
        return [(c[:, 0], c[:, 1]), (c[:, 1], c[:, 2]), (c[:, 2], c[:, 3]), (c[:, 3], c[:, 0])]

    is_wall_edge = np.zeros(nE, bool)
    for a, b in face_sides(faces[wall_faces]):
        is_wall_edge[lookup(a, b)] = True
    # plane normal of a cap face (from its diagonals), for its edges and vertices
    edge_plane = np.zeros((nE, 3))
    is_cap_edge = np.zeros(nE, bool)
    vert_plane = np.zeros((nv, 3))
    edge_centre = np.full((nE, 3), np.nan)
    vert_centre = np.full((nv, 3), np.nan)
    if cap_faces.size:
        c = faces[cap_faces]
        nrm = np.cross(V[c[:, 2]] - V[c[:, 0]], V[c[:, 3]] - V[c[:, 1]])
        nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
        for a, b in face_sides(c):
            edge_plane[lookup(a, b)] = nrm
            is_cap_edge[lookup(a, b)] = True
        vert_plane[c.ravel()] = np.repeat(nrm, 4, axis=0)
        # centre of each cap (mean of its vertices), for the ray fallback of cap points
        tags = face_tag[cap_faces]
        cen = np.zeros((tags.max() + 1, 3))
        cnt = np.zeros(tags.max() + 1)
        np.add.at(cen, np.repeat(tags, 4), V[c.ravel()])
        np.add.at(cnt, np.repeat(tags, 4), 1.0)
        cen /= np.maximum(cnt, 1.0)[:, None]
        for a, b in face_sides(c):
            edge_centre[lookup(a, b)] = cen[tags]
        vert_centre[c.ravel()] = np.repeat(cen[tags], 4, axis=0)
    edge_plane[~is_wall_edge] = 0.0
    vert_plane[~wall_v] = 0.0

    wall_edges = np.flatnonzero(is_wall_edge)
    L = float(np.linalg.norm(np.ptp(V, axis=0))) or 1.0
    if wall_v.any():
        _, gw = surface.value_and_gradient(V[wall_v])
        gscale = float(np.median(np.linalg.norm(gw, axis=1)))
    else:
        gscale = 1.0
    tol = REL_TOL * L * (gscale if gscale > 0 else 1.0)
    elen = np.linalg.norm(V[edges[:, 1]] - V[edges[:, 0]], axis=1)
    project = _Projector(surface, bs, tol)
    if wall_edges.size:
        # wall edges that are not on a cap and turn gently (end normals within ~70 degrees):
        # project within the fixed plane through the chord and the mean end normal, so all
        # nodes lie on one smooth planar section of the surface (on a cylinder or torus the
        # cross-section / the plane of the arc). Strongly turning edges (junction saddles) keep a
        # zero plane here and are projected normal to their local tangent instead.
        _, gv = surface.value_and_gradient(V[edges[wall_edges].ravel()])
        gv = gv / np.maximum(np.linalg.norm(gv, axis=1, keepdims=True), 1e-300)
        nm = gv[0::2] + gv[1::2]
        chord = V[edges[wall_edges, 1]] - V[edges[wall_edges, 0]]
        pn = np.cross(chord, nm)
        ln = np.linalg.norm(pn, axis=1)
        ok = (ln > 1e-6 * np.linalg.norm(chord, axis=1) * np.maximum(np.linalg.norm(nm, axis=1), 1e-300)) \
            & (np.einsum("ij,ij->i", gv[0::2], gv[1::2]) > GENTLE_TURN)
        pn[ok] /= ln[ok, None]
        pn[~ok] = 0.0
        free = ~is_cap_edge[wall_edges]
        edge_plane[wall_edges[free]] = pn[free]
    edge_free_ok = np.zeros(nE, bool)                      # not a cap edge: may drop its plane
    edge_free_ok[wall_edges] = ~is_cap_edge[wall_edges]
    edge_step = 0.25 * elen

    points = np.empty((num.n_nodes, 3))
    points[:nv] = V
    wv = np.flatnonzero(wall_v)
    vert_owner = _first_index(bs.blocks, nv) // 8
    points[wv] = project(V[wv], vert_plane[wv], vert_owner[wv], "wall vertex", centre=vert_centre[wv])

    # geometry-order wall edges (canonical direction), inner nodes projected
    tG = np.linspace(0.0, 1.0, G + 1)
    levels = int(np.ceil(np.log2(4 * G)))
    # with the fallback, a wall edge whose nodes cannot all be placed stays straight (share 0)
    soft_edge = np.zeros(len(wall_edges), bool) if fallback else None
    Ge = _geometry_edges(points[edges[wall_edges, 0]], points[edges[wall_edges, 1]], G, project,
                         edge_plane[wall_edges], edge_owner[wall_edges], edge_step[wall_edges], levels,
                         edge_free_ok[wall_edges], edge_centre[wall_edges], soft_edge)
    a_edge0 = np.ones(nE)                                  # largest share of curvature per edge
    if fallback and soft_edge.any():
        a_edge0[wall_edges[soft_edge]] = 0.0
        P0, P1 = points[edges[wall_edges[soft_edge], 0]], points[edges[wall_edges[soft_edge], 1]]
        Ge[soft_edge] = P0[:, None] + tG[None, :, None] * (P1 - P0)[:, None]
    wall_slot = np.full(nE, -1, dtype=np.int64)
    wall_slot[wall_edges] = np.arange(len(wall_edges))

    def g_edge(a, b, src=None):
        e = wall_slot[lookup(a, b)]
        if (e < 0).any():
            raise MeshingError("a wall face has an edge that is not a wall edge")
        x = (Ge if src is None else src)[e].copy()
        rev = a > b
        x[rev] = x[rev, ::-1]
        return x

    Gf = None
    if wall_faces.size:
        c = faces[wall_faces]
        Gf = quad_tfi(g_edge(c[:, 0], c[:, 1]), g_edge(c[:, 3], c[:, 2]),
                      g_edge(c[:, 0], c[:, 3]), g_edge(c[:, 1], c[:, 2]), tG, tG)   # (nWF, G+1, G+1, 3)
        if G > 1:
            rep = (G - 1) ** 2
            inner = Gf[:, 1:-1, 1:-1].reshape(-1, 3)
            Gf[:, 1:-1, 1:-1] = project(inner, np.zeros_like(inner), np.repeat(face_owner[wall_faces], rep),
                                        "geometry face").reshape(len(wall_faces), G - 1, G - 1, 3)
    done("geometry")

    # ------------------------------------------------------------ 4.-6. nodes
    def oriented_param(a, b, N):
        e = lookup(a, b)
        s = S[e, :N].copy()
        rev = a > b
        s[rev] = 1.0 - s[rev, ::-1]
        return s

    wall_pos = np.full(nF, -1, dtype=np.int64)
    wall_pos[wall_faces] = np.arange(len(wall_faces))
    fshape, finv = np.unique(num.face_N, axis=0, return_inverse=True)
    finv = finv.reshape(-1)
    if wall_edges.size:
        P0, P1 = points[edges[wall_edges, 0]], points[edges[wall_edges, 1]]
        chord = P0[:, None] + tG[None, :, None] * (P1 - P0)[:, None]      # straight wall edges
    Gf0 = None
    if wall_faces.size:
        c = faces[wall_faces]
        Gf0 = quad_tfi(g_edge(c[:, 0], c[:, 1]), g_edge(c[:, 3], c[:, 2]),
                       g_edge(c[:, 0], c[:, 3]), g_edge(c[:, 1], c[:, 2]), tG, tG)
    cache = {}            # projected wall edge / face nodes of the full curvature (first pass)

    def fill(a_edge, a_face, first, only=None):
        """Place all non-vertex nodes. a_edge (nE,), a_face (nF,): share of the curved wall
        kept (1: on the surface; a < 1: straight + a (curved - straight), not projected).
        only: None or (nb,) bool, blocks whose interior is refilled (others keep theirs)."""
        Gb = Gfb = None
        if wall_edges.size and (a_edge[wall_edges] < 1).any():
            aw = a_edge[wall_edges][:, None, None]
            Gb = chord + aw * (Ge - chord)
        if wall_faces.size and Gb is not None:
            c = faces[wall_faces]
            Gfb = quad_tfi(g_edge(c[:, 0], c[:, 1], Gb), g_edge(c[:, 3], c[:, 2], Gb),
                           g_edge(c[:, 0], c[:, 3], Gb), g_edge(c[:, 1], c[:, 2], Gb), tG, tG) \
                + a_face[wall_faces][:, None, None, None] * (Gf - Gf0)
        elif wall_faces.size and (a_face[wall_faces] < 1).any():
            Gfb = Gf0 + a_face[wall_faces][:, None, None, None] * (Gf - Gf0)
        # 4. edge nodes
        for N in np.unique(edge_N):
            if N < 3:
                continue
            sel = np.flatnonzero(edge_N == N)
            ids = edge_grid_ids(num, edges, sel)[:, 1:-1]
            s = S[sel, 1:N - 1]
            w = is_wall_edge[sel]
            lin = sel[~w]
            a, b = points[edges[lin, 0]], points[edges[lin, 1]]
            points[ids[~w]] = a[:, None] + s[~w][..., None] * (b - a)[:, None]
            if w.any():
                we = sel[w]
                rep = N - 2
                if first:
                    X = eval_curve(Ge[wall_slot[we]], s[w])
                    h = a_edge[we] >= 1                            # edges kept on the surface
                    if h.any():
                        C = Ge[wall_slot[we[h]]]
                        sh = s[w][h]
                        if lobatto:
                            sh = _per_element(S[we[h], :N], to_lob, 1)[:, 1:-1]
                            X[h] = eval_curve(C, sh)
                        _, dphi = lagrange_basis(equispaced_nodes(G), sh.ravel(), derivative=True)
                        tan = np.einsum("bmg,bgx->bmx", dphi.reshape(sh.shape + (G + 1,)), C).reshape(-1, 3)
                        wh = we[h]
                        X[h] = project(X[h].reshape(-1, 3), _local_plane(np.repeat(edge_plane[wh], rep, 0), tan),
                                       np.repeat(edge_owner[wh], rep),
                                       "wall edge", np.repeat(edge_step[wh], rep),
                                       np.repeat(edge_free_ok[wh], rep),
                                       np.repeat(edge_centre[wh], rep, 0)).reshape(-1, rep, 3)
                        if lobatto:
                            full = np.concatenate([points[edges[wh, 0]][:, None], X[h],
                                                   points[edges[wh, 1]][:, None]], 1)
                            X[h] = _per_element(full, from_lob, 1)[:, 1:-1]
                    cache[("e", N)] = X
                X = cache[("e", N)].copy()
                soft = a_edge[we] < 1
                if soft.any():
                    X[soft] = eval_curve(Gb[wall_slot[we[soft]]], s[w][soft])
                points[ids[w]] = X
        done("edges")

        # 5. face nodes
        for g, (Nu, Nv) in enumerate(fshape):
            if Nu < 3 or Nv < 3:
                continue
            sel = np.flatnonzero(finv == g)
            c = faces[sel]
            au = 0.5 * (oriented_param(c[:, 0], c[:, 1], Nu) + oriented_param(c[:, 3], c[:, 2], Nu))
            av = 0.5 * (oriented_param(c[:, 0], c[:, 3], Nv) + oriented_param(c[:, 1], c[:, 2], Nv))
            ids = face_grid_ids(num, lookup, edges, faces, sel)
            w = wall_pos[sel] >= 0
            if (~w).any():
                X = tfi_fill(points[ids[~w]], [au[~w], av[~w]])
                points[ids[~w, 1:-1, 1:-1]] = X[:, 1:-1, 1:-1]
            if w.any():
                rep = (Nu - 2) * (Nv - 2)
                fw = sel[w]
                soft = a_face[fw] < 1
                for a, b in face_sides(c[w]):
                    soft |= a_edge[lookup(a, b)] < 1
                if first:
                    X = eval_patch(Gf[wall_pos[fw]], au[w, 1:-1], av[w, 1:-1])
                    h = ~soft
                    if h.any():
                        if lobatto:
                            ul = _per_element(au[w][h], to_lob, 1)
                            vl = _per_element(av[w][h], to_lob, 1)
                            X[h] = eval_patch(Gf[wall_pos[fw[h]]], ul[:, 1:-1], vl[:, 1:-1])
                        X[h] = project(X[h].reshape(-1, 3), np.zeros((h.sum() * rep, 3)),
                                       np.repeat(face_owner[fw[h]], rep), "wall face").reshape(-1, Nu - 2, Nv - 2, 3)
                        if lobatto:
                            # the face's edge rows (already placed) at their Gauss-Lobatto points,
                            # the projected interior, then back to the equispaced nodes
                            Y = points[ids[w][h]]
                            Y[:, 1:-1, 1:-1] = 0.0        # not placed yet (np.empty: may be NaN)
                            Y = _per_element(_per_element(Y, to_lob, 1), to_lob, 2)
                            Y[:, 1:-1, 1:-1] = X[h]
                            X[h] = _per_element(_per_element(Y, from_lob, 1), from_lob, 2)[:, 1:-1, 1:-1]
                    cache[("f", g)] = X
                X = cache[("f", g)].copy()
                if soft.any():
                    X[soft] = eval_patch(Gfb[wall_pos[fw[soft]]], au[w][soft, 1:-1], av[w][soft, 1:-1])
                points[ids[w, 1:-1, 1:-1]] = X
        done("faces")

        # 6. volume
        for grp in num.groups:
            if min(grp.shape) < 3:
                continue
            gsel = np.arange(len(grp.blocks)) if only is None else np.flatnonzero(only[grp.blocks])
            if gsel.size == 0:
                continue
            bg = grp.blocks[gsel]
            gids = grp.ids[gsel]
            blk = bs.blocks[bg]
            alphas = []
            for ax, Na in enumerate(grp.shape):
                acc = np.zeros((len(bg), Na))
                for k in AXIS_EDGES[ax]:
                    acc += oriented_param(blk[:, EDGES[k, 0]], blk[:, EDGES[k, 1]], Na)
                alphas.append(acc / 4.0)
            X = tfi_fill(points[gids], alphas)
            points[gids[:, 1:-1, 1:-1, 1:-1]] = X[:, 1:-1, 1:-1, 1:-1]
        done("volume")

    fill(a_edge0, np.ones(nF), True)
    full_curvature = points.copy() if fallback else None

    # ------------------------------------------------------------ 7. cells + boundary
    n_el = np.prod((num.block_N - 1) // p, axis=1)
    el_off = np.concatenate([[0], np.cumsum(n_el)[:-1]])
    nc = int(n_el.sum())
    cells = np.empty((nc, (p + 1) ** 3), dtype=np.int64)
    block_id = np.repeat(np.arange(nb), n_el)
    q_faces, q_ids = [], []
    face_bid = face_tag[block_face]                           # (nb, 6) tag or -1
    for grp in num.groups:
        bg = grp.blocks
        flat = grp.ids.reshape(len(bg), -1)
        tpl = element_template(grp.shape, p)
        rows = el_off[bg][:, None] + np.arange(len(tpl))[None]
        cells[rows.ravel()] = flat[:, tpl].reshape(-1, tpl.shape[1])
        for lf in range(6):
            on = face_bid[bg, lf] >= 0
            if not on.any():
                continue
            ft = face_template(grp.shape, lf, p)
            q_faces.append(flat[on][:, ft].reshape(-1, ft.shape[1]))
            q_ids.append(np.repeat(face_bid[bg[on], lf], len(ft)))
    qf = np.concatenate(q_faces) if q_faces else np.empty((0, (p + 1) ** 2), np.int64)
    qi = np.concatenate(q_ids) if q_ids else np.empty(0, np.int64)
    order_q = np.argsort(qi, kind="stable")
    info = {}
    soften = mode == "always"
    if optimise and mode != "always" and nb:
        # wall edges left straight (only possible when the fallback may follow) keep the wall off
        # the surface whatever the optimisation does: the softening way from the start
        straight = np.flatnonzero(a_edge0 < 1)
        failed = (f"{straight.size} wall edge(s) could not be placed on the surface; the first in "
                  f"{_block_name(bs, int(edge_owner[straight[0]]))}") if straight.size else None
        if failed is None:
            try:
                info = _optimise(points, cells, p, qf, qi, surface, tol, lobatto,
                                 optimise_below, bs, block_id, progress)
            except ValidityError as exc:
                if mode == "never":
                    raise
                failed = str(exc)
        if failed is not None:
            # if-needed: the whole mesh the softening way, from the full-curvature nodes (a
            # mesh, not a refusal; the report and the CLI say so)
            points[:] = full_curvature
            info = {"optimisation_failed": failed}
            soften = True
    # ------------------------------------------------------------ validity fallback
    # A block whose curved elements are invalid (or below quality_floor) keeps a smaller share
    # of its wall's curvature: straight + share (curved - straight) on its wall edges and faces
    # (not projected; edges take the smallest share of their blocks, so the mesh stays
    # conforming), refilled by the same transfinite maps, until every element is valid.
    info.update({"fallback_blocks": 0, "fallback_rounds": 0, "straight_edges": 0, "min_wall_share": 1.0,
                 "max_wall_offset": 0.0, "mean_wall_offset": 0.0, "moved_wall_nodes": 0, "wall_nodes": 0})
    if soften and nb:
        level = np.zeros(nb, dtype=np.int64)                  # index into FALLBACK_SHARES per block
        shares = np.asarray(FALLBACK_SHARES, float)
        ok, sj = _element_checks(points, cells, p)
        a_edge = a_edge0
        floor = np.full(nb, float(quality_floor))
        low = np.unique(block_id[sj < quality_floor]) if quality_floor > 0 else np.empty(0, np.int64)
        if low.size:
            # a block is only softened for quality as far as its straight version allows
            # (measured on the blocks below the floor now)
            fill(np.zeros(nE), np.zeros(nF), False)
            el = np.flatnonzero(np.isin(block_id, low))
            _, sj0 = _element_checks(points, cells[el], p)
            f0 = np.full(nb, np.inf)
            np.minimum.at(f0, block_id[el], sj0)
            floor = np.minimum(floor, 0.999 * f0)
            fill(a_edge0, np.ones(nF), False)
        top = len(shares) - 1
        elevel = np.zeros(nE, dtype=np.int64)                 # per edge
        dev = np.zeros(nE)                                     # largest distance of a wall edge from its chord
        if wall_edges.size:
            dev[wall_edges] = np.linalg.norm(Ge - chord, axis=2).max(1)
        for rnd in range(MAX_FALLBACK_ROUNDS):
            weak = ~ok | (sj < floor[block_id])
            if not weak.any():
                break
            bad = np.unique(block_id[weak])
            be = block_edge[bad]                                # (nbad, 12)
            d = np.where(elevel[be] < top, dev[be] * shares[elevel[be]] * (a_edge0[be] > 0), 0.0)
            bad_ok = (level[bad] < top) | (d > 0).any(1)
            bad, be, d = bad[bad_ok], be[bad_ok], d[bad_ok]
            if bad.size == 0:
                break
            level[bad] = np.minimum(level[bad] + 1, top)
            # soften first the wall edges that bend most (>= half the block's largest: those
            # crossing a crease)
            sel = (d > 0) & (d >= 0.5 * d.max(1, keepdims=True))
            elevel[np.unique(be[sel])] += 1
            ab = shares[level]
            prev = a_edge
            a_edge = np.minimum(a_edge0, shares[elevel])
            a_face = np.ones(nF)
            np.minimum.at(a_face, block_face.ravel(), np.repeat(ab, 6))
            # refill and re-check the blocks whose boundary changed
            hit = (a_edge != prev)[block_edge].any(1)
            hit[bad] = True
            fill(a_edge, a_face, False, only=hit)
            el = np.flatnonzero(hit[block_id])
            ok[el], sj[el] = _element_checks(points, cells[el], p)
            info["fallback_rounds"] = rnd + 1
        info["straight_edges"] = int((a_edge0 < 1).sum())
        touched = (level > 0) | (a_edge < 1)[block_edge].any(1)     # blocks with a softened edge
        if touched.any():
            info["fallback_blocks"] = int(touched.sum())
            info["fallback_block_ids"] = np.flatnonzero(touched)
            info["min_wall_share"] = float(a_edge.min())
            # wall nodes the fallback moved (off their full-curvature place, which is on the
            # surface or within the geometric error of the Gauss-Lobatto wall), and their
            # distance from the surface (from their projection onto it: an upper bound)
            wn = np.unique(qf[qi == 0])
            on = np.zeros(len(points), bool)
            on[wn] = True
            near = np.zeros(len(points), bool)
            near[cells[np.flatnonzero(touched[block_id])].ravel()] = True
            wn = np.flatnonzero(on & near)
            moved = np.linalg.norm(full_curvature[wn] - points[wn], axis=1) > 1e-9 * L
            off = np.zeros(len(wn))
            if moved.any():
                pr = surface.project_to_surface(points[wn[moved]], tol=tol, max_iter=MAX_ITER, strict=False)
                off[moved] = np.linalg.norm(pr.points - points[wn[moved]], axis=1)
            info["max_wall_offset"] = float(off.max())
            info["moved_wall_nodes"] = int(moved.sum())
            info["wall_nodes"] = int(on.sum())
            info["mean_wall_offset"] = float(off[moved].mean()) if moved.any() else 0.0
    if report is not None:
        report.update(info)
    # per block, the smallest share of wall curvature the fallback left on its edges and faces
    # (1: the wall follows the surface; straight wall edges count as 0), for users to see where
    share = np.ones(nb)
    if soften and nb:
        share = np.minimum(a_edge[block_edge].min(1), shares[level])
    branch = np.asarray(bs.block_branch)
    mesh = HexMesh(points=points, cells=cells, order=p,
                   cell_data={"BlockId": block_id.astype(np.int32),
                              "BranchId": branch[block_id].astype(np.int32),
                              "WallCurvatureShare": share[block_id].astype(np.float32)},
                   boundary_faces=qf[order_q], boundary_ids=qi[order_q],
                   boundary_names=tuple(bs.boundary_names))
    done("cells")
    return mesh
