"""Lagrange polynomials on equispaced nodes and the tubemesh tensor node order.

Reference cell: [0, 1]^d. For order p the 1D nodes are x_k = k / p, k = 0..p.
tubemesh node order of a hexahedron of order p: node (i, j, k) has index
i + (p + 1) * (j + (p + 1) * k)  (i fastest). Quadrilaterals: i + (p + 1) * j.
The VTK order is applied only in :mod:`tubemesh.vtkio`.
"""
from __future__ import annotations

from functools import lru_cache

import numpy as np


def equispaced_nodes(p: int) -> np.ndarray:
    """(p + 1,) float, 1D reference nodes k / p on [0, 1] (p = 0 gives [0.5])."""
    return np.array([0.5]) if p == 0 else np.linspace(0.0, 1.0, p + 1)


@lru_cache(maxsize=32)
def gauss_lobatto_nodes(p: int) -> np.ndarray:
    """(p + 1,) float, Gauss-Lobatto-Legendre points on [0, 1] (0, 1 and the roots of P_p').

    Interpolating a smooth function at them leaves an error whose leading term has zero mean
    over the interval for p >= 2 (the nodal polynomial (1 - x^2) P_p' integrates to zero), the
    property the mesher uses to place curved walls.
    """
    if p <= 1:
        return equispaced_nodes(p)
    r = np.sort(np.polynomial.legendre.Legendre.basis(p).deriv().roots().real)
    return np.concatenate([[0.0], 0.5 * (r + 1.0), [1.0]])


def lagrange_basis(nodes: np.ndarray, x: np.ndarray, derivative: bool = False):
    """Values (and first derivatives) of the Lagrange basis of `nodes` at `x`.

    nodes: (q,) float distinct; x: (m,) float.
    Returns phi (m, q) and, if derivative, dphi (m, q).
    """
    nodes = np.asarray(nodes, float)
    x = np.asarray(x, float).reshape(-1)
    q = len(nodes)
    diff = x[:, None] - nodes[None, :]                      # (m, q)
    denom = nodes[:, None] - nodes[None, :]
    np.fill_diagonal(denom, 1.0)
    denom = denom.prod(axis=1)                              # (q,)
    # phi_j(x) = prod_{l != j} (x - x_l) / denom_j, computed without dividing by (x - x_j).
    mask = ~np.eye(q, dtype=bool)
    terms = np.where(mask[None, :, :], diff[:, None, :], 1.0)   # (m, q, q): [., j, l]
    phi = terms.prod(axis=2) / denom
    if not derivative:
        return phi
    dphi = np.zeros_like(phi)
    for l in range(q):  # q <= 11: loop over polynomial terms, array work inside
        t = terms.copy()
        t[:, :, l] = 1.0
        dphi += np.where(mask[None, :, l], t.prod(axis=2), 0.0)
    return phi, dphi / denom


def gauss_legendre_01(n: int):
    """n-point Gauss–Legendre rule on [0, 1]: points (n,), weights (n,)."""
    x, w = np.polynomial.legendre.leggauss(n)
    return 0.5 * (x + 1.0), 0.5 * w


@lru_cache(maxsize=64)
def hex_ijk(p: int) -> np.ndarray:
    """((p+1)^3, 3) int, the (i, j, k) of each node in tubemesh order."""
    r = np.arange(p + 1)
    k, j, i = np.meshgrid(r, r, r, indexing="ij")
    return np.c_[i.ravel(), j.ravel(), k.ravel()]


@lru_cache(maxsize=64)
def quad_ij(p: int) -> np.ndarray:
    """((p+1)^2, 2) int, the (i, j) of each node in tubemesh order."""
    r = np.arange(p + 1)
    j, i = np.meshgrid(r, r, indexing="ij")
    return np.c_[i.ravel(), j.ravel()]


def hex_basis(p: int, xi: np.ndarray, derivative: bool = False, nodes: np.ndarray | None = None):
    """Tensor Lagrange basis of a hex of order p at reference points.

    xi: (m, 3) float in [0, 1]^3; nodes: the (p + 1,) 1D nodes (default equispaced_nodes(p)).
    Returns N (m, (p+1)^3) and, if derivative, dN (3, m, (p+1)^3) with dN[a] = dN/dxi_a.
    """
    xi = np.asarray(xi, float).reshape(-1, 3)
    nodes = equispaced_nodes(p) if nodes is None else np.asarray(nodes, float)
    ijk = hex_ijk(p)
    out = [lagrange_basis(nodes, xi[:, a], derivative=True) for a in range(3)]
    v = [o[0][:, ijk[:, a]] for a, o in enumerate(out)]
    N = v[0] * v[1] * v[2]
    if not derivative:
        return N
    d = [o[1][:, ijk[:, a]] for a, o in enumerate(out)]
    dN = np.stack([d[0] * v[1] * v[2], v[0] * d[1] * v[2], v[0] * v[1] * d[2]])
    return N, dN
