"""Implicit Laplacian mesh contraction (Au et al. 2008): step 3 of tubemesh.extraction."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.sparse import coo_matrix, diags
from scipy.sparse.linalg import splu

from .surface_mesh import _diag, triangle_areas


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
