"""Triangle-surface basics of the extraction: cleaning, boundary loops and caps, genus and
topology, the point-in-surface test, distance samples. Units: any length unit."""
from __future__ import annotations

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from .base import ExtractionError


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


def unique_pairs(pairs, return_inverse: bool = False, return_counts: bool = False):
    """np.unique(pairs, axis=0, ...) of (k, 2) non-negative int pairs through one int64 key per
    row: the same rows in the same order, the same inverse and counts, without the row sort's
    structured view (the extraction's edge sets: most of its np.unique time)."""
    p = np.asarray(pairs, np.int64).reshape(-1, 2)
    n = int(p.max()) + 1 if len(p) else 1
    out = np.unique(p[:, 0] * n + p[:, 1], return_inverse=return_inverse, return_counts=return_counts)
    keys = out[0] if isinstance(out, tuple) else out
    rows = np.stack([keys // n, keys % n], axis=1)
    return (rows, *out[1:]) if isinstance(out, tuple) else rows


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
    _, inv, counts = unique_pairs(key, return_inverse=True, return_counts=True)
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
    n_e = len(unique_pairs(np.sort(_edges(f), axis=1)))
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


#: InsideTest's largest raster (cells per side): its bins hold ~20 (triangle, cell) pairs per
#: triangle at sqrt(m) cells, so a million triangles stop at 512
GRID_MAX = 512
#: offset of InsideTest's ray origins, in units of the surface's box (irrational ratios)
RAY_JITTER = 1e-9 * np.array([np.sqrt(2.0), np.pi / 2.0, np.e / 3.0])


class InsideTest:
    """Point-in-closed-surface test, orientation-free: parity of the crossings of rays along
    +x, +y and +z (majority vote). The triangles are binned once on a grid x grid raster of
    the plane orthogonal to each ray, so each query point only meets its cell's triangles.

    vertices (n, 3), faces (m, 3); call with points (k, 3) -> (k,) bool. grid: cells per side of
    the raster (default sqrt(m) within [48, GRID_MAX]): a query point meets the triangles of its
    cell's column, so a fixed raster made the test quadratic in m on fine surfaces. The answers
    do not depend on it (the raster only sorts).
    """

    def __init__(self, vertices, faces, grid: int | None = None):
        self.tri = np.asarray(vertices, float)[np.asarray(faces, np.int64)]  # (m, 3, 3)
        if grid is None:
            grid = int(np.clip(np.sqrt(len(self.tri)), 48, GRID_MAX))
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
        # the rays start a hair off the points (RAY_JITTER of the box, irrational ratios): a ray
        # through a shared edge or vertex counted every triangle there, so points on the axis of
        # a symmetric tube (rays along its vertex columns) came out inside or not at random
        p = np.atleast_2d(np.asarray(points, float)) + RAY_JITTER * self.size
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


def outward(centres, normals, step, inside) -> np.ndarray:
    """normals (m, 3) with each flipped where a point step (m,) or scalar along it from its
    centre (m, 3) is inside the closed surface (inside: callable (k, 3) -> (k,) bool): outward,
    whatever the input's orientation (STLs are often inconsistent). step: well below the local
    thickness, well above rounding (a tenth of the triangle size)."""
    n = np.array(normals, float)
    probe = np.asarray(centres, float) + np.reshape(step, (-1, 1)) * n / np.maximum(
        np.linalg.norm(n, axis=1, keepdims=True), 1e-300)
    n[inside(probe)] *= -1.0
    return n


def inside_closed_surface(points, vertices, faces) -> np.ndarray:
    """(k,) bool: is each point inside the closed triangle surface (see :class:`InsideTest`)?"""
    return InsideTest(vertices, faces)(points)


# ---------------------------------------------------------------------------- surgery
def _surface_samples(vertices, faces):
    """Points on the surface for distance queries: vertices, edge midpoints, face centroids."""
    v = vertices
    e = unique_pairs(np.sort(_edges(faces), axis=1))
    return np.vstack([v, 0.5 * (v[e[:, 0]] + v[e[:, 1]]), v[faces].mean(1)])
