"""The skeleton graph being cleaned up, and the operations on it: clustering, pruning, merging
junctions, medial ascent, smoothing and resampling of chains (tubemesh.extraction, step 4)."""
from __future__ import annotations

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import minimum_spanning_tree
from scipy.spatial import cKDTree

from ..skeleton import Skeleton


def _cluster(x, size, order, min_count=4):
    """Greedy ball clustering: seeds in `order`, each absorbs unassigned points within size[seed].

    x: (n, 3) float, size: (n,) float.
    Seeds whose ball caught fewer than min_count points
    (stragglers of the contraction) are dropped; every point then joins its nearest remaining
    seed. Returns labels (n,) int.
    """
    tree = cKDTree(x)
    free = np.ones(len(x), bool)
    seeds, counts = [], []
    for i in order:
        if not free[i]:
            continue
        ball = np.asarray(tree.query_ball_point(x[i], size[i]), np.int64)
        seeds.append(i)
        counts.append(int(free[ball].sum()))
        free[ball] = False
    seeds = np.asarray(seeds, np.int64)
    counts = np.asarray(counts)
    if (counts >= min_count).sum() >= 2:
        seeds = seeds[counts >= min_count]
    _, lab = cKDTree(x[seeds]).query(x)
    return lab


def _group_mean(labels, values, k):
    w = np.bincount(labels, minlength=k).astype(float)
    return np.stack([np.bincount(labels, values[:, d], minlength=k) for d in range(values.shape[1])], 1) / np.maximum(w, 1)[:, None]


class _Graph:
    """Mutable skeleton graph used during clean-up (points, edges)."""

    def __init__(self, points, edges):
        self.points = np.asarray(points, float)
        self.edges = np.unique(np.sort(np.asarray(edges, np.int64).reshape(-1, 2), axis=1), axis=0)
        self.edges = self.edges[self.edges[:, 0] != self.edges[:, 1]]

    def skeleton(self, radii=None):
        r = np.ones(len(self.points)) if radii is None else radii
        return Skeleton(self.points, r, self.edges)

    def compact(self, keep_mask):
        """Drop points not in keep_mask (and their edges), renumber."""
        new = -np.ones(len(self.points), np.int64)
        new[keep_mask] = np.arange(int(keep_mask.sum()))
        e = new[self.edges]
        self.points = self.points[keep_mask]
        self.edges = e[(e >= 0).all(1)]
        return new


def _branch_length(points, chain):
    return float(np.linalg.norm(np.diff(points[chain], axis=0), axis=1).sum())


def _prune(g: _Graph, radius_fn, factor: float, protect=()):
    """Remove terminal branches sticking out of the parent by < factor * their radius.

    "Sticking out": the tip's inscribed sphere sticks out of the union of the other points'
    spheres by less than factor tip radii.
    Stubs shorter than 1.5 junction radii whose tip radius is below 0.3 of the junction's (tip on
    a wall) are removed too."""
    protect = set(int(p) for p in protect)
    all_r = None                             # the points' radii, kept through the compactions
    for _ in range(100):
        sk = g.skeleton()
        deg = sk.degree
        if len(sk.junctions) == 0:
            return
        if all_r is None:
            all_r = radius_fn(g.points)
        cands = {}
        for ch in sk.branches:
            a, b = int(ch[0]), int(ch[-1])
            if deg[a] == 1 and deg[b] >= 3:
                a, b, ch = b, a, ch[::-1]
            if not (deg[b] == 1 and deg[a] >= 3) or b in protect:
                continue
            r = all_r[ch]
            r_tip = float(np.median(r[1:])) if len(ch) > 1 else float(r[0])
            # how far the tip's inscribed sphere sticks out of the union of the spheres of the
            # rest of the skeleton (a spurious stub lies inside its parent vessel)
            others = np.ones(len(g.points), bool)
            others[ch[1:]] = False
            q = g.points[others]
            excess = float(np.min(np.linalg.norm(q - g.points[ch[-1]], axis=1) + r_tip - all_r[others]))
            # a short stub whose tip sits on a wall (radius collapsing) is no vessel either
            wall_stub = r_tip < 0.3 * r[0] and _branch_length(g.points, ch) < 1.5 * r[0]
            if excess < factor * max(r_tip, 1e-300) or wall_stub:
                score = -1.0 if wall_stub else excess / max(r_tip, 1e-300)
                if a not in cands or score < cands[a][0]:
                    cands[a] = (score, ch)
        if not cands:
            return
        drop = np.zeros(len(g.points), bool)
        for _, ch in cands.values():
            drop[ch[1:]] = True
        g.compact(~drop)
        all_r = all_r[~drop]


def _merge_junctions(g: _Graph, radius_fn, factor: float):
    """Contract branches joining two junctions that are closer than factor * radius."""
    for _ in range(100):
        sk = g.skeleton()
        deg = sk.degree
        best = None
        for ch in sk.branches:
            a, b = int(ch[0]), int(ch[-1])
            if a == b or deg[a] < 3 or deg[b] < 3:
                continue
            length = _branch_length(g.points, ch)
            r = radius_fn(g.points[[a, b]])
            if length < factor * float(r.max()) and (best is None or length < best[0]):
                best = (length, ch)
        if best is None:
            return
        ch = best[1]
        a = int(ch[0])
        g.points[a] = g.points[ch].mean(0)
        rep = np.arange(len(g.points))
        rep[ch] = a
        g.edges = rep[g.edges]
        g.edges = np.unique(np.sort(g.edges, axis=1), axis=0)
        g.edges = g.edges[g.edges[:, 0] != g.edges[:, 1]]
        keep = np.ones(len(g.points), bool)
        keep[ch[1:]] = False
        g.compact(keep)


def _resample_chain(points, radii, spacing):
    """Resample a polyline at about `spacing` local radii; ends kept. Returns (k, 3) points."""
    seg = np.linalg.norm(np.diff(points, axis=0), axis=1)
    rmid = 0.5 * (radii[1:] + radii[:-1])
    rmid = np.maximum(rmid, 0.3 * np.median(radii) + 1e-300)
    u = np.concatenate([[0.0], np.cumsum(seg / (spacing * rmid))])
    n_seg = max(1, int(round(u[-1])))
    s = np.concatenate([[0.0], np.cumsum(seg)])
    target = np.interp(np.linspace(0, u[-1], n_seg + 1), u, s)
    return np.stack([np.interp(target, s, points[:, d]) for d in range(3)], 1)


def _smooth_chain(points, iterations=3, weight=0.5):
    p = points.copy()
    if len(p) < 3:
        return p
    for _ in range(iterations):
        p[1:-1] = (1 - weight) * p[1:-1] + weight * 0.5 * (p[:-2] + p[2:])
    return p


def _center_points(p, tangents, samples, sample_w, tree, radii, movable):
    """Move each movable point to the area-weighted centroid of the surface samples in its
    cross-sectional slab (|(y - p).t| < 0.3 r, |y - p| < 1.6 r), within its normal plane."""
    out = p.copy()
    idx = np.flatnonzero(movable)
    if len(idx) == 0:
        return out
    lists = tree.query_ball_point(p[idx], 1.6 * radii[idx])
    counts = np.fromiter((len(l) for l in lists), np.int64, len(lists))
    if counts.sum() == 0:
        return out
    owner = np.repeat(np.arange(len(idx)), counts)
    nb = np.concatenate([np.asarray(l, np.int64) for l in lists])
    t = tangents[idx][owner]
    d = samples[nb] - p[idx][owner]
    along = np.einsum("ij,ij->i", d, t)
    sel = np.abs(along) < 0.3 * radii[idx][owner]
    w = sample_w[nb] * sel
    wsum = np.bincount(owner, w, minlength=len(idx))
    proj = d - along[:, None] * t
    shift = np.stack([np.bincount(owner, w * proj[:, k], minlength=len(idx)) for k in range(3)], 1)
    ok = wsum > 0
    shift[ok] /= wsum[ok, None]
    shift[~ok] = 0
    # never move by more than half a radius in one step
    norm = np.linalg.norm(shift, axis=1)
    lim = 0.5 * radii[idx]
    shift *= np.minimum(1.0, lim / np.maximum(norm, 1e-300))[:, None]
    out[idx] = p[idx] + shift
    return out


def _tree_edges(n, edges, weights, genus, keep_cycles):
    """Minimum spanning tree of the cluster graph plus up to `genus` cycle-closing edges
    (the non-tree edges whose cycle through the tree is longest)."""
    g = coo_matrix((weights, tuple(edges.T)), shape=(n, n)).tocsr()
    g = g.maximum(g.T)
    mst = minimum_spanning_tree(g).tocoo()
    tree = np.c_[mst.row, mst.col].astype(np.int64)
    if genus <= 0 or not keep_cycles:
        return tree
    from scipy.sparse.csgraph import shortest_path
    key = set(map(tuple, np.sort(tree, axis=1).tolist()))
    extra = np.array([e for e in np.sort(edges, axis=1).tolist() if tuple(e) not in key], np.int64).reshape(-1, 2)
    chosen = []
    for _ in range(genus):
        if len(extra) == 0:
            break
        tg = coo_matrix((_tree_w(tree, edges, weights), tuple(tree.T)), shape=(n, n)).tocsr()
        src = np.unique(extra[:, 0])
        dist = shortest_path(tg, directed=False, indices=src)
        row = np.searchsorted(src, extra[:, 0])
        cyc = dist[row, extra[:, 1]]
        k = int(np.argmax(np.where(np.isfinite(cyc), cyc, -1)))
        chosen.append(extra[k])
        tree = np.vstack([tree, extra[k]])
        extra = np.delete(extra, k, axis=0)
    return tree


def _tree_w(tree, edges, weights):
    lookup = {tuple(e): w for e, w in zip(np.sort(edges, axis=1).tolist(), weights)}
    return np.array([lookup[tuple(e)] for e in np.sort(tree, axis=1).tolist()])


def _medial(points, edges, samples, tree, iterations=12, free=None, fixed=None, inside=None):
    """Push points away from the nearest wall (ascent of the distance to the surface) towards
    the centres of maximal inscribed spheres. Points with two neighbours move only in their
    normal plane; `free` (n,) bool marks points that may move in 3D (default: junctions and
    endpoints); `fixed` points do not move. The step is tied to the branch radius (upper
    quartile of the distances along the branch), so points stuck on a wall still move.
    inside: optional callable points -> bool; points found outside are first moved through
    their nearest wall, and no move may leave the surface."""
    p = np.array(points, float)
    n = len(p)
    deg = np.bincount(edges.ravel(), minlength=n)
    free = (deg != 2) if free is None else free
    fixed = np.zeros(n, bool) if fixed is None else fixed
    d0 = tree.query(p)[0]
    r_ref = d0.copy()
    try:
        chains = Skeleton(p, np.ones(n), edges).branches
    except Exception:  # noqa: BLE001 - graph without branches: fall back to point distances
        chains = []
    for ch in chains:
        q = np.percentile(d0[ch], 75)
        r_ref[ch] = np.maximum(r_ref[ch], q)
    d, j = tree.query(p)
    if inside is not None:
        out = ~inside(p) & ~fixed
        for _ in range(3):
            if not out.any():
                break
            u = (samples[j[out]] - p[out]) / np.maximum(d[out], 1e-300)[:, None]
            p[out] = samples[j[out]] + u * 0.25 * r_ref[out, None]
            d[out], j[out] = tree.query(p[out])
            out[out] = ~inside(p[out])
    step = np.full(n, 0.25)
    for _ in range(iterations):
        u = (p - samples[j]) / np.maximum(d, 1e-300)[:, None]
        t = _tangents(p, edges)
        inplane = u - np.einsum("ij,ij->i", u, t)[:, None] * t
        u = np.where(free[:, None], u, inplane)
        h = step * np.maximum(d, 0.5 * r_ref)
        cand = np.where(fixed[:, None], p, p + h[:, None] * u)
        d_new, j_new = tree.query(cand)
        ok = d_new > d  # monotone ascent: accept only moves that enlarge the inscribed sphere
        if inside is not None and ok.any():
            ok[ok] = inside(cand[ok])
        p[ok], d[ok], j[ok] = cand[ok], d_new[ok], j_new[ok]
        step = np.where(ok, step, 0.5 * step)
    return p


def _unkink(points, edges, fixed=None, max_turn=40.0, iterations=10, radius_fn=None):
    """Smooth points with two neighbours where the polyline turns by more than max_turn
    degrees (zig-zags left by the contraction near junctions) or, with radius_fn, whose
    radius is below half their neighbours' (stuck on a wall). fixed points never move."""
    p = np.array(points, float)
    n = len(p)
    deg = np.bincount(edges.ravel(), minlength=n)
    mid = np.flatnonzero((deg == 2) & (np.zeros(n, bool) if fixed is None else ~fixed))
    if len(mid) == 0:
        return p
    src = np.concatenate([edges[:, 0], edges[:, 1]])
    dst = np.concatenate([edges[:, 1], edges[:, 0]])
    order = np.argsort(src, kind="stable")
    src, dst = src[order], dst[order]
    start = np.searchsorted(src, mid)
    a, b = dst[start], dst[start + 1]
    cos_max = np.cos(np.radians(max_turn))
    for _ in range(iterations):
        u = p[mid] - p[a]
        w = p[b] - p[mid]
        c = np.einsum("ij,ij->i", u, w) / np.maximum(np.linalg.norm(u, axis=1) * np.linalg.norm(w, axis=1), 1e-300)
        bad = c < cos_max
        if radius_fn is not None:
            r = radius_fn(p)
            bad |= r[mid] < 0.5 * 0.5 * (r[a] + r[b])
        if not bad.any():
            break
        sel = mid[bad]
        cand = 0.5 * p[sel] + 0.25 * (p[a[bad]] + p[b[bad]])
        if radius_fn is not None:
            # monotone: a move must enlarge the inscribed sphere. A sharp turn next to a
            # junction or on a short branch between two junctions is often real, and averaging
            # it away drags the point off the axis (towards a wall); a point stuck on a wall
            # still moves, since smoothing frees it
            grow = radius_fn(cand) > r[sel]
            sel, cand = sel[grow], cand[grow]
            if len(sel) == 0:
                break
        p[sel] = cand
    return p


def _tangents(points, edges):
    """(n, 3) unit tangent per point from its neighbours (degree 1 and 2 meaningful)."""
    n = len(points)
    d = points[edges[:, 1]] - points[edges[:, 0]]
    d /= np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-300)
    # orient edge contributions consistently per point: a -> b counts +d at both ends
    t = np.zeros((n, 3))
    np.add.at(t, edges[:, 0], d)
    np.add.at(t, edges[:, 1], d)
    return t / np.maximum(np.linalg.norm(t, axis=1, keepdims=True), 1e-300)
