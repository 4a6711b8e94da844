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
   sphere touches the end cap (a tail stuck on the wall is dropped first). Branches are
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
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np
from scipy.sparse import coo_matrix, diags
from scipy.sparse.csgraph import connected_components, minimum_spanning_tree
from scipy.sparse.linalg import splu
from scipy.spatial import cKDTree

from .medial_paths import covering_tree, interior_voronoi
from .options import SkeletonOptions
from .skeleton import Skeleton, SkeletonError
from .skeleton_check import check_skeleton

__all__ = ["InsideTest", "inside_closed_surface", "ExtractionError", "ExtractionOptions", "ContractionResult", "clean_triangles",
           "boundary_loops", "cap_boundary_loops", "cotangent_laplacian", "contract_mesh",
           "skeleton_from_triangles", "surface_genus", "surface_topology", "triangle_areas"]


class ExtractionError(SkeletonError):
    """The surface cannot be turned into a skeleton; the message says why and what to change."""


class _SingleCluster(ExtractionError):
    """The contracted vertices fell into one cluster (see :func:`_tree_graph`)."""


@dataclass
class ExtractionOptions:
    """Parameters of :func:`skeleton_from_triangles` (all lengths relative to the local radius).

    spacing:        distance between consecutive output skeleton points, in local radii.
    prune_length:   terminal branches that stick out of their parent vessel by less than
                    prune_length local radii are removed as contraction artefacts.
    prune_mode:     "ball" (the tip's inscribed sphere vs the junction's sphere) or "length"
                    (branch length minus the junction radius).
    merge_length:   junctions closer than merge_length times their radius are merged.
    cluster_size:   radius of the clusters of contracted vertices, in local radii.
    max_iterations: contraction iterations at most.
    area_ratio:     contraction stops once area / initial area falls below this.
    s_l:            growth factor of the contraction weight per iteration.
    wl0_factor:     initial contraction weight, times 1 / (10 sqrt(mean triangle area)).
    junction_ball:  branch points closer to a junction than junction_ball times its radius are
                    replaced by a straight segment before resampling.
    max_turn:       points where the skeleton turns by more than this many degrees are smoothed.
    radius_weighted_tree: weight cluster-graph edges by length / inscribed radius ** power
                    (True) or by length only (default: measured more robust on the case set;
                    the weighted tree avoids carina bridges on some decimated surfaces but can
                    merge junctions closer than a radius).
    radius_weight_power: the power above.
    surgery:        "tree" (minimum spanning tree of the clusters of all contracted vertices) or
                    "paths" (then re-routed along minimal paths of cost length / r^2 between the
                    tree's endpoints, kept when the endpoint and junction counts are unchanged).
    path_cluster_size: cluster size (local radii) used to thin the minimal paths into a tree.
    extend_ends:    track endpoints of closed ends on until their inscribed sphere touches the
                    end cap (contraction leaves them short of it).
    sliver_max_cot: if the contraction (cotangents clamped to [0, 5]) collapses the surface into
                    a single cluster, it is redone with each triangle's exact cotangents scaled
                    to at most this magnitude (see :func:`cotangent_laplacian`, obtuse="scale").
                    So it is too if it kept less than min_length_kept of the surface's length
                    (5-95 % range along the main axis; see :func:`_length_kept`).
    keep_cycles:    keep genus-many cycles (True) or always return a tree (False).
    center:         re-centre the resampled points in their local cross-sections (area centroid
                    of the face centroids in a thin slab). Off by default: it pulls the medial
                    points off the axis near junctions and in coarse or curved tubes, and which
                    face centroids fall into the slab depends on how the quads are split
                    (benchmarks/skeleton_sensitivity.py: SynthAorta 003 with VTK 9.2's
                    triangulation 0.20 local radii from the authors' axis with it, 0.07 without).
    method:         "auto", "contraction" or "voronoi" (see :func:`skeleton_from_triangles`).
    embedding:      "contracted" (cluster mean of the contracted vertices) or "original"
                    (centroid of the original positions of the absorbed vertices).
    """

    spacing: float = SkeletonOptions.spacing              # the user options' defaults (tubemesh.options)
    prune_length: float = SkeletonOptions.prune_length
    merge_length: float = 0.5
    cluster_size: float = 1.5
    max_iterations: int = 30
    area_ratio: float = 1e-4
    s_l: float = 2.0
    keep_cycles: bool = True
    center: bool = False
    embedding: str = "contracted"
    prune_mode: str = "ball"
    wl0_factor: float = 1.0
    junction_ball: float = 1.0
    max_turn: float = 40.0
    radius_weighted_tree: bool = False
    radius_weight_power: float = 0.5
    surgery: str = "paths"
    path_cluster_size: float = 0.5
    extend_ends: bool = True
    sliver_max_cot: float = 1000.0
    min_length_kept: float = 0.5
    few_clusters: int = 6
    short_cluster_size: float = 1.0
    method: str = SkeletonOptions.method


@dataclass
class ContractionResult:
    """Output of :func:`contract_mesh`.

    points:     (n, 3) float, contracted vertex positions (input unit).
    iterations: number of solves done.
    area_ratio: final surface area / initial surface area.
    history:    area ratio after each iteration.
    """

    points: np.ndarray
    iterations: int
    area_ratio: float
    history: list = field(default_factory=list)


# --------------------------------------------------------------------------- mesh basics
def triangle_areas(vertices, faces) -> np.ndarray:
    """(m,) float, area of each triangle. vertices (n,3) float, faces (m,3) int."""
    v = vertices[faces]
    return 0.5 * np.linalg.norm(np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0]), axis=1)


def _diag(vertices) -> float:
    d = float(np.linalg.norm(vertices.max(0) - vertices.min(0)))
    if not np.isfinite(d) or d <= 0:
        raise ExtractionError("the surface has zero size (all vertices coincide)")
    return d


def clean_triangles(vertices, faces, merge_tol: float = 1e-7, largest_only: bool = True):
    """Merge duplicate vertices, drop degenerate/duplicate triangles and unused vertices.

    vertices: (n, 3) float; faces: (m, 3) int. merge_tol is relative to the bounding-box
    diagonal. With largest_only the largest connected piece (by triangle count) is kept.
    Returns (vertices (n', 3) float, faces (m', 3) int64), both in a canonical order (vertices
    by rounded position, faces lexicographically), independent of the input's order.
    """
    v = np.asarray(vertices, float).reshape(-1, 3)
    f = np.asarray(faces, np.int64).reshape(-1, 3)
    if len(f) == 0:
        raise ExtractionError("the surface has no triangles")
    if not np.isfinite(v).all():
        raise ExtractionError("the surface has non-finite vertex coordinates")
    diag = _diag(v)
    key = np.round((v - v.min(0)) / (merge_tol * diag)).astype(np.int64)
    _, first, inv = np.unique(key, axis=0, return_index=True, return_inverse=True)
    inv = inv.reshape(-1)
    f = inv[f]
    v = v[first]
    f = f[(f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 0] != f[:, 2])]
    f = f[triangle_areas(v, f) > (1e-12 * diag) ** 2]
    _, keep = np.unique(np.sort(f, axis=1), axis=0, return_index=True)
    f = f[np.sort(keep)]
    # canonical face order (vertices are already ordered by position): each face starts at its
    # smallest index (orientation kept), faces sorted, so the input's order cannot matter
    rot = np.argmin(f, axis=1)
    f = np.take_along_axis(f, (np.arange(3)[None, :] + rot[:, None]) % 3, axis=1)
    f = f[np.lexsort((f[:, 2], f[:, 1], f[:, 0]))]
    if len(f) == 0:
        raise ExtractionError("the surface has only degenerate triangles")
    if largest_only:
        n = len(v)
        e = np.concatenate([f[:, [0, 1]], f[:, [1, 2]]])
        ncomp, lab = connected_components(coo_matrix((np.ones(len(e)), tuple(e.T)), shape=(n, n)), directed=False)
        if ncomp > 1:
            counts = np.bincount(lab[f[:, 0]], minlength=ncomp)
            f = f[lab[f[:, 0]] == np.argmax(counts)]
    used = np.unique(f)
    new = -np.ones(len(v), np.int64)
    new[used] = np.arange(len(used))
    return v[used], new[f]


def _edges(faces):
    """Half-edges (3m, 2) in face order: (f0,f1), (f1,f2), (f2,f0) for each face."""
    return np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])


def boundary_loops(faces, n_vertices=None):
    """Boundary half-edges and their loop label.

    faces: (m, 3) int. Returns (half_edges (b, 2) int in face orientation, labels (b,) int
    loop id 0..k-1). A boundary edge belongs to exactly one triangle.
    """
    he = _edges(np.asarray(faces, np.int64))
    key = np.sort(he, axis=1)
    _, inv, counts = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    inv = inv.reshape(-1)
    b = he[counts[inv] == 1]
    if len(b) == 0:
        return b, np.zeros(0, np.int64)
    n = int(n_vertices if n_vertices is not None else faces.max() + 1)
    _, lab = connected_components(coo_matrix((np.ones(len(b)), tuple(b.T)), shape=(n, n)), directed=False)
    _, labels = np.unique(lab[b[:, 0]], return_inverse=True)
    return b, labels.reshape(-1)


def cap_boundary_loops(vertices, faces):
    """Close each boundary loop with a fan of triangles around the loop centroid.

    Returns (vertices (n+k, 3), faces (m+b, 3), centres (k,) int indices of the new centre
    vertices, one per loop, and loop_radius (k,) float mean distance of the loop to its centre).
    """
    v = np.asarray(vertices, float)
    f = np.asarray(faces, np.int64)
    b, lab = boundary_loops(f, len(v))
    k = int(lab.max()) + 1 if len(lab) else 0
    if k == 0:
        return v, f, np.zeros(0, np.int64), np.zeros(0)
    # centroid weighted by edge length (robust to uneven sampling of the rim)
    mid = 0.5 * (v[b[:, 0]] + v[b[:, 1]])
    w = np.linalg.norm(v[b[:, 1]] - v[b[:, 0]], axis=1)
    wsum = np.bincount(lab, w, minlength=k)
    c = np.stack([np.bincount(lab, w * mid[:, d], minlength=k) for d in range(3)], 1) / wsum[:, None]
    rad = np.bincount(lab, w * np.linalg.norm(mid - c[lab], axis=1), minlength=k) / wsum
    centres = len(v) + np.arange(k)
    fan = np.c_[b[:, 1], b[:, 0], centres[lab]]  # reversed: consistent with the neighbour face
    return np.vstack([v, c]), np.vstack([f, fan]), centres, rad


def surface_genus(vertices, faces) -> int:
    """Genus of a closed connected triangle surface from its Euler characteristic."""
    f = np.asarray(faces, np.int64)
    n_v = len(np.unique(f))
    n_e = len(np.unique(np.sort(_edges(f), axis=1), axis=0))
    chi = n_v - n_e + len(f)
    return max(0, (2 - chi) // 2)


def surface_topology(vertices, faces) -> tuple:
    """(connected pieces, boundary loops, genus after capping the loops) of a triangle surface
    vertices (n, 3) float, faces (m, 3) int: what a decimation must not change."""
    v, f = clean_triangles(vertices, faces, largest_only=False)
    n = len(v)
    e = np.concatenate([f[:, [0, 1]], f[:, [1, 2]]])
    pieces, _ = connected_components(coo_matrix((np.ones(len(e)), tuple(e.T)), shape=(n, n)), directed=False)
    _, loops = boundary_loops(f, n)
    vc, fc, _, _ = cap_boundary_loops(v, f)
    return int(pieces), int(loops.max() + 1 if len(loops) else 0), surface_genus(vc, fc)


def _expand_ranges(starts, counts):
    """Concatenate arange(s, s + c) for each (s, c); returns (values, owner index)."""
    owner = np.repeat(np.arange(len(counts)), counts)
    offsets = np.arange(int(counts.sum())) - np.repeat(np.cumsum(counts) - counts, counts)
    return np.repeat(starts, counts) + offsets, owner


class InsideTest:
    """Point-in-closed-surface test, orientation-free: parity of the crossings of rays along
    +x, +y and +z (majority vote). The triangles are binned once on a grid x grid raster of
    the plane orthogonal to each ray, so each query point only meets its cell's triangles.

    vertices (n, 3), faces (m, 3); call with points (k, 3) -> (k,) bool.
    """

    def __init__(self, vertices, faces, grid: int = 48):
        self.tri = np.asarray(vertices, float)[np.asarray(faces, np.int64)]  # (m, 3, 3)
        self.lo, self.hi = self.tri.min(1), self.tri.max(1)
        self.box_lo, self.box_hi = self.lo.min(0), self.hi.max(0)
        self.size = np.maximum(self.box_hi - self.box_lo, 1e-300)
        self.grid = grid
        self.bins = []
        for axis in range(3):
            a1, a2 = (axis + 1) % 3, (axis + 2) % 3
            i0, i1 = self._cell(self.lo[:, a1], a1), self._cell(self.hi[:, a1], a1)
            j0, j1 = self._cell(self.lo[:, a2], a2), self._cell(self.hi[:, a2], a2)
            ti, tri_of_i = _expand_ranges(i0, i1 - i0 + 1)
            tj, row = _expand_ranges(j0[tri_of_i], (j1 - j0 + 1)[tri_of_i])
            c_id = ti[row] * grid + tj
            order = np.argsort(c_id, kind="stable")
            bounds = np.searchsorted(c_id[order], np.arange(grid * grid + 1))
            self.bins.append((tri_of_i[row][order], bounds))

    def _cell(self, c, ax):
        return np.clip(((c - self.box_lo[ax]) / self.size[ax] * self.grid).astype(np.int64), 0, self.grid - 1)

    def __call__(self, points) -> np.ndarray:
        p = np.atleast_2d(np.asarray(points, float))
        tri, lo, hi = self.tri, self.lo, self.hi
        votes = np.zeros(len(p), np.int64)
        for axis in range(3):
            a1, a2 = (axis + 1) % 3, (axis + 2) % 3
            t_sorted, bounds = self.bins[axis]
            pc = self._cell(p[:, a1], a1) * self.grid + self._cell(p[:, a2], a2)
            in_box = ((p[:, a1] >= self.box_lo[a1]) & (p[:, a1] <= self.box_hi[a1])
                      & (p[:, a2] >= self.box_lo[a2]) & (p[:, a2] <= self.box_hi[a2]))
            cnt = np.where(in_box, bounds[pc + 1] - bounds[pc], 0)
            idx, k = _expand_ranges(bounds[pc], cnt)
            if len(idx) == 0:
                continue
            m = t_sorted[idx]
            q = p[k]
            keep = ((lo[m, a1] <= q[:, a1]) & (hi[m, a1] >= q[:, a1]) & (lo[m, a2] <= q[:, a2])
                    & (hi[m, a2] >= q[:, a2]) & (hi[m, axis] >= q[:, axis]))
            k, m, q = k[keep], m[keep], q[keep]
            # 2D barycentric test in the plane orthogonal to the ray, then the crossing side
            t = tri[m]
            y = q[:, [a1, a2]]
            a, b, c = t[:, 0][:, [a1, a2]], t[:, 1][:, [a1, a2]], t[:, 2][:, [a1, a2]]
            det = (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (c[:, 0] - a[:, 0]) * (b[:, 1] - a[:, 1])
            ok = np.abs(det) > 1e-300
            det = np.where(ok, det, 1.0)
            l1 = ((y[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (c[:, 0] - a[:, 0]) * (y[:, 1] - a[:, 1])) / det
            l2 = ((b[:, 0] - a[:, 0]) * (y[:, 1] - a[:, 1]) - (y[:, 0] - a[:, 0]) * (b[:, 1] - a[:, 1])) / det
            l0 = 1 - l1 - l2
            hit = ok & (l0 >= 0) & (l1 >= 0) & (l2 >= 0)
            xa = l0 * t[:, 0, axis] + l1 * t[:, 1, axis] + l2 * t[:, 2, axis]
            hit &= xa > q[:, axis]
            votes += np.bincount(k[hit], minlength=len(p)) % 2
        return votes >= 2


def inside_closed_surface(points, vertices, faces) -> np.ndarray:
    """(k,) bool: is each point inside the closed triangle surface (see :class:`InsideTest`)?"""
    return InsideTest(vertices, faces)(points)


# ------------------------------------------------------------------------- contraction
def cotangent_laplacian(vertices, faces, max_cot: float = 5.0, obtuse: str = "clamp"):
    """Symmetric cotangent weight matrix L (n, n) csr with L_ij = cot a + cot b, L_ii = -sum.

    Robust: cotangents come from dot/|cross| with the cross product floored relative to the
    edge lengths (degenerate triangles give finite values). obtuse="clamp" (default) clamps
    each cotangent to [0, max_cot] (obtuse angles do not produce negative weights).
    obtuse="scale" instead scales the three cotangents of a triangle together so that none
    exceeds max_cot in magnitude: each triangle still pulls its vertices along its exact area
    gradient, only less hard, and an obtuse triangle keeps its negative weight. That weight
    cancels the pull of the other two along an obtuse sliver; clamped away, a wall of slivers
    (quadric decimation of a cylinder leaves triangles 8 radii long) contracts along the
    vessel as fast as across it and a short tube collapses to a point.
    """
    v = np.asarray(vertices, float)
    f = np.asarray(faces, np.int64)
    n = len(v)
    cots = []
    for i, j, k in ((0, 1, 2), (1, 2, 0), (2, 0, 1)):
        a = v[f[:, j]] - v[f[:, i]]
        b = v[f[:, k]] - v[f[:, i]]
        dot = np.einsum("ij,ij->i", a, b)
        cr = np.linalg.norm(np.cross(a, b), axis=1)
        scale = np.linalg.norm(a, axis=1) * np.linalg.norm(b, axis=1)
        cots.append(np.nan_to_num(dot / np.maximum(cr, 1e-12 * scale + 1e-300), nan=0.0))
    cots = np.stack(cots, 1)  # (m, 3): cotangent at corner 0, 1, 2
    if obtuse == "scale":
        peak = np.abs(cots).max(1)
        cots = cots * np.minimum(1.0, max_cot / np.maximum(peak, 1e-300))[:, None]
    else:
        cots = np.clip(np.nan_to_num(cots, posinf=max_cot, neginf=0.0), 0.0, max_cot)
    rows, cols, vals = [], [], []
    for c, (i, j, k) in enumerate(((0, 1, 2), (1, 2, 0), (2, 0, 1))):
        rows += [f[:, j], f[:, k]]
        cols += [f[:, k], f[:, j]]
        vals += [cots[:, c], cots[:, c]]
    w = coo_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(n, n)).tocsr()
    return (w - diags(np.asarray(w.sum(axis=1)).ravel())).tocsr()


def _one_ring_area(vertices, faces, n):
    a = triangle_areas(vertices, faces)
    return np.bincount(faces.ravel(), np.repeat(a, 3), minlength=n)


def contract_mesh(vertices, faces, max_iterations: int = 30, area_ratio: float = 1e-4,
                  s_l: float = 2.0, wl0: float | None = None, wh0: float = 1.0,
                  max_wl: float = 2048.0, max_wh: float = 1e4, stall: float = 0.9,
                  wl0_factor: float = 1.0, max_cot: float = 5.0, obtuse: str = "clamp") -> ContractionResult:
    """Implicit Laplacian mesh contraction (Au et al. 2008).

    vertices: (n, 3) float, faces: (m, 3) int of a closed triangle surface. Each iteration
    solves min |WL L V'|^2 + sum_i WH_i^2 |V'_i - V_i|^2 (normal equations, sparse LU), then
    WL *= s_l and WH_i = wh0 * sqrt(A0_i / A_i) with A_i the one-ring area. Runs in
    coordinates centred and scaled by the bounding-box diagonal, so the result is independent
    of the unit. wl0 defaults to wl0_factor / (10 sqrt(mean triangle area)) in those coordinates.
    Stops when the total area falls below area_ratio times the initial area, or when an
    iteration no longer reduces it below stall times the best so far (the collapsed curve then
    only drifts); the iterate with the smallest area is returned. max_cot and obtuse are
    passed to :func:`cotangent_laplacian`.
    """
    v0 = np.asarray(vertices, float)
    f = np.asarray(faces, np.int64)
    n = len(v0)
    centre = 0.5 * (v0.min(0) + v0.max(0))
    scale = _diag(v0)
    x = (v0 - centre) / scale
    a_face0 = triangle_areas(x, f)
    area0 = a_face0.sum()
    ring0 = np.maximum(_one_ring_area(x, f, n), 1e-300)
    wl = (wl0_factor / (10.0 * np.sqrt(area0 / len(f)))) if wl0 is None else float(wl0)
    wl_max = wl * max_wl
    wh = np.full(n, float(wh0))
    history = []
    best_x, best_ratio, best_it = x, 1.0, 0
    it = 0
    for it in range(1, max_iterations + 1):
        lap = cotangent_laplacian(x, f, max_cot=max_cot, obtuse=obtuse)
        a = (wl * wl) * (lap.T @ lap) + diags(wh * wh)
        rhs = (wh * wh)[:, None] * x
        try:
            # a is symmetric positive definite: symmetric ordering, no pivoting (2-3x faster
            # than the default COLAMD with partial pivoting, same solution to 1e-11)
            x_new = splu(a.tocsc(), permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
                         options=dict(SymmetricMode=True)).solve(rhs)
        except RuntimeError:  # singular system: keep the best iterate so far
            break
        if not np.isfinite(x_new).all():
            break
        x = x_new
        ring = _one_ring_area(x, f, n)
        ratio = float(triangle_areas(x, f).sum() / area0)
        history.append(ratio)
        stalled = ratio > stall * best_ratio
        if ratio < best_ratio:
            best_x, best_ratio, best_it = x, ratio, it
        # once the area stops falling the collapsed curve only drifts (curve shortening):
        # stop and keep the best iterate
        if ratio < area_ratio or (stalled and it > 3):
            break
        wl = min(wl * s_l, wl_max)
        wh = np.minimum(wh0 * np.sqrt(ring0 / np.maximum(ring, 1e-300)), max_wh)
    return ContractionResult(best_x * scale + centre, best_it, best_ratio, history)


# ---------------------------------------------------------------------------- surgery
def _surface_samples(vertices, faces):
    """Points on the surface for distance queries: vertices, edge midpoints, face centroids."""
    v = vertices
    e = np.unique(np.sort(_edges(faces), axis=1), axis=0)
    return np.vstack([v, 0.5 * (v[e[:, 0]] + v[e[:, 1]]), v[faces].mean(1)])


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


def _prune(g: _Graph, radius_fn, factor: float, protect=(), mode="ball"):
    """Remove terminal branches sticking out of the parent by < factor * their radius.

    mode "ball": the tip's inscribed sphere sticks out of the union of the other points' spheres
    by less than factor tip radii; mode "length": branch length minus the junction radius.
    Stubs shorter than 1.5 junction radii whose tip radius is below 0.3 of the junction's (tip on
    a wall) are removed too."""
    protect = set(int(p) for p in protect)
    for _ in range(100):
        sk = g.skeleton()
        deg = sk.degree
        if len(sk.junctions) == 0:
            return
        all_r = radius_fn(g.points)
        cands = {}
        for ch in sk.branches:
            a, b = int(ch[0]), int(ch[-1])
            if deg[a] == 1 and deg[b] >= 3:
                a, b, ch = b, a, ch[::-1]
            if not (deg[b] == 1 and deg[a] >= 3) or b in protect:
                continue
            r = radius_fn(g.points[ch])
            r_tip = float(np.median(r[1:])) if len(ch) > 1 else float(r[0])
            if mode == "ball":
                # how far the tip's inscribed sphere sticks out of the union of the spheres of
                # the rest of the skeleton (a spurious stub lies inside its parent vessel)
                others = np.ones(len(g.points), bool)
                others[ch[1:]] = False
                q = g.points[others]
                excess = float(np.min(np.linalg.norm(q - g.points[ch[-1]], axis=1) + r_tip - all_r[others]))
            else:
                excess = _branch_length(g.points, ch) - r[0]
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


def _tree_graph(ids, mesh_edges, x, vc, rx, o, genus, radius_fn, inside, samples, stree, d_raw,
                min_count=4):
    """Cluster the contracted vertices ids (at o.cluster_size local radii; clusters of fewer
    than min_count vertices are stragglers, see :func:`_cluster`), join clusters that share
    one of mesh_edges, reduce to a tree (plus genus cycles), refine and prune.
    Returns (_Graph, number of clusters)."""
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
    ce = _group_mean(lab_s, vc[ids], k)
    he = np.sort(lab[mesh_edges], axis=1)
    he = he[(he >= 0).all(1) & (he[:, 0] != he[:, 1])]
    he = np.unique(he, axis=0)
    if len(he) == 0:
        raise _SingleCluster("the contracted surface fell into a single cluster: no tube found (is the "
                             "input a vessel surface? if so, raise TargetTriangles / --target-triangles)")
    # edge weight: length, optionally over the inscribed radius along it
    length = np.linalg.norm(cx[he[:, 0]] - cx[he[:, 1]], axis=1) + 1e-12 * _diag(vc)
    w = length
    if o.radius_weighted_tree:
        d_c = radius_fn(cx) * inside(cx)
        mid = 0.5 * (cx[he[:, 0]] + cx[he[:, 1]])
        d_m = radius_fn(mid) * inside(mid)
        eff = np.minimum(np.minimum(d_c[he[:, 0]], d_c[he[:, 1]]), d_m)
        floor = 0.02 * np.median(d_c[d_c > 0]) if (d_c > 0).any() else 1.0
        w = length / np.maximum(eff, floor) ** o.radius_weight_power
    tree = _tree_edges(k, he, w, genus, o.keep_cycles)
    g = _Graph(cx if o.embedding == "contracted" else ce, tree)
    g.points = _medial(g.points, g.edges, samples, stree, inside=inside)
    _place_junctions(g, x, d_raw, radius_fn, inside)
    _prune(g, radius_fn, o.prune_length, mode=o.prune_mode)
    _merge_junctions(g, radius_fn, o.merge_length)
    _prune(g, radius_fn, o.prune_length, mode=o.prune_mode)
    _place_junctions(g, x, d_raw, radius_fn, inside)
    return g, k


def _path_graph(g, mesh_edges, x, vc, rx, o, genus, radius_fn, inside, samples, stree, d_raw):
    """Re-route the skeleton along minimal paths (VMTK-like): from the thickest endpoint of g,
    Dijkstra over the contracted mesh with cost length / r^2 (r = distance to the surface,
    tiny outside), keep the union of the paths to the other endpoints and rebuild the tree
    from it. Returns the new graph, or None if its endpoint or junction count differs from g's."""
    from scipy.sparse.csgraph import dijkstra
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
    r_in = d_raw * inside(x)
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
        g2, _ = _tree_graph(ids, pe, x, vc, rx, o2, 0, radius_fn, inside, samples, stree, d_raw, min_count=1)
    except _SingleCluster:  # the paths are shorter than one cluster: keep the tree
        return None
    sk2 = g2.skeleton()
    if len(sk2.endpoints) != len(ends) or len(sk2.junctions) != len(sk.junctions):
        return None
    return g2


def _extend_ends(g: _Graph, cap_set, radius_fn, inside, samples, stree, max_steps=400):
    """Closed ends: contraction leaves endpoints short of the (closed) vessel end. Track each
    endpoint that is not an open-end cap centre further along its vessel (steps of half a
    radius, re-centred in the normal plane) while the vessel goes on; like VMTK's centerlines
    it stops where the inscribed sphere touches the end (the nearest wall point lies ahead).
    Returns (number extended, cap point set)."""
    sk = g.skeleton()
    new_caps = set(cap_set)
    count = 0
    tail_drop = np.zeros(len(g.points), bool)
    for end in sk.endpoints:
        if int(end) in cap_set:
            continue
        chain = next(ch for ch in sk.branches if end in (ch[0], ch[-1]))
        if chain[0] != end:
            chain = chain[::-1]
        if len(chain) < 2:
            continue
        # an end pressed against the wall (a contracted vertex that never left it) cannot be
        # tracked on: drop the tail whose radius is below half the branch's median, track on
        # from the first point clear of the wall
        r_ch = radius_fn(g.points[chain])
        clear = np.flatnonzero(r_ch[:-1] >= 0.5 * np.median(r_ch))
        if len(clear) and clear[0] > 0:
            tail_drop[chain[:clear[0]]] = True
            chain = chain[clear[0]:]
            end = chain[0]
        p = g.points[end].copy()
        r0 = float(radius_fn(p)[0])
        # direction from a point about two radii back
        back = chain[1:]
        dist = np.linalg.norm(g.points[back] - p, axis=1)
        k = int(np.argmax(dist >= 2 * r0)) if (dist >= 2 * r0).any() else len(back) - 1
        t = p - g.points[back[k]]
        if np.linalg.norm(t) == 0:
            continue
        t /= np.linalg.norm(t)
        track = []
        r_prev = r0
        for _ in range(max_steps):
            step = 0.5 * r_prev
            q = p + step * t
            if not inside(q[None])[0]:
                break
            # re-centre q in the plane normal to t (ascent of the distance to the surface)
            d, j = stree.query(q)
            h = 0.25 * d
            for _ in range(8):
                u = q - samples[j]
                u -= np.dot(u, t) * t
                nu = np.linalg.norm(u)
                if nu == 0:
                    break
                cand = q + h * u / nu
                d2, j2 = stree.query(cand)
                if d2 > d and inside(cand[None])[0]:
                    q, d, j = cand, d2, j2
                else:
                    h *= 0.5
            # stop like VMTK where the inscribed sphere touches the end: the nearest wall point
            # lies ahead, or the vessel suddenly narrows
            ahead = np.dot(samples[j] - q, t) / max(d, 1e-300)
            if ahead > 0.5 or d < 0.6 * r_prev:
                break
            t_new = q - p
            t_new = 0.5 * t + 0.5 * t_new / max(np.linalg.norm(t_new), 1e-300)
            t = t_new / max(np.linalg.norm(t_new), 1e-300)
            track.append(q)
            p, r_prev = q, d
        if not track:
            continue
        pts = np.vstack(track)
        base = len(g.points)
        g.points = np.vstack([g.points, pts])
        ids = np.concatenate([[end], base + np.arange(len(pts))])
        g.edges = np.vstack([g.edges, np.c_[ids[:-1], ids[1:]]])
        count += 1
    if tail_drop.any():
        keep = np.ones(len(g.points), bool)  # the tracks were appended after the old points
        keep[: len(tail_drop)] = ~tail_drop
        new = g.compact(keep)
        new_caps = set(int(new[i]) for i in new_caps)
    return count, new_caps


def _end_radii(p, e, radii, cap_nodes):
    """Endpoints on a closed end: distance to the surface there is the distance to the cap.
    Walking in from each such endpoint, points whose arclength from the end is below their
    radius take the radius of the first point beyond (whose sphere no longer touches the cap).
    Open-end cap centres (cap_nodes on an open surface) keep their rim distance."""
    r = radii.copy()
    sk = Skeleton(p, np.maximum(r, 1e-300), e)
    open_caps = set(int(c) for c in cap_nodes)
    deg = sk.degree
    for ch in sk.branches:
        for chain in (ch, ch[::-1]):
            end = int(chain[0])
            if deg[end] != 1 or end in open_caps and r[end] > 0.8 * r[chain[1]]:
                continue
            s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(p[chain], axis=0), axis=1))])
            ok = np.flatnonzero(s >= r[chain])
            ok = ok[ok > 0]
            if len(ok):
                k = int(ok[0])
                r[chain[:k]] = r[chain[k]]
    return r


def _attach_caps(g: _Graph, cap_pts, cap_r, diag):
    """Open ends: make each cap centre the endpoint of the nearest terminal branch (points of
    that branch within 0.75 cap radii of the centre are dropped). Returns (number attached,
    set of the cap points' indices in g)."""
    attached = 0
    for c, rc in zip(cap_pts, cap_r):
        sk = g.skeleton()
        ends = sk.endpoints
        if len(ends) == 0:
            break
        de = np.linalg.norm(g.points[ends] - c, axis=1)
        j = int(np.argmin(de))
        if de[j] > 3.0 * rc:
            continue
        chain = next(ch for ch in sk.branches if ends[j] in (ch[0], ch[-1]))
        if chain[0] != ends[j]:
            chain = chain[::-1]
        near = np.linalg.norm(g.points[chain] - c, axis=1) < 0.75 * rc
        near[-1] = False  # never drop the far end (junction or other endpoint)
        ndrop = int(np.argmin(near)) if not near.all() else len(near) - 1
        keep = np.ones(len(g.points), bool)
        keep[chain[:ndrop]] = False
        anchor = int(chain[ndrop])
        new = g.compact(keep)
        g.points = np.vstack([g.points, c])
        g.edges = np.vstack([g.edges, [new[anchor], len(g.points) - 1]])
        attached += 1
    return attached, _points_at(g, cap_pts, diag)


def _points_at(g: _Graph, positions, diag) -> set:
    """Indices of g's points at positions (k, 3) (to 1e-9 of diag)."""
    if len(positions) == 0 or len(g.points) == 0:
        return set()
    dc, ic = cKDTree(g.points).query(positions)
    return set(ic[dc < 1e-9 * diag].tolist())


def _resample_graph(g: _Graph, cap_set, radius_fn, o: ExtractionOptions):
    """Smooth and resample every branch at o.spacing local radii, junctions and endpoints kept.
    Returns (points (n, 3), edges (m, 2), cap_nodes (k,) indices of the cap points)."""
    sk = g.skeleton()
    deg = sk.degree
    nodes = np.flatnonzero(deg != 2)
    node_new = -np.ones(len(g.points), np.int64)
    node_new[nodes] = np.arange(len(nodes))
    pts = [g.points[nodes]]
    edges = []
    count = len(nodes)
    r_nodes = radius_fn(g.points)
    for ch in sk.branches:
        # inside a junction's inscribed sphere the contracted curve is ill-defined: go straight
        # from the junction to the first point outside its sphere
        keep = np.ones(len(ch), bool)
        for end in (ch[0], ch[-1]):
            if deg[end] >= 3:
                dist = np.linalg.norm(g.points[ch[1:-1]] - g.points[end], axis=1)
                keep[1:-1] &= dist > o.junction_ball * r_nodes[end]
        ch_pts = g.points[ch[keep]]
        cpts = _smooth_chain(ch_pts)
        cpts[0], cpts[-1] = ch_pts[0], ch_pts[-1]
        rs = _resample_chain(cpts, radius_fn(cpts), o.spacing)
        inner = rs[1:-1]
        ids = np.concatenate([[node_new[ch[0]]], count + np.arange(len(inner)), [node_new[ch[-1]]]])
        if node_new[ch[0]] < 0:  # pure loop without nodes: keep its first point as a node
            ids[0] = ids[-1] = count + len(inner)
            inner = np.vstack([inner, rs[:1]])
        pts.append(inner)
        edges.append(np.c_[ids[:-1], ids[1:]])
        count += len(inner)
    p = np.vstack(pts)
    e = np.vstack(edges)
    e = np.unique(np.sort(e, axis=1), axis=0)
    e = e[e[:, 0] != e[:, 1]]
    cap_nodes = np.array(sorted(node_new[i] for i in cap_set), np.int64)
    return p, e, cap_nodes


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
    mesh_edges = np.unique(np.sort(ee, axis=1), axis=0)

    def contract(**laplacian):
        c = contract_mesh(vc, fc, max_iterations=o.max_iterations, area_ratio=o.area_ratio, s_l=o.s_l,
                          wl0_factor=o.wl0_factor, **laplacian)
        r = radius_fn(c.points)
        # smooth the radius estimate over the mesh so stragglers get their neighbourhood's size
        for _ in range(10):
            r = adj @ r
        return c, np.maximum(r, 0.05 * np.median(r)), radius_fn(c.points)

    con, rx, d_raw = contract()
    x = con.points
    contraction = "clamped"
    surgery = "tree"
    try:
        if _length_kept(x, vc) < o.min_length_kept:
            raise _SingleCluster("the contraction shortened the surface")
        g, k = _tree_graph(np.arange(len(x)), mesh_edges, x, vc, rx, o, genus, radius_fn, inside,
                           samples, stree, d_raw)
    except _SingleCluster:
        # obtuse slivers (a decimated short tube): with their negative cotangent clamped away the
        # wall contracts along the vessel as fast as across it, down to a point. Contract again
        # with the triangles' exact (scaled) cotangents, which do not shorten the vessel
        con, rx, d_raw = contract(obtuse="scale", max_cot=o.sliver_max_cot)
        x = con.points
        contraction = "scaled"
        try:
            g, k = _tree_graph(np.arange(len(x)), mesh_edges, x, vc, rx, o, genus, radius_fn, inside,
                               samples, stree, d_raw)
        except _SingleCluster:
            # a tube about as long as wide contracts to a blob shorter than one cluster: its
            # skeleton is a short piece of its long axis, grown to the ends below
            g, k, surgery = _axis_graph(x, vc, fc, radius_fn, inside, samples, stree), 1, "axis"
    if o.surgery == "paths" and surgery == "tree":
        g2 = _path_graph(g, mesh_edges, x, vc, rx, o, genus, radius_fn, inside, samples, stree, d_raw)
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
    _prune(g, radius_fn, o.prune_length, protect=protect, mode=o.prune_mode)
    _merge_junctions(g, radius_fn, o.merge_length)
    _prune(g, radius_fn, o.prune_length, protect=protect, mode=o.prune_mode)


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
    sk = _reach_closed_ends(Skeleton(p, radii, e, name=name), inside, cap_nodes).validate()
    check = check_skeleton(sk, s.fine_vertices, s.fine_faces, inside, radius_fn, caps=len(caps),
                           caps_attached=attached, exempt=cap_nodes)
    return sk, dict(caps_attached=attached, graph_components=int(ncomp), ends_extended=int(extended),
                    check=check)


#: closed ends are extended along the end direction up to this many radii, in steps of
#: CAP_STEP, while a disc of CAP_DISC radii around the new end stays inside
CAP_SEARCH, CAP_STEP, CAP_DISC = 3.0, 0.05, 0.9


def _reach_closed_ends(sk: Skeleton, inside, cap_nodes) -> Skeleton:
    """Skeleton whose closed ends reach the surface: extraction stops where the inscribed
    sphere touches the end (like VMTK), about a radius short of a flat cap, and the mesh, which
    ends at the endpoint's plane, would be a radius short of the vessel at each outlet. Each
    endpoint that is not an open end's cap centre gets a point as far along its end direction
    as the disc of CAP_DISC times its radius around it (the mesh's cap) stays inside the surface
    (within CAP_SEARCH radii, in CAP_STEP radius steps): at a flat cap square to the vessel that
    is the cap; at a tilted cap or a rounded end, where the cap's first point is met."""
    ends, directions = sk.end_directions()
    closed = ~np.isin(ends, np.asarray(cap_nodes, np.int64))
    ends, directions = ends[closed], directions[closed]
    if len(ends) == 0:
        return sk
    # two unit vectors across each end direction, and the disc's rim points (8 around)
    helper = np.where(np.abs(directions[:, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
    u = np.cross(directions, helper)
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    w = np.cross(directions, u)
    angle = np.linspace(0.0, 2 * np.pi, 8, endpoint=False)
    rim = np.cos(angle)[None, :, None] * u[:, None] + np.sin(angle)[None, :, None] * w[:, None]   # (e, 8, 3)
    disc = np.concatenate([np.zeros((len(ends), 1, 3)), CAP_DISC * rim], axis=1)                # (e, 9, 3)
    steps = np.arange(1, int(CAP_SEARCH / CAP_STEP) + 1) * CAP_STEP                               # (s,)
    r = sk.radii[ends]
    centre = sk.points[ends][:, None] + (steps[None, :, None] * r[:, None, None]) * directions[:, None]
    probe = centre[:, :, None] + r[:, None, None, None] * disc[:, None]                        # (e, s, 9, 3)
    out = ~inside(probe.reshape(-1, 3)).reshape(len(ends), len(steps), -1).all(axis=2)
    first = np.where(out.any(axis=1), np.argmax(out, axis=1), -1)
    reach = first > 0                        # the first step already leaves: the end is at the cap
    if not reach.any():
        return sk
    k = np.flatnonzero(reach)
    tips = centre[k, first[k] - 1]
    new = len(sk.points) + np.arange(len(k))
    return Skeleton(np.vstack([sk.points, tips]), np.r_[sk.radii, r[k]],
                    np.vstack([sk.edges, np.c_[ends[k], new]]), name=sk.name)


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
