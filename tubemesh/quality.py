"""Quality of Lagrange hexahedra of any order p (numpy only, vectorised over elements).

Reference cell [0, 1]^3, nodes in tubemesh order (see :mod:`tubemesh.lagrange`). The map
X(xi) = sum_n N_n(xi) x_n has the Jacobian J(xi) with columns J_r, J_s, J_t = dX/dr, dX/ds,
dX/dt. det J is taken w.r.t. the unit reference cube, so det J = element volume for an affine
element (units: length^3). Verdict/VTK's ``hex_jacobian`` uses [-1, 1]^3 (8 times smaller).

Validity is certified, not sampled (:mod:`tubemesh.validity`): the Bernstein coefficients of
det J, refined by subdivision, prove det J > 0 on the whole element (``validity`` 1), or a point
with det J <= 0 is found (0), or neither within the subdivision limits (-1, uncertain).

Samples (per element, all elements at once): the tensor Gauss-Legendre points of order p + 1,
the (p+1)^3 equispaced nodes, the (3p)^3 Chebyshev-Lobatto points of the certificate and the
worst corner of its refined sub-cubes; p = 1 also the cell centre.

Metrics (arrays of shape (nc,)):
- ``scaled_jacobian``: min over samples of det J / (|J_r| |J_s| |J_t|), in [-1, 1]
  (0 where an edge vector has zero length).
  * p = 1: exactly VTK's ``vtkMeshQuality`` HexScaledJacobian (verdict ``hex_scaled_jacobian``):
    the minimum over the 8 corners (edge vectors leaving the corner, i.e. the trilinear
    Jacobian there) and the centre (principal axes = 4 J(centre)).
  * p > 1: min over all samples above. The certificate refines where det J is smallest, so the
    minimum is no longer missed between Gauss points and nodes.
- ``min_det_j``, ``max_det_j``: smallest / largest det J sampled (length^3).
- ``det_j_lower``, ``det_j_upper``: Bernstein bounds, det_j_lower <= det J <= det_j_upper
  everywhere in the element up to rounding (det_j_lower <= min_det_j; the gap is below the
  certificate's rtol of max |det J| where it refined; validity alone takes rounding off).
- ``jacobian_ratio``: det_j_lower / |det J(centre)|, a lower bound of the Jacobian
  ratio (Gmsh's J / J(centre); 1 for an affine element, < 0 for an element inverted somewhere,
  -1 for a mirrored one; -inf where det J(centre) = 0). ``jacobian_ratio_max``: det_j_upper /
  |det J(centre)|.
- ``validity``: int8 1 certified valid / 0 certified invalid / -1 uncertain; ``valid`` is
  validity == 1, the only verdict a claim of validity may rest on.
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

from . import validity as _cert
from .lagrange import equispaced_nodes, gauss_legendre_01, hex_basis, hex_ijk, lagrange_basis

METRICS = ("scaled_jacobian", "min_det_j", "jacobian_ratio", "skewness")
CHUNK = 4096  # elements per vectorised block of the skewness (memory ~ 20 (p+1)^3 * 8 bytes each)
_TINY = _cert._TINY
VALID, INVALID, UNCERTAIN = _cert.VALID, _cert.INVALID, _cert.UNCERTAIN
certify = _cert.certify   #: the certificate alone: tubemesh.validity.certify -> JacobianBounds


@dataclass(frozen=True)
class ElementQuality:
    """Per-element quality, every array (nc,). See the module docstring for definitions."""

    scaled_jacobian: np.ndarray
    min_det_j: np.ndarray
    max_det_j: np.ndarray
    det_j_lower: np.ndarray
    det_j_upper: np.ndarray
    jacobian_ratio: np.ndarray
    jacobian_ratio_max: np.ndarray
    validity: np.ndarray
    skewness: np.ndarray
    order: int

    @property
    def valid(self) -> np.ndarray:
        """(nc,) bool, certified valid (det J > 0 proven on the whole element)."""
        return self.validity == VALID

    @property
    def n_elements(self) -> int:
        return len(self.validity)

    @property
    def n_invalid(self) -> int:
        """Elements not certified valid: certified invalid or uncertain."""
        return int((self.validity != VALID).sum())

    @property
    def n_certified_invalid(self) -> int:
        return int((self.validity == INVALID).sum())

    @property
    def n_uncertain(self) -> int:
        return int((self.validity == UNCERTAIN).sum())

    def validate(self) -> "ElementQuality":
        for name in ("scaled_jacobian", "min_det_j", "max_det_j", "det_j_lower", "det_j_upper", "jacobian_ratio",
                     "jacobian_ratio_max", "skewness"):
            if len(getattr(self, name)) != self.n_elements:
                raise ValueError(f"ElementQuality.{name} has {len(getattr(self, name))} values for "
                                 f"{self.n_elements} elements")
        return self

    def as_dict(self) -> dict:
        return {"scaled_jacobian": self.scaled_jacobian, "min_det_j": self.min_det_j,
                "max_det_j": self.max_det_j, "det_j_lower": self.det_j_lower, "det_j_upper": self.det_j_upper,
                "jacobian_ratio": self.jacobian_ratio, "jacobian_ratio_max": self.jacobian_ratio_max,
                "validity": self.validity, "valid": self.valid, "skewness": self.skewness}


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


def sampled_extremes(points, cells, p):
    """det J and the scaled Jacobian at the Gauss points, the nodes and (p = 1) the centre.

    Returns (min det J, max det J, min scaled Jacobian), each (nc,): det over Gauss points and
    nodes; the scaled Jacobian over those for p > 1 and over the corners and the centre for
    p = 1 (VTK's definition). Samples only: jacobian_metrics' minima are at most these."""
    nc = len(cells)
    dmin, dmax, sjmin = np.empty(nc), np.empty(nc), np.empty(nc)
    kinds = ("gauss", "nodes") + (("centre",) if p == 1 else ())
    step = max(1, _cert.POINTS_PER_CHUNK // (2 * (p + 1) ** 3))
    for s in range(0, nc, step):
        L = _cert.local_lattice(points, cells[s:s + step], p)
        det, sj = {}, {}
        for kind in kinds:
            _, V, D = _cert.grid_tables(p, kind)
            d, j, _ = _cert.det_and_scaled(*_cert.tensor_frames(L, V, D))
            det[kind], sj[kind] = d.reshape(-1, L.shape[-1]), j.reshape(-1, L.shape[-1])
        d = np.vstack([det["gauss"], det["nodes"]])
        j = np.vstack([sj["nodes"], sj["centre"]]) if p == 1 else np.vstack([sj["gauss"], sj["nodes"]])
        dmin[s:s + step], dmax[s:s + step], sjmin[s:s + step] = d.min(0), d.max(0), j.min(0)
    return dmin, dmax, sjmin


def jacobian_metrics(points, cells, order, **certify_options) -> dict:
    """Every metric of ElementQuality but the skewness, as a dict of (nc,) arrays.

    points (N, 3) float; cells (nc, (p+1)^3) int, tubemesh order. certify_options: rtol,
    max_depth, max_boxes of tubemesh.validity.certify.
    """
    points, cells, p = np.asarray(points, float), np.asarray(cells), int(order)
    if cells.ndim != 2 or cells.shape[1] != (p + 1) ** 3:
        raise ValueError(f"cells have shape {cells.shape}, expected (nc, {(p + 1) ** 3}) for order {p}")
    b = _cert.certify(points, cells, p, **certify_options)
    gmin, gmax, sj = sampled_extremes(points, cells, p)
    if p > 1:
        sj = np.minimum(sj, b.sj_grid)
    dmin, dmax = np.minimum(gmin, b.det_min), np.maximum(gmax, b.det_max)
    lower, upper = np.minimum(b.det_lower, dmin), np.maximum(b.det_upper, dmax)
    validity = b.validity
    c = np.abs(b.det_centre)
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(c > 0, lower / np.where(c > 0, c, 1.0), -np.inf)
        ratio_max = np.where(c > 0, upper / np.where(c > 0, c, 1.0), np.inf)
    return {"scaled_jacobian": sj, "min_det_j": dmin, "max_det_j": dmax, "det_j_lower": lower,
            "det_j_upper": upper, "jacobian_ratio": ratio, "jacobian_ratio_max": ratio_max, "validity": validity}


def element_quality(mesh_or_points, cells=None, order=None, chunk: int = CHUNK, **certify_options) -> ElementQuality:
    """All metrics of every element: ``element_quality(mesh)`` or ``(points, cells, order)``.

    points (N, 3) float; cells (nc, (p+1)^3) int in tubemesh order. Work is done in blocks of
    elements; certify_options go to tubemesh.validity.certify (rtol, max_depth, max_boxes).
    """
    points, cells, p = _as_arrays(mesh_or_points, cells, order)
    metrics = jacobian_metrics(points, cells, p, **certify_options)
    return ElementQuality(**metrics, skewness=equiangular_skewness(points, cells, p, chunk=chunk), order=p).validate()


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
    V, D = lagrange_basis(equispaced_nodes(p), q, derivative=True)
    wt = np.einsum("a,b,c->abc", w, w, w).reshape(-1, 1)
    vol = np.empty(len(cells))
    step = max(1, _cert.POINTS_PER_CHUNK // len(q) ** 3)
    for s in range(0, len(cells), step):
        det, _, _ = _cert.det_and_scaled(*_cert.tensor_frames(_cert.local_lattice(points, cells[s:s + step], p), V, D))
        vol[s:s + step] = (wt * det.reshape(len(wt), -1)).sum(0)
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
    """Summary: {"elements", "order", "certified_valid", "certified_invalid", "uncertain",
    "invalid" (not certified valid), "jacobian_ratio_min", metric: {"min", "p5", "median", "max"} ...}.

    Accepts a HexMesh, (points, cells, order) or an ElementQuality.
    """
    q = mesh_or_quality if isinstance(mesh_or_quality, ElementQuality) else \
        element_quality(mesh_or_quality, cells, order)
    out = {"elements": q.n_elements, "order": q.order, "invalid": q.n_invalid, **validity_counts(q)}
    for m in METRICS:
        out[m] = summarize(getattr(q, m))
    return out


def validity_counts(q: ElementQuality) -> dict:
    """The certificate's verdict counts: certified_valid, certified_invalid, uncertain, and
    jacobian_ratio_min (the lower bound over the mesh)."""
    return {"certified_valid": int(q.valid.sum()), "certified_invalid": q.n_certified_invalid,
            "uncertain": q.n_uncertain,
            "jacobian_ratio_min": float(q.jacobian_ratio.min()) if q.n_elements else float("nan")}


def validity_warning(q: ElementQuality) -> str | None:
    """One line for users when some elements are not certified valid, else None."""
    if not q.n_invalid:
        return None
    return (f"{q.n_invalid} of {q.n_elements} elements are not certified valid "
            f"({q.n_certified_invalid} invalid: det J <= 0 found; {q.n_uncertain} uncertain: det J > 0 "
            f"could not be proven)")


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
