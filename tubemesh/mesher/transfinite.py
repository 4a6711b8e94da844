"""Transfinite (Gordon–Hall blending-function) maps on node grids (paper Sec. 3.4, eqs. 12-13).

The maps act on *discrete* node grids: a grid X of shape (..., N_1, ..., N_d, 3) whose boundary
nodes (the 4 edges of a quad, the 6 faces of a hex) are given; the interior is filled by the
Boolean sum of the linear blending projectors along each axis,

    P X = X - (I - P_1)(I - P_2) ... (I - P_d) X,
    (P_a X)[.., i_a, ..] = (1 - alpha_a[i_a]) X[.., 0, ..] + alpha_a[i_a] X[.., N_a - 1, ..],

which for d = 2 is eq. (12) (edge ramps minus vertex terms) and for d = 3 eq. (13) (faces minus
edges plus vertices), evaluated at the node parameters alpha_a in node-index space. alpha_a is
the blending parameter of node index i_a along axis a (e.g. the mean graded parameter of the
parallel block edges), so graded and unequal distributions work; any increasing alpha with
alpha[0] = 0 and alpha[-1] = 1 reproduces the boundary data exactly.
"""
from __future__ import annotations

import numpy as np

from ..lagrange import equispaced_nodes, lagrange_basis


def tfi_fill(X: np.ndarray, alphas, axes=None) -> np.ndarray:
    """Fill the interior of node grids from their boundary by the transfinite map.

    X: (B..., N_1, ..., N_d, 3) float, boundary nodes set (interior values are ignored).
    alphas: d arrays, alphas[a] of shape (N_a,) or (B..., N_a): blending parameter per node index.
    Returns a new array of X's shape: boundary equal to X's boundary, interior from the map.
    """
    X = np.asarray(X, float)
    d = len(alphas)
    nb = X.ndim - 1 - d                              # number of batch axes
    inner = tuple(slice(1, -1) for _ in range(d))
    Z = X.copy()
    Z[(Ellipsis,) + inner + (slice(None),)] = 0.0    # the interior carries no data
    Y = Z.copy()
    for a in range(d):
        ax = nb + a
        al = np.asarray(alphas[a], float)
        # broadcast alpha to (B..., 1, .., N_a, .., 1, 1)
        shape = [1] * X.ndim
        shape[ax] = X.shape[ax]
        if al.ndim > 1:
            shape[:nb] = al.shape[:-1]
        al = al.reshape(shape)
        z0 = np.take(Z, [0], axis=ax)
        z1 = np.take(Z, [-1], axis=ax)
        Z = Z - ((1.0 - al) * z0 + al * z1)
    return Y - Z


def quad_tfi(bottom, top, left, right, alpha_u=None, alpha_v=None) -> np.ndarray:
    """Quad transfinite map (eq. 12) from its 4 boundary node rows.

    bottom, top: (B..., Nu, 3) at v = 0 and v = 1 (running in +u); left, right: (B..., Nv, 3) at
    u = 0 and u = 1 (running in +v); corners must agree. alpha_u: (Nu,) or (B..., Nu), default
    equispaced; alpha_v likewise. Returns (B..., Nu, Nv, 3), index [.., i, j, :] at (u_i, v_j).
    """
    bottom, top, left, right = (np.asarray(a, float) for a in (bottom, top, left, right))
    Nu, Nv = bottom.shape[-2], left.shape[-2]
    X = np.zeros(bottom.shape[:-2] + (Nu, Nv, 3))
    X[..., :, 0, :] = bottom
    X[..., :, -1, :] = top
    X[..., 0, :, :] = left
    X[..., -1, :, :] = right
    au = np.linspace(0, 1, Nu) if alpha_u is None else alpha_u
    av = np.linspace(0, 1, Nv) if alpha_v is None else alpha_v
    return tfi_fill(X, [au, av])


def hex_tfi(X: np.ndarray, alphas=None) -> np.ndarray:
    """Hex transfinite map (eq. 13): X (B..., N0, N1, N2, 3) with its 6 faces set -> filled grid."""
    if alphas is None:
        alphas = [np.linspace(0, 1, n) for n in X.shape[-4:-1]]
    return tfi_fill(X, alphas)


def eval_curve(nodes: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Evaluate equispaced Lagrange curves of order G = nodes.shape[-2] - 1.

    nodes: (B, G+1, 3); t: (B, m) or (m,) parameters in [0, 1]. Returns (B, m, 3).
    """
    G = nodes.shape[-2] - 1
    t = np.asarray(t, float)
    phi = lagrange_basis(equispaced_nodes(G), t.reshape(-1)).reshape(t.shape + (G + 1,))
    if t.ndim == 1:
        return np.einsum("mg,bgx->bmx", phi, nodes)
    return np.einsum("bmg,bgx->bmx", phi, nodes)


def eval_patch(nodes: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Evaluate tensor Lagrange patches of order G on the tensor grid of parameters.

    nodes: (B, G+1, G+1, 3) indexed [.., i(u), j(v), :]; u: (B, mu) or (mu,); v: (B, mv) or (mv,).
    Returns (B, mu, mv, 3).
    """
    G = nodes.shape[-2] - 1
    ref = equispaced_nodes(G)
    u, v = np.asarray(u, float), np.asarray(v, float)
    pu = lagrange_basis(ref, u.reshape(-1)).reshape(u.shape + (G + 1,))
    pv = lagrange_basis(ref, v.reshape(-1)).reshape(v.shape + (G + 1,))
    su = "mg" if u.ndim == 1 else "bmg"
    sv = "nh" if v.ndim == 1 else "bnh"
    return np.einsum(f"{su},{sv},bghx->bmnx", pu, pv, nodes)
