"""Certified validity of Lagrange hexahedra: Bernstein bounds of det J (numpy only).

Johnen, Remacle & Geuzaine, *Geometrical validity of curvilinear finite elements*, JCP 233
(2013); Gmsh's AnalyseMeshQuality plugin does the same for its elements.

Reference cell [0, 1]^3, nodes in tubemesh order (i fastest). Each column of the Jacobian of an
order-p hex has degree p - 1 in its own direction and p in the others, so det J is a tensor
polynomial of degree d = 3p - 1 per direction. Its (3p)^3 Bernstein coefficients are exact
(up to rounding): det J is sampled on the (3p)^3 Chebyshev-Lobatto grid and transformed per axis
(:mod:`tubemesh.bernstein`). min coefficient <= det J <= max coefficient on the cube, and the
corner coefficients are values of det J.

Subdivision (branch and bound, per element, all elements at once): a sub-cube is split into its
8 octants (de Casteljau, exact coefficients, no resampling) while its smallest coefficient is
not positive (sign not settled) or, where it is below TIGHTEN_BELOW x (largest |det J|
sampled), lies more than ``rtol`` x that largest value below the smallest value of det J found
so far (the bound not yet tight), up to ``max_depth`` levels and ``max_boxes`` sub-cubes per
element. Sub-cubes of an element proven invalid are not refined.

Verdicts (``validity``, int8 per element):
  1  certified valid: every coefficient of every leaf sub-cube exceeds its rounding allowance;
  0  certified invalid: det J <= 0 at a point (a sample, or a sub-cube corner whose value is
     below minus its rounding allowance);
  -1 uncertain: neither within the limits (det J touches 0, or is within rounding of it).

Rounding allowance (``sample_error_bound``, ``coefficient_error_bound``): each sample of det J
carries a bound of its rounding error from first principles (the Jacobian entries are sums
x_n w_n with x relative to the element's first node, so the bound grows with the element's
extent and the weights, not only with |J|: stretched elements, where the entries cancel, get a
larger allowance). Each axis transform moves coefficient a by at most (row a of |M|) times the
sample errors (M = bernstein.from_samples), so each coefficient has its own allowance E: the
corner coefficients are samples (their rows of M are unit vectors) and keep the sample's bound.
Splits carry E along (their matrices are non-negative with unit row sums) plus their own
rounding. Valid means B - E > 0 on every leaf; invalid, a sample or sub-cube corner value below
minus its allowance. Sub-cubes whose coefficients are all positive but within their allowance
are not split for the sign (E does not shrink); such elements are uncertain. The transform's
amplification grows with p (max row sum of |M| cubed: 6e6 at p = 3, 3e9 at p = 4, 1e11 at p = 5):
bricks of aspect 1e4 are certified at p <= 3, of aspect 100 but not 1000 at p = 4, and not even
of aspect 10 at p = 5. Beyond MAX_CERTIFIED_ORDER = 4 every element is uncertain, with its bounds.
(Coefficients built from the Bernstein control points of X, with products of non-negative
tables, would hardly amplify rounding: the way to certify higher orders.)

Also returned: the Bernstein bounds det_lower <= det J <= det_upper (exact up to rounding; the
verdict alone takes the allowance off), the smallest and largest det J sampled (the grid and the
refined sub-cube corners), det J at the centre, and the smallest scaled Jacobian
det J / (|J_r| |J_s| |J_t|) at those samples (:mod:`tubemesh.quality` adds the Gauss points and
nodes).
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from . import bernstein
from .lagrange import equispaced_nodes, gauss_legendre_01, lagrange_basis

#: verdicts of ``JacobianBounds.validity``
VALID, INVALID, UNCERTAIN = 1, 0, -1
#: default relative tightness of the lower bound (Gmsh: 1e-3), largest depth and sub-cubes
RTOL, MAX_DEPTH, MAX_BOXES = 1e-3, 6, 2000
#: the bound is tightened only in sub-cubes whose coefficients reach below this share of the
#: element's max |det J|: where the element's minimum matters (its Jacobian ratio is low);
#: tightening every wavy but good element cost 19-47 sub-cubes each
TIGHTEN_BELOW = 0.2
#: highest order certified: beyond it the (3p)^3 collocation amplifies rounding past use (row
#: sums of |M| cubed 3e9 at p = 4, 1e11 at p = 5: a p = 5 brick of aspect 10 is not provable),
#: so elements of order > 4 are reported uncertain
MAX_CERTIFIED_ORDER = 4
#: grid points evaluated at once (memory ~ 100 bytes per point): small enough for the arrays to
#: stay in cache and be reused by the allocator (SynthAorta 1, n = 2, 1456 elements, best of 4:
#: p = 3 0.16 -> 0.11 s, p = 4 0.41 -> 0.22 s with 1e6; a process's first call 0.41 -> 0.11 s)
POINTS_PER_CHUNK = 100_000
#: sub-cube coefficients held at once during refinement (8 bytes each)
COEFFS_PER_BATCH = 20_000_000
_TINY = 1e-300


@dataclass(frozen=True)
class JacobianBounds:
    """Per-element det J certificate, every array (nc,). Units of det J: length^3 on [0,1]^3.

    validity: int8, VALID / INVALID / UNCERTAIN (module docstring).
    det_lower, det_upper: Bernstein bounds of det J over the element (the smallest coefficient of
        the leaf sub-cubes, the largest of the element), exact up to the rounding allowance,
        which the verdict alone takes off.
    det_min, det_max: smallest / largest det J sampled (det_lower <= det_min).
    det_centre: det J at the centre (0.5, 0.5, 0.5).
    sj_grid: smallest scaled Jacobian over the Bernstein grid and the refined sub-cube corners.
    boxes: sub-cubes examined (1 = the element's own coefficients settled it).
    det_min_at: (nc, 3) reference point (r, s, t) in [0, 1]^3 where det_min was found: a witness
        of an invalid element, where an optimiser must push det J up.
    """

    validity: np.ndarray
    det_lower: np.ndarray
    det_upper: np.ndarray
    det_min: np.ndarray
    det_max: np.ndarray
    det_centre: np.ndarray
    sj_grid: np.ndarray
    boxes: np.ndarray
    det_min_at: np.ndarray

    def validate(self) -> "JacobianBounds":
        n = len(self.validity)
        for name in ("det_lower", "det_upper", "det_min", "det_max", "det_centre", "sj_grid", "boxes"):
            if len(getattr(self, name)) != n:
                raise ValueError(f"JacobianBounds.{name} has {len(getattr(self, name))} values for {n} elements")
        if self.det_min_at.shape != (n, 3):
            raise ValueError(f"JacobianBounds.det_min_at has shape {self.det_min_at.shape}, expected ({n}, 3)")
        bad = np.flatnonzero(self.det_lower > self.det_min)
        if bad.size:
            raise ValueError(f"element {bad[0]}: certified lower bound {self.det_lower[bad[0]]} above a sample "
                             f"{self.det_min[bad[0]]}")
        return self


@lru_cache(maxsize=64)
def grid_tables(p: int, kind: str) -> tuple:
    """1D Lagrange values and derivatives of order p at a tensor grid: (t (m,), V (m,p+1), D (m,p+1)).

    kind: "bernstein" (the (3p) Chebyshev-Lobatto certificate points), "gauss" (p + 1 Gauss-
    Legendre points), "nodes" (the p + 1 equispaced nodes), "centre" (0.5).
    """
    t = {"bernstein": lambda: bernstein.sample_nodes(3 * p - 1), "gauss": lambda: gauss_legendre_01(p + 1)[0],
         "nodes": lambda: equispaced_nodes(p), "centre": lambda: np.array([0.5])}[kind]()
    V, D = lagrange_basis(equispaced_nodes(p), t, derivative=True)
    for a in (V, D):
        a.setflags(write=False)
    return np.asarray(t), V, D


def local_lattice(points: np.ndarray, cells: np.ndarray, p: int) -> np.ndarray:
    """(p+1, p+1, p+1, 3, ne) float: element nodes relative to each element's first node, axes
    (k, j, i, xyz, element). Shifting first keeps rounding relative to the element's size; the
    element axis last makes every 1D contraction below one batched matrix product."""
    X = points[cells]                                       # (ne, n, 3)
    X = X - X[:, :1]
    n1 = p + 1
    return np.ascontiguousarray(X.transpose(1, 2, 0)).reshape(n1, n1, n1, 3, len(cells))


def tensor_frames(L: np.ndarray, V: np.ndarray, D: np.ndarray) -> tuple:
    """Columns J_r, J_s, J_t of the Jacobian on a tensor grid, by sum factorisation.

    L: (p+1, p+1, p+1, 3, ne) from local_lattice; V, D: (m, p+1) from grid_tables.
    Returns three (m, m, m, 3, ne) arrays over grid axes (k, j, i) = (t, s, r).
    """
    along = bernstein.along
    Vi, Di = along(V, L, 2), along(D, L, 2)
    ViVj = along(V, Vi, 1)
    Jr = along(V, along(V, Di, 1), 0)
    Js = along(V, along(D, Vi, 1), 0)
    Jt = along(D, ViVj, 0)
    return Jr, Js, Jt


def det_and_scaled(Jr: np.ndarray, Js: np.ndarray, Jt: np.ndarray) -> tuple:
    """Columns (..., 3, ne) -> det J, scaled Jacobian, |J_r||J_s||J_t|, each (..., ne).

    The scaled Jacobian is 0 where an edge vector has zero length."""
    (rx, ry, rz), (sx, sy, sz), (tx, ty, tz) = (np.moveaxis(J, -2, 0) for J in (Jr, Js, Jt))
    det = rx * (sy * tz - sz * ty) + ry * (sz * tx - sx * tz) + rz * (sx * ty - sy * tx)
    scale = np.sqrt((rx * rx + ry * ry + rz * rz) * (sx * sx + sy * sy + sz * sz) * (tx * tx + ty * ty + tz * tz))
    sj = np.divide(det, scale, out=np.zeros_like(det), where=scale > _TINY)
    return det, sj, scale


@lru_cache(maxsize=32)
def _abs_tables(p: int) -> tuple:
    """|V|, |D| on the certificate grid and |M| of its transform (for the rounding bounds)."""
    _, V, D = grid_tables(p, "bernstein")
    out = (np.abs(V), np.abs(D), np.abs(bernstein.from_samples(3 * p - 1)))
    for a in out:
        a.setflags(write=False)
    return out


def sample_error_bound(L: np.ndarray, p: int, Jr, Js, Jt, det) -> np.ndarray:
    """(m, m, m, ne) bound of the rounding error of det J at the certificate's samples.

    Each Jacobian entry is a sum over nodes of x_n w_n (x relative to the element's first node,
    w the basis derivative weights): its error is at most gamma * sum |x_n| |w_n| with
    gamma = (4 (p + 1) + 4) eps (the contractions, the tables' own rounding), and
    sum |x_n| |w_n| <= max |x_n| sum |w_n|, where sum |w_n| is a product of three 1D sums
    (the weights are a tensor product): per column A_r <= gamma |x|_max W_r, a bound at most a
    few times the contraction of |x| with |w| (|x| <= the element's diameter) at none of its
    cost. That bound enters det J = J_r . (J_s x J_t) to first order as |A_r| |J_s| |J_t| +
    |J_r| |A_s| |J_t| + |J_r| |J_s| |A_t|; the determinant's own arithmetic adds
    8 eps |J_r| |J_s| |J_t|. Unlike a bound in |J| alone this holds for stretched elements,
    where the entries cancel."""
    aV, aD, _ = _abs_tables(p)
    eps = np.finfo(float).eps
    gamma = (4 * (p + 1) + 4) * eps
    sV, sD = aV.sum(1), aD.sum(1)                                   # (m,) per sample, one axis
    # the axes (k, j, i) = (t, s, r) of tensor_frames: D on the column's own axis
    w = [np.einsum("k,j,i->kji", *f)[..., None] for f in ((sV, sV, sD), (sV, sD, sV), (sD, sV, sV))]
    ne = L.shape[-1]
    x_max = gamma * np.sqrt((np.abs(L).reshape(-1, 3, ne).max(0) ** 2).sum(0))    # (ne,)
    n = [np.sqrt(np.einsum("...ce,...ce->...e", J, J)) for J in (Jr, Js, Jt)]
    return x_max * (w[0] * n[1] * n[2] + n[0] * w[1] * n[2] + n[0] * n[1] * w[2]) \
        + 8 * eps * n[0] * n[1] * n[2] + 4 * eps * np.abs(det)


def coefficient_error_bound(err: np.ndarray, det: np.ndarray, p: int) -> np.ndarray:
    """(n, n, n, ne) rounding allowance of each Bernstein coefficient: |M| per axis applied to
    the sample error bound, plus the transform's own rounding (3 axes x n terms x eps)."""
    _, _, aM = _abs_tables(p)
    return 2.0 * bernstein.per_axis(aM, err + 3 * len(aM) * np.finfo(float).eps * np.abs(det))


def frames_at(L: np.ndarray, owner: np.ndarray, xi: np.ndarray) -> tuple:
    """Jacobian columns at one reference point per row: L (p+1, p+1, p+1, 3, ne) from
    local_lattice, owner (m,) elements of L, xi (m, 3) -> J_r, J_s, J_t each (3, m)."""
    p = L.shape[0] - 1
    nodes = equispaced_nodes(p)
    (vr, dr), (vs, ds), (vt, dt) = (lagrange_basis(nodes, xi[:, a], derivative=True) for a in range(3))
    X = L[..., owner]                                        # (k, j, i, 3, m)

    def contract(wi, wj, wk):
        return np.einsum("kjixm,mi,mj,mk->xm", X, wi, wj, wk, optimize=True)
    return contract(dr, vs, vt), contract(vr, ds, vt), contract(vr, vs, dt)


def certify(points, cells, order: int, rtol: float = RTOL, max_depth: int = MAX_DEPTH,
            max_boxes: int = MAX_BOXES) -> JacobianBounds:
    """Certificate of det J > 0 for every element (module docstring), vectorised over elements.

    points: (N, 3) float; cells: (nc, (p+1)^3) int, tubemesh order; order: p >= 1.
    rtol: relative tightness of det_lower; max_depth, max_boxes: subdivision limits per element.
    """
    points = np.asarray(points, float)
    cells = np.asarray(cells)
    p = int(order)
    nc = len(cells)
    out = {k: np.empty(nc) for k in ("lo", "hi", "dmin", "dmax", "centre", "sj", "boxes")}
    out["at"] = np.empty((nc, 3))
    validity = np.empty(nc, np.int8)
    step = max(1, POINTS_PER_CHUNK // (3 * p) ** 3)
    for s in range(0, nc, step):
        part = _certify_chunk(local_lattice(points, cells[s:s + step], p), p, rtol, max_depth, max_boxes)
        validity[s:s + step] = part.pop("validity")
        for k, v in part.items():
            out[k][s:s + step] = v
    return JacobianBounds(validity=validity, det_lower=out["lo"], det_upper=out["hi"], det_min=out["dmin"],
                          det_max=out["dmax"], det_centre=out["centre"], sj_grid=out["sj"],
                          boxes=out["boxes"].astype(np.int64), det_min_at=out["at"]).validate()


def _certify_chunk(L, p, rtol, max_depth, max_boxes) -> dict:
    """Certificate of the elements of one chunk (L from local_lattice): arrays for certify."""
    ne = L.shape[-1]
    _, V, D = grid_tables(p, "bernstein")
    frames = tensor_frames(L, V, D)
    det, sj, _ = det_and_scaled(*frames)                              # (m, m, m, ne)
    err = sample_error_bound(L, p, *frames, det)
    B = np.ascontiguousarray(np.moveaxis(bernstein.to_bernstein(det), -1, 0))   # (ne, n, n, n)
    E = np.ascontiguousarray(np.moveaxis(coefficient_error_bound(err, det, p), -1, 0))
    flat = det.reshape(-1, ne)
    sample = flat.min(0)
    t = bernstein.sample_nodes(3 * p - 1)
    k, j, i = np.unravel_index(flat.argmin(0), det.shape[:3])
    at = np.c_[t[i], t[j], t[k]]                                      # where the grid minimum is
    # a sample below minus its own error bound is a point with det J < 0
    negative = ((det + err).reshape(-1, ne) < 0).any(0)
    _, Vc, Dc = grid_tables(p, "centre")
    centre = det_and_scaled(*tensor_frames(L, Vc, Dc))[0].reshape(ne)
    state = {"sample": sample.copy(), "lower": np.full(ne, np.inf), "bound": np.full(ne, np.inf),
             "negative": negative, "boxes": np.ones(ne), "tol": rtol * np.abs(flat).max(0),
             "tighten_below": TIGHTEN_BELOW * np.abs(flat).max(0),
             "best_xi": np.full((ne, 3), np.nan)}
    if p > MAX_CERTIFIED_ORDER:
        max_depth = 0                                                  # bounds only, no verdict
    _refine(B, E, np.zeros((ne, 3)), np.arange(ne), 0, state, max_depth, max_boxes)
    sj_min = sj.reshape(-1, ne).min(0)
    refined = np.flatnonzero(np.isfinite(state["best_xi"][:, 0]))
    if refined.size:                     # the worst refined corner, evaluated directly
        d_at, sj_at, _ = det_and_scaled(*frames_at(L, refined, state["best_xi"][refined]))
        state["sample"][refined] = np.minimum(state["sample"][refined], d_at)
        sj_min[refined] = np.minimum(sj_min[refined], sj_at)
    at[refined] = state["best_xi"][refined]
    validity = np.full(ne, UNCERTAIN, np.int8)
    if p <= MAX_CERTIFIED_ORDER:
        validity[state["lower"] > 0] = VALID
        validity[state["negative"]] = INVALID
    return {"validity": validity, "lo": np.minimum(state["bound"], state["sample"]),
            "hi": B.reshape(ne, -1).max(1), "dmin": state["sample"], "dmax": flat.max(0), "centre": centre,
            "sj": sj_min, "boxes": state["boxes"], "at": at}


#: (8, 3) int: corner / octant c of a cube as its (r, s, t) halves, c = h_r + 2 h_s + 4 h_t
_CORNERS = np.array([[c & 1, (c >> 1) & 1, (c >> 2) & 1] for c in range(8)])


def _refine(B, E, origin, owner, depth, state, max_depth, max_boxes):
    """Branch and bound on sub-cubes (module docstring); updates ``state`` in place.

    B (m, n, n, n) coefficients over axes (t, s, r) and E (m, n, n, n) their rounding allowance;
    origin (m, 3) lower corner (r, s, t) of each sub-cube of edge 2^-depth; owner (m,) element
    of each. state, per element: "sample" (smallest det J value found), "negative" (a value
    proven < 0), "lower" / "bound" (smallest B - E / B of the sub-cubes settled), "boxes", "tol",
    "best_xi" (where "sample" was found, NaN if only on the grid).
    """
    m, n = len(B), B.shape[-1]
    bmin = B.reshape(m, -1).min(1)
    lower = (B - E).reshape(m, -1).min(1)
    # split to settle the sign where a coefficient is not positive (where all are positive but
    # within their allowance, splitting cannot help: the allowance does not shrink), or to
    # tighten the bound; never once the element is proven invalid
    sign = (lower <= 0) & (bmin <= 0)
    tight = (bmin < state["sample"][owner] - state["tol"][owner]) & (bmin < state["tighten_below"][owner])
    split = (sign | tight) & ~state["negative"][owner] & (depth < max_depth)
    if split.any():
        # a sub-cube splits only while its element stays within max_boxes
        cnt = np.bincount(owner[split], minlength=len(state["boxes"]))
        room = state["boxes"] + 8 * cnt <= max_boxes
        split &= room[owner]
    keep = ~split
    np.minimum.at(state["lower"], owner[keep], lower[keep])
    np.minimum.at(state["bound"], owner[keep], bmin[keep])
    if not split.any():
        return
    B, E, origin, owner = B[split], E[split], origin[split], owner[split]
    np.add.at(state["boxes"], owner, 8)
    h = 0.5 ** (depth + 1)
    idx = _CORNERS * (n - 1)
    per_batch = max(1, COEFFS_PER_BATCH // (16 * n ** 3))
    for s in range(0, len(B), per_batch):
        mb = len(B[s:s + per_batch])
        # L, R >= 0 with unit row sums: the allowance splits like the coefficients, plus the
        # rounding of the split itself (3 axes x n terms x eps x the largest |coefficient|)
        CE = bernstein.split_octants(np.concatenate([B[s:s + per_batch], E[s:s + per_batch]]))
        C, CE = CE[:mb].reshape(-1, n, n, n), CE[mb:].reshape(-1, n, n, n)
        big = np.abs(B[s:s + per_batch]).reshape(mb, -1).max(1)
        CE += np.repeat(3 * n * np.finfo(float).eps * big, 8)[:, None, None, None]
        o = (origin[s:s + per_batch, None, :] + h * _CORNERS[None]).reshape(-1, 3)
        w = np.repeat(owner[s:s + per_batch], 8)
        # corner coefficients are values of det J at the sub-cube corners
        corner = C[:, idx[:, 2], idx[:, 1], idx[:, 0]]                         # (8 mb, 8)
        neg = (corner + CE[:, idx[:, 2], idx[:, 1], idx[:, 0]] < 0).any(1)
        state["negative"][w[neg]] = True
        k = corner.argmin(1)
        _record_samples(state, w, corner[np.arange(len(C)), k], o + h * _CORNERS[k])
        _refine(C, CE, o, w, depth + 1, state, max_depth, max_boxes)


def _record_samples(state, owner, val, xi):
    """Keep per element the smallest sampled det J (val (m,), at xi (m, 3)) and where it is."""
    order = np.lexsort((val, owner))
    first = np.unique(owner[order], return_index=True)[1]
    rows = order[first]
    e = owner[rows]
    better = val[rows] < state["sample"][e]
    e, rows = e[better], rows[better]
    state["sample"][e] = val[rows]
    state["best_xi"][e] = xi[rows]
