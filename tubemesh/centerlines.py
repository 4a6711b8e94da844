"""Centerline polylines (one per inlet -> outlet path, as VMTK and SimVascular write them) -> one
skeleton graph.

VMTK's ``vmtkcenterlines`` writes one polyline per path; every path restarts at the inlet, so
the trunk is stored once per outlet, and the paths overlap up to each bifurcation. Read as they
are, the copies of a shared part become parallel duplicate branches: extra parts, or a *ladder*
of cycles where the copies happen to touch. :func:`merge_centerline_paths` stores each shared
part once: a point of a later line that lies on the centerline of an earlier one (closer than
merge_tol times the local radius to its *segments*, so differently sampled copies still match)
is replaced by the nearest earlier point, and the line's own edges along that stretch are
dropped. Only runs of such points that start or end the line, or that are at least one radius
long, are merged: two vessels that merely cross stay apart (no false cycles).

Pure numpy / scipy, like the rest of the core.
"""
from __future__ import annotations

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

#: default merge_tol: shared if closer than this many local radii to an earlier centerline.
#: VMTK copies of the trunk coincide exactly (iliac: 0 until they part), re-sampled or smoothed
#: copies differ by a few hundredths of a radius; daughters separate by 2 s sin(angle / 2) after
#: the bifurcation, so 0.2 moves the junction by ~0.2 r downstream at 60 degrees (and copies
#: jittered by 0.05 r per point still merge: tests/core/test_centerlines.py).
MERGE_TOL = 0.2
#: interior runs of shared points shorter than this many radii of arc length are not merged
MIN_INTERIOR_RUN = 1.0
#: gaps between shared runs shorter than MIN_INTERIOR_RUN radii and never deeper than this many
#: radii from the earlier centerline are shared too (jitter of a copy, not a vessel of its own)
GAP_DEPTH = 0.5
#: exact coincidence, in units of the smallest radius (Skeleton.validate's coincident_tol)
COINCIDENT_TOL = 1e-3
#: candidate segments per point when looking for the nearest segment (by their midpoints)
_CANDIDATES = 8


def nearest_on_segments(x, a, b, ra, rb):
    """The closest point on any of the segments a[j] -> b[j] to each point x[i].

    x: (n, 3); a, b: (m, 3) segment ends; ra, rb: (m,) radii at the ends (m >= 1).
    Returns (distance (n,), segment (n,) int, t (n,) in [0, 1] along it, radius there (n,)).
    Candidates are the segments with the nearest midpoints, so the answer is exact when the
    segments near a point are of similar length (centerlines are evenly sampled).
    """
    k = min(_CANDIDATES, len(a))
    _, cand = cKDTree(0.5 * (a + b)).query(x, k=k)
    cand = np.asarray(cand).reshape(len(x), k)
    A, AB = a[cand], (b - a)[cand]                                     # (n, k, 3)
    length2 = np.maximum(np.einsum("nkc,nkc->nk", AB, AB), 1e-300)
    t = np.clip(np.einsum("nkc,nkc->nk", x[:, None] - A, AB) / length2, 0.0, 1.0)
    d = np.linalg.norm(A + t[..., None] * AB - x[:, None], axis=2)
    best = np.argmin(d, axis=1)
    rows = np.arange(len(x))
    seg, t = cand[rows, best], t[rows, best]
    return d[rows, best], seg, t, (1 - t) * ra[seg] + t * rb[seg]


def _runs(mask):
    """(run label (n,) int, -1 outside runs; number of runs) of the True stretches of mask."""
    start = mask & ~np.r_[False, mask[:-1]]
    label = np.cumsum(start) - 1
    return np.where(mask, label, -1), int(start.sum())


def _run_arc(mask, step, radius):
    """(label (n,), n_runs, arc length of each run (n_runs,), mean radius of each run (n_runs,))."""
    label, n_runs = _runs(mask)
    inside = (label[:-1] >= 0) & (label[:-1] == label[1:])
    arc = np.bincount(label[:-1][inside], step[inside], minlength=n_runs)
    count = np.bincount(label[mask], minlength=n_runs)
    return label, n_runs, arc, np.bincount(label[mask], radius[mask], minlength=n_runs) / np.maximum(count, 1)


def _short_runs(mask, step, radius, interior_only):
    """(n,) bool: the points of the runs of mask shorter than MIN_INTERIOR_RUN radii of arc length
    (interior_only: not the runs that start or end the line). step: (n - 1,) segment lengths."""
    label, n_runs, arc, mean_r = _run_arc(mask, step, radius)
    if n_runs == 0:
        return mask.copy()
    short = arc < MIN_INTERIOR_RUN * mean_r
    if interior_only:
        short[label[[0, -1]][mask[[0, -1]]]] = False
    return mask & short[np.maximum(label, 0)]


def _run_max(mask, values):
    """(n,) float: at each point of a run of mask the largest value over its run (0 elsewhere)."""
    label, n_runs = _runs(mask)
    top = np.zeros(max(n_runs, 1))
    np.maximum.at(top, label[mask], values[mask])
    return np.where(mask, top[np.maximum(label, 0)], 0.0)


def shared_points(points, radii, line, known, seg_a, seg_b, merge_tol, coincident):
    """Which points of one line lie on the centerline already placed, and onto which point.

    line: (k,) point ids, k > 2; known: (k,) bool, the ids already placed (shared by index);
    seg_a, seg_b: (m, 2) placed edges as point ids. Returns (on (k,) bool, target (k,) int:
    the placed point each shared point becomes; the point itself where not shared).
    """
    target = line.copy()
    if len(seg_a) == 0:
        return known.copy(), target
    d, seg, t, r = nearest_on_segments(points[line], points[seg_a], points[seg_b], radii[seg_a], radii[seg_b])
    depth = d / np.maximum(np.abs(r), 1e-300)
    exact = d <= coincident
    step = np.linalg.norm(np.diff(points[line], axis=0), axis=1)
    on = known | exact | (depth <= merge_tol)
    # a short excursion well inside the tube between two shared runs is noise, not a new vessel
    on |= _short_runs(~on, step, np.abs(radii[line]), interior_only=True) & (_run_max(~on, depth) < GAP_DEPTH)
    # interior runs must be long (or touch the tree exactly): a crossing vessel is not a copy
    short = _short_runs(on, step, np.abs(radii[line]), interior_only=True)
    label, n_runs = _runs(on)
    anchored = np.bincount(label[on], (known | exact)[on], minlength=max(n_runs, 1)) > 0
    on &= ~(short & ~anchored[np.maximum(label, 0)])
    geo = on & ~known
    nearer_end = np.where(t[geo] < 0.5, seg_a[seg[geo]], seg_b[seg[geo]])
    target[geo] = nearer_end
    return on, target


def merge_centerline_paths(points, radii, lines, merge_tol: float = MERGE_TOL):
    """Polylines that may repeat shared parts -> (point ids used (p,), edges (m, 2) in those ids).

    points: (n, 3) float; radii: (n,) float (may hold bad values: only |r| is used to scale
    tolerances); lines: list of (k,) int point-id arrays, all ids valid. Lines are placed in
    order; points shared by index are one point, exactly coincident points too. Lines of two
    points are the edges of a graph and are kept as they are (no geometric merging).
    The returned edges are sorted pairs, unique, without self-loops, in the original point ids.
    """
    points = np.asarray(points, float)
    radii = np.asarray(radii, float)
    n = len(points)
    good = np.abs(radii[np.isfinite(radii) & (radii != 0)])
    coincident = COINCIDENT_TOL * (good.min() if good.size else 1.0)
    rep = coincident_representatives(points, coincident)
    placed = np.zeros(n, bool)
    edges = np.zeros((0, 2), np.int64)
    for line in lines:
        line = rep[np.asarray(line, dtype=np.int64)]
        line = line[np.r_[True, line[1:] != line[:-1]]]        # repeated points of one line
        if len(line) < 2:
            continue
        known = placed[line]
        if len(line) > 2:
            on, line_to = shared_points(points, radii, line, known, edges[:, 0], edges[:, 1], merge_tol, coincident)
        else:
            on, line_to = known, line
        # the edges along a shared stretch are the earlier line's; keep the file's own edges
        # between points it shares by index, and every edge that leaves the stretch
        keep = ~(on[:-1] & on[1:]) | (known[:-1] & known[1:])
        new = np.c_[line_to[:-1], line_to[1:]][keep]
        edges = np.r_[edges, new[new[:, 0] != new[:, 1]]]
        placed[line[~on]] = True
    edges = attach_loose_parts(points, radii, np.unique(np.sort(edges, axis=1), axis=0))
    return np.unique(edges), edges


def coincident_representatives(points, tol):
    """(n,) int: for each point the lowest index of the points within tol of it (transitively)."""
    n = len(points)
    pairs = cKDTree(points).query_pairs(tol, output_type="ndarray")
    if not len(pairs):
        return np.arange(n)
    _, lab = connected_components(coo_matrix((np.ones(len(pairs)), tuple(pairs.T)), shape=(n, n)), directed=False)
    first = np.full(lab.max() + 1, n)
    np.minimum.at(first, lab, np.arange(n))
    return first[lab]


def attach_loose_parts(points, radii, edges):
    """Connect a part whose free end lies inside another part's vessel (closer to its centerline
    than the radius there) to that part's nearest point: a line that starts a little off the
    line it branches from is one tree, not two. One attachment per round, the deepest first, so
    two overlapping ends give one edge, not a cycle. edges: (m, 2) sorted unique; returns the
    edges with the attachments added."""
    while len(edges):
        used = np.unique(edges)
        local = np.searchsorted(used, edges)
        n_parts, part = connected_components(
            coo_matrix((np.ones(len(edges)), tuple(local.T)), shape=(len(used),) * 2), directed=False)
        if n_parts < 2:
            return edges
        ends = used[np.bincount(local.ravel(), minlength=len(used)) == 1]
        best = None
        for p in range(n_parts):                         # one query per part: parts are few
            mine = part[np.searchsorted(used, ends)] == p
            other = part[local[:, 0]] != p
            if not mine.any() or not other.any():
                continue
            a, b = edges[other, 0], edges[other, 1]
            d, seg, t, r = nearest_on_segments(points[ends[mine]], points[a], points[b], radii[a], radii[b])
            depth = d / np.maximum(np.abs(r), 1e-300)
            k = int(np.argmin(depth))
            if depth[k] < 1.0 and (best is None or depth[k] < best[0]):
                best = (depth[k], ends[mine][k], a[seg[k]] if t[k] < 0.5 else b[seg[k]])
        if best is None:
            return edges
        edges = np.unique(np.sort(np.r_[edges, [[best[1], best[2]]]], axis=1), axis=0)
    return edges
