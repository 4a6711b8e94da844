"""Interior vertex placement that maximises the block quality.

The wall vertices are fixed on the surface; interior vertices (junction cubes, centre squares)
are moved to raise the smallest corner scaled Jacobian of the blocks, with a smooth soft-min
objective and its analytic gradient (L-BFGS). Laplacian smoothing gives the start.
"""
from __future__ import annotations

import numpy as np
from scipy.optimize import minimize
from scipy.sparse import coo_matrix

from .structure import _CORNER_EDGES, BlockStructure

_C = np.array([[c, a, b, d] for c, (a, b, d) in enumerate(_CORNER_EDGES)])   # (8, 4)


def laplacian_smooth(bs: BlockStructure, movable: np.ndarray, iterations: int) -> None:
    """Move each movable vertex to the mean of its block-edge neighbours, `iterations` times."""
    edges, _ = bs.edge_topology
    n = bs.n_vertices
    A = coo_matrix((np.ones(2 * len(edges)), (np.r_[edges[:, 0], edges[:, 1]], np.r_[edges[:, 1], edges[:, 0]])),
                   shape=(n, n)).tocsr()
    idx = np.flatnonzero(movable)
    Am = A[idx]
    deg = np.asarray(Am.sum(1)).ravel()
    V = bs.vertices
    for _ in range(iterations):
        V[idx] = (Am @ V) / deg[:, None]


def corner_quality(V: np.ndarray, blocks: np.ndarray, gradient: bool = False):
    """Scaled Jacobian at every block corner, (nb, 8), and optionally d sj / d corner positions.

    Returns sj (nb, 8) and, if gradient, (nb, 8, 4, 3): derivative with respect to the corner
    itself and its three neighbours (order of _C).
    """
    X = V[blocks]                                       # (nb, 8, 3)
    P = X[:, _C]                                        # (nb, 8, 4, 3)
    e = P[:, :, 1:] - P[:, :, :1]                       # (nb, 8, 3, 3)
    e1, e2, e3 = e[:, :, 0], e[:, :, 1], e[:, :, 2]
    c23, c31, c12 = np.cross(e2, e3), np.cross(e3, e1), np.cross(e1, e2)
    det = np.einsum("...i,...i->...", e1, c23)
    L = np.linalg.norm(e, axis=-1)                      # (nb, 8, 3)
    Lp = np.maximum(L.prod(-1), 1e-300)
    sj = det / Lp
    if not gradient:
        return sj
    g = np.stack([c23, c31, c12], axis=2) / Lp[..., None, None] - sj[..., None, None] * e / np.maximum(L, 1e-300)[..., None] ** 2
    out = np.empty(P.shape)
    out[:, :, 1:] = g
    out[:, :, 0] = -g.sum(axis=2)
    return sj, out


#: all 28 vertex pairs of a hexahedron (edges, face and body diagonals): corner scaled
#: Jacobians cannot see two corners of a face meet (each corner's own three edges stay
#: fine), so the optimiser also keeps every pair from shrinking below PAIR_FLOOR of its start
_PAIRS = np.array([(a, b) for a in range(8) for b in range(a + 1, 8)])
PAIR_FLOOR = 0.5


def pair_shrink_penalty(V: np.ndarray, L0: np.ndarray, pairs: np.ndarray, beta: float):
    """Soft barrier against collapsing vertex pairs.

    V: (nv, 3) positions; pairs: (m, 2) vertex ids; L0: (m,) their starting distances.
    Returns (f float, dV (m, 2, 3) d f / d pair ends) of sum exp(-beta (L/L0 - PAIR_FLOOR)) / beta.
    """
    d = V[pairs[:, 1]] - V[pairs[:, 0]]
    L = np.maximum(np.linalg.norm(d, axis=1), 1e-300)
    w = np.exp(-beta * (L / L0 - PAIR_FLOOR))
    gL = -w / L0                                        # d f / d L
    g1 = (gL / L)[:, None] * d
    return float(w.sum() / beta), np.stack([-g1, g1], axis=1)


def optimise_vertices(bs: BlockStructure, movable: np.ndarray, target: float = 0.6, beta: float = 12.0,
                      max_iter: int = 200) -> dict:
    """Raise the minimum corner scaled Jacobian by moving the `movable` vertices (in place).

    Objective: sum over block corners of exp(-beta (sj - target)) / beta, a soft minimum, plus
    pair_shrink_penalty over the vertex pairs of the blocks (no two corners of a block may
    meet). Only blocks that touch a movable vertex are evaluated. Returns before/after minima.
    """
    idx = np.flatnonzero(movable)
    if idx.size == 0:
        return {}
    V0 = bs.vertices
    touch = np.isin(bs.blocks, idx).any(1)
    blocks = bs.blocks[touch]
    scale = float(np.median(np.linalg.norm(V0[blocks[:, 0]] - V0[blocks[:, 6]], axis=1)))
    flat_c = blocks[:, _C]                              # (nb, 8, 4) vertex ids
    pairs = np.unique(np.sort(blocks[:, _PAIRS].reshape(-1, 2), axis=1), axis=0)
    L0 = np.linalg.norm(V0[pairs[:, 1]] - V0[pairs[:, 0]], axis=1)
    pairs, L0 = pairs[L0 > 0], L0[L0 > 0]
    before = corner_quality(V0, blocks).min()
    owner = np.concatenate([flat_c.reshape(-1), pairs.reshape(-1)])     # gradient rows' vertices

    def fun(z):
        V = V0.copy()
        V[idx] = z.reshape(-1, 3) * scale
        sj, g = corner_quality(V, blocks, gradient=True)
        w = np.exp(-beta * (sj - target))
        fp, gp = pair_shrink_penalty(V, L0, pairs, beta)
        f = w.sum() / beta + fp
        dv = -(w[..., None, None] * g)                  # d f / d corner positions
        # summed per vertex in the order np.add.at would (corners, then pairs): the same bits, faster
        vals = np.concatenate([dv.reshape(-1, 3), gp.reshape(-1, 3)])
        grad = np.stack([np.bincount(owner, vals[:, c], minlength=bs.n_vertices) for c in range(3)], axis=1)
        return f, grad[idx].ravel() * scale

    res = minimize(fun, V0[idx].ravel() / scale, jac=True, method="L-BFGS-B", options={"maxiter": max_iter})
    cand = V0.copy()
    cand[idx] = res.x.reshape(-1, 3) * scale
    after = corner_quality(cand, blocks).min()
    if after > before:
        V0[idx] = cand[idx]
    return {"min_sj_before": float(before), "min_sj_after": float(max(after, before)), "iterations": int(res.nit)}
