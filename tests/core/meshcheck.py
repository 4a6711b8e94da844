"""Numerical checks of HexMesh geometry for the mesher tests (Gauss-point Jacobians, volume)."""
from __future__ import annotations

import numpy as np

from tubemesh.lagrange import equispaced_nodes, gauss_legendre_01, hex_basis, lagrange_basis, quad_ij


def jacobian_dets(mesh, n_gauss=None, nodal=True):
    """(nc, nq) det J at Gauss points (and the nodes, if nodal) of every element."""
    p = mesh.order
    g, _ = gauss_legendre_01(n_gauss or p + 1)
    pts = [np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)]
    if nodal:
        x = equispaced_nodes(p)
        pts.append(np.stack(np.meshgrid(x, x, x, indexing="ij"), -1).reshape(-1, 3))
    xi = np.concatenate(pts)
    _, dN = hex_basis(p, xi, derivative=True)                 # (3, nq, nn)
    return np.linalg.det(_jac(mesh, dN))


def volume(mesh, n_gauss=None):
    p = mesh.order
    g, w = gauss_legendre_01(n_gauss or p + 2)
    xi = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)
    W = np.einsum("i,j,k->ijk", w, w, w).ravel()
    _, dN = hex_basis(p, xi, derivative=True)
    return float((np.linalg.det(_jac(mesh, dN)) * W).sum())


def _jac(mesh, dN):
    """(nc, nq, 3, 3) Jacobians dx/dxi (columns = xi directions) from dN (3, nq, nn)."""
    X = mesh.points[mesh.cells]                               # (nc, nn, 3)
    nq, nn = dN.shape[1], dN.shape[2]
    J = np.matmul(dN.reshape(3 * nq, nn)[None], X)            # (nc, 3 nq, 3): [c, a q, x]
    return J.reshape(len(X), 3, nq, 3).transpose(0, 2, 3, 1)


def boundary_samples(mesh, ids=(0,), n=4, t=None):
    """(nq * m^2, 3) points of the boundary quads with ids in `ids` on the tensor grid of the
    reference parameters t (m,) (default: n params strictly between nodes)."""
    p = mesh.order
    if t is None:
        t = (np.arange(n) + 0.5) / n
        t = t + 0.37 / (n * p)                                # avoid coinciding with nodes
        t = t[t < 1]
    uv = np.stack(np.meshgrid(t, t, indexing="ij"), -1).reshape(-1, 2)
    x = equispaced_nodes(p)
    ij = quad_ij(p)
    Nu = lagrange_basis(x, uv[:, 0])[:, ij[:, 0]] * lagrange_basis(x, uv[:, 1])[:, ij[:, 1]]
    sel = np.isin(mesh.boundary_ids, ids)
    Q = mesh.points[mesh.boundary_faces[sel]]                 # (nq, nn, 3)
    return np.einsum("sn,qnx->qsx", Nu, Q).reshape(-1, 3)


def torus_distance(x, major, minor):
    rho = np.hypot(x[:, 0], x[:, 1])
    return np.abs(np.hypot(rho - major, x[:, 2]) - minor)
