"""The softening fallback of mesh_blocks: validity bought with wall fidelity.

A block whose curved elements are not certified valid (or below quality_floor) keeps a smaller
share of its wall's curvature: straight + share (curved - straight) on its wall edges and faces
(not projected; edges take the smallest share of their blocks, so the mesh stays conforming),
refilled by the same transfinite maps, until every element is valid. Its wall nodes leave the
surface there; the report says how far.
"""
from __future__ import annotations

import numpy as np

from .errors import not_valid
from .fill import fill
from .projection import MAX_ITER
from .rounds import element_checks

#: shares of the wall curvature tried, in turn, by the validity fallback of a block
FALLBACK_SHARES = (1.0, 0.9, 0.8, 0.7, 0.6, 0.5, 0.4, 0.3, 0.2, 0.1, 0.0)
MAX_FALLBACK_ROUNDS = 4 * len(FALLBACK_SHARES)


def soften(b, cells, block_id, qf, quality_floor, full_curvature, info) -> np.ndarray:
    """Soften the blocks of MeshBuild b (points changed in place) until every element is valid
    and above its floor; fills info (fallback_rounds, straight_edges, fallback_blocks, ...).
    Returns (nb,) the smallest share of wall curvature each block kept (1: on the surface)."""
    nb = b.nb
    level = np.zeros(nb, dtype=np.int64)                  # index into FALLBACK_SHARES per block
    shares = np.asarray(FALLBACK_SHARES, float)
    ok, sj = element_checks(b.points, cells, b.p)
    floor = _floors(b, cells, block_id, sj, quality_floor)
    a_edge = b.a_edge0
    top = len(shares) - 1
    elevel = np.zeros(b.nE, dtype=np.int64)               # per edge
    cored = np.zeros(nb, bool)                             # blocks whose interior edges were straightened
    dev = np.zeros(b.nE)                                   # largest distance of a wall edge from its chord
    if b.wall_edges.size:
        dev[b.wall_edges] = np.linalg.norm(b.Ge - b.chord, axis=2).max(1)
    for rnd in range(MAX_FALLBACK_ROUNDS):
        weak = ~ok | (sj < floor[block_id])
        if not weak.any():
            break
        bad = np.unique(block_id[weak])
        be = b.block_edge[bad]                              # (nbad, 12)
        d = np.where(elevel[be] < top, dev[be] * shares[elevel[be]] * (b.a_edge0[be] > 0), 0.0)
        bad_ok = (level[bad] < top) | (d > 0).any(1)
        stuck = bad[~bad_ok & ~cored[bad]]
        bad, be, d = bad[bad_ok], be[bad_ok], d[bad_ok]
        if bad.size == 0 and stuck.size == 0:
            break
        # a block with its wall straight that still folds: its interior edges bent towards the
        # curved wall of a neighbouring block (MeshBuild.interior_curves) go straight too
        cored[stuck] = True
        unbent = np.isin(b.interior_facing[:, 0], b.block_edge[stuck])
        b.interior_bend = np.where(unbent[:, None], 0.0, b.interior_bend)
        straightened = np.zeros(b.nE, bool)
        straightened[b.interior_facing[unbent, 0]] = True
        level[bad] = np.minimum(level[bad] + 1, top)
        # soften first the wall edges that bend most (>= half the block's largest: those
        # crossing a crease)
        sel = (d > 0) & (d >= 0.5 * d.max(1, keepdims=True))
        elevel[np.unique(be[sel])] += 1
        prev = a_edge
        a_edge = np.minimum(b.a_edge0, shares[elevel])
        a_face = np.ones(b.nF)
        np.minimum.at(a_face, b.block_face.ravel(), np.repeat(shares[level], 6))
        # refill and re-check the blocks whose boundary changed (a wall edge, or an interior
        # edge whose bend follows it)
        hit = (b.with_facing(a_edge != prev) | straightened)[b.block_edge].any(1)
        hit[bad] = True
        hit[stuck] = True
        fill(b, a_edge, a_face, False, only=hit)
        el = np.flatnonzero(hit[block_id])
        ok[el], sj[el] = element_checks(b.points, cells[el], b.p)
        info["fallback_rounds"] = rnd + 1
    if not ok.all():
        # every share is used up and elements still fold (a twisted block, a wall that folds
        # even straight): a refusal, never a mesh with certified-invalid elements
        raise not_valid(ok, sj, b.bs, block_id, f"even with the wall softened to {float(a_edge.min()):.2g} of its "
                        "curvature", "The blocks there fold: smooth or resample the skeleton there, or try more "
                        "elements per block.")
    info["straight_edges"] = int((b.a_edge0 < 1).sum())
    touched = (level > 0) | (a_edge < 1)[b.block_edge].any(1)     # blocks with a softened edge
    if touched.any():
        info["fallback_blocks"] = int(touched.sum())
        info["fallback_block_ids"] = np.flatnonzero(touched)
        info["min_wall_share"] = float(a_edge.min())
        info.update(_wall_offsets(b, cells, block_id, qf, touched, full_curvature))
    return np.minimum(a_edge[b.block_edge].min(1), shares[level])


def _floors(b, cells, block_id, sj, quality_floor):
    """(nb,) scaled-Jacobian floor per block: quality_floor, lowered below a block's straight
    version where that is already below it (a block is only softened for quality as far as its
    straight version allows; measured on the blocks below the floor now)."""
    floor = np.full(b.nb, float(quality_floor))
    low = np.unique(block_id[sj < quality_floor]) if quality_floor > 0 else np.empty(0, np.int64)
    if low.size:
        fill(b, np.zeros(b.nE), np.zeros(b.nF), False)
        el = np.flatnonzero(np.isin(block_id, low))
        _, sj0 = element_checks(b.points, cells[el], b.p)
        f0 = np.full(b.nb, np.inf)
        np.minimum.at(f0, block_id[el], sj0)
        floor = np.minimum(floor, 0.999 * f0)
        fill(b, b.a_edge0, np.ones(b.nF), False)
    return floor


def _wall_offsets(b, cells, block_id, qf_wall, touched, full_curvature) -> dict:
    """Wall nodes the fallback moved (off their full-curvature place, which is on the surface or
    within the geometric error of the Gauss-Lobatto wall), and their distance from the surface
    (from their projection onto it: an upper bound). qf_wall: (k, (p+1)^2) wall quads."""
    points = b.points
    wn = np.unique(qf_wall)
    on = np.zeros(len(points), bool)
    on[wn] = True
    near = np.zeros(len(points), bool)
    near[cells[np.flatnonzero(touched[block_id])].ravel()] = True
    wn = np.flatnonzero(on & near)
    moved = np.linalg.norm(full_curvature[wn] - points[wn], axis=1) > 1e-9 * b.L
    off = np.zeros(len(wn))
    if moved.any():
        pr = b.surface.project_to_surface(points[wn[moved]], tol=b.tol, max_iter=MAX_ITER, strict=False)
        off[moved] = np.linalg.norm(pr.points - points[wn[moved]], axis=1)
    return {"max_wall_offset": float(off.max()), "moved_wall_nodes": int(moved.sum()), "wall_nodes": int(on.sum()),
            "mean_wall_offset": float(off[moved].mean()) if moved.any() else 0.0}
