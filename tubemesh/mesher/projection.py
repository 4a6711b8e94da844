"""Projection of mesher nodes onto the implicit surface: batches of points, free or within a
plane, with the fallbacks the mesher needs (slow saddles, rays from a cap centre), failures named
by block; and the geometry-order wall edges built from such projections."""
from __future__ import annotations

import numpy as np

from ..surface import ProjectionError, project_in_plane, ray_to_surface
from .errors import MeshingError, block_name

#: Relative surface tolerance: |f - iso| <= REL_TOL * L * median|grad f| (L = bounding-box
#: diagonal of the block vertices), i.e. a distance of about REL_TOL * L.
REL_TOL = 1e-12
MAX_ITER = 40
#: in-plane projection steps allowed to the few points that did not converge in MAX_ITER
SLOW_MAX_ITER = 400


def project_along_rays(surface, origins, points, tol):
    """Move each point along the ray from its origin through it to the first crossing of f = iso
    (t in (0, 3]; tubemesh.surface.ray_to_surface). Returns (x, converged, residual)."""
    o = np.asarray(origins, float).reshape(-1, 3)
    x, hit = ray_to_surface(surface, o, np.asarray(points, float).reshape(-1, 3) - o, 3.0)
    res = np.abs(surface.value(x) - surface.iso)
    return x, hit & (res <= tol), res


class Projector:
    """Projects batches of points; unconstrained via surface.project_to_surface, cap points in
    their plane; failures raise MeshingError naming a block."""

    def __init__(self, surface, bs, tol):
        self.surface, self.bs, self.tol = surface, bs, tol
        self.points = 0
        self.fallbacks = 0

    def __call__(self, X, normals, owner_block, what, max_step=None, free_ok=None, centre=None, soft=None):
        """X: (n, 3); normals: (n, 3), zero rows = unconstrained; owner_block: (n,) block ids;
        max_step: None, scalar or (n,) step clamp of the constrained points; free_ok: None or
        (n,) bool, constrained points that may fall back to the unconstrained projection;
        centre: None or (n, 3), finite rows: constrained points that may fall back to the ray
        from that centre (cap points: the ray stays in the cap plane); soft: None or (n,) bool
        output: constrained points that fail are marked there (and kept at their best position)
        instead of raising."""
        X = np.asarray(X, float).reshape(-1, 3)
        out = X.copy()
        if len(X) == 0:
            return out
        self.points += len(X)
        con = np.einsum("ij,ij->i", normals, normals) > 0
        free = np.flatnonzero(~con)
        if free.size:
            try:
                # the surface's own step safeguard (e.g. ConvolutionSurface: half the local radius)
                pr = self.surface.project_to_surface(X[free], tol=self.tol, max_iter=MAX_ITER, strict=True)
            except ProjectionError as err:
                bad = free[np.asarray(err.indices, int)]
                self._fail(X, bad, owner_block, what, str(err))
            out[free] = pr.points
        cidx = np.flatnonzero(con)
        if cidx.size:
            ms = None if max_step is None else np.broadcast_to(np.asarray(max_step, float), (len(X),))[cidx]
            x, ok, res = project_in_plane(self.surface, X[cidx], normals[cidx], self.tol, max_step=ms)
            if not ok.all():
                # slow convergence where the plane runs along a saddle of the field (between two
                # branches that merge): more damped steps for those few points
                sub = np.flatnonzero(~ok)
                y, good, r = project_in_plane(self.surface, X[cidx[sub]], normals[cidx[sub]], self.tol,
                                              max_iter=SLOW_MAX_ITER, max_step=None if ms is None else ms[sub])
                x[sub[good]], ok[sub[good]], res[sub[good]] = y[good], True, r[good]
            if free_ok is not None and not ok.all():
                # the plane is nearly tangent to the surface there, or leads out of the field:
                # project those points without the plane (allowed only where free_ok)
                sub = np.flatnonzero(~ok & np.asarray(free_ok, bool)[cidx])
                if sub.size:
                    pr = self.surface.project_to_surface(X[cidx[sub]], tol=self.tol, max_iter=MAX_ITER,
                                                         strict=False)
                    g = sub[pr.converged]
                    x[g], ok[g], res[g] = pr.points[pr.converged], True, pr.residual[pr.converged]
                    self.fallbacks += int(g.size)
            if free_ok is not None and max_step is not None and not ok.all():
                # last resort of free points: bisect along the line of the surface gradient
                # through the start point (within +-2 step lengths)
                sub = np.flatnonzero(~ok & np.asarray(free_ok, bool)[cidx])
                if sub.size:
                    x0 = X[cidx[sub]]
                    _, g0 = self.surface.value_and_gradient(x0)
                    g0 /= np.maximum(np.linalg.norm(g0, axis=1, keepdims=True), 1e-300)
                    h = 2.0 * ms[sub][:, None]
                    y, good, r = project_along_rays(self.surface, x0 + h * g0, x0, self.tol)
                    g = sub[good]
                    x[g], ok[g], res[g] = y[good], True, r[good]
                    self.fallbacks += int(g.size)
            if centre is not None and not ok.all():
                cen = np.asarray(centre, float)[cidx]
                sub = np.flatnonzero(~ok & np.isfinite(cen).all(1))
                if sub.size:
                    y, good, r = project_along_rays(self.surface, cen[sub], X[cidx[sub]], self.tol)
                    g = sub[good]
                    x[g], ok[g], res[g] = y[good], True, r[good]
                    self.fallbacks += int(g.size)
            if soft is not None and not ok.all():
                soft[cidx[~ok]] = True
                ok[:] = True
            if not ok.all():
                bad = cidx[~ok]
                self._fail(X, bad, owner_block, what, f"|f - C| = {res[~ok][0]:.3g}, projected within a plane")
            out[cidx] = x
        if not np.isfinite(out).all():
            bad = np.flatnonzero(~np.isfinite(out).all(1))
            self._fail(X, bad, owner_block, what, "non-finite position")
        return out

    def _fail(self, X, bad, owner_block, what, detail):
        b = int(owner_block[bad[0]])
        raise MeshingError(
            f"{len(bad)} {what} node(s) did not reach the surface; first in {block_name(self.bs, b)} "
            f"starting at {X[bad[0]].tolist()} ({detail}). Likely causes: the block is too coarse or "
            f"too far from the surface there, or (cap points, projected within the cap plane) the "
            f"surface does not cross the cap plane near that point, e.g. where the surfaces of two "
            f"branches merge.")



def _arc_inverse(X, target):
    """Batched inverse of the normalised arc length of polylines.

    X: (nc, M, 3) polyline vertices; target: (k,) values in [0, 1]. Returns idx (nc, k) int in
    1..M-1 and w (nc, k) in [0, 1]: the point at arc fraction target lies on segment idx - 1 -> idx
    at fraction w.
    """
    nc, M = X.shape[:2]
    seg = np.linalg.norm(np.diff(X, axis=1), axis=2)
    cum = np.concatenate([np.zeros((nc, 1)), np.cumsum(seg, axis=1)], axis=1)
    cum /= np.maximum(cum[:, -1:], 1e-300)
    # rows shifted apart so one searchsorted serves all
    shift = 2.0 * np.arange(nc)[:, None]
    q = target[None] + shift
    idx = np.searchsorted((cum + shift).ravel(), q.ravel()).reshape(q.shape) - np.arange(nc)[:, None] * M
    idx = np.clip(idx, 1, M - 1)
    rows = np.arange(nc)[:, None]
    c0, c1 = cum[rows, idx - 1], cum[rows, idx]
    w = np.clip((target[None] - c0) / np.maximum(c1 - c0, 1e-300), 0.0, 1.0)
    return idx, w


def local_plane(cap_plane, tangent):
    """(n, 3) constraint normals: the given plane (cap, or the planar section of a gently turning
    edge) where nonzero, else the unit tangent (zero if none)."""
    t = np.asarray(tangent, float)
    ln = np.linalg.norm(t, axis=1, keepdims=True)
    out = np.where(ln > 0, t / np.maximum(ln, 1e-300), 0.0)
    cap = np.einsum("ij,ij->i", cap_plane, cap_plane) > 0
    out[cap] = cap_plane[cap]
    return out


def _project_rows(X, tangent, project, plane, owner, step, free_ok, centre, soft):
    """(nW, k, 3): the points X (nW, k, 3) of nW wall edges projected, each within
    local_plane(its edge's plane, tangent (nW, k, 3)), with its edge's owner, step clamp, free_ok
    and cap centre (geometry_edges' arguments); soft as there."""
    nW, k = X.shape[:2]
    fl = None if soft is None else np.zeros(nW * k, bool)
    out = project(X.reshape(-1, 3), local_plane(np.repeat(plane, k, 0), tangent.reshape(-1, 3)),
                  np.repeat(owner, k), "geometry edge", np.repeat(step, k), np.repeat(free_ok, k),
                  np.repeat(centre, k, 0), soft=fl).reshape(nW, k, 3)
    if soft is not None:
        soft |= fl.reshape(nW, k).any(1)
    return out


def geometry_edges(P0, P1, G, project, plane, owner, step, levels, free_ok, centre, soft=None, start=None):
    """(nW, G+1, 3) geometry-order wall edges from end points P0, P1 (nW, 3) on the surface.

    The edge is refined by bisection `levels` times (each new midpoint projected from the
    midpoint of its already projected neighbours, so every start point is close to the surface
    even on a strongly curved tube), then G + 1 nodes are placed at equal arc length along the
    fine polyline and projected. Each projection is restricted to the plane normal to the local
    tangent (the segment being split), so points cannot slide along the curve or jump across a
    strongly turning edge; cap edges and gently turning edges use their fixed plane instead.
    plane: (nW, 3) fixed plane normals (zero rows: use the local tangent); owner: (nW,) blocks;
    step: (nW,) step clamp; free_ok: (nW,) bool, may fall back to unconstrained projection;
    centre: (nW, 3) cap centre (NaN: none) for the ray fallback; soft: None or (nW,) bool
    output, edges with a node that did not reach the surface (instead of raising). start: None
    or (nW, k+1, 3) polylines from P0 to P1 near the surface (e.g. the edges on another surface)
    to refine instead of the chords: their inner vertices are projected first (within the plane
    normal to the polyline there), step is then per segment of start.
    """
    nW = len(P0)
    if start is None:
        X = np.stack([P0, P1], 1)
    else:
        X = np.array(start, float)
        X[:, 0], X[:, -1] = P0, P1
        if X.shape[1] > 2:
            X[:, 1:-1] = _project_rows(X[:, 1:-1], X[:, 2:] - X[:, :-2], project, plane, owner, step, free_ok,
                                       centre, soft)
    for lev in range(levels):
        mid = _project_rows(0.5 * (X[:, :-1] + X[:, 1:]), X[:, 1:] - X[:, :-1], project, plane, owner,
                            step / 2 ** lev, free_ok, centre, soft)
        Y = np.empty((nW, 2 * mid.shape[1] + 1, 3))
        Y[:, 0::2] = X
        Y[:, 1::2] = mid
        X = Y
    idx, w = _arc_inverse(X, np.linspace(0.0, 1.0, G + 1))
    rows = np.arange(nW)[:, None]
    Ge = (1 - w)[..., None] * X[rows, idx - 1] + w[..., None] * X[rows, idx]
    Ge[:, 0], Ge[:, -1] = P0, P1
    if G > 1:
        tan = (X[rows, idx] - X[rows, idx - 1])[:, 1:-1]
        Ge[:, 1:-1] = _project_rows(Ge[:, 1:-1], tan, project, plane, owner, step / 2 ** levels, free_ok,
                                    centre, soft)
    return Ge
