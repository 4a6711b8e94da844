"""The patient's lumen as a smooth implicit surface: the mesh wall on the input, not on the
convolution surface of the skeleton.

:class:`LumenSurface` is the implicit moving-least-squares (IMLS) surface of an oriented
triangle surface (Kolluri 2008; Shen et al. 2004): at x, the weighted mean of the signed
distances to the tangent planes of the nearby triangles,

    f(x) = sum_i w_i(x) n_i . (c_i - x) / sum_i w_i(x),   w_i(x) = a_i exp(-|x - c_i|^2 / h_i^2),

with c_i, n_i, a_i the centroid, outward unit normal and area of triangle i and h_i a
bandwidth of a few triangle sizes; each plane is then moved along its normal by s_i (n_i . (c_i - x)
- s_i), s_i the field's value on triangle i, which removes the field's offset from a coarse curved
triangulation (BIAS_PASSES). f > 0 inside, iso 0; the gradient is analytic. Near the
surface f is the signed distance to it to within the triangles' chord error, and f is smooth
where the triangles are not, so Newton projections (Algorithm 1) and the node optimisation
work on it unchanged. The blocks are still built on the convolution surface (its tubular
topology and junction blending); only the wall nodes go onto the lumen.

Units: any length unit (the input's); everything scales with the triangles.
"""
from __future__ import annotations

import threading

import numpy as np
from scipy.spatial import cKDTree

from .extraction.surface_mesh import outward
from .surface import ImplicitSurface

__all__ = ["LumenSurface", "end_cap_faces", "BANDWIDTH", "NEIGHBOURS"]

#: h_i in units of the local triangle size (sqrt of the mean area of the 8 nearest triangles):
#: below ~1.5 the field shows the facets, above ~4 it rounds off the curvature of thin vessels
BANDWIDTH = 2.5
#: ... and at most this share of the local radius of curvature (angle between neighbouring
#: normals over their distance): a coarse surface (10 triangles around a vessel) would otherwise
#: be averaged over most of its circumference and shrink (left coronary STL: median 6 % of the
#: radius inside)
CURVATURE_SHARE = 0.5
#: passes of the bias correction. The IMLS field of a coarse curved triangulation lies outside it
#: (on a convex surface a triangle is inside the other triangles' planes): the left coronary STL's
#: fit was 3.2 % of the radius outside the input's vertices (median; 0.1 % on the finer iliac).
#: Each pass moves every triangle's plane along its normal by the field's value on the triangle
#: (_bias), so the surface passes between the vertices and the facet centres: mesh wall -> input
#: median 4.2 -> 0.6 % of the radius there, p95 6.1 -> 1.6 % (benchmarks/README.md, real cases).
#: The correction is applied through the same weights, so the field stays as smooth.
BIAS_PASSES = 1
#: triangles each evaluation sums over (the k nearest centroids, tapered to zero weight at the
#: (k+1)-th, so the taper, not the bandwidth, bounds the support): 24 meshed the five-outlet SV
#: tree twice as fast as 48, with the wall as close to the input (benchmarks/README.md)
NEIGHBOURS = 24
#: points per chunk of an evaluation ((chunk, NEIGHBOURS, 3) floats at a time)
CHUNK = 20000
#: the neighbourhoods of batches of up to CACHED_ROWS points are kept for the next batch of the
#: same size (the optimiser projects the same nodes again and again), of the CACHED_BATCHES sizes
#: seen last
CACHED_ROWS, CACHED_BATCHES = CHUNK, 8
#: a row's neighbourhood is reused while its point stays within this share of the half gap
#: around the (k+1)-th neighbour's distance (the share keeps rounding out of the proof)
REUSE_SHARE = 0.9


#: a face belongs to an end cap if its centroid lies within CAP_DEPTH radii of the endpoint's
#: plane, within CAP_REACH radii of the endpoint, and its normal is within ~25 deg of the end
#: direction
CAP_DEPTH, CAP_REACH, CAP_COS = 0.5, 2.5, 0.9


def end_cap_faces(vertices, faces, skeleton) -> np.ndarray:
    """(m,) bool: the faces of the flat caps at the skeleton's endpoints (skeleton in the unit
    and frame of vertices (n, 3) float; faces (m, 3) int)."""
    corners = np.asarray(vertices, float)[np.asarray(faces, np.int64)]
    centroid = corners.mean(axis=1)
    normal = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
    normal /= np.maximum(np.linalg.norm(normal, axis=1, keepdims=True), 1e-300)
    cap = np.zeros(len(corners), bool)
    ends, directions = skeleton.end_directions()
    for e, d in zip(ends, directions):     # loop over the skeleton's few endpoints
        r = skeleton.radii[e]
        rel = centroid - skeleton.points[e]
        along = rel @ d
        lateral = np.linalg.norm(rel - along[:, None] * d, axis=1)
        cap |= (np.abs(along) < CAP_DEPTH * r) & (lateral < CAP_REACH * r) & (np.abs(normal @ d) > CAP_COS)
    return cap


class LumenSurface(ImplicitSurface):
    """IMLS implicit surface of a closed triangle surface (see the module doc).

    vertices: (n, 3) float; faces: (m, 3) int, closed (cap open ends first:
    tubemesh.extraction.cap_boundary_loops); inside: callable (k, 3) -> (k,) bool for the same
    surface, used once to orient the normals outward (the input's orientation is not trusted).
    wall: optional (m,) bool, the faces that make the field (default all): leave the flat end
    caps out, so the field continues the wall past them like an open tube and the mesh's own
    cap planes cut it cleanly (in a cap the wall would be parallel to the plane its rim nodes
    are projected in).
    """

    iso = 0.0

    def __init__(self, vertices, faces, inside, wall=None):
        v = np.asarray(vertices, float)
        f = np.asarray(faces, np.int64)
        if wall is not None:
            f = f[np.asarray(wall, bool)]
        corners = v[f]
        cross = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
        double_area = np.linalg.norm(cross, axis=1)
        keep = double_area > 1e-14 * max(double_area.max(), 1e-300)
        self.centroids = corners[keep].mean(axis=1)
        self.normals = cross[keep] / double_area[keep, None]
        self.areas = 0.5 * double_area[keep]
        self.tree = cKDTree(self.centroids)
        self._hoods = {}                    # (thread, batch size) -> _Neighbourhoods, least recent first
        size = np.sqrt(self.areas)
        _, near = self.tree.query(self.centroids, k=min(8, len(size)))
        local = size[near].mean(axis=1)
        # outward: a step of a tenth of the local size along the normal must leave the surface
        self.normals = outward(self.centroids, self.normals, 0.1 * local, inside)
        # curvature from the turn of the normal towards the neighbours (orientation now agrees)
        turn = np.linalg.norm(self.normals[near[:, 1:]] - self.normals[:, None], axis=2)
        gap = np.linalg.norm(self.centroids[near[:, 1:]] - self.centroids[:, None], axis=2)
        curvature = np.median(turn / np.maximum(gap, 1e-300), axis=1)
        self.h2 = np.minimum(BANDWIDTH * local, CURVATURE_SHARE / np.maximum(curvature, 1e-300)) ** 2
        self.shift = np.zeros(len(self.areas))       # s_i: triangle i's plane moved inward by s_i
        used, corner_of = np.unique(f[keep], return_inverse=True)
        for _ in range(BIAS_PASSES):
            self.shift += self._bias(v[used], corner_of.reshape(-1, 3))

    def _bias(self, vertices, faces) -> np.ndarray:
        """(m,) the field on each triangle: the mean of its value at the centroid and the mean of
        its values at the corners (vertices (n, 3) float, each evaluated once; faces (m, 3) int
        into them); 0 where the surface passes between the triangle's vertices and its centre."""
        at_centroid, _ = self.value_and_gradient(self.centroids)
        at_vertex, _ = self.value_and_gradient(vertices)
        return 0.5 * (at_centroid + at_vertex[faces].mean(axis=1))

    def value_and_gradient(self, points):
        x = np.asarray(points, float).reshape(-1, 3)
        return self.evaluator(len(x))(x, np.arange(len(x)))

    def evaluator(self, n: int):
        """As ImplicitSurface.evaluator: each row keeps the triangle neighbourhood of its last
        query point (_Neighbourhoods), so the Newton steps of a projection, and the optimiser's
        projections of the same nodes batch after batch, query the k-d tree only where a point
        has moved out of it (the query is most of a fresh evaluation's cost)."""
        key = (threading.get_ident(), n)           # a thread's rows are its own
        hoods = self._hoods.pop(key, None)
        if hoods is None:
            hoods = _Neighbourhoods(n, self)
        if n <= CACHED_ROWS:
            self._hoods[key] = hoods                # the most recent last
            while len(self._hoods) > CACHED_BATCHES:
                self._hoods.pop(next(iter(self._hoods)))

        def evaluate(points, rows):
            x = np.asarray(points, float).reshape(-1, 3)
            rows = np.asarray(rows, np.int64)
            f = np.empty(len(x))
            g = np.empty((len(x), 3))
            for s in range(0, len(x), CHUNK):
                part = slice(s, s + CHUNK)
                near, outer = hoods.of(x[part], rows[part])
                f[part], g[part] = self._evaluate(x[part], near, outer)
            return f, g
        return evaluate

    def _evaluate(self, x, idx, outer_idx):
        """f (n,), grad f (n, 3) at x (n, 3) from the k nearest triangles idx (n, k) (in
        increasing index order, so the sums do not depend on how they were found) and the
        (k+1)-th nearest outer_idx (n,)."""
        outer = self.centroids[outer_idx] - x                                   # (n, 3) c_(k+1) - x
        reach2 = np.maximum(np.einsum("nd,nd->n", outer, outer), 1e-300)[:, None]
        d = np.take(self.centroids, idx, axis=0)
        d -= x[:, None]                                                         # (n, k, 3) c_i - x
        dist2 = np.einsum("nkd,nkd->nk", d, d)
        # taper to 0 at the (k+1)-th neighbour: a triangle enters or leaves the k nearest with
        # zero weight, so f is continuous (Newton would oscillate across a jump)
        taper = np.maximum(1.0 - dist2 / reach2, 1e-12)
        h2 = self.h2[idx]
        q = dist2 / h2
        q -= q.min(axis=1, keepdims=True)                                      # a common factor: cancels
        w = self.areas[idx] * np.exp(-q) * taper ** 2
        n = np.take(self.normals, idx, axis=0)
        plane = np.einsum("nkd,nkd->nk", n, d) - self.shift[idx]               # n_i . (c_i - x) - s_i
        total = np.maximum(w.sum(axis=1), 1e-300)
        f = (w * plane).sum(axis=1) / total
        # grad w_i / w_i = 2 (c_i - x) / h_i^2 + 2 grad t_i / t_i, with t_i = 1 - |x - c_i|^2 / R^2,
        # R = |x - c_(k+1)|: grad t_i = 2 (c_i - x) / R^2 - 2 |x - c_i|^2 (c_(k+1) - x) / R^4;
        # grad plane_i = -n_i. Collected per neighbour: sum_i a_i (c_i - x) + (sum_i b_i) (c_(k+1)
        # - x) - sum_i w_i n_i, so no (n, k, 3) temporary beyond d and n
        pw = (plane - f[:, None]) * w
        a = pw * (2.0 / h2 + 4.0 / (reach2 * taper))
        b = -(pw * (4.0 * dist2 / (reach2 ** 2 * taper))).sum(axis=1)
        grad = (np.einsum("nk,nkd->nd", a, d) + b[:, None] * outer - np.einsum("nk,nkd->nd", w, n)) / total[:, None]
        return f, grad


class _Neighbourhoods:
    """Per row of a batch of n points: the k nearest triangle centroids of the point it was last
    queried at (x0), the (k+1)-th, and the radius within which a point has the same ones.

    If |x - x0| < r = min(d_(k+1) - d_k, d_(k+2) - d_(k+1)) / 2 (distances from x0, 1-based),
    every distance changes by less than r, so the k nearest of x are those of x0 and its
    (k+1)-th nearest is theirs: the field at x from them is exactly the field of a fresh query.
    Rows whose point left its radius are queried again (k + 2 neighbours)."""

    def __init__(self, n, lumen):
        self.lumen = lumen
        self.k = min(NEIGHBOURS, len(lumen.areas) - 1)
        self.x0 = np.zeros((n, 3))
        self.near = np.zeros((n, self.k), np.int64)
        self.outer = np.zeros(n, np.int64)
        self.radius = np.full(n, -1.0)                  # < 0: never queried

    def of(self, x, rows):
        """(near (m, k) int, outer (m,) int) for the points x (m, 3) in rows (m,) int."""
        step = x - self.x0[rows]
        radius = self.radius[rows]
        stale = (np.einsum("md,md->m", step, step) >= radius * radius) | (radius < 0)
        if stale.any():
            self._query(x[stale], rows[stale])
        return self.near[rows], self.outer[rows]

    def _query(self, x, rows):
        k, m = self.k, len(self.lumen.areas)
        q = min(k + 2, m)
        dist, idx = self.lumen.tree.query(x, k=q)
        dist, idx = dist.reshape(len(x), q), idx.reshape(len(x), q)
        self.x0[rows] = x
        self.near[rows] = np.sort(idx[:, :k], axis=1)
        self.outer[rows] = idx[:, k]
        if q == k + 2:
            gap = np.minimum(dist[:, k] - dist[:, k - 1], dist[:, k + 1] - dist[:, k])
            self.radius[rows] = REUSE_SHARE * 0.5 * gap
        else:                                           # too few triangles for a (k+2)-th: no reuse
            self.radius[rows] = 0.0
