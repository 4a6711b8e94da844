"""Experimental: place interior block vertices for the CURVED blocks (research, not default).

The mesher's curved block b (order p, n elements per block edge, no grading) is, node for node,

    X_b = trilinear(V[blocks[b]]) + D_b,

where D_b (the transfinite fill of the wall's deviation from the straight block) depends only on
the wall vertices and the surface: the wall edges/faces are curves and patches through wall
vertices, inner edges are straight, inner faces and volumes transfinite maps, all linear in the
boundary data, and the transfinite map reproduces the trilinear block. So with the wall vertices
fixed, the Jacobian of every element at every sample point is affine in the block corners:

    J[b, e, s] = sum_c V[blocks[b, c]] (x) W[e, s, c] + JD[b, e, s],

W the (fixed) derivative of the trilinear weights. optimise_curved maximises a soft minimum of
the scaled Jacobian at the elements' Gauss points and nodes (those the mesher's validity check
uses) over the movable interior vertices, with the analytic gradient (L-BFGS).

Measured (curved-placement branch, builder option curved_placement={} = builder.CURVED_DEFAULTS:
softplus hinge of (0.3 - sj) at the element nodes, beta 20, plus the linear corner soft-min;
kept only if fewer blocks are invalid and the linear corner SJ stays >= min(0.15, before)):
SynthAorta 1,4,..,49, p = n = 2, no fallback: 36 -> 27 invalid curved blocks, min linear SJ
0.200 -> 0.242, fallback-moved wall nodes 3.6 -> 2.8 % (max 10.6 -> 6.9 %); all 50: 142 -> 108-110,
4.4 -> 3.5 % (max 15.3 -> 9.4 %); p3n2 39 -> 35, p4n1 44 -> 35; side 5:1 / 3:1 / Y60 / six-furcation
become valid without the fallback. Limit: of the 142 invalid blocks only 78 can be made valid
even by moving their own 4 interior vertices with the neighbours ignored (the rest fold because
of the fixed wall). Cost: + ~0.4 s per SynthAorta case (block_structure 0.19 -> 0.60 s mean,
max 1.0 s, measured side by side on a loaded 2-core machine), L-BFGS 35-120 iterations. The
optimum is non-convex: numerically equivalent runs differ by +-2-3 blocks on 17 cases.
"""
from __future__ import annotations

import time

import numpy as np
from scipy.optimize import minimize

from .smoothing import _C, corner_quality
from .structure import CORNERS


def _trilinear_weights(u):
    """u (m, 3) in [0,1]^3 -> (m, 8) trilinear weights of the CORNERS."""
    w = np.ones((len(u), 8))
    for a in range(3):
        w *= np.where(CORNERS[None, :, a] == 1, u[:, a:a + 1], 1.0 - u[:, a:a + 1])
    return w


def curved_model(bs, surface, order: int = 2, elements: int = 2, blocks=None, samples: str = "all",
                 check: bool = False):
    """Affine Jacobian model of the curved blocks.

    Returns dict: blocks (nsel,) block ids, W (8, 3*E*S) trilinear-derivative matrix (columns
    (a, element, sample)), JD (3, 3, nsel, E*S) constant part [x, a, block, sample],
    S samples per element, E elements per block, seconds.
    """
    from ..lagrange import hex_basis
    from ..mesher import mesh_blocks
    from ..mesher.diagnostics import _Everywhere
    from ..mesher.numbering import element_template
    from ..quality import sample_points
    t0 = time.perf_counter()
    p = int(order)
    curved = mesh_blocks(bs, surface, order=p, elements=elements, optimise=False)
    bid = np.asarray(curved.cell_data["BlockId"])
    nb = bs.n_blocks
    n_el = np.bincount(bid, minlength=nb)
    if (n_el != n_el[0]).any():
        raise ValueError("curved_model needs the same element count in every block")
    E = int(n_el[0])
    N = elements * p + 1
    tpl = element_template((N, N, N), p)                        # (E, (p+1)^3)
    I, J, K = tpl // (N * N), (tpl // N) % N, tpl % N
    u = np.stack([I, J, K], -1).reshape(-1, 3) / (N - 1.0)
    Phi = _trilinear_weights(u).reshape(E, -1, 8)                # (E, nn, 8)
    gauss, nodes, _ = sample_points(p)
    xi = {"all": lambda: np.vstack([gauss, nodes]), "nodes": lambda: nodes, "gauss": lambda: gauss,
          "corners": lambda: CORNERS.astype(float),
          "corners+centre": lambda: np.vstack([CORNERS, [[0.5, 0.5, 0.5]]]).astype(float)}[samples]()
    _, dN = hex_basis(p, xi, derivative=True)                   # (3, S, nn)
    S = xi.shape[0]
    W = np.einsum("asn,enc->caes", dN, Phi).reshape(8, 3 * E * S)       # columns (a, e, s)
    sel = np.arange(nb) if blocks is None else np.asarray(blocks)
    cells = np.asarray(curved.cells).reshape(nb, E, -1)[sel]     # cells are contiguous per block
    # the straight (trilinear) block at the same nodes; the mesher's straight mesh is exactly this
    Xt = np.einsum("enc,bcx->benx", Phi, bs.vertices[bs.blocks[sel]])
    Dc = curved.points[cells] - Xt                               # (nsel, E, nn, 3)
    JD = np.ascontiguousarray(np.einsum("asn,benx->xabes", dN, Dc).reshape(3, 3, len(sel), E * S))
    err = 0.0
    if check:
        straight = mesh_blocks(bs, _Everywhere(), order=p, elements=elements, optimise=False)
        err = float(np.abs(straight.points[cells] - Xt).max()) if len(sel) else 0.0
    return {"blocks": sel, "W": W, "JD": JD, "S": S, "E": E, "model_error": err,
            "seconds": time.perf_counter() - t0}


def _cross(u, v):
    return np.stack([u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2], u[0] * v[1] - u[1] * v[0]])


def curved_sj(V, blocks, W, JD, gradient=False):
    """Scaled Jacobian of the curved elements at their samples, (nsel, E*S); with gradient also
    d sj / d J (3, 3, nsel, E*S) [x, a]."""
    nsel = len(blocks)
    ns = JD.shape[-1]
    Vb = np.ascontiguousarray(V[blocks].transpose(2, 0, 1)).reshape(3 * nsel, 8)
    J = (Vb @ W).reshape(3, nsel, 3, ns).transpose(0, 2, 1, 3) + JD      # [x, a, b, s]
    r, s, t = J[:, 0], J[:, 1], J[:, 2]                         # (3, nsel, ns)
    st = _cross(s, t)
    det = (r * st).sum(0)
    L2 = (J * J).sum(0)                                         # (3a, nsel, ns)
    scale = np.sqrt(np.maximum(L2[0] * L2[1] * L2[2], 1e-300))
    sj = det / scale
    if not gradient:
        return sj
    cof = np.stack([st, _cross(t, r), _cross(r, s)], 1)         # d det / d J [x, a]
    dsj = cof / scale - sj * J / np.maximum(L2, 1e-300)
    return sj, dsj


def optimise_curved(bs, surface, movable, order: int = 2, elements: int = 2, target: float = 0.6,
                    beta: float = 12.0, max_iter: int = 200, linear_weight: float = 1.0,
                    block_weight: str = "sum", curved_only_where_bent: bool = True,
                    penalty: str = "exp", linear_floor: float = 0.0, accept: str = "min",
                    linear_target: float | None = None, drop_rounds: int = 0, drop_below: float = 0.0,
                    drop_weight: float = 0.0, active_below: float | None = None,
                    samples: str = "all", continuation=(), watch_below: float | None = None,
                    skip_above: float | None = 0.2) -> dict:
    """Move the movable (interior) vertices in place to raise the soft-min scaled Jacobian of the
    curved order-`order` blocks (elements per edge `elements`) plus linear_weight times the
    linear corner objective of optimise_vertices. Kept only if the curved minimum rises and the
    linear corner minimum stays > 0. Returns before/after minima and timing."""
    t0 = time.perf_counter()
    idx = np.flatnonzero(movable)
    if idx.size == 0:
        return {}
    V0 = bs.vertices
    model = curved_model(bs, surface, order, elements, None, samples=samples)
    t_model = time.perf_counter() - t0
    W, JD = model["W"], model["JD"]
    if active_below is not None:
        # only the interior vertices of blocks whose curved quality is low move
        sjall = curved_sj(V0, bs.blocks, W, JD).min(1)
        act = np.zeros(bs.n_vertices, bool)
        act[bs.blocks[sjall < active_below].ravel()] = True
        idx = np.flatnonzero(movable & act)
        if idx.size == 0:
            return {"n_movable": 0}
    touch = np.flatnonzero(np.isin(bs.blocks, idx).any(1))
    JD = np.ascontiguousarray(JD[:, :, touch])
    blocks = bs.blocks[touch]
    if curved_only_where_bent:
        bent = np.abs(JD).max(axis=(0, 1, 3)) > 1e-12 * float(np.abs(JD).max() or 1.0)
        if watch_below is not None:
            # blocks whose curved quality has a margin keep only the linear term
            bent &= curved_sj(V0, blocks, W, JD).min(1) < watch_below
        JD = np.ascontiguousarray(JD[:, :, bent])
        cblocks = blocks[bent]
    else:
        cblocks = blocks
    scale = float(np.median(np.linalg.norm(V0[blocks[:, 0]] - V0[blocks[:, 6]], axis=1)))
    flat_c = blocks[:, _C]
    ns = JD.shape[-1]
    # per-sample weight: every block counts the same as the 8 corners of its linear version
    wc = 8.0 / ns if block_weight == "mean" else 1.0

    lt = target if linear_target is None else linear_target
    bw = np.ones((len(cblocks), 1))                             # per-block weight of the curved term

    cur = {"beta": beta}
    # scatter matrices: per-corner gradients -> movable vertices
    from scipy.sparse import csr_matrix
    pos = np.full(bs.n_vertices, -1)
    pos[idx] = np.arange(idx.size)

    def scatter(ids):
        r = pos[ids.reshape(-1)]
        k = np.flatnonzero(r >= 0)
        return csr_matrix((np.ones(k.size), (r[k], k)), shape=(idx.size, ids.size))
    Sc, Sl = scatter(cblocks), scatter(flat_c)

    def fun(z):
        beta = cur["beta"]
        V = V0.copy()
        V[idx] = z.reshape(-1, 3) * scale
        sj, dsj = curved_sj(V, cblocks, W, JD, gradient=True)
        if penalty == "exp":
            w = bw * wc * np.exp(-beta * (sj - target))         # (nsel, ns): d f / d (-sj)
            f = w.sum() / beta
        else:                                                   # softplus: ~ hinge (target - sj)+
            z = -beta * (sj - target)
            f = (bw * wc * np.logaddexp(0.0, z)).sum() / beta
            w = bw * wc * 0.5 * (1.0 + np.tanh(0.5 * z))
        G = -(w * dsj)                                          # (3x, 3a, nsel, ns)
        G = G.transpose(0, 2, 1, 3).reshape(3 * len(cblocks), -1)  # ((x, nsel), (a, s))
        dVb = (G @ W.T).reshape(3, len(cblocks), 8).transpose(1, 2, 0)   # (nsel, 8, 3)
        grad = Sc @ dVb.reshape(-1, 3)                          # (n_movable, 3)
        if linear_weight:
            sjl, gl = corner_quality(V, blocks, gradient=True)
            wl = linear_weight * np.exp(-beta * (sjl - lt))
            f += wl.sum() / beta
            grad -= Sl @ (wl[..., None, None] * gl).reshape(-1, 3)
        return f, grad.ravel() * scale

    sj0 = curved_sj(V0, cblocks, W, JD)
    before = float(sj0.min())
    if skip_above is not None and before >= skip_above:
        return {"curved_min_before": before, "kept": False, "skipped": True, "invalid_before": 0, "invalid_after": 0,
                "model_seconds": t_model, "seconds": time.perf_counter() - t0}
    lin_before = float(corner_quality(V0, blocks).min())
    best = None
    nit = 0
    for rnd in range(drop_rounds + 1):
        # each round from the start; blocks that stayed below drop_below get drop_weight
        z0 = V0[idx].ravel() / scale
        for b in tuple(continuation):      # smoother objectives first (beta continuation)
            cur["beta"] = b
            res = minimize(fun, z0, jac=True, method="L-BFGS-B", options={"maxiter": max_iter})
            z0 = res.x
            nit += int(res.nit)
        cur["beta"] = beta
        res = minimize(fun, z0, jac=True, method="L-BFGS-B", options={"maxiter": max_iter})
        nit += int(res.nit)
        msg = str(res.message)
        cand = V0.copy()
        cand[idx] = res.x.reshape(-1, 3) * scale
        sj1 = curved_sj(cand, cblocks, W, JD)
        key = (int((sj1.min(1) <= 0).sum()), -float(sj1.min()))
        if best is None or key < best[0]:
            best = (key, cand, sj1)
        hopeless = sj1.min(1) < drop_below
        if not hopeless.any() or (bw[hopeless] == drop_weight).all():
            break
        bw[hopeless] = drop_weight
    _, cand, sj1 = best
    after = float(sj1.min())
    lin_after = float(corner_quality(cand, blocks).min())
    bmin0 = sj0.min(1)
    bmin1 = sj1.min(1)
    lin_ok = lin_after > min(linear_floor, lin_before) and lin_after > 0
    if accept == "min":
        kept = after > before and lin_ok
    else:                                                       # fewer invalid blocks
        n0, n1 = int((bmin0 <= 0).sum()), int((bmin1 <= 0).sum())
        kept = lin_ok and (n1 < n0 or (n1 == n0 and after > before))
    if kept:
        saved = V0[idx].copy()
        V0[idx] = cand[idx]
        try:
            bs.validate()                      # e.g. two vertices moved onto each other
        except Exception:
            V0[idx] = saved
            kept = False
    return {"curved_min_before": before, "curved_min_after": after, "kept": kept,
            "linear_min_before": lin_before, "linear_min_after": lin_after,
            "invalid_before": int((bmin0 <= 0).sum()), "invalid_after": int((bmin1 <= 0).sum()),
            "iterations": nit, "message": msg, "model_seconds": t_model, "model_error": model["model_error"],
            "seconds": time.perf_counter() - t0, "n_blocks": len(blocks), "n_bent": len(cblocks), "n_movable": int(idx.size)}
