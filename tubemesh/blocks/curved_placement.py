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

Measured: benchmarks/README.md, "Curved placement of interior block vertices".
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


def optimise_curved(bs, surface, movable, order: int = 2, elements: int = 2, target: float = 0.3,
                    beta: float = 20.0, max_iter: int = 200, linear_weight: float = 1.0,
                    linear_floor: float = 0.15, samples: str = "nodes", skip_above: float | None = 0.2) -> dict:
    """Move the movable (interior) vertices in place to raise the curved order-`order` blocks'
    scaled Jacobian (elements per edge `elements`, at `samples` of curved_model): a softplus
    hinge of (target - sj) with sharpness beta, plus linear_weight times the linear corner
    objective of optimise_vertices. Kept when fewer curved blocks are invalid (or as many and a
    higher minimum) and the linear corner minimum stays above min(linear_floor, before) and 0;
    skipped when the curved minimum is already >= skip_above. Returns before/after minima and
    timing."""
    t0 = time.perf_counter()
    idx = np.flatnonzero(movable)
    if idx.size == 0:
        return {}
    V0 = bs.vertices
    model = curved_model(bs, surface, order, elements, None, samples=samples)
    t_model = time.perf_counter() - t0
    W, JD = model["W"], model["JD"]
    touch = np.flatnonzero(np.isin(bs.blocks, idx).any(1))
    JD = np.ascontiguousarray(JD[:, :, touch])
    blocks = bs.blocks[touch]
    # only the blocks whose wall bends carry the curved term
    bent = np.abs(JD).max(axis=(0, 1, 3)) > 1e-12 * float(np.abs(JD).max() or 1.0)
    JD = np.ascontiguousarray(JD[:, :, bent])
    cblocks = blocks[bent]
    scale = float(np.median(np.linalg.norm(V0[blocks[:, 0]] - V0[blocks[:, 6]], axis=1)))
    sj0 = curved_sj(V0, cblocks, W, JD)
    before = float(sj0.min())
    if skip_above is not None and before >= skip_above:
        return {"curved_min_before": before, "kept": False, "skipped": True, "invalid_before": 0, "invalid_after": 0,
                "model_seconds": t_model, "seconds": time.perf_counter() - t0}
    lin_before = float(corner_quality(V0, blocks).min())
    fun = _objective(V0, idx, blocks, cblocks, W, JD, scale, target, beta, linear_weight)
    res = minimize(fun, V0[idx].ravel() / scale, jac=True, method="L-BFGS-B", options={"maxiter": max_iter})
    cand = V0.copy()
    cand[idx] = res.x.reshape(-1, 3) * scale
    sj1 = curved_sj(cand, cblocks, W, JD)
    after = float(sj1.min())
    lin_after = float(corner_quality(cand, blocks).min())
    n0, n1 = int((sj0.min(1) <= 0).sum()), int((sj1.min(1) <= 0).sum())
    kept = lin_after > min(linear_floor, lin_before) and lin_after > 0 and (n1 < n0 or (n1 == n0 and after > before))
    if kept:
        saved = V0[idx].copy()
        V0[idx] = cand[idx]
        try:
            bs.validate()                      # e.g. two vertices moved onto each other
        except Exception:
            V0[idx] = saved
            kept = False
    return {"curved_min_before": before, "curved_min_after": after, "kept": kept,
            "linear_min_before": lin_before, "linear_min_after": lin_after, "invalid_before": n0, "invalid_after": n1,
            "iterations": int(res.nit), "message": str(res.message), "model_seconds": t_model,
            "model_error": model["model_error"], "seconds": time.perf_counter() - t0, "n_blocks": len(blocks),
            "n_bent": len(cblocks), "n_movable": int(idx.size)}


def _objective(V0, idx, blocks, cblocks, W, JD, scale, target, beta, linear_weight):
    """f(z) -> (value, gradient) of optimise_curved over the movable vertices idx, z = their
    positions / scale (flat): softplus(beta (target - sj)) / beta summed over the curved samples
    of cblocks, plus the exponential corner soft-min of the linear blocks."""
    from scipy.sparse import csr_matrix
    pos = np.full(len(V0), -1)
    pos[idx] = np.arange(idx.size)

    def scatter(ids):
        # per-corner gradients -> movable vertices
        r = pos[ids.reshape(-1)]
        k = np.flatnonzero(r >= 0)
        return csr_matrix((np.ones(k.size), (r[k], k)), shape=(idx.size, ids.size))
    Sc, Sl = scatter(cblocks), scatter(blocks[:, _C])

    def fun(z):
        V = V0.copy()
        V[idx] = z.reshape(-1, 3) * scale
        sj, dsj = curved_sj(V, cblocks, W, JD, gradient=True)
        t = -beta * (sj - target)
        f = np.logaddexp(0.0, t).sum() / beta                   # ~ hinge (target - sj)+
        w = 0.5 * (1.0 + np.tanh(0.5 * t))
        G = -(w * dsj)                                          # (3x, 3a, nsel, ns)
        G = G.transpose(0, 2, 1, 3).reshape(3 * len(cblocks), -1)  # ((x, nsel), (a, s))
        dVb = (G @ W.T).reshape(3, len(cblocks), 8).transpose(1, 2, 0)   # (nsel, 8, 3)
        grad = Sc @ dVb.reshape(-1, 3)                          # (n_movable, 3)
        if linear_weight:
            sjl, gl = corner_quality(V, blocks, gradient=True)
            wl = linear_weight * np.exp(-beta * (sjl - target))
            f += wl.sum() / beta
            grad -= Sl @ (wl[..., None, None] * gl).reshape(-1, 3)
        return f, grad.ravel() * scale
    return fun
