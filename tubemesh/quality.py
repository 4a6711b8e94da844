"""Quality of Lagrange hexahedra of any order p (numpy only, vectorised over elements).

Reference cell [0, 1]^3, nodes in tubemesh order (see :mod:`tubemesh.lagrange`). The map
X(xi) = sum_n N_n(xi) x_n has the Jacobian J(xi) with columns J_r, J_s, J_t = dX/dr, dX/ds,
dX/dt. det J is taken w.r.t. the unit reference cube, so det J = element volume for an affine
element (units: length^3). Verdict/VTK's ``hex_jacobian`` uses [-1, 1]^3 (8 times smaller).

Sample points (per element, all elements at once):
- Gauss: the tensor Gauss–Legendre points of order p + 1 ((p+1)^3 points);
- nodes: the (p+1)^3 equispaced nodes (corners included);
- p = 1 only: also the cell centre (where VTK evaluates its "principal axes" frame).

Metrics (arrays of shape (nc,)):
- ``scaled_jacobian``: min over samples of det J / (|J_r| |J_s| |J_t|), in [-1, 1]
  (0 where an edge vector has zero length).
  * p = 1: exactly VTK's ``vtkMeshQuality`` HexScaledJacobian (verdict ``hex_scaled_jacobian``):
    the minimum over the 8 corners (edge vectors leaving the corner, i.e. the trilinear
    Jacobian there) and the centre (principal axes = 4 J(centre)); Gauss points are not used.
  * p > 1: min over Gauss points and nodes.
- ``min_det_j``, ``max_det_j``: min / max of det J over Gauss points and nodes (length^3).
- ``jacobian_ratio``: min_det_j / max_det_j (1 for an affine element; < 0 for a partly
  inverted one; -inf if max_det_j <= 0, i.e. entirely inverted or degenerate).
- ``valid``: min_det_j > 0 (at Gauss points and nodes). A sampled test: it can miss a
  sign change between samples, but never reports a sample with det J <= 0 as valid.
- ``skewness``: equiangular skewness, paper eq. 14,
  S = max((theta_max - 90) / 90, (90 - theta_min) / 90) with angles in degrees, where the
  angles are those between the edges at the corners of every linear sub-cell: the p^3
  sub-hexes whose corners are neighbouring nodes of the (p+1)^3 node lattice. Each corner
  angle of each lattice sub-face (3 p^2 (p+1) faces, 4 angles each) is used once. At p = 1 this
  is the usual definition (the 24 face angles of the linear hex). 0 is ideal, 1 degenerate;
  zero-length edges count as angle 0 (S = 1).
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from .lagrange import gauss_legendre_01, hex_basis, hex_ijk

METRICS = ("scaled_jacobian", "min_det_j", "jacobian_ratio", "skewness")
CHUNK = 4096  # elements per vectorised block (memory ~ 9 (p+1)^3 * 16 bytes per element)
_TINY = 1e-300


@dataclass(frozen=True)
class ElementQuality:
    """Per-element quality, every array (nc,). See the module docstring for definitions."""

    scaled_jacobian: np.ndarray
    min_det_j: np.ndarray
    max_det_j: np.ndarray
    jacobian_ratio: np.ndarray
    valid: np.ndarray
    skewness: np.ndarray
    order: int

    @property
    def n_elements(self) -> int:
        return len(self.valid)

    @property
    def n_invalid(self) -> int:
        return int((~self.valid).sum())

    def as_dict(self) -> dict:
        return {"scaled_jacobian": self.scaled_jacobian, "min_det_j": self.min_det_j,
                "max_det_j": self.max_det_j, "jacobian_ratio": self.jacobian_ratio,
                "valid": self.valid, "skewness": self.skewness}


@lru_cache(maxsize=32)
def sample_points(p: int) -> tuple:
    """Reference sample points of order p: (gauss (g,3), nodes (n,3), extra (e,3)), read-only.

    extra is the centre for p = 1 (VTK's principal-axes point) and empty otherwise.
    """
    q, _ = gauss_legendre_01(p + 1)
    gauss = np.stack(np.meshgrid(q, q, q, indexing="ij"), -1).reshape(-1, 3)[:, ::-1].copy()  # r fastest
    nodes = hex_ijk(p) / float(p)
    extra = np.full((1, 3), 0.5) if p == 1 else np.zeros((0, 3))
    for a in (gauss, nodes, extra):
        a.setflags(write=False)
    return gauss, nodes, extra


@lru_cache(maxsize=32)
def _dN(p: int) -> tuple:
    """Stacked basis derivatives at all samples: ((3 m, n) float, m_gauss, m_nodes, m_extra)."""
    gauss, nodes, extra = sample_points(p)
    xi = np.vstack([gauss, nodes, extra])
    _, dN = hex_basis(p, xi, derivative=True)           # (3, m, n)
    d = np.ascontiguousarray(dN.reshape(3 * len(xi), -1))
    d.setflags(write=False)
    return d, len(gauss), len(nodes), len(extra)


def _as_arrays(mesh_or_points, cells, order):
    if cells is None:
        m = mesh_or_points
        return np.asarray(m.points, float), np.asarray(m.cells), int(m.order)
    return np.asarray(mesh_or_points, float), np.asarray(cells), int(order)


def jacobians(points, cells, order, xi) -> np.ndarray:
    """Jacobians of the elements at reference points.

    points (N, 3) float; cells (nc, (p+1)^3) int tubemesh order; xi (m, 3) in [0, 1]^3.
    Returns J (nc, m, 3, 3) float with J[e, q, :, a] = dX/dxi_a (columns are J_r, J_s, J_t).
    """
    _, dN = hex_basis(int(order), xi, derivative=True)  # (3, m, n)
    X = np.asarray(points, float)[np.asarray(cells)]    # (nc, n, 3)
    return np.einsum("aqn,enx->eqxa", dN, X)


def _frames(X, dN2):
    """X (ne, n, 3); dN2 (3m, n) -> J (3, m, 3, ne): J[a, q, x, e] = dX_x/dxi_a, one BLAS product."""
    ne, n, _ = X.shape
    D = dN2 @ X.transpose(1, 2, 0).reshape(n, 3 * ne)   # (3m, 3 ne), contiguous along elements
    return D.reshape(3, -1, 3, ne)


def _det_and_scaled(J):
    """J (3, m, 3, ne) -> det J (m, ne) and det J / (|J_r| |J_s| |J_t|) (m, ne); 0 where degenerate."""
    (rx, ry, rz), (sx, sy, sz), (tx, ty, tz) = (J[a].transpose(1, 0, 2) for a in range(3))
    det = rx * (sy * tz - sz * ty) + ry * (sz * tx - sx * tz) + rz * (sx * ty - sy * tx)
    scale = np.sqrt((rx * rx + ry * ry + rz * rz) * (sx * sx + sy * sy + sz * sz) * (tx * tx + ty * ty + tz * tz))
    ok = scale > _TINY
    sj = np.divide(det, scale, out=np.zeros_like(det), where=ok)
    return det, sj


def _slc(ndim, axis, s):
    out = [slice(None)] * ndim
    out[axis] = s
    return tuple(out)


def _skewness_block(X, p):
    """X (ne, (p+1)^3, 3) tubemesh order -> (ne,) equiangular skewness (module docstring)."""
    ne = len(X)
    L = np.ascontiguousarray(X.transpose(2, 0, 1)).reshape(3, ne, p + 1, p + 1, p + 1)  # (xyz, e, k, j, i)
    E = {}
    for ax in (2, 3, 4):
        d = np.diff(L, axis=ax)
        nrm = np.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2])
        ok = nrm > _TINY
        E[ax] = np.where(ok, d / np.where(ok, nrm, 1.0), np.nan)

    def dot(u, v):
        return u[0] * v[0] + u[1] * v[1] + u[2] * v[2]

    cmax = np.full(ne, -np.inf)
    cmin = np.full(ne, np.inf)
    lo, hi = slice(None, -1), slice(1, None)
    for a, b in ((4, 3), (4, 2), (3, 2)):                # lattice faces in planes (i,j) (i,k) (j,k)
        Ea, Eb = E[a], E[b]                                # Ea: p along a; Eb: p along b
        cs = (dot(Ea[_slc(5, b, lo)], Eb[_slc(5, a, lo)]),     # corner (a, b)
              -dot(Ea[_slc(5, b, lo)], Eb[_slc(5, a, hi)]),    # corner (a+1, b)
              dot(Ea[_slc(5, b, hi)], Eb[_slc(5, a, hi)]),     # corner (a+1, b+1)
              -dot(Ea[_slc(5, b, hi)], Eb[_slc(5, a, lo)]))    # corner (a, b+1)
        for c in cs:
            c = np.where(np.isnan(c), 1.0, c).reshape(ne, -1)   # zero-length edge: angle 0
            cmax = np.maximum(cmax, c.max(1))
            cmin = np.minimum(cmin, c.min(1))
    th_min = np.degrees(np.arccos(np.clip(cmax, -1.0, 1.0)))
    th_max = np.degrees(np.arccos(np.clip(cmin, -1.0, 1.0)))
    return np.maximum((th_max - 90.0) / 90.0, (90.0 - th_min) / 90.0)


def element_quality(mesh_or_points, cells=None, order=None, chunk: int = CHUNK) -> ElementQuality:
    """All metrics of every element: ``element_quality(mesh)`` or ``(points, cells, order)``.

    points (N, 3) float; cells (nc, (p+1)^3) int in tubemesh order. Work is done in blocks of
    ``chunk`` elements (each block is one matrix product plus array work).
    """
    points, cells, p = _as_arrays(mesh_or_points, cells, order)
    nc = len(cells)
    if cells.ndim != 2 or cells.shape[1] != (p + 1) ** 3:
        raise ValueError(f"cells have shape {cells.shape}, expected (nc, {(p + 1) ** 3}) for order {p}")
    dN2, mg, mn, me = _dN(p)
    out = {k: np.empty(nc) for k in ("sj", "dmin", "dmax", "skew")}
    for s in range(0, nc, max(int(chunk), 1)):   # blocks of elements, not points
        X = points[cells[s:s + chunk]]
        det, sj = _det_and_scaled(_frames(X, dN2))      # (m, ne)
        sj_rows = slice(mg, mg + mn + me) if p == 1 else slice(0, mg + mn)
        out["sj"][s:s + chunk] = sj[sj_rows].min(0)
        out["dmin"][s:s + chunk] = det[:mg + mn].min(0)
        out["dmax"][s:s + chunk] = det[:mg + mn].max(0)
        out["skew"][s:s + chunk] = _skewness_block(X, p)
    dmin, dmax = out["dmin"], out["dmax"]
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(dmax > 0, dmin / np.where(dmax > 0, dmax, 1.0), -np.inf)
    return ElementQuality(scaled_jacobian=out["sj"], min_det_j=dmin, max_det_j=dmax, jacobian_ratio=ratio,
                          valid=dmin > 0, skewness=out["skew"], order=p)


def scaled_jacobian(mesh_or_points, cells=None, order=None) -> np.ndarray:
    """(nc,) scaled Jacobian (see module docstring); p = 1 equals vtkMeshQuality HexScaledJacobian."""
    return element_quality(mesh_or_points, cells, order).scaled_jacobian


def equiangular_skewness(mesh_or_points, cells=None, order=None, chunk: int = CHUNK) -> np.ndarray:
    """(nc,) equiangular skewness (paper eq. 14) on the node-lattice sub-cells."""
    points, cells, p = _as_arrays(mesh_or_points, cells, order)
    return np.concatenate([_skewness_block(points[cells[s:s + chunk]], p) for s in range(0, len(cells), chunk)]
                          or [np.zeros(0)])


def element_volumes(mesh_or_points, cells=None, order=None, n_gauss: int = None) -> np.ndarray:
    """(nc,) volume of each curved element by tensor Gauss quadrature (default p + 2 points)."""
    points, cells, p = _as_arrays(mesh_or_points, cells, order)
    q, w = gauss_legendre_01(n_gauss or p + 2)
    xi = np.stack(np.meshgrid(q, q, q, indexing="ij"), -1).reshape(-1, 3)
    wt = np.einsum("a,b,c->abc", w, w, w).ravel()
    _, dN = hex_basis(p, xi, derivative=True)
    dN2 = dN.reshape(3 * len(xi), -1)
    vol = np.empty(len(cells))
    for s in range(0, len(cells), CHUNK):
        det, _ = _det_and_scaled(_frames(points[cells[s:s + CHUNK]], dN2))
        vol[s:s + CHUNK] = wt @ det
    return vol


def summarize(values) -> dict:
    """min / p5 / median / max of a metric (NaN-free input assumed; empty -> NaNs)."""
    v = np.asarray(values, float)
    if v.size == 0:
        return {"min": float("nan"), "p5": float("nan"), "median": float("nan"), "max": float("nan")}
    with np.errstate(invalid="ignore"):
        p5, med = np.percentile(v, [5, 50])
    return {"min": float(v.min()), "p5": float(p5), "median": float(med), "max": float(v.max())}


def quality_report(mesh_or_quality, cells=None, order=None) -> dict:
    """Summary: {"elements", "order", "invalid", metric: {"min", "p5", "median", "max"} ...}.

    Accepts a HexMesh, (points, cells, order) or an ElementQuality.
    """
    q = mesh_or_quality if isinstance(mesh_or_quality, ElementQuality) else \
        element_quality(mesh_or_quality, cells, order)
    out = {"elements": q.n_elements, "order": q.order, "invalid": q.n_invalid}
    for m in METRICS:
        out[m] = summarize(getattr(q, m))
    return out


def histogram(values, bins: int = 20, range=None) -> tuple:
    """Histogram of a metric: (edges (bins+1,), centres (bins,), counts (bins,) int64).

    range defaults to the finite data range (a unit range around a constant value);
    non-finite values are not counted.
    """
    v = np.asarray(values, float)
    v = v[np.isfinite(v)]
    if range is None:
        if v.size == 0:
            range = (0.0, 1.0)
        else:
            lo, hi = float(v.min()), float(v.max())
            range = (lo - 0.5, hi + 0.5) if hi - lo <= 1e-12 * max(1.0, abs(lo)) else (lo, hi)
    counts, edges = np.histogram(v, bins=int(bins), range=range)
    return edges, 0.5 * (edges[1:] + edges[:-1]), counts.astype(np.int64)
