"""Connectivity surgery: the contracted vertices -> a skeleton graph (cluster tree, minimal
paths, junction placement, the axis of a short tube); tubemesh.extraction step 4."""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from scipy.sparse import coo_matrix
from scipy.spatial import cKDTree

from .base import ExtractionError, _SingleCluster
from .graph import _branch_length, _cluster, _Graph, _group_mean, _medial, _merge_junctions, _prune, _tree_edges
from .surface_mesh import _diag, triangle_areas


@dataclass
class Contracted:
    """A contracted surface: points x (n, 3) (the contracted closed surface's vertices), rx (n,)
    their smoothed local radii, d_raw (n,) their raw distances to the surface, mesh_edges
    (m, 2) the closed surface's edges."""

    x: np.ndarray
    rx: np.ndarray
    d_raw: np.ndarray
    mesh_edges: np.ndarray


def _tree_graph(ids, edges, c: Contracted, s, o, genus, min_count=4):
    """Cluster the contracted vertices ids of c (at o.cluster_size local radii; clusters of fewer
    than min_count vertices are stragglers, see :func:`_cluster`), join clusters that share
    one of edges (c.mesh_edges or a subset of paths), reduce to a tree (plus genus cycles),
    refine and prune. s: the extraction's _Surface (closed_vertices, radius_fn, inside,
    samples, sample_tree). Returns (_Graph, number of clusters)."""
    x, rx, d_raw, radius_fn, inside = c.x, c.rx, c.d_raw, s.radius_fn, s.inside
    xs = x[ids]
    lab_s = _cluster(xs, o.cluster_size * rx[ids], np.argsort(-rx[ids], kind="stable"), min_count=min_count)
    k = int(lab_s.max()) + 1
    if k < o.few_clusters and o.cluster_size > o.short_cluster_size:
        # a shape only a few radii long (a short bifurcation): clusters of 1.5 radii swallow
        # its branches whole; cluster finer
        lab_s = _cluster(xs, o.short_cluster_size * rx[ids], np.argsort(-rx[ids], kind="stable"),
                         min_count=min_count)
        k = int(lab_s.max()) + 1
    lab = -np.ones(len(x), np.int64)
    lab[ids] = lab_s
    cx = _group_mean(lab_s, xs, k)
    he = np.sort(lab[edges], axis=1)
    he = he[(he >= 0).all(1) & (he[:, 0] != he[:, 1])]
    he = np.unique(he, axis=0)
    if len(he) == 0:
        raise _SingleCluster("the contracted surface fell into a single cluster: no tube found (is the "
                             "input a vessel surface? if so, raise TargetTriangles / --target-triangles)")
    # edge weight: length (weighted by the inscribed radius along it, the tree was measured less
    # robust on the case set: it can merge junctions closer than a radius)
    length = np.linalg.norm(cx[he[:, 0]] - cx[he[:, 1]], axis=1) + 1e-12 * _diag(s.closed_vertices)
    tree = _tree_edges(k, he, length, genus, o.keep_cycles)
    g = _Graph(cx, tree)
    g.points = _medial(g.points, g.edges, s.samples, s.sample_tree, inside=inside)
    _place_junctions(g, x, d_raw, radius_fn, inside)
    _prune(g, radius_fn, o.prune_length)
    _merge_junctions(g, radius_fn, o.merge_length)
    _prune(g, radius_fn, o.prune_length)
    _place_junctions(g, x, d_raw, radius_fn, inside)
    return g, k


def _path_graph(g, c: Contracted, s, o):
    """Re-route the skeleton along minimal paths (VMTK-like): from the thickest endpoint of g,
    Dijkstra over the contracted mesh c with cost length / r^2 (r = distance to the surface s,
    tiny outside), keep the union of the paths to the other endpoints and rebuild the tree
    from it. Returns the new graph, or None if its endpoint or junction count differs from g's."""
    from scipy.sparse.csgraph import dijkstra
    x, mesh_edges, radius_fn, inside = c.x, c.mesh_edges, s.radius_fn, s.inside
    sk = g.skeleton()
    if sk.n_cycles:
        return None
    # a short terminal branch whose tip is much thicker than its junction is a piece of the
    # parent vessel hung on a junction that slid into a thinner branch (the tree took a short
    # cut through the branch bases): its tip is no vessel end, so no path is routed to it
    deg = sk.degree
    drop = np.zeros(len(g.points), bool)
    for ch in sk.branches:
        if deg[ch[0]] == 1 and deg[ch[-1]] >= 3:
            ch = ch[::-1]
        if not (deg[ch[-1]] == 1 and deg[ch[0]] >= 3):
            continue
        r_j, r_tip = radius_fn(g.points[[ch[0], ch[-1]]])
        if r_tip > 1.5 * r_j and _branch_length(g.points, ch) < 2.0 * r_tip:
            drop[ch[1:]] = True
    if drop.any():
        rest = _Graph(g.points, g.edges)
        rest.compact(~drop)
        sk = rest.skeleton()
    ends = sk.endpoints
    if len(ends) < 2:
        return None
    r_in = c.d_raw * inside(x)
    pos = r_in[r_in > 0]
    if not len(pos):
        return None
    floor = 0.05 * np.median(pos)
    a, b = mesh_edges[:, 0], mesh_edges[:, 1]
    cost = np.linalg.norm(x[a] - x[b], axis=1) / np.maximum(np.minimum(r_in[a], r_in[b]), floor) ** 2
    n = len(x)
    graph = coo_matrix((cost + 1e-300, (a, b)), shape=(n, n)).tocsr()
    graph = graph.maximum(graph.T)
    _, end_v = cKDTree(x).query(sk.points[ends])
    root = int(end_v[np.argmax(radius_fn(sk.points[ends]))])
    _, pred = dijkstra(graph, indices=root, return_predecessors=True)
    seen = np.zeros(n, bool)
    seen[root] = True
    pe = []
    for t in np.unique(end_v):
        cur = int(t)
        while not seen[cur]:
            prv = int(pred[cur])
            if prv < 0:
                return None  # unreachable endpoint
            pe.append((prv, cur))
            seen[cur] = True
            cur = prv
    if not pe:
        return None
    pe = np.asarray(pe, np.int64)
    ids = np.flatnonzero(seen)
    # the paths are curves already: cluster them finely, so that junctions closer than the
    # tree's cluster size (the arch branches of an aorta, ~1 radius apart) stay apart
    o2 = replace(o, cluster_size=o.path_cluster_size)
    # (and keep every cluster: a thin branch's short path has only a few vertices, none of them
    # a contraction straggler)
    try:
        g2, _ = _tree_graph(ids, pe, c, s, o2, 0, min_count=1)
    except _SingleCluster:  # the paths are shorter than one cluster: keep the tree
        return None
    sk2 = g2.skeleton()
    if len(sk2.endpoints) != len(ends) or len(sk2.junctions) != len(sk.junctions):
        return None
    return g2


def _place_junctions(g, x, d_raw, radius_fn, inside):
    """Move each junction to the contracted vertex nearby with the largest inscribed sphere
    (inside the surface): the cluster mean of a half-contracted bifurcation can sit on the
    carina or in the thinner branch."""
    sk = g.skeleton()
    if len(sk.junctions) == 0:
        return
    xtree = cKDTree(x)
    for jn in sk.junctions:
        pj = g.points[jn]
        nb_r = radius_fn(g.points[sk.neighbours[jn]]).max()
        reach = 2.0 * max(float(radius_fn(pj)[0]), float(nb_r))
        cand = np.asarray(xtree.query_ball_point(pj, reach), np.int64)
        if len(cand):
            cand = cand[inside(x[cand])]
        if len(cand):
            score = d_raw[cand] - 0.5 * np.linalg.norm(x[cand] - pj, axis=1)
            best = int(np.argmax(score))
            if score[best] > float(radius_fn(pj)[0]) or not inside(pj[None])[0]:
                g.points[jn] = x[cand[best]]


def _length_kept(x, vc) -> float:
    """How much of the surface's length the contraction kept: the 5-95 % range of the
    contracted vertices x (n, 3) along the main axis of the vertices vc (n, 3), over the same
    range of vc. A contraction to the skeleton keeps most of it (0.7 for a capped tube 4 radii
    long, whose caps contract in by about a radius each, near 1 for long vessels); a collapse
    along the vessel loses most of it."""
    c = vc.mean(0)
    _, vec = np.linalg.eigh(np.cov((vc - c).T))
    a = vec[:, -1]
    lo, hi = np.percentile(vc @ a, [5, 95])
    lo_x, hi_x = np.percentile(x @ a, [5, 95])
    return float((hi_x - lo_x) / max(hi - lo, 1e-300))


def _axis_graph(x, vc, fc, radius_fn, inside, samples, stree):
    """Skeleton of a tube about as long as wide, whose contraction fell into one cluster: a
    segment of half a radius on the surface's long axis (main axis of the area-weighted face
    centroids; the contracted cloud is no guide, it flattens into the mid-plane) through the
    medial point nearest the middle of the contracted vertices x (:func:`_extend_ends` grows
    it to the ends). A surface with no clear long axis (a sphere) raises ExtractionError."""
    p, w = vc[fc].mean(1), triangle_areas(vc, fc)
    c = np.average(p, axis=0, weights=w)
    val, vec = np.linalg.eigh(np.cov((p - c).T, aweights=w))
    ratio = val[-1] / max(val[-2], 1e-300)
    if ratio < 1.15:
        raise ExtractionError("the contracted surface fell into a single cluster and the surface has no "
                              f"long axis (variance ratio {ratio:.2f}): no tube found (is the input a "
                              "vessel surface? if so, raise TargetTriangles / --target-triangles)")
    axis = vec[:, -1] * np.sign(vec[np.argmax(np.abs(vec[:, -1])), -1])  # canonical sign
    c = x.mean(0)
    if not inside(c[None])[0]:
        c = vc.mean(0)
    c = _medial(c[None], np.zeros((0, 2), np.int64), samples, stree, inside=inside)[0]
    r = float(radius_fn(c)[0])
    return _Graph(c + np.outer([-0.25, 0.25], axis) * r, [[0, 1]])
