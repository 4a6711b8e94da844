"""Curve skeletons with radii from closed or open triangle surfaces (numpy/scipy only).

Pipeline (paper §2.1 and §4.1; Au et al. 2008, "Skeleton extraction by mesh contraction"):

1. :func:`clean_triangles` merges duplicate vertices, drops degenerate/duplicate triangles and
   keeps the largest connected piece.
2. :func:`cap_boundary_loops` closes every open end with a fan around the loop centroid.
3. :func:`contract_mesh` — implicit Laplacian contraction with (clamped) cotangent weights and
   attraction weights, in coordinates normalised by the bounding-box diagonal (unit-free),
   until the area has collapsed or stops falling (the best iterate is kept). If it kept less
   than half the surface's length or fell into a single cluster (obtuse slivers, e.g. a short
   tube subdivided and decimated back by the filter: clamping their negative cotangent makes
   the wall contract along the vessel), it is redone with each triangle's exact cotangents,
   scaled (``obtuse="scale"``). A tube about as long as wide that still gives one cluster gets
   a piece of its long axis.
4. Connectivity surgery: the contracted vertices are clustered at 1.5 local radii (a thick
   vessel's cluster does not swallow a thin branch; at 1 radius if that gives fewer than 6
   clusters: a short Y's branches), clusters sharing mesh edges are joined and
   the cluster graph is reduced to a minimum spanning tree (plus genus-many cycles). Points are
   pushed onto the medial axis (monotone ascent of the distance to the surface, never leaving
   the surface: :class:`InsideTest`), junctions go to the largest inscribed sphere nearby,
   stubs whose inscribed sphere stays inside the rest of the skeleton are pruned, close
   junctions merged. The tree is then re-routed along minimal paths of cost length / r^2 over
   the contracted mesh (like VMTK's centerlines) from its thickest end to its other ends (not
   to thick stubs hung on a thin junction), thinned at 0.5 local radii, and kept when that
   keeps its topology.
5. Ends: open ends end at their cap centres; closed ends are tracked on until the inscribed
   sphere touches the end cap (a tail stuck on the wall is dropped first). At the end, every
   endpoint with a cap plane (an open end's loop, or a flat cap face) is put at the cap's
   centroid with the cap's normal as its end direction (``caps``), so the mesh's inlet and
   outlets lie in the input's caps; a rounded end stops where the mesh's cap disc of 0.9 radii
   would leave the surface. Branches are
   smoothed, resampled at a spacing tied to the radius and pushed back onto the medial axis
   (optionally re-centred in their cross-sections; off by default); the radius of each point
   is its distance to the surface (KD-tree of vertices, edge midpoints and face centroids).

Robustness to the triangulation (benchmarks/skeleton_sensitivity.py): splitting quads along
the other diagonal, reordering or jittering the input must not change the answer. Every step
after the contraction is order-independent (stable sorts, seeds by decreasing radius), and
the steps that amplified the contraction's small triangulation-dependent differences (hard
slab centring, unconditional smoothing, the cluster tree through the branch bases of an
aortic arch) were replaced by monotone or path-based ones.

Units: any length unit; the skeleton is in the unit of the input vertices.

Modules: ``base`` (errors, options), ``surface_mesh`` (cleaning, loops, caps, genus, the inside
test), ``contraction`` (step 3), ``graph`` and ``surgery`` (step 4), ``ends`` and ``caps`` (step 5); the
Voronoi paths are :mod:`tubemesh.medial_paths`, the self-check :mod:`tubemesh.skeleton_check`.
This package holds the driver: both methods and the choice between them.
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
from scipy.sparse import coo_matrix, diags
from scipy.spatial import cKDTree

from ..medial_paths import covering_tree, interior_voronoi
from ..skeleton import Skeleton
from ..skeleton_check import check_skeleton
from .base import ExtractionError, ExtractionOptions, _SingleCluster
from .caps import CapCandidates, cap_candidates, ends_in_cap_planes
from .contraction import ContractionResult, contract_mesh, cotangent_laplacian
from .ends import _attach_caps, _end_radii, _extend_ends, _points_at, _reach_closed_ends, _resample_graph
from .graph import _center_points, _Graph, _medial, _merge_junctions, _prune, _tangents, _unkink
from .surface_mesh import (
    InsideTest,
    _diag,
    _edges,
    _surface_samples,
    boundary_loops,
    cap_boundary_loops,
    clean_triangles,
    inside_closed_surface,
    surface_genus,
    surface_topology,
    triangle_areas,
    unique_pairs,
)
from .surgery import Contracted, _axis_graph, _length_kept, _path_graph, _tree_graph

__all__ = ["InsideTest", "inside_closed_surface", "ExtractionError", "ExtractionOptions", "ContractionResult",
           "clean_triangles", "boundary_loops", "cap_boundary_loops", "cotangent_laplacian", "contract_mesh",
           "skeleton_from_triangles", "surface_genus", "surface_topology", "triangle_areas"]


@dataclass
class _Surface:
    """The surface an extraction works on, prepared once for both methods.

    vertices, faces:     (n, 3) float, (m, 3) int, cleaned, as passed (maybe decimated).
    closed_vertices, closed_faces: the same with every boundary loop capped (contraction input).
    caps, cap_radii:     (k,) int indices of the cap centres in closed_vertices, (k,) float.
    genus:               genus of the closed surface.
    inside:              InsideTest of the closed surface.
    fine_vertices, fine_faces: the full-resolution surface (distance_surface, or the above).
    samples, sample_tree: points on the fine surface and their KD-tree (distance queries).
    candidate_caps: the fine surface's open-end loops and triangle planes (caps.cap_candidates,
                         found once, on first use), where each method's ends are put in the cap planes.
    """

    vertices: np.ndarray
    faces: np.ndarray
    closed_vertices: np.ndarray
    closed_faces: np.ndarray
    caps: np.ndarray
    cap_radii: np.ndarray
    genus: int
    inside: InsideTest
    fine_vertices: np.ndarray
    fine_faces: np.ndarray
    samples: np.ndarray
    sample_tree: cKDTree

    @cached_property
    def candidate_caps(self) -> CapCandidates:
        return cap_candidates(self.fine_vertices, self.fine_faces)

    def radius_fn(self, p):
        """(k,) float distance of points (k, 3) to the fine surface."""
        return self.sample_tree.query(np.atleast_2d(p))[0]

    def approximate_distance(self, p):
        """radius_fn within 25 %, 2-3x faster on the Voronoi vertices (which are equidistant
        from several surface points by construction, the exact query's worst case)."""
        return self.sample_tree.query(np.atleast_2d(p), eps=0.25)[0]

    @classmethod
    def prepare(cls, vertices, faces, distance_surface=None) -> "_Surface":
        v, f = clean_triangles(vertices, faces)
        if len(f) < 20:
            raise ExtractionError(f"the surface has only {len(f)} usable triangles; a vessel needs hundreds")
        vd, fd = (v, f) if distance_surface is None else clean_triangles(*distance_surface, largest_only=False)
        samples = _surface_samples(vd, fd)
        vc, fc, caps, cap_r = cap_boundary_loops(v, f)
        return cls(v, f, vc, fc, caps, cap_r, surface_genus(vc, fc), InsideTest(vc, fc), vd, fd, samples,
                   cKDTree(samples))


def _contraction_graph(s: _Surface, o: ExtractionOptions) -> tuple:
    """Contraction and connectivity surgery (steps 3-4 of the module doc): (_Graph, details)."""
    vc, fc, radius_fn, inside = s.closed_vertices, s.closed_faces, s.radius_fn, s.inside
    samples, stree, genus = s.samples, s.sample_tree, s.genus
    nv = len(vc)
    ee = _edges(fc)
    adj = coo_matrix((np.ones(len(ee)), tuple(ee.T)), shape=(nv, nv)).tocsr()
    adj = adj.maximum(adj.T) + diags(np.ones(nv))
    adj = diags(1.0 / np.asarray(adj.sum(1)).ravel()) @ adj
    mesh_edges = unique_pairs(np.sort(ee, axis=1))

    def contract(**laplacian):
        c = contract_mesh(vc, fc, max_iterations=o.max_iterations, area_ratio=o.area_ratio, s_l=o.s_l,
                          wl0_factor=o.wl0_factor, **laplacian)
        d_raw = radius_fn(c.points)
        # smooth the radius estimate over the mesh so stragglers get their neighbourhood's size
        r = d_raw
        for _ in range(10):
            r = adj @ r
        return c, np.maximum(r, 0.05 * np.median(r)), d_raw

    con, rx, d_raw = contract()
    x = con.points
    c = Contracted(x, rx, d_raw, mesh_edges)
    contraction = "clamped"
    surgery = "tree"
    try:
        if _length_kept(x, vc) < o.min_length_kept:
            raise _SingleCluster("the contraction shortened the surface")
        g, k = _tree_graph(np.arange(len(x)), mesh_edges, c, s, o, genus)
    except _SingleCluster:
        # obtuse slivers (a decimated short tube): with their negative cotangent clamped away the
        # wall contracts along the vessel as fast as across it, down to a point. Contract again
        # with the triangles' exact (scaled) cotangents, which do not shorten the vessel
        con, rx, d_raw = contract(obtuse="scale", max_cot=o.sliver_max_cot)
        x = con.points
        c = Contracted(x, rx, d_raw, mesh_edges)
        contraction = "scaled"
        try:
            g, k = _tree_graph(np.arange(len(x)), mesh_edges, c, s, o, genus)
        except _SingleCluster:
            # a tube about as long as wide contracts to a blob shorter than one cluster: its
            # skeleton is a short piece of its long axis, grown to the ends below
            g, k, surgery = _axis_graph(x, vc, fc, radius_fn, inside, samples, stree), 1, "axis"
    if surgery == "tree":
        g2 = _path_graph(g, c, s, o)
        if g2 is not None:
            g, surgery = g2, "paths"
    details = dict(iterations=con.iterations, area_ratio=con.area_ratio, area_history=con.history, clusters=k,
                   surgery=surgery, contraction=contraction)
    return g, details


def _voronoi_graph(s: _Surface, o: ExtractionOptions) -> tuple:
    """Minimal paths over the interior Voronoi diagram of the fine surface
    (:mod:`tubemesh.medial_paths`), pruned and with close junctions merged: (_Graph, details)."""
    # the contraction's (maybe decimated) surface: the Delaunay tetrahedralisation of a full
    # patient surface costs 10-20x more and the self-check against the full one catches a
    # branch lost to the decimation
    graph = interior_voronoi(s.closed_vertices, s.inside, s.approximate_distance)
    tree = covering_tree(graph)
    used = np.zeros(len(graph.points), bool)
    used[tree.ravel()] = True
    g = _Graph(graph.points, tree)
    g.compact(used)
    _tidy(g, s.radius_fn, o)
    return g, dict(surgery="voronoi", voronoi_vertices=int(len(graph.points)))


def _tidy(g: _Graph, radius_fn, o: ExtractionOptions, protect=()):
    """Prune stubs, merge close junctions, prune again (the stubs a merge leaves)."""
    _prune(g, radius_fn, o.prune_length, protect=protect)
    _merge_junctions(g, radius_fn, o.merge_length)
    _prune(g, radius_fn, o.prune_length, protect=protect)


def _finish(g: _Graph, s: _Surface, o: ExtractionOptions, name: str, tidy_ends: bool = False) -> tuple:
    """Ends, resampling, centring and radii (step 5 of the module doc): (Skeleton, details).
    tidy_ends: prune and merge again once the ends are tracked to the caps (the Voronoi
    paths fork at a flat cap's rim; tracked on, both prongs end at the same cap)."""
    radius_fn, inside, samples, stree = s.radius_fn, s.inside, s.samples, s.sample_tree
    vc, caps = s.closed_vertices, s.caps
    ncomp = g.skeleton().n_components
    attached, cap_set = _attach_caps(g, vc[caps] if len(caps) else np.zeros((0, 3)), s.cap_radii, _diag(vc))
    extended = 0
    if o.extend_ends:
        extended, cap_set = _extend_ends(g, cap_set, radius_fn, inside, samples, stree)
    if tidy_ends:
        _tidy(g, radius_fn, o, protect=cap_set)
        cap_set = _points_at(g, vc[caps], _diag(vc))   # the tidying renumbers the points
    p, e, cap_nodes = _resample_graph(g, cap_set, radius_fn, o)

    # re-centre in the cross-sections (away from junctions), then radii
    degree = np.bincount(e.ravel(), minlength=len(p))
    fixed = np.zeros(len(p), bool)
    fixed[cap_nodes] = True
    fixed[degree >= 3] = True
    p = _medial(p, e, samples, stree, iterations=15, fixed=fixed, inside=inside)
    if o.center:
        a_f = triangle_areas(s.fine_vertices, s.fine_faces)
        cent_samples = s.fine_vertices[s.fine_faces].mean(1)
        cent_tree = cKDTree(cent_samples)
        junc = np.flatnonzero(degree >= 3)
        movable = degree <= 2
        movable[cap_nodes] = False
        for _ in range(3):
            r = radius_fn(p)
            if len(junc):
                dj, ij = cKDTree(p[junc]).query(p)
                movable_now = movable & (dj > 1.5 * r[junc][ij])
            else:
                movable_now = movable
            p = _center_points(p, _tangents(p, e), cent_samples, a_f, cent_tree, r, movable_now)
    p = _unkink(p, e, fixed=fixed, max_turn=o.max_turn, radius_fn=radius_fn)
    radii = radius_fn(p)
    # near a closed end the distance to the surface is the distance to the cap: keep the
    # radius of the first point (from the end) whose sphere no longer touches the cap
    radii = _end_radii(p, e, radii, cap_nodes)
    radii = np.maximum(radii, 1e-6 * _diag(s.vertices))
    sk, caps = ends_in_cap_planes(Skeleton(p, radii, e, name=name), s.fine_vertices, s.fine_faces,
                                  s.candidate_caps)
    placed = np.union1d(cap_nodes, np.array(sorted(caps), np.int64))     # on the surface: not tested
    sk = _reach_closed_ends(sk, inside, placed).validate()
    check = check_skeleton(sk, s.fine_vertices, s.fine_faces, inside, radius_fn, caps=len(s.caps),
                           caps_attached=attached, exempt=placed, surface_loops=s.genus)
    return sk, dict(caps_attached=attached, graph_components=int(ncomp), ends_extended=int(extended),
                    ends_on_caps=len(caps), check=check)


def _better(a: dict, b: dict) -> bool:
    """Is extraction a's self-check better than b's? Passing beats failing; then fewer points
    and chords outside, then less uncovered surface."""
    ca, cb = a["check"], b["check"]
    key = (lambda c: (not c.ok, c.points_outside + c.chords_outside, round(c.uncovered_share, 3)))
    return key(ca) < key(cb)


def skeleton_from_triangles(vertices, faces, options: ExtractionOptions | None = None,
                            name: str = "skeleton", info: dict | None = None,
                            distance_surface: tuple | None = None, progress=None) -> Skeleton:
    """Curve skeleton with radii of a triangle surface (closed, or open-ended: ends are capped).

    vertices: (n, 3) float in any unit; faces: (m, 3) int. Returns a validated
    :class:`~tubemesh.skeleton.Skeleton` in the same unit; radius = distance to the surface.
    options.method: "contraction", "voronoi" or "auto" (the contraction, then the Voronoi
    paths where the contraction's self-check fails; the better of the two by
    :func:`tubemesh.skeleton_check.check_skeleton` is kept).
    If info is a dict, it is filled with diagnostics (method, iterations, area ratio, caps,
    genus, the self-check, ...).
    distance_surface: optional (vertices, faces) of a finer version of the same surface (e.g.
    before decimation) used for radii, centring, the Voronoi paths and the self-check; the
    contraction runs on (vertices, faces).
    progress: optional callable(stage: str, fraction: float), called after each method's
    graph and after its ends.
    """
    o = options or ExtractionOptions()
    report = progress or (lambda stage, fraction: None)
    s = _Surface.prepare(vertices, faces, distance_surface)
    methods = ("contraction", "voronoi") if o.method == "auto" else (o.method,)
    if o.method == "auto" and s.genus > 0 and o.keep_cycles:
        methods = ("contraction",)  # the Voronoi paths make a tree: they would lose the loops
    best = None
    for i, method in enumerate(methods):
        g, details = (_contraction_graph if method == "contraction" else _voronoi_graph)(s, o)
        report(method, 0.4 + 0.5 * i / len(methods))
        sk, finish = _finish(g, s, o, name, tidy_ends=method == "voronoi")
        details.update(finish, method=method)
        report("ends", 0.5 + 0.5 * i / len(methods))
        if best is None or _better(details, best[1]):
            best = (sk, details)
        if best[1]["check"].ok:
            break
    sk, details = best
    if info is not None:
        check = details.pop("check")
        info.update(details, caps=int(len(s.caps)), genus=int(s.genus), triangles=int(len(s.faces)),
                    **check.summary())
        if not check.ok:
            info.setdefault("warnings", []).extend(f"skeleton self-check: {p}" for p in check.problems())
    return sk
