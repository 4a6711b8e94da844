"""A curve skeleton as minimal paths over the interior Voronoi diagram of a closed surface.

The second skeleton method of :mod:`tubemesh.extraction`, after the mesh contraction. Like
VMTK's centerlines (Antiga et al. 2003) it works on the vertices of the Voronoi diagram of the
surface points that lie inside the surface: they approximate the medial axis, each with the
radius of its maximal inscribed sphere. Paths between them minimise length / r^2, so they
run along the vessel's axis. Which paths to take is decided like TEASAR (Sato et al. 2000,
the method of kimimaro): from a root at one end of the vessel, take the path to the Voronoi
vertex farthest from the root that no path covers yet, cover everything within
``cover_scale`` inscribed radii of that path, and repeat until every vertex is covered. All
paths come from one shortest-path tree, so their union is a tree whose branches meet at the
junctions; every part of the vessel wider than the cover ends up in it, so no branch is lost,
and the path vertices lie inside the surface by construction.

Units: any length unit; the output is in the unit of the input vertices.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components, dijkstra
from scipy.spatial import Delaunay, cKDTree

__all__ = ["MedialGraph", "interior_voronoi", "covering_tree"]

#: Voronoi vertices farther than this many inscribed radii from every path are uncovered
#: (kimimaro's default invalidation scale). Below ~1.2 the wall's own Voronoi vertices beside
#: the axis start spurs; above 2 side branches shorter than a parent radius vanish.
COVER_SCALE = 1.5

#: a Voronoi vertex can be a path's target only where two of its tetrahedron's corners, seen
#: from the circumcentre, lie at least this many degrees apart (the theta-medial axis of
#: Foskey et al. 2003): on the axis of a tube the sphere touches opposite walls (180 deg);
#: near a wall, a flat cap's rim or a bump it touches one patch of the surface, and targets
#: there would grow spurs. Scale-free, so a thin branch counts as much as its parent. Paths
#: may still pass any interior vertex: the filtered set alone falls apart near flat caps
MEDIAL_ANGLE = 120.0

#: a medial vertex whose sphere is below SIGNIFICANT_SHARE of a larger medial sphere u within
#: DOMINANCE_SCALE r_u is no target either: the flat caps' rims and corners lie outside
#: the spheres of the vessel's axis but inside their cover, and their tiny spheres touch the
#: crease on both sides. A branch thinner than this share of its parent keeps its targets
#: beyond the parent's cover
SIGNIFICANT_SHARE = 0.25
#: (2, not COVER_SCALE: a flat cap wider than the vessel before it has its rim corners up to
#: ~1.6 radii from the last axis sphere)
DOMINANCE_SCALE = 2.0

#: at most this many paths: a vessel tree has tens of ends; a surface giving more is noise.
MAX_PATHS = 400


@dataclass
class MedialGraph:
    """Interior Voronoi vertices of a closed surface and the Delaunay adjacency between them.

    points: (k, 3) float, Voronoi vertices (circumcentres of Delaunay tetrahedra) inside the
            surface, in the surface's unit.
    radii:  (k,) float, distance of each to the surface (inscribed sphere radius).
    edges:  (e, 2) int, pairs of tetrahedra sharing a face, both with an interior centre.
    medial: (k,) bool, on the theta-medial axis (see MEDIAL_ANGLE): may be a path's target.
    """

    points: np.ndarray
    radii: np.ndarray
    edges: np.ndarray
    medial: np.ndarray

    def validate(self) -> "MedialGraph":
        if len(self.points) == 0:
            raise ValueError("no Voronoi vertex lies inside the surface (is it closed?)")
        if len(self.radii) != len(self.points) or not (self.radii > 0).all():
            bad = int(np.argmin(self.radii)) if len(self.radii) else 0
            raise ValueError(f"Voronoi vertex {bad} has no positive radius")
        return self


def _circumcentres(corners) -> tuple:
    """corners (t, 4, 3) float -> (centres (t, 3) float, ok (t,) bool: not flat)."""
    a = corners[:, 0]
    rows = corners[:, 1:] - a[:, None]                       # (t, 3, 3)
    rhs = 0.5 * np.einsum("tij,tij->ti", rows, rows)
    scale = np.abs(rows).max(axis=(1, 2)) ** 3
    ok = np.abs(np.linalg.det(rows)) > 1e-10 * np.maximum(scale, 1e-300)
    centres = np.full(a.shape, np.nan)
    centres[ok] = a[ok] + np.linalg.solve(rows[ok], rhs[ok][..., None])[..., 0]
    return centres, ok


def _spread(corners, centres) -> np.ndarray:
    """(t,) float: the smallest cosine between two corners (t, 4, 3) seen from centres (t, 3)."""
    u = corners - centres[:, None]
    u /= np.maximum(np.linalg.norm(u, axis=2, keepdims=True), 1e-300)
    cos = np.einsum("tid,tjd->tij", u, u)
    return cos.reshape(len(u), -1).min(axis=1)


def interior_voronoi(vertices, inside, distance) -> MedialGraph:
    """The interior part of the Voronoi diagram of the surface points.

    vertices: (n, 3) float, points of a closed surface; inside: callable (k, 3) -> (k,) bool,
    the point-in-surface test; distance: callable (k, 3) -> (k,) float, distance to the
    surface (not the circumradius: near a flat cap's rim the sphere through four rim vertices
    is much larger than the distance to the triangles between them). Only the largest connected piece of the interior graph is kept (pieces cut off
    by a tetrahedron whose centre falls outside are specks of a few vertices).
    """
    tri = Delaunay(np.asarray(vertices, float))
    corners = tri.points[tri.simplices]
    centres, ok = _circumcentres(corners)
    lo, hi = tri.points.min(axis=0), tri.points.max(axis=0)
    ok[ok] = np.all((centres[ok] >= lo) & (centres[ok] <= hi), axis=1)   # cheap before the inside test
    medial = np.zeros(len(ok), bool)
    medial[ok] = _spread(corners[ok], centres[ok]) < np.cos(np.radians(MEDIAL_ANGLE))
    keep = ok.copy()
    keep[ok] = inside(centres[ok])
    idx = np.flatnonzero(keep)
    new = -np.ones(len(keep), np.int64)
    new[idx] = np.arange(len(idx))
    a = np.repeat(np.arange(len(keep)), 4)
    b = tri.neighbors.ravel()
    pair = (b > a) & keep[a] & keep[np.maximum(b, 0)]
    edges = np.c_[new[a[pair]], new[b[pair]]]
    points = centres[idx]
    n = len(points)
    if n == 0:
        return MedialGraph(points, np.zeros(0), edges, np.zeros(0, bool)).validate()
    _, label = connected_components(coo_matrix((np.ones(len(edges)), tuple(edges.T)), shape=(n, n)),
                                    directed=False)
    big = label == np.argmax(np.bincount(label))
    renum = np.cumsum(big) - 1
    edges = renum[edges[big[edges[:, 0]] & big[edges[:, 1]]]]
    points = points[big]
    radii = np.maximum(distance(points), 1e-300)
    return MedialGraph(points, radii, edges, medial[idx][big]).validate()


def _dominated(points, radii, candidates, scale, share) -> np.ndarray:
    """(k,) bool: vertices whose sphere is below share of a larger one u of candidates with
    |v - u| < scale r_u. The larger spheres u are thinned greedily (widest first, one
    per quarter radius) so each vertex is tested against a few dozen of them."""
    order = np.argsort(-radii[candidates], kind="stable")
    seeds_at = points[candidates][order]
    seed_r = radii[candidates][order]
    tree = cKDTree(points)
    free = np.ones(len(order), bool)
    seed_tree = cKDTree(seeds_at)
    out = np.zeros(len(points), bool)
    for i in range(len(order)):   # greedy thinning: each seed depends on the ones before
        if not free[i]:
            continue
        free[seed_tree.query_ball_point(seeds_at[i], 0.25 * seed_r[i])] = False
        near = np.asarray(tree.query_ball_point(seeds_at[i], scale * seed_r[i]), np.int64)
        out[near[radii[near] < share * seed_r[i]]] = True
    return out


def _graph(n, edges, weights):
    g = coo_matrix((weights + 1e-300, tuple(edges.T)), shape=(n, n)).tocsr()
    return g.maximum(g.T)


def _trace(pred, target, in_tree) -> list:
    """Vertices from target back along the predecessor tree up to the first one in in_tree
    (which ends the list); marks them in_tree. A loop over the steps of one path: a path is
    a 1D chain, and each step depends on the one before."""
    path = [int(target)]
    cur = int(target)
    while not in_tree[cur]:
        in_tree[cur] = True
        cur = int(pred[cur])
        if cur < 0:
            break
        path.append(cur)
    return path


def covering_tree(graph: MedialGraph, root=None, cover_scale: float = COVER_SCALE) -> np.ndarray:
    """Edges (m, 2) int between graph.points: the union of the minimal paths (cost length / r^2)
    from the root to the medial vertices that no earlier path covers, farthest (in path length
    from the root) first; a vertex v is covered once |v - p| + r(v) <= cover_scale * R(p) for a path
    point p, R(p) the radius of the largest path sphere that contains p.

    root: index of the start vertex; default: the target farthest from the widest vertex, at
    one end of the vessel.
    """
    n = len(graph.points)
    e = graph.edges
    length = np.linalg.norm(graph.points[e[:, 0]] - graph.points[e[:, 1]], axis=1)
    plain = _graph(n, e, length)
    # only medial vertices that no larger sphere dominates are targets (or the root)
    candidate = graph.medial & ~_dominated(graph.points, graph.radii, np.flatnonzero(graph.medial),
                                           DOMINANCE_SCALE, SIGNIFICANT_SHARE)
    if root is None:
        from_widest = dijkstra(plain, indices=int(np.argmax(graph.radii)))
        root = int(np.argmax(np.where(np.isfinite(from_widest) & candidate, from_widest, -1.0)))
    from_root = dijkstra(plain, indices=root)
    cost = length / np.minimum(graph.radii[e[:, 0]], graph.radii[e[:, 1]]) ** 2
    _, pred = dijkstra(_graph(n, e, cost), indices=root, return_predecessors=True)
    vertex_tree = cKDTree(graph.points)
    covered = ~np.isfinite(from_root) | ~candidate
    in_tree = np.zeros(n, bool)
    in_tree[root] = True

    def cover(ids):
        # each path point covers with the largest path sphere that contains it: near a flat
        # cap the spheres shrink to the distance to the cap, and the rest of the cap's rim
        # would stay uncovered and fork the end
        pts = graph.points[ids]
        holders = cKDTree(pts).query_ball_point(pts, graph.radii[ids])
        held = np.concatenate([np.asarray(h, np.int64) for h in holders])
        holder = np.repeat(np.arange(len(ids)), [len(h) for h in holders])
        r_eff = graph.radii[ids].copy()
        np.maximum.at(r_eff, held, graph.radii[ids][holder])
        reach = cover_scale * r_eff
        # v is covered when its sphere lies inside p's enlarged one: a bulge wider than the
        # vessel (a rounded end, an aneurysm) is not, though its centre is near the axis
        hits = vertex_tree.query_ball_point(pts, reach)
        owner = np.repeat(np.arange(len(ids)), [len(h) for h in hits])
        near = np.concatenate([np.asarray(h, np.int64) for h in hits])
        inner = np.linalg.norm(graph.points[near] - pts[owner], axis=1) + graph.radii[near] <= reach[owner]
        covered[near[inner]] = True

    cover(np.array([root]))
    edges = []
    for _ in range(MAX_PATHS):
        if covered.all():
            break
        target = int(np.argmax(np.where(covered, -1.0, from_root)))
        path = _trace(pred, target, in_tree)
        edges.extend(zip(path[1:], path[:-1]))
        cover(np.asarray(path, np.int64))
        covered[target] = True
    return np.asarray(edges, np.int64).reshape(-1, 2)
