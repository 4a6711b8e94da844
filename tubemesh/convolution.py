r"""Radius-controlled convolution surface of a skeleton (paper Sect. 2.2-2.3, eqs. 5-9).

Field
-----
For a skeleton segment Gamma(s) = a + s (b - a), s in [0, 1], of length L, the segment field is
(paper eq. 5)

    C_Gamma(x) = int_0^1 K(g(Gamma(s), x - Gamma(s))) g(Gamma(s), Gamma'(s)) ds,

with the compactly supported kernel (eq. 7) K(q) = 35/16 (1 - q^2)^3 on [0, 1], 0 beyond, and the
metric (eq. 8) g(y, v) = sqrt(v^T G(y) v). For circular cross-sections we use the isotropic metric
G(s) = I / lambda(s)^2, i.e. U is any frame and D = I / lambda^2, with a scale lambda(s) that varies
linearly along the segment between its two end values. Then

    g(Gamma, x - Gamma) = |x - Gamma(s)| / lambda(s),   g(Gamma, Gamma') = L / lambda(s),

and the total field is f(x) = sum over segments (eq. 9). f > C inside the vessel.

Radius control (derivation of rho*)
-----------------------------------
Take an infinite straight line with constant lambda and a point at distance d from it; t is the
arc length along the line and delta = d / lambda. The arc-length factor g(Gamma, Gamma') dt
= dt / lambda turns the integral into one over u = t / lambda:

    f(d) = int K(sqrt(delta^2 + u^2)) du = 35/16 int_{-w}^{w} (w^2 - u^2)^3 du,  w^2 = 1 - delta^2
         = 35/16 w^7 int_{-1}^{1} (1 - v^2)^3 dv = 35/16 * 32/35 * w^7 = 2 (1 - delta^2)^{7/2}.

(Checked numerically in tests/core/test_convolution.py.) Without the 1/lambda in the
arc-length factor the field would be 2 lambda (1 - delta^2)^{7/2}, so the iso-surface would move
relative to r as r changes: the metric must scale the tangent too. Setting f(d) = C and
solving for delta gives

    delta* = rho*(C) = sqrt(1 - (C/2)^{2/7}),   defined for 0 < C < 2,

so choosing lambda(s) = r(s) / rho*(C) puts the iso-surface {f = C} of a long straight tube
exactly at the skeleton radius r for any iso value C. The kernel support radius is
lambda = r / rho*: 1.13 r at C = 0.01, 1.32 r at C = 0.1, 1.75 r at C = 0.5, 2.36 r at C = 1.
The iso value therefore sets how far segments blend at junctions: small C = tight support,
little blending.

Along a tapering segment the surface follows r(s) to first order (the error is O((dr/ds)^2)).

Quadrature
----------
With q^2 = |x - Gamma(s)|^2 / lambda(s)^2, the kernel is non-zero where
P(s) = lambda(s)^2 - |x - Gamma(s)|^2 > 0, a quadratic in s. For each (point, segment) pair we solve
P(s) = 0 analytically and integrate only over [s0, s1] = {P >= 0} cap [0, 1]: on that interval
the integrands

    f:      35/16 L P(s)^3 / lambda(s)^7
    grad f: -105/8 L P(s)^2 / lambda(s)^7 (x - Gamma(s))

are smooth (rational, polynomial for constant radius), so Clenshaw-Curtis quadrature with
n + 1 nodes (``quadrature_order`` = n) converges spectrally; for constant radius it is exact for
n >= 6. The clip bounds depend on x, but the integrands vanish there, so the gradient of the
exact integral is the integral of the gradient; the CC gradient agrees with finite differences
of the CC value to the quadrature error.

A segment whose scale changes faster than its length (|lambda1 - lambda0| >= L) has a convex P;
its support balls are then nested, so {P >= 0} cap [0, 1] is still one interval, ending at the
larger end: [root_hi, 1] when lambda grows, [0, root_lo] when it shrinks.

Edges whose radius changes by more than a factor 1.2 are split (internally, geometrically in r)
into sub-segments with a ratio <= 1.2: lambda stays linear on each piece, so the field is the
same, but lambda^-7 is resolved to ~1e-10 relative at the default order 10 (measured: order 8
gives 4e-8, order 10 1.5e-10, order 12 4e-13 at ratio 1.2; ratio 1.05 at order 10: 6e-14).

Cost
----
A uniform grid of cells (edge: a quarter of the median support radius, at most ~4M cells)
holds, per cell, the segments whose support capsule (segment swept by a ball of radius
max(lambda0, lambda1)) can reach the cell. A point's candidate segments are those of its cell;
pairs whose support interval is empty are dropped (P is concave: test P at its maximiser)
before the quadrature, so the cost per point depends only on nearby segments. Per pair the
quadrature needs scalars only: P(s) and lambda(s) at the nodes come from one small matrix
product each, and the sums sum w P^3/lambda^7, sum w P^2/lambda^7 and sum w s P^2/lambda^7
give f and grad f = -105/8 L h (G0 (x - a) - G1 (b - a)). Points are processed in chunks and
pairs in cache-sized blocks (bounded memory), optionally on several threads.

SynthAorta case 1 (27 segments, 10^5 points near the wall, benchmarks/bench_convolution.py):
1.2-2.4 M points/s for f + grad f on one core of the (shared, loaded) test machine, 6.6-9.3x
the all-segments evaluation; the ideal ratio there is 27 / 2.48 supporting segments per point
= 10.9x. With every edge split into 4 (117 segments) the ratio is 8-14x (ideal 14.4x).
"""
from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor

import numpy as np

from .skeleton import Skeleton
from .surface import ImplicitSurface, Projection, ProjectionError

__all__ = ["ConvolutionSurface", "rho_star", "clenshaw_curtis", "line_field", "RADIUS_CONVENTIONS"]

#: Ways the radius of a segment that touches a junction is taken (see ConvolutionSurface).
RADIUS_CONVENTIONS = ("own", "linear")

_KF = 35.0 / 16.0   # kernel constant of f
_MAX_RATIO = 1.2    # largest scale ratio lambda_max / lambda_min within one sub-segment
_KG = -105.0 / 8.0  # d/d(x) of 35/16 (1 - q^2)^3 = -105/8 (1 - q^2)^2 (x - Gamma) / lambda^2
_ONES3 = np.ones(3)


def rho_star(iso: float) -> float:
    """rho*(C) = sqrt(1 - (C/2)^(2/7)): the iso-surface of a line sits at d = rho* lambda."""
    iso = float(iso)
    if not 0.0 < iso < 2.0:
        raise ValueError(f"iso value must lie in (0, 2) for the radius-controlled kernel, got {iso}")
    return float(np.sqrt(1.0 - (iso / 2.0) ** (2.0 / 7.0)))


def line_field(d, lam):
    """Field of an infinite straight line with constant scale lam at distance d: 2 (1 - (d/lam)^2)^(7/2)."""
    u = np.clip(1.0 - (np.asarray(d, float) / lam) ** 2, 0.0, None)
    return 2.0 * u ** 3.5


def clenshaw_curtis(n: int):
    """Clenshaw-Curtis rule with n + 1 nodes on [-1, 1]: nodes (n+1,), weights (n+1,).

    Exact for polynomials of degree n (n + 1 for even n).
    """
    n = int(n)
    if n < 2:
        raise ValueError(f"quadrature order must be >= 2, got {n}")
    k = np.arange(n + 1)
    theta = k * np.pi / n
    t = np.cos(theta)
    j = np.arange(1, n // 2 + 1)
    b = np.where(2 * j == n, 1.0, 2.0)
    s = (b / (4.0 * j * j - 1.0))[None, :] * np.cos(2.0 * np.outer(theta, j))
    c = np.where((k == 0) | (k == n), 1.0, 2.0)
    w = c / n * (1.0 - s.sum(axis=1))
    t[np.abs(t) < 1e-15] = 0.0
    return t[::-1].copy(), w[::-1].copy()


def segment_radii(skeleton: Skeleton, convention: str = "own") -> np.ndarray:
    """(m, 2) float, the radius at the start and end of each skeleton edge.

    'linear': the radii of the two skeleton points (every segment at a junction starts with the
    junction radius). 'own': a segment that joins a junction (degree >= 3) to a non-junction
    takes the radius of its non-junction end at both ends, so side branches keep their own
    radius up to the junction instead of inheriting the (larger) trunk radius; segments between
    two junctions or two non-junctions are linear.
    """
    if convention not in RADIUS_CONVENTIONS:
        raise ValueError(f"branch_radius must be one of {RADIUS_CONVENTIONS}, got {convention!r}")
    e = skeleton.edges
    r = skeleton.radii[e].astype(float)  # (m, 2)
    if convention == "own":
        junc = skeleton.degree[e] >= 3
        first = junc[:, 0] & ~junc[:, 1]
        second = junc[:, 1] & ~junc[:, 0]
        r[first, 0] = r[first, 1]
        r[second, 1] = r[second, 0]
    return r


class ConvolutionSurface(ImplicitSurface):
    """Radius-controlled convolution surface of a skeleton (see the module docstring).

    skeleton: Skeleton, points (n,3) and radii (n,) in the same length unit.
    iso: the iso value C in (0, 2); the surface is {f = C}, f > C inside. It also sets the kernel
        support lambda = r / rho*(C) and so the amount of blending at junctions (smaller = tighter).
        The default 0.1 matches the authors' SynthAorta meshes best of the values measured
        (benchmarks/surface_vs_authors.py).
    quadrature_order: n, Clenshaw-Curtis rule with n + 1 nodes per (point, segment) pair.
    branch_radius: 'own' (default) or 'linear', see :func:`segment_radii`.
    n_threads: worker threads over chunks of a large point set (numpy releases the GIL in its
        loops). Default 1: on the 2-core test machine, shared with other jobs, 2 threads were
        not reliably faster (benchmarks/bench_convolution.py prints both).
    chunk_size: points per chunk (bounds memory; chunks are the unit of threading).
    pair_block: (point, segment) pairs per quadrature block (keeps the work arrays in cache).
    cell_size: edge of the culling grid cells (default a quarter of the median support radius).
    """

    def __init__(self, skeleton: Skeleton, iso: float = 0.1, quadrature_order: int = 10,
                 branch_radius: str = "own", n_threads: int = 1, chunk_size: int = 16384,
                 cell_size: float | None = None, pair_block: int = 8192):
        self.skeleton = skeleton
        self.iso = float(iso)
        self.rho = rho_star(self.iso)
        self.quadrature_order = int(quadrature_order)
        self.branch_radius = branch_radius
        self.n_threads = max(1, int(n_threads or 1))
        self.chunk_size = int(chunk_size)
        self.pair_block = int(pair_block)
        t, w = clenshaw_curtis(self.quadrature_order)
        self._t = t
        self._W = np.ascontiguousarray(np.c_[w, w * t])  # (nq, 2): sums of Q and of t Q
        self._T3 = np.ascontiguousarray(np.stack([t * t, t, np.ones_like(t)]))  # (3, nq)
        self._w = w
        e = skeleton.edges
        if len(e) == 0:
            raise ValueError("the skeleton has no edges")
        length = np.linalg.norm(skeleton.points[e[:, 1]] - skeleton.points[e[:, 0]], axis=1)
        if (length <= 0).any():
            k = int(np.flatnonzero(length <= 0)[0])
            raise ValueError(f"skeleton edge {k} {e[k].tolist()} has zero length")
        self.edge_radii = segment_radii(skeleton, branch_radius)  # (m, 2)
        # Split edges whose radius changes a lot into sub-segments with a scale ratio <= 1.2 at
        # most (the field is additive and lambda stays linear, so this is the same field; it
        # keeps lambda^-7 well resolved by the quadrature). Split points are geometric in r.
        r0, r1 = self.edge_radii[:, 0], self.edge_radii[:, 1]
        nsub = np.maximum(1, np.ceil(np.log(np.maximum(r0, r1) / np.minimum(r0, r1)) / np.log(_MAX_RATIO) - 1e-9)).astype(np.int64)
        edge = np.repeat(np.arange(len(e)), nsub)
        k = np.arange(nsub.sum()) - np.repeat(np.cumsum(nsub) - nsub, nsub)
        q = r1[edge] / r0[edge]
        def split(j):  # edge parameter of split point j of each sub-segment
            with np.errstate(invalid="ignore", divide="ignore"):
                s_geo = (r0[edge] * q ** (j / nsub[edge]) - r0[edge]) / (r1[edge] - r0[edge])
            return np.where(np.isclose(q, 1.0), j / nsub[edge], s_geo)
        sa, sb = split(k), split(k + 1)
        sa[k == 0] = 0.0
        sb[k == nsub[edge] - 1] = 1.0
        pa, pb = skeleton.points[e[edge, 0]], skeleton.points[e[edge, 1]]
        self.seg_edge = edge                       # (ms,) skeleton edge of each sub-segment
        self.seg_s = np.c_[sa, sb]                 # (ms, 2) edge parameters of its ends
        a = pa + sa[:, None] * (pb - pa)
        b = pa + sb[:, None] * (pb - pa)
        self.seg_a = np.ascontiguousarray(a)
        self.seg_e = np.ascontiguousarray(b - a)
        self.seg_length = np.linalg.norm(self.seg_e, axis=1)
        self.seg_radii = np.c_[r0[edge] + sa * (r1[edge] - r0[edge]), r0[edge] + sb * (r1[edge] - r0[edge])]
        lam = self.seg_radii / self.rho
        self.seg_lam0 = np.ascontiguousarray(lam[:, 0])
        self.seg_dlam = np.ascontiguousarray(lam[:, 1] - lam[:, 0])
        self.seg_lam_max = lam.max(axis=1)
        L2 = self.seg_length ** 2
        A = self.seg_dlam ** 2 - L2  # leading coefficient of P(s)
        # |dlambda| >= L: the support balls are nested and P is convex (A = 0 is moved to a
        # relative 1e-14 > 0, a negligible change of P, so that both roots exist)
        self.seg_degenerate = A >= -1e-14 * L2
        self.seg_A = np.where(self.seg_degenerate, np.maximum(A, 1e-14 * L2), A)
        self._any_degenerate = bool(self.seg_degenerate.any())
        self.seg_c0 = self.seg_lam0 ** 2
        self.seg_c1 = 2.0 * self.seg_lam0 * self.seg_dlam
        self.seg_m2A = np.where(self.seg_degenerate, 0.0, -0.5 / np.where(self.seg_degenerate, -1.0, self.seg_A))
        self._build_grid(cell_size)

    # ------------------------------------------------------------------ grid
    def _build_grid(self, cell_size):
        """Uniform grid: for each cell, the segments whose support capsule may reach it."""
        a, e, lam = self.seg_a, self.seg_e, self.seg_lam_max
        lo = np.minimum(a, a + e) - lam[:, None]
        hi = np.maximum(a, a + e) + lam[:, None]
        origin = lo.min(axis=0)
        extent = hi.max(axis=0) - origin
        h = float(cell_size) if cell_size else 0.25 * float(np.median(lam))
        h = max(h, float((np.prod(extent) / 4e6) ** (1.0 / 3.0)))  # at most ~4M cells
        dims = np.maximum(np.ceil(extent / h).astype(np.int64), 1)
        ilo = np.clip(np.floor((lo - origin) / h).astype(np.int64), 0, dims - 1)
        ihi = np.clip(np.floor((hi - origin) / h).astype(np.int64), 0, dims - 1)
        span = ihi - ilo + 1  # (m, 3)
        count = span.prod(axis=1)
        seg = np.repeat(np.arange(len(a)), count)
        local = np.arange(count.sum()) - np.repeat(np.cumsum(count) - count, count)
        sx, sy = span[seg, 0], span[seg, 1]
        ijk = ilo[seg] + np.c_[local % sx, (local // sx) % sy, local // (sx * sy)]
        # keep cells whose centre is within lam + half diagonal of the segment
        c = origin + (ijk + 0.5) * h
        w = c - a[seg]
        L2 = np.einsum("ij,ij->i", e, e)
        s = np.clip(np.einsum("ij,ij->i", w, e[seg]) / L2[seg], 0.0, 1.0)
        dist = np.linalg.norm(w - s[:, None] * e[seg], axis=1)
        keep = dist <= lam[seg] + 0.5 * np.sqrt(3.0) * h
        seg, ijk = seg[keep], ijk[keep]
        key = ijk[:, 0] + dims[0] * (ijk[:, 1] + dims[1] * ijk[:, 2])
        order = np.argsort(key, kind="stable")
        ncell = int(dims.prod())
        self._grid_origin, self._grid_h, self._grid_dims = origin, h, dims
        self._grid_seg = seg[order].astype(np.int64)
        self._grid_ptr = np.searchsorted(key[order], np.arange(ncell + 1)).astype(np.int64)

    def candidate_pairs(self, points: np.ndarray):
        """(point index (k,), segment index (k,)) of all pairs that may interact (grid lookup)."""
        x = np.asarray(points, float).reshape(-1, 3)
        ijk = np.floor((x - self._grid_origin) / self._grid_h).astype(np.int64)
        dims = self._grid_dims
        inside = ((ijk >= 0) & (ijk < dims)).all(axis=1)
        idx = np.flatnonzero(inside)
        ijk = ijk[idx]
        key = ijk[:, 0] + dims[0] * (ijk[:, 1] + dims[1] * ijk[:, 2])
        start = self._grid_ptr[key]
        cnt = self._grid_ptr[key + 1] - start
        total = int(cnt.sum())
        pi = np.repeat(idx, cnt)
        off = np.repeat(start - (np.cumsum(cnt) - cnt), cnt) + np.arange(total)
        return pi, self._grid_seg[off]

    # -------------------------------------------------------------- kernel
    def _pairs(self, x, pi, si, prune=True):
        """Contributions of (point, segment) pairs.

        x: (n, 3) points; pi, si: (k,) int pair indices. Returns (pi' (k',), f (k',), g (k', 3));
        when prune, pairs whose support interval is empty are dropped first.
        """
        # (np.take is much faster than fancy indexing for row gathers; (u * v) @ 1 than einsum)
        w = np.take(x, pi, axis=0)
        w -= np.take(self.seg_a, si, axis=0)  # x - a
        e = np.take(self.seg_e, si, axis=0)
        B = (w * e) @ _ONES3
        B *= 2.0
        B += self.seg_c1[si]                 # 2 (lam0 dlam + (x - a).e)
        Cc = self.seg_c0[si]
        Cc -= (w * w) @ _ONES3               # lam0^2 - |x - a|^2
        A = self.seg_A[si]
        has_degen = self._any_degenerate
        if prune:
            # P is concave: the support interval is non-empty iff P > 0 at its maximiser in [0, 1]
            sm = B * self.seg_m2A[si]
            np.clip(sm, 0.0, 1.0, out=sm)
            Pmax = A * sm
            Pmax += B
            Pmax *= sm
            Pmax += Cc
            if has_degen:  # convex P: its maximum on [0, 1] is at an end
                degen = self.seg_degenerate[si]
                Pmax[degen] = np.maximum(Cc[degen], (A + B + Cc)[degen])
            ok = Pmax > 0.0
            keep = np.flatnonzero(ok)
            pi, si, A, B, Cc = pi[keep], si[keep], A[keep], B[keep], Cc[keep]
            w, e = np.take(w, keep, axis=0), np.take(e, keep, axis=0)
        # support interval {P(s) = A s^2 + B s + Cc >= 0} cap [0, 1] from the roots of P
        disc = B * B
        disc -= 4.0 * A * Cc
        ok = disc > 0.0
        np.maximum(disc, 0.0, out=disc)
        sq = np.sqrt(disc, out=disc)
        q = np.copysign(sq, B)
        q += B
        q *= -0.5
        with np.errstate(divide="ignore", invalid="ignore"):
            r1 = q / A
            r2 = Cc / q
        s0 = np.fmin(r1, r2)
        s1 = np.fmax(r1, r2)
        np.maximum(s0, 0.0, out=s0)
        np.minimum(s1, 1.0, out=s1)
        if has_degen:
            # nested balls: {P >= 0} cap [0, 1] = [max(root_hi, 0), 1] if lambda grows, else
            # [0, min(root_lo, 1)]; all of [0, 1] if P has no real root
            d = np.flatnonzero(self.seg_degenerate[si])
            grow = self.seg_dlam[si[d]] > 0.0
            lo_d, hi_d = np.fmin(r1[d], r2[d]), np.fmax(r1[d], r2[d])
            real = ok[d]
            s0[d] = np.where(grow & real, np.maximum(hi_d, 0.0), 0.0)
            s1[d] = np.where(~grow & real, np.minimum(lo_d, 1.0), 1.0)
            ok[d] = True
        ok &= s1 > s0
        s0[~ok] = 0.0
        s1[~ok] = 0.0
        half = s1 - s0
        half *= 0.5
        mid = s1
        mid += s0
        mid *= 0.5
        # P(s) and lambda(s) at the CC nodes s = mid + half t, as matrix products with [t^2, t, 1]
        k = len(pi)
        c = np.empty((k, 3))
        c[:, 0] = A * half * half
        c[:, 1] = (2.0 * A * mid + B) * half
        c[:, 2] = (A * mid + B) * mid + Cc
        v = c @ self._T3                     # P at the nodes, (k, nq)
        dlam = self.seg_dlam[si]
        c[:, 0] = dlam * half
        c[:, 1] = self.seg_lam0[si] + dlam * mid
        u = c[:, :2] @ self._T3[1:]          # lambda at the nodes
        np.reciprocal(u, out=u)              # u = 1/lambda
        z = u * u
        v *= z                               # v = P / lambda^2 = 1 - q^2
        np.multiply(v, u, out=z)             # z = v u
        u *= z
        u *= z                               # Q = v^2 u^3 = P^2 / lambda^7
        S = u @ self._W                      # (k, 2): sum w Q, sum w t Q
        z *= v
        z *= v                               # v^3 u = P^3 / lambda^7
        F0 = z @ self._w
        Lh = self.seg_length[si] * half
        f = _KF * Lh * F0
        G1 = half * S[:, 1]
        G1 += mid * S[:, 0]                  # sum w s Q
        Lh *= _KG
        w *= (Lh * S[:, 0])[:, None]
        w -= (Lh * G1)[:, None] * e
        return pi, f, w

    def _evaluate(self, x, naive):
        """f, grad f of one chunk of points; the pairs are processed in blocks of pair_block."""
        n = len(x)
        if naive:
            m = len(self.seg_a)
            pi = np.repeat(np.arange(n), m)
            si = np.tile(np.arange(m), n)
        else:
            pi, si = self.candidate_pairs(x)
        f = np.zeros(n)
        g = np.zeros((n, 3))
        block = self.pair_block
        for b in range(0, len(pi), block):  # pairs are sorted by point
            pb, fb, gb = self._pairs(x, pi[b:b + block], si[b:b + block], prune=not naive)
            if len(pb) == 0:
                continue
            lo, hi = pb[0], pb[-1] + 1
            pb = pb - lo
            f[lo:hi] += np.bincount(pb, fb, minlength=hi - lo)
            for c in range(3):
                g[lo:hi, c] += np.bincount(pb, gb[:, c], minlength=hi - lo)
        return f, g

    def _run(self, points, naive):
        x = np.ascontiguousarray(np.asarray(points, dtype=float).reshape(-1, 3))
        n = len(x)
        chunk = max(1, self.chunk_size // (max(1, len(self.seg_a) // 4) if naive else 1))
        if n <= chunk:
            return self._evaluate(x, naive)
        starts = range(0, n, chunk)
        f = np.empty(n)
        g = np.empty((n, 3))

        def job(s):
            f[s:s + chunk], g[s:s + chunk] = self._evaluate(x[s:s + chunk], naive)

        if self.n_threads > 1:
            with ThreadPoolExecutor(self.n_threads) as pool:
                list(pool.map(job, starts))
        else:
            for s in starts:
                job(s)
        return f, g

    # ----------------------------------------------------------- nearest
    def closest_segment(self, points: np.ndarray):
        """Closest (sub-)segment of each point (index into seg_a; see closest_edge).

        points (n, 3) -> (sub-segment (n,) int, s (n,) float in [0, 1], distance (n,) float,
        radius (n,) float: the segment radius at s, after the branch_radius convention).
        Uses the grid candidates; points without candidates fall back to all segments.
        """
        x = np.ascontiguousarray(np.asarray(points, float).reshape(-1, 3))
        n = len(x)
        if n == 0:
            return np.zeros(0, np.int64), np.zeros(0), np.zeros(0), np.zeros(0)
        seg = np.full(n, -1, dtype=np.int64)
        par = np.zeros(n)
        dist = np.full(n, np.inf)
        pi, si = self.candidate_pairs(x)
        missing = np.setdiff1d(np.arange(n), pi)
        if missing.size:
            m = len(self.seg_a)
            step = max(1, 2 ** 20 // m)
            parts = [(np.repeat(missing[i:i + step], m), np.tile(np.arange(m), len(missing[i:i + step])))
                     for i in range(0, missing.size, step)]
            pi = np.concatenate([pi] + [p[0] for p in parts])
            si = np.concatenate([si] + [p[1] for p in parts])
        e = np.take(self.seg_e, si, axis=0)
        w = np.take(x, pi, axis=0) - np.take(self.seg_a, si, axis=0)
        s = np.clip(((w * e) @ _ONES3) / (self.seg_length[si] ** 2), 0.0, 1.0)
        d = np.linalg.norm(w - s[:, None] * e, axis=1)
        order = np.lexsort((d, pi))
        first = order[np.r_[True, pi[order][1:] != pi[order][:-1]]]
        seg[pi[first]] = si[first]
        par[pi[first]] = s[first]
        dist[pi[first]] = d[first]
        r = self.seg_radii[seg]
        radius = r[:, 0] + par * (r[:, 1] - r[:, 0])
        return seg, par, dist, radius

    def closest_edge(self, points: np.ndarray):
        """Closest skeleton edge of each point: (edge (n,) int, s (n,) edge parameter in [0, 1],
        distance (n,), radius (n,) at s under the branch_radius convention)."""
        seg, par, dist, radius = self.closest_segment(points)
        s0, s1 = self.seg_s[seg, 0], self.seg_s[seg, 1]
        return self.seg_edge[seg], s0 + par * (s1 - s0), dist, radius

    def project_to_surface(self, points: np.ndarray, tol: float = 1e-10, max_iter: int = 30,
                           max_step=None, strict: bool = True) -> Projection:
        """Algorithm 1 (Newton steps x <- x - (f - C) grad f / |grad f|^2), safeguarded.

        Same contract as :meth:`ImplicitSurface.project_to_surface`, with two safeguards the
        compact kernel needs: a point without a usable gradient (outside every kernel support
        where f = 0, or on an axis where grad f vanishes by symmetry; detected as a Newton step
        longer than 1000 local radii) is moved radially to the skeleton radius around its
        closest segment instead (counted as one iteration); and each step is clamped to
        max_step, a scalar or (n,) array, by default half the local skeleton radius (the field is
        flat near the support boundary, so an unclamped step can jump through the axis).
        Measured: <= 8 steps to |f - C| <= 1e-10 from 0.5-1.5 r on tubes (iso 0.01-1), <= 5 for
        the authors' SynthAorta wall nodes (iso 0.1).
        """
        x = np.array(points, dtype=float).reshape(-1, 3)
        x0 = x.copy()
        n = len(x)
        iters = np.zeros(n, dtype=np.int64)
        residual = np.full(n, np.inf)
        # the local radius at the start point (a closest-segment search, as dear as a field
        # evaluation) is needed only where a step could be clamped or refused: it is at least
        # r_floor, so a step shorter than half of that (as every Newton step of a point near
        # the surface) needs none, and the result is the same as with every radius searched
        r_loc = np.full(n, np.nan)
        r_floor = float(self.seg_radii.min()) * (1.0 - 1e-12) if len(self.seg_radii) else 0.0
        if max_step is not None:
            max_step = np.broadcast_to(np.asarray(max_step, float), (n,))

        def local_radius(idx):
            """r_loc of the points idx at their start, searched once per point."""
            new = idx[np.isnan(r_loc[idx])]
            if new.size:
                r_loc[new] = self.closest_segment(x0[new])[3]
            return r_loc[idx]
        active = np.arange(n)
        for it in range(max_iter + 1):
            if active.size == 0:
                break
            xa = x[active]
            f, g = self.value_and_gradient(xa)
            F = f - self.iso
            residual[active] = np.abs(F)
            done = np.abs(F) <= tol
            active, xa, F, g = active[~done], xa[~done], F[~done], g[~done]
            if it == max_iter or active.size == 0:
                break
            g2 = np.einsum("ij,ij->i", g, g)
            # a Newton step longer than 1000 radii means no usable gradient (outside every
            # support, or on an axis where it vanishes by symmetry)
            ok = F * F < g2 * (1e3 * r_floor) ** 2
            if not ok.all():
                bad = ~ok
                ok[bad] = F[bad] * F[bad] < g2[bad] * (1e3 * local_radius(active[bad])) ** 2
            step = np.zeros_like(g)
            step[ok] = (F[ok] / g2[ok])[:, None] * g[ok]
            length = np.linalg.norm(step, axis=1)
            if max_step is None:
                # the default clamp, half the local radius, can bind only beyond 0.5 r_floor
                limit = np.full(len(active), np.inf)
                far = length > 0.5 * r_floor
                if far.any():
                    limit[far] = 0.5 * local_radius(active[far])
            else:
                limit = max_step[active]
            step *= np.minimum(1.0, limit / np.maximum(length, 1e-300))[:, None]
            xa = xa - step
            if not ok.all():  # no gradient (outside every support, or on an axis): restart
                out = np.flatnonzero(~ok)  # from the skeleton radius around the closest segment
                seg, s, d, r = self.closest_segment(xa[out])
                c = self.seg_a[seg] + s[:, None] * self.seg_e[seg]
                v = xa[out] - c
                axis = d <= 1e-12 * r
                if axis.any():  # any direction perpendicular to the segment
                    t = self.seg_e[seg[axis]]
                    k = np.argmin(np.abs(t), axis=1)
                    v[axis] = np.cross(t, np.eye(3)[k])
                    d[axis] = np.linalg.norm(v[axis], axis=1)
                xa[out] = c + (r / np.maximum(d, 1e-300))[:, None] * v
            x[active] = xa
            iters[active] += 1
        converged = residual <= tol
        if strict and not converged.all():
            bad = np.flatnonzero(~converged)
            raise ProjectionError(
                f"{bad.size} of {n} points did not reach the surface f = {self.iso:g} within "
                f"{max_iter} Newton steps (first: point {bad[0]} at {x[bad[0]].tolist()}, "
                f"|f - C| = {residual[bad[0]]:.3g})", bad)
        return Projection(x, converged, iters, residual)

    # ------------------------------------------------------------------ API
    def value_and_gradient(self, points: np.ndarray):
        """points (n, 3) -> f (n,), grad f (n, 3); f = 0 outside every kernel support."""
        return self._run(points, naive=False)

    def naive_value_and_gradient(self, points: np.ndarray):
        """Same field without spatial culling: every segment's quadrature at every point."""
        return self._run(points, naive=True)

    def support_radius(self) -> np.ndarray:
        """(m,) float, the largest kernel support radius lambda of each skeleton edge."""
        out = np.zeros(self.skeleton.n_edges)
        np.maximum.at(out, self.seg_edge, self.seg_lam_max)
        return out

    def __repr__(self):
        return (f"ConvolutionSurface({self.skeleton.name!r}, iso={self.iso}, "
                f"quadrature_order={self.quadrature_order}, branch_radius={self.branch_radius!r})")
