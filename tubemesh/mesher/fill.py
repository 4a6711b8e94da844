"""Steps 4-6 of mesh_blocks: the mesh nodes on block edges, inside block faces and inside blocks.

Wall edges and faces take their nodes from the geometry-order wall curves and patches
(MeshBuild.Ge / Gf), projected onto the surface (at the Gauss-Lobatto points with lobatto);
every other edge is a parabola through its end vertices with the sagitta MeshBuild.interior_sag
(zero: straight, for edges facing no wall edge or with core_turn 0; a softened wall edge takes
the bend of the edges facing it down with it), every other face and every block interior is the transfinite map
of its boundary nodes (eqs. 12, 13). A share a < 1 of a wall edge's or face's curvature (the
softening fallback) gives straight + a (curved - straight) there instead, not projected.
"""
from __future__ import annotations

from functools import lru_cache

import numpy as np

from ..hexref import EDGES
from ..lagrange import equispaced_nodes, gauss_lobatto_nodes, lagrange_basis
from .build import face_sides
from .numbering import AXIS_EDGES, edge_grid_ids, face_grid_ids
from .projection import local_plane
from .transfinite import eval_curve, eval_patch, tfi_fill


def per_element(A: np.ndarray, mat: np.ndarray, axis: int) -> np.ndarray:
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


@lru_cache(maxsize=16)
def lobatto_maps(p: int) -> tuple:
    """(to_lob, from_lob) (p+1, p+1): nodal values -> values at the Gauss-Lobatto points, and back
    (read-only; built once per order, not per edge or face group)."""
    out = (lagrange_basis(equispaced_nodes(p), gauss_lobatto_nodes(p)),
           lagrange_basis(gauss_lobatto_nodes(p), equispaced_nodes(p)))
    for a in out:
        a.setflags(write=False)
    return out


def place_nodes(b, core_turn):
    """Run MeshBuild b through every node-placing step (counts, numbering, wall geometry,
    interior curves with core_turn degrees, the first fill); returns b."""
    b.counts()
    b.numbering()
    b.wall_geometry()
    b.interior_curves(core_turn)
    fill(b, b.a_edge0, np.ones(b.nF), True)
    return b


def fill(b, a_edge, a_face, first, only=None):
    """Place all non-vertex nodes of MeshBuild b (in b.points).

    a_edge (nE,), a_face (nF,): share of the curved wall kept (1: on the surface; a < 1: straight
    + a (curved - straight), not projected). first: the first fill, which projects the wall
    nodes of full curvature (kept in b.cache for later fills). only: None or (nb,) bool, blocks
    whose interior is refilled (others keep theirs)."""
    Gb, Gfb = _blended_wall(b, a_edge, a_face)
    _edge_nodes(b, a_edge, Gb, first)
    b.done("edges")
    _face_nodes(b, a_edge, a_face, Gfb, first)
    b.done("faces")
    _volume_nodes(b, only)
    b.done("volume")


def _blended_wall(b, a_edge, a_face):
    """The wall curves Gb and patches Gfb with only a share of their curvature (None where the
    whole wall keeps all of it)."""
    we, wf = b.wall_edges, b.wall_faces
    Gb = Gfb = None
    if we.size and (a_edge[we] < 1).any():
        Gb = b.chord + a_edge[we][:, None, None] * (b.Ge - b.chord)
    if wf.size and Gb is not None:
        Gfb = b.wall_patches(Gb) + a_face[wf][:, None, None, None] * (b.Gf - b.Gf0)
    elif wf.size and (a_face[wf] < 1).any():
        Gfb = b.Gf0 + a_face[wf][:, None, None, None] * (b.Gf - b.Gf0)
    return Gb, Gfb


def _edge_nodes(b, a_edge, Gb, first):
    """Step 4: nodes inside block edges."""
    points, edges, S = b.points, b.edges, b.S
    sag = b.interior_sag(a_edge)
    for N in np.unique(b.edge_N):
        if N < 3:
            continue
        sel = np.flatnonzero(b.edge_N == N)
        ids = edge_grid_ids(b.num, edges, sel)[:, 1:-1]
        s = S[sel, 1:N - 1]
        w = b.is_wall_edge[sel]
        lin = sel[~w]
        p0, p1 = points[edges[lin, 0]], points[edges[lin, 1]]
        t = s[~w][..., None]
        points[ids[~w]] = p0[:, None] + t * (p1 - p0)[:, None] + 4.0 * t * (1.0 - t) * sag[lin][:, None]
        if not w.any():
            continue
        we = sel[w]
        if first:
            b.cache[("e", N)] = _wall_edge_nodes(b, we, s[w], N, a_edge[we] >= 1)
        X = b.cache[("e", N)].copy()
        soft = a_edge[we] < 1
        if soft.any():
            X[soft] = eval_curve(Gb[b.wall_slot[we[soft]]], s[w][soft])
        points[ids[w]] = X


def _wall_edge_nodes(b, we, s, N, h):
    """(k, N - 2, 3) inner nodes of wall edges we (k,) at parameters s (k, N - 2), those of h
    (k,) bool (kept on the surface) projected within their plane (lobatto: at the Gauss-Lobatto
    points, then re-expressed at the equispaced nodes)."""
    G, rep = b.G, N - 2
    X = eval_curve(b.Ge[b.wall_slot[we]], s)
    if not h.any():
        return X
    C = b.Ge[b.wall_slot[we[h]]]
    sh = s[h]
    if b.lobatto:
        to_lob, from_lob = lobatto_maps(b.p)
        sh = per_element(b.S[we[h], :N], to_lob, 1)[:, 1:-1]
        X[h] = eval_curve(C, sh)
    _, dphi = lagrange_basis(equispaced_nodes(G), sh.ravel(), derivative=True)
    tan = np.einsum("bmg,bgx->bmx", dphi.reshape(sh.shape + (G + 1,)), C).reshape(-1, 3)
    wh = we[h]
    X[h] = b.project(X[h].reshape(-1, 3), local_plane(np.repeat(b.edge_plane[wh], rep, 0), tan),
                     np.repeat(b.edge_owner[wh], rep), "wall edge", np.repeat(b.edge_step[wh], rep),
                     np.repeat(b.edge_free_ok[wh], rep), np.repeat(b.edge_centre[wh], rep, 0)).reshape(-1, rep, 3)
    if b.lobatto:
        full = np.concatenate([b.points[b.edges[wh, 0]][:, None], X[h], b.points[b.edges[wh, 1]][:, None]], 1)
        X[h] = per_element(full, from_lob, 1)[:, 1:-1]
    return X


def _face_nodes(b, a_edge, a_face, Gfb, first):
    """Step 5: nodes inside block faces, once per unique face."""
    points, faces = b.points, b.faces
    fshape, finv = np.unique(b.num.face_N, axis=0, return_inverse=True)
    finv = finv.reshape(-1)
    for g, (Nu, Nv) in enumerate(fshape):
        if Nu < 3 or Nv < 3:
            continue
        sel = np.flatnonzero(finv == g)
        c = faces[sel]
        au, av, ids = _face_grid(b, sel, Nu, Nv)
        w = b.wall_pos[sel] >= 0
        if (~w).any():
            X = tfi_fill(points[ids[~w]], [au[~w], av[~w]])
            points[ids[~w, 1:-1, 1:-1]] = X[:, 1:-1, 1:-1]
        if not w.any():
            continue
        fw = sel[w]
        soft = a_face[fw] < 1
        for e0, e1 in face_sides(c[w]):
            soft |= a_edge[b.lookup(e0, e1)] < 1
        if first:
            b.cache[("f", g)] = _wall_face_nodes(b, fw, ids[w], au[w], av[w], ~soft)
        X = b.cache[("f", g)].copy()
        if soft.any():
            X[soft] = eval_patch(Gfb[b.wall_pos[fw[soft]]], au[w][soft, 1:-1], av[w][soft, 1:-1])
        points[ids[w, 1:-1, 1:-1]] = X


def _face_grid(b, sel, Nu, Nv):
    """Blending parameters au (k, Nu), av (k, Nv) (the mean of each pair of opposite sides' node
    parameters) and node ids (k, Nu, Nv) of the faces sel (k,) of one grid shape."""
    c = b.faces[sel]
    au = 0.5 * (b.oriented_param(c[:, 0], c[:, 1], Nu) + b.oriented_param(c[:, 3], c[:, 2], Nu))
    av = 0.5 * (b.oriented_param(c[:, 0], c[:, 3], Nv) + b.oriented_param(c[:, 1], c[:, 2], Nv))
    return au, av, face_grid_ids(b.num, b.lookup, b.edges, b.faces, sel)


def _wall_face_nodes(b, fw, ids, au, av, h):
    """(k, Nu - 2, Nv - 2, 3) inner nodes of wall faces fw (k,) with node ids (k, Nu, Nv) and
    parameters au (k, Nu), av (k, Nv); those of h (k,) bool projected onto the surface."""
    Nu, Nv = au.shape[1], av.shape[1]
    rep = (Nu - 2) * (Nv - 2)
    X = eval_patch(b.Gf[b.wall_pos[fw]], au[:, 1:-1], av[:, 1:-1])
    if not h.any():
        return X
    if b.lobatto:
        to_lob, from_lob = lobatto_maps(b.p)
        ul = per_element(au[h], to_lob, 1)
        vl = per_element(av[h], to_lob, 1)
        X[h] = eval_patch(b.Gf[b.wall_pos[fw[h]]], ul[:, 1:-1], vl[:, 1:-1])
    X[h] = b.project(X[h].reshape(-1, 3), np.zeros((h.sum() * rep, 3)),
                     np.repeat(b.face_owner[fw[h]], rep), "wall face").reshape(-1, Nu - 2, Nv - 2, 3)
    if b.lobatto:
        # the face's edge rows (already placed) at their Gauss-Lobatto points, the projected
        # interior, then back to the equispaced nodes
        Y = b.points[ids[h]]
        Y[:, 1:-1, 1:-1] = 0.0        # not placed yet (np.empty: may be NaN)
        Y = per_element(per_element(Y, to_lob, 1), to_lob, 2)
        Y[:, 1:-1, 1:-1] = X[h]
        X[h] = per_element(per_element(Y, from_lob, 1), from_lob, 2)[:, 1:-1, 1:-1]
    return X


def block_alphas(b, blocks, shape):
    """Blending parameters of the hex transfinite map of blocks (k,) with node grid shape
    (N0, N1, N2): per axis a (k, N_a) array, the mean node parameters of the axis's 4 edges."""
    blk = b.bs.blocks[blocks]
    alphas = []
    for ax, Na in enumerate(shape):
        acc = np.zeros((len(blocks), Na))
        for k in AXIS_EDGES[ax]:
            acc += b.oriented_param(blk[:, EDGES[k, 0]], blk[:, EDGES[k, 1]], Na)
        alphas.append(acc / 4.0)
    return alphas


def _volume_nodes(b, only, X=None):
    """Step 6: block interiors from the hex transfinite map of their 6 face grids (eq. 13), in
    X (default b.points)."""
    X = b.points if X is None else X
    for grp in b.num.groups:
        if min(grp.shape) < 3:
            continue
        gsel = np.arange(len(grp.blocks)) if only is None else np.flatnonzero(only[grp.blocks])
        if gsel.size == 0:
            continue
        gids = grp.ids[gsel]
        X[gids[:, 1:-1, 1:-1, 1:-1]] = tfi_fill(X[gids], block_alphas(b, grp.blocks[gsel], grp.shape))[:, 1:-1, 1:-1, 1:-1]


def spread_into_blocks(b, D):
    """Spread values given on the wall nodes into the mesh by the fill's own transfinite maps (in
    place): D (N, 3), e.g. the displacement of the wall nodes; the inner nodes of every face
    that is not a wall face, then of every block interior, get the maps of their boundary rows
    (non-wall edges keep theirs: zero for a displacement of the wall alone). Returns D."""
    fshape, finv = np.unique(b.num.face_N, axis=0, return_inverse=True)
    finv = finv.reshape(-1)
    for g, (Nu, Nv) in enumerate(fshape):
        sel = np.flatnonzero(finv == g)
        sel = sel[b.wall_pos[sel] < 0]
        if Nu < 3 or Nv < 3 or not sel.size:
            continue
        au, av, ids = _face_grid(b, sel, Nu, Nv)
        D[ids[:, 1:-1, 1:-1]] = tfi_fill(D[ids], [au, av])[:, 1:-1, 1:-1]
    _volume_nodes(b, None, D)
    return D

