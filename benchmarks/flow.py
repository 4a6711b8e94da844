"""Steady blood flow on tubemesh meshes in MFEM: Stokes and Navier-Stokes, Taylor-Hood (issue 19).

    pip install -e .[flow]           # MFEM (`mfem`), Gmsh for the tet peer, pypardiso (direct solver)
    python benchmarks/flow.py --quick                       # Poiseuille at p = 3, n = 1 only
    python benchmarks/flow.py --study poiseuille [--orders 1 2 3] [--elements 1 2 3]
    python benchmarks/flow.py --study aorta [--orders 1 2 3 4] [--elements 1 2] [--re 0 100 300]
        [--peer-sizes 2 3 4] [--out DIR]

Problem. Incompressible Newtonian flow, density rho, viscosity mu:
    rho (u . grad) u - mu lap u + grad p = 0,  div u = 0,
no-slip u = 0 on `wall`, a parabolic profile u = U_max (1 - d^2/R^2)_+ (-n) on `inlet` (d the
distance from the inlet's centre, R its radius, n its outward normal; the wall's zero wins on
the rim), and zero pseudo-traction mu du/dn - p n = 0 on every `outlet_k`. The viscous term is
the vector Laplacian mu (grad u, grad v), not the symmetric-gradient form: with it the
"do-nothing" outlet condition is exact for Poiseuille flow (du/dn = 0 there), so the straight
tube has an exact solution to check against. The wall shear stress is the physical one,
tau = mu (grad u + grad u^T) n minus its normal part (on a no-slip wall the two forms have the
same tangential part).

Discretisation. Taylor-Hood: velocity H1 order k = p + 1 (vector), pressure H1 order k - 1, on
the order-p geometry (the aorta study with --velocity-offsets 0 also k = p, the isoparametric
pair) read by MFEM (`mfem.ser.Mesh(path, 1, 1)`). The mesh is read
from our Gmsh MSH 4.1 (tubemesh.gmsh_io.write_msh), not from the VTU: MFEM's VTU reader makes
every boundary face attribute 1, while the MSH physical groups arrive as boundary attributes
(wall 1, inlet 2, outlet_k 2 + k, the ids of HexMesh.boundary_ids plus one). Stokes is one
saddle-point solve; Navier-Stokes is Newton's method (MFEM's VectorConvectionNLFIntegrator and
its gradient) from the Stokes solution, with continuation in Re = rho U_mean D_inlet / mu over
the --re list. Linear systems are solved directly (pypardiso when installed, else SuperLU);
MFEM's serial wheel has no direct or AMG solver of its own.

Quantities (all vectorised: MFEM linear forms for the fluxes and means, numpy for the wall):
- flow through each outlet Q_k = int u . n (VectorBoundaryFluxLFIntegrator), split Q_k / sum Q;
- mean pressure on each cap (BoundaryLFIntegrator), pressure drop inlet -> outlet k;
- WSS at Gauss points of the wall faces: the elements' geometry and velocity are taken from
  MFEM's lexicographic element restriction (E-vectors), the wall faces found by matching face
  centres with the mesh file's wall faces, gradients evaluated with tensor (hexahedra) or P2
  (tetrahedra) Lagrange bases in numpy; mean |WSS| and its L2 norm over the wall.

Studies.
- poiseuille: straight tube radius R = 1, length 3 (benchmarks._common cylinder, on the exact
  CylinderSurface); exact u_z = 2 U (1 - r^2/R^2), p = 8 mu U (L - z) / R^2, WSS 4 mu Q/(pi R^3).
  Velocity L2 error (Gauss quadrature on the curved elements), WSS error over the wall, rates.
  Navier-Stokes has the same solution (the convection term vanishes): --quick checks it at the
  largest --re too.
- aorta: SynthAorta case 1 (../shared/cases/synthaorta, skipped when absent): pressure drop,
  outlet flow split, mean WSS at orders x elements; for each Re the reference is our run with
  the most DOF at that Re. Peer: Gmsh P2-P1 tetrahedra of the same domain (its boundary
  triangulated from the boundary faces of our p = max(orders), n = 1 mesh, s x s x 2 triangles
  per face, one discrete surface per boundary tag, wall edge midpoints moved onto our curved
  wall), at --peer-sizes s; compared at matched DOF (our best run with <= 1.1x the tets' DOF).
Solution fields (velocity, pressure, and on the boundary file WSS) are written as VTU point data
on our Lagrange cells (--out), and a PNG of WSS on the aorta wall is rendered with VTK offscreen.
Measurements: benchmarks/README.md, section "Blood flow".
"""
from __future__ import annotations

import argparse
import json
import math
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import (  # noqa: E402
    CYL_L,
    CYL_R,
    Mesher,
    fit_rate,
    fmt,
    have,
    print_table,
    warn,
)

WALL_ATTR, INLET_ATTR = 1, 2          # MSH physical tag = HexMesh boundary id + 1


# ------------------------------------------------------------------ pure parts (numpy)
def poiseuille(x, radius, u_mean, mu, length):
    """Exact Poiseuille flow along +z in the tube r < radius, 0 < z < length.

    x: (m, 3) points. Returns velocity (m, 3) (u_z = 2 U (1 - r^2/R^2), also outside r < R as the
    same polynomial) and pressure (m,) = 8 mu U (L - z) / R^2 (zero at the outlet z = L).
    """
    x = np.asarray(x, float)
    r2 = x[:, 0] ** 2 + x[:, 1] ** 2
    u = np.zeros_like(x)
    u[:, 2] = 2.0 * u_mean * (1.0 - r2 / radius ** 2)
    return u, 8.0 * mu * u_mean * (length - x[:, 2]) / radius ** 2


def poiseuille_wss(mu, flow_rate, radius):
    """Wall shear stress magnitude of Poiseuille flow, 4 mu Q / (pi R^3)."""
    return 4.0 * mu * flow_rate / (math.pi * radius ** 3)


def parabolic_inflow(x, centre, normal, radius, u_mean):
    """Parabolic inflow into a cap: (m, 3) velocity 2 U (1 - d^2/R^2)_+ along -normal.

    x: (m, 3) points; centre (3,), normal (3,) outward unit normal of the cap, radius R; d is the
    distance of x from the cap's axis line (centre, normal). The mean over the disc r < R is U.
    """
    n = np.asarray(normal, float) / np.linalg.norm(normal)
    w = np.asarray(x, float) - np.asarray(centre, float)
    d2 = np.sum(w * w, axis=1) - (w @ n) ** 2
    return -2.0 * u_mean * np.clip(1.0 - d2 / radius ** 2, 0.0, None)[:, None] * n[None, :]


def cap_frames(mesh):
    """{boundary id: (centre (3,), outward unit normal (3,), radius)} of the cap faces (id >= 1).

    From Gauss quadrature on the curved cap quads: centre = area centroid, normal = the summed
    vector area (i x j, outward by HexMesh's convention) normalised, radius = sqrt(area / pi)
    (the disc of the same area; the corner polygon of a coarse cap would be 20 % short).
    """
    from tubemesh.lagrange import equispaced_nodes, gauss_legendre_01, lagrange_basis
    ids = np.asarray(mesh.boundary_ids)
    p = int(mesh.order)
    t, w = gauss_legendre_01(p + 2)
    phi, dphi = lagrange_basis(equispaced_nodes(p), t, derivative=True)          # (q, p+1)
    out = {}
    for k in np.unique(ids[ids >= 1]):                        # a handful of caps
        X = mesh.points[np.asarray(mesh.boundary_faces)[ids == k]].reshape(-1, p + 1, p + 1, 3)  # (f, j, i, 3)
        x = np.einsum("ai,bj,fjix->fbax", phi, phi, X)
        du = np.einsum("ai,bj,fjix->fbax", dphi, phi, X)
        dv = np.einsum("ai,bj,fjix->fbax", phi, dphi, X)
        da = np.cross(du, dv) * np.outer(w, w)[None, :, :, None]                # vector area elements
        A = np.linalg.norm(da, axis=-1)
        s = da.reshape(-1, 3).sum(0)
        c = (A[..., None] * x).reshape(-1, 3).sum(0) / A.sum()
        out[int(k)] = (c, s / np.linalg.norm(s), float(np.sqrt(A.sum() / math.pi)))
    return out


def face_reference_points(axis, side, t):
    """Reference points on the hex face xi_axis = side of [0, 1]^3 at the tensor grid t x t.

    t: (q,) in [0, 1]. Returns (q^2, 3), the first free axis fastest.
    """
    free = [a for a in range(3) if a != axis]
    A, B = np.meshgrid(t, t, indexing="xy")
    xi = np.empty((A.size, 3))
    xi[:, axis] = float(side)
    xi[:, free[0]], xi[:, free[1]] = A.ravel(), B.ravel()
    return xi


def tet_p2_basis(xi):
    """P2 Lagrange basis on the reference tet (0,0,0) (1,0,0) (0,1,0) (0,0,1) in MFEM's dof order.

    xi: (m, 3). Returns N (m, 10) and dN (3, m, 10); dofs: the 4 vertices, then the edge
    midpoints of (0,1) (0,2) (0,3) (1,2) (1,3) (2,3) (MFEM H1_TetrahedronElement, order 2).
    """
    xi = np.asarray(xi, float).reshape(-1, 3)
    L = np.c_[1.0 - xi.sum(1), xi]                                    # (m, 4) barycentric
    dL = np.array([[-1.0, 1, 0, 0], [-1.0, 0, 1, 0], [-1.0, 0, 0, 1]])  # (3, 4) d lambda_j / d xi_a
    E = np.array([(0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3)])
    N = np.c_[L * (2 * L - 1), 4 * L[:, E[:, 0]] * L[:, E[:, 1]]]
    dV = dL[:, None, :] * (4 * L - 1)[None]                           # (3, m, 4)
    dE = 4 * (dL[:, None, E[:, 0]] * L[None, :, E[:, 1]] + L[None, :, E[:, 0]] * dL[:, None, E[:, 1]])
    return N, np.concatenate([dV, dE], axis=2)


#: reference tet faces: (vertex ids, centroid)
TET_FACES = ((1, 2, 3), (0, 2, 3), (0, 1, 3), (0, 1, 2))
_TET_V = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]])


def tet_face_points(face, n_gauss=3):
    """Reference points and weights of a symmetric triangle rule on tet face `face` (0..3).

    Returns xi (m, 3) and weights (m,) summing to 1 (the face's reference area is taken out by
    the Jacobian later: the caller scales by the physical area element). Rule: 6-point degree 4
    (Dunavant) when n_gauss >= 3, else the 3-point degree 2 rule.
    """
    if n_gauss >= 3:
        a, b = 0.445948490915965, 0.091576213509771
        wa, wb = 0.223381589678011, 0.109951743655322
        bary = np.array([[a, a, 1 - 2 * a], [a, 1 - 2 * a, a], [1 - 2 * a, a, a],
                         [b, b, 1 - 2 * b], [b, 1 - 2 * b, b], [1 - 2 * b, b, b]])
        w = np.r_[[wa] * 3, [wb] * 3]
    else:
        bary = np.array([[2 / 3, 1 / 6, 1 / 6], [1 / 6, 2 / 3, 1 / 6], [1 / 6, 1 / 6, 2 / 3]])
        w = np.full(3, 1 / 3)
    return bary @ _TET_V[list(TET_FACES[face])], w


def match_points(a, b, tol):
    """For each row of b (m, 3), the index of the row of a (n, 3) within tol, or -1."""
    from scipy.spatial import cKDTree
    d, i = cKDTree(np.asarray(a, float)).query(np.asarray(b, float), distance_upper_bound=tol)
    return np.where(np.isfinite(d), i, -1)


def wall_shear(J, G, mu, ref_normal):
    """Wall shear stress at face points from the geometry and velocity reference gradients.

    J: (m, 3, 3) dX/dxi (columns = derivatives along xi_a); G: (m, 3, 3) du/dxi (row i = u_i);
    ref_normal: (3,) outward normal of the reference face (e.g. -e_axis for xi_axis = 0).
    Returns wss (m, 3) (tangential part of mu (grad u + grad u^T) n), n (m, 3) outward unit
    normals and the area factor (m,) = |det J| |J^-T n_ref| (times the reference face area
    element gives dA).
    """
    Jinv = np.linalg.inv(J)
    grad = np.einsum("mib,mbj->mij", G, Jinv)                 # du_i/dx_j
    nv = np.einsum("mbj,b->mj", Jinv, np.asarray(ref_normal, float))  # J^-T n_ref
    nn = np.linalg.norm(nv, axis=1)
    n = nv / nn[:, None]
    tau = mu * np.einsum("mij,mj->mi", grad + grad.transpose(0, 2, 1), n)
    wss = tau - np.sum(tau * n, axis=1)[:, None] * n
    return wss, n, np.abs(np.linalg.det(J)) * nn


def wall_samples_hex(Xe, Ue, p_geo, p_vel, faces, mu, n_gauss, t=None):
    """Wall shear stress at Gauss points of hex faces.

    Xe: (ne, 3, (p_geo+1)^3) geometry E-vector, Ue: (ne, 3, (p_vel+1)^3) velocity E-vector, both
    lexicographic on Gauss-Lobatto nodes (MFEM's H1 default); faces: (nf, 3) int rows
    (element, axis, side); t: optional (q,) 1D points in [0, 1] instead of the n_gauss Gauss
    points (weights then meaningless). Returns dict points (M, 3), wss (M, 3), normal (M, 3),
    weight (M,) (dA of each point), face (M,) row of `faces`; each face's points are a q x q grid,
    the first free axis fastest.
    """
    from tubemesh.lagrange import gauss_legendre_01, gauss_lobatto_nodes, hex_basis
    tg, w = gauss_legendre_01(n_gauss)
    if t is None:
        t = tg
    else:
        w = np.full(len(t), 1.0 / len(t))
    w2 = np.outer(w, w).ravel()
    out = {k: [] for k in ("points", "wss", "normal", "weight", "face")}
    for axis in range(3):                                      # 6 face types, arrays inside
        for side in (0, 1):
            sel = np.flatnonzero((faces[:, 1] == axis) & (faces[:, 2] == side))
            if not len(sel):
                continue
            xi = face_reference_points(axis, side, t)
            Ng, dNg = hex_basis(p_geo, xi, True, gauss_lobatto_nodes(p_geo))
            _, dNu = hex_basis(p_vel, xi, True, gauss_lobatto_nodes(p_vel))
            X, U = Xe[faces[sel, 0]], Ue[faces[sel, 0]]
            J = np.einsum("aqn,exn->eqxa", dNg, X).reshape(-1, 3, 3)
            G = np.einsum("aqn,ein->eqia", dNu, U).reshape(-1, 3, 3)
            nref = np.zeros(3)
            nref[axis] = 1.0 if side else -1.0
            wss, n, area = wall_shear(J, G, mu, nref)
            out["points"].append(np.einsum("qn,exn->eqx", Ng, X).reshape(-1, 3))
            out["wss"].append(wss)
            out["normal"].append(n)
            out["weight"].append(area * np.tile(w2, len(sel)))
            out["face"].append(np.repeat(sel, len(w2)))
    return {k: np.concatenate(v) for k, v in out.items()}


def wall_samples_tet(Xe, Ue, faces, mu):
    """Wall shear stress at quadrature points of P2 tet faces (P2 geometry, P2 velocity).

    Xe, Ue: (ne, 3, 10) E-vectors in MFEM's native P2 order; faces: (nf, 2) rows (element, local
    face 0..3, the face opposite vertex `face`). Returns the dict of wall_samples_hex.
    """
    out = {k: [] for k in ("points", "wss", "normal", "weight", "face")}
    for f in range(4):
        sel = np.flatnonzero(faces[:, 1] == f)
        if not len(sel):
            continue
        xi, w = tet_face_points(f)
        N, dN = tet_p2_basis(xi)
        X, U = Xe[faces[sel, 0]], Ue[faces[sel, 0]]
        J = np.einsum("aqn,exn->eqxa", dN, X).reshape(-1, 3, 3)
        G = np.einsum("aqn,ein->eqia", dN, U).reshape(-1, 3, 3)
        # outward reference normal of face f (opposite vertex f); reference face area
        V = _TET_V[list(TET_FACES[f])]
        nref = np.cross(V[1] - V[0], V[2] - V[0])
        ref_area = 0.5 * np.linalg.norm(nref)
        nref = nref / np.linalg.norm(nref)
        if nref @ (V.mean(0) - _TET_V[f]) < 0:
            nref = -nref
        wss, n, area = wall_shear(J, G, mu, nref)
        out["points"].append(np.einsum("qn,exn->eqx", N, X).reshape(-1, 3))
        out["wss"].append(wss)
        out["normal"].append(n)
        out["weight"].append(area * ref_area * np.tile(w, len(sel)))
        out["face"].append(np.repeat(sel, len(w)))
    return {k: np.concatenate(v) for k, v in out.items()}


def element_face_centres_hex(Xe, p_geo):
    """(ne, 6, 3) physical centres of the 6 faces (axis, side) = (0,0) (0,1) (1,0) ... of each hex."""
    from tubemesh.lagrange import gauss_lobatto_nodes, hex_basis
    xi = np.array([[0.5, 0.5, 0.5]] * 6)
    xi[np.arange(6), np.arange(6) // 2] = np.arange(6) % 2
    N = hex_basis(p_geo, xi, nodes=gauss_lobatto_nodes(p_geo))
    return np.einsum("fn,exn->efx", N, Xe)


def element_face_centres_tet(Xe):
    """(ne, 4, 3) physical centroids of the 4 faces of each P2 tet (face f opposite vertex f)."""
    N, _ = tet_p2_basis(np.array([_TET_V[list(v)].mean(0) for v in TET_FACES]))
    return np.einsum("fn,exn->efx", N, Xe)


# ------------------------------------------------------------------ MFEM
def _scipy(mat):
    """mfem.SparseMatrix -> scipy.sparse.csr_matrix (copies)."""
    import scipy.sparse as sp
    return sp.csr_matrix((mat.GetDataArray().copy(), mat.GetJArray().copy(), mat.GetIArray().copy()),
                         shape=(mat.Height(), mat.Width()))


def direct_solve(K, rhs):
    """Solve the sparse system K x = rhs: pypardiso (MKL) when importable, else SuperLU."""
    try:
        import pypardiso
        return pypardiso.spsolve(K.tocsr(), rhs)
    except ImportError:
        import scipy.sparse.linalg as sla
        return sla.spsolve(K.tocsc(), rhs)


def solver_name():
    return "pypardiso" if have("pypardiso") else "scipy SuperLU"


class Factorised:
    """A sparse symmetric matrix factorised once, then solved for many right-hand sides:
    PARDISO's Cholesky of the upper triangle when pypardiso is importable and the matrix is
    positive definite, else PARDISO's LU of the whole matrix (a curved P2 tet with a fold makes
    the Laplacian indefinite), else SuperLU. M: (n, n) scipy sparse; solve(b): b (n,) or (n, k)
    -> same shape."""

    def __init__(self, M):
        import scipy.sparse as sp
        self._ps = None
        try:
            import pypardiso
        except ImportError:
            import scipy.sparse.linalg as sla
            self._lu = sla.splu(M.tocsc())
            return
        self._A = sp.triu(M, format="csr")
        self._A.sort_indices()
        self._ps = pypardiso.PyPardisoSolver(mtype=2)        # real SPD: Cholesky, half the fill
        try:
            self._ps.factorize(self._A)
        except pypardiso.pardiso_wrapper.PyPardisoError:
            self._ps.free_memory(everything=True)
            self._A = M.tocsr()
            self._A.sort_indices()
            self._ps = pypardiso.PyPardisoSolver(mtype=11)
            self._ps.factorize(self._A)

    def solve(self, b):
        b = np.asarray(b, float)
        if self._ps is None:
            return self._lu.solve(b)
        return self._ps.solve(self._A, b)


def schur_cg_stokes(L, B, Mp, r_u, r_p, mu, rtol=1e-11, maxiter=500):
    """Solve the Stokes saddle point [[A, B^T], [B, 0]] [u; p] = [r_u; r_p] with A = I_3 (x) L
    (the vector Laplacian of byNODES vector spaces: three copies of one scalar block) by
    conjugate gradients on the pressure Schur complement S = B A^-1 B^T, A^-1 exact (one
    Cholesky factor of L, three right-hand sides per product), preconditioned by mu Mp^-1
    (S and Mp / mu are spectrally equivalent for an inf-sup stable pair like Taylor-Hood, with
    constants independent of the mesh size: the iteration count stays bounded under refinement).

    L: (m, m) SPD scalar block on the free velocity nodes; B: (np, 3 m); Mp: (np, np) pressure
    mass matrix; r_u: (3 m,); r_p: (np,). Returns (u (3 m,), p (np,), info dict with iterations,
    the relative residual of the whole system and the factorisation/solve seconds).
    Why not one direct solve of the saddle point: its LU needs ~14 GB at 337 k DOF (order 4
    velocity) here; the scalar Cholesky is a fraction of that and is the only factor stored.
    """
    import scipy.sparse.linalg as sla
    m = L.shape[0]
    t0 = time.perf_counter()
    Lf, Mf = Factorised(L), Factorised(Mp)
    t_factor = time.perf_counter() - t0

    def a_inv(v):
        return Lf.solve(v.reshape(3, m).T).T.ravel()

    calls = [0]

    def schur(q):
        calls[0] += 1
        return B @ a_inv(B.T @ q)

    n_p = B.shape[0]
    S = sla.LinearOperator((n_p, n_p), matvec=schur, dtype=float)
    P = sla.LinearOperator((n_p, n_p), matvec=lambda q: mu * Mf.solve(q), dtype=float)
    w = a_inv(r_u)
    p, status = sla.cg(S, B @ w - r_p, rtol=rtol, maxiter=maxiter, M=P)
    u = a_inv(r_u - B.T @ p)
    res_u = np.concatenate([(L @ u.reshape(3, m).T).T.ravel() + B.T @ p - r_u, B @ u - r_p])
    info = {"iterations": calls[0], "converged": status == 0, "seconds_factor": t_factor,
            "residual": float(np.linalg.norm(res_u) / (np.linalg.norm(np.r_[r_u, r_p]) or 1.0)),
            "seconds": time.perf_counter() - t0}
    return u, p, info


def _marker(mfem, n_attr, attrs):
    m = [0] * n_attr
    for a in attrs:
        m[a - 1] = 1
    return mfem.intArray(m)


def _evector(mfem, gf_or_vec, fes):
    """(ne, vdim, ndof) E-vector of a GridFunction/Vector on fes: lexicographic (i fastest) on
    hexahedra, the native dof order on tetrahedra (MFEM's "lexicographic" simplex order is another)."""
    tet = fes.GetMesh().GetElementBaseGeometry(0) == mfem.Geometry.TETRAHEDRON
    R = fes.GetElementRestriction(mfem.ElementDofOrdering_NATIVE if tet else mfem.ElementDofOrdering_LEXICOGRAPHIC)
    ev = mfem.Vector(R.Height())
    R.Mult(gf_or_vec, ev)
    ne = fes.GetMesh().GetNE()
    return ev.GetDataArray().copy().reshape(ne, fes.GetVDim(), -1)


class FlowSolver:
    """Taylor-Hood Stokes / Navier-Stokes on a mesh file that MFEM reads with boundary attributes.

    path: MSH (wall attribute 1, inlet 2, outlet_k 2 + k); order_u, order_p: velocity and pressure
    orders; mu: viscosity. Assembly happens once in __init__ (MFEM forms); solves in scipy.
    """

    verbose = False   # Newton residuals on stderr
    # Stokes: "schur" (schur_cg_stokes) or "direct" (one LU of the saddle point). Schur is the
    # default: PARDISO's LU of the indefinite saddle point leaves relative residuals up to 1e-5
    # (perturbed pivots; the tube at p = 3, n = 2: 8.3e-6 against 3.1e-13) and needs 13.8 GB
    # at 337 k DOF. Navier-Stokes' Newton steps are direct solves either way (they iterate to
    # their own residual).
    stokes_solver = "schur"

    def __init__(self, path, order_u, order_p, mu=1.0):
        import mfem.ser as mfem
        self.mfem, self.mu = mfem, float(mu)
        t0 = time.perf_counter()
        self.mesh = mesh = mfem.Mesh(str(path), 1, 1)
        if mesh.GetNodes() is None:
            mesh.SetCurvature(1)                       # linear meshes: nodes for the E-vectors
        self.n_attr = int(mesh.bdr_attributes.Max())
        self.outlets = [a for a in mesh.bdr_attributes.ToList() if a > INLET_ATTR]
        self.order_u, self.order_p = int(order_u), int(order_p)
        self.fec_u = mfem.H1_FECollection(self.order_u, 3)
        self.fec_p = mfem.H1_FECollection(self.order_p, 3)
        self.vfes = mfem.FiniteElementSpace(mesh, self.fec_u, 3, mfem.Ordering.byNODES)
        self.pfes = mfem.FiniteElementSpace(mesh, self.fec_p)
        self.nu, self.np_ = self.vfes.GetVSize(), self.pfes.GetVSize()
        self._mu_c = mfem.ConstantCoefficient(self.mu)
        a = mfem.BilinearForm(self.vfes)
        a.AddDomainIntegrator(mfem.VectorDiffusionIntegrator(self._mu_c))
        a.Assemble()
        a.Finalize()
        self._m1 = mfem.ConstantCoefficient(-1.0)
        b = mfem.MixedBilinearForm(self.vfes, self.pfes)
        b.AddDomainIntegrator(mfem.VectorDivergenceIntegrator(self._m1))
        b.Assemble()
        b.Finalize()
        self.A, self.B = _scipy(a.SpMat()), _scipy(b.SpMat())
        del a, b
        self._K = None
        ess = mfem.intArray()
        self.vfes.GetEssentialTrueDofs(_marker(mfem, self.n_attr, [WALL_ATTR, INLET_ATTR]), ess)
        self.ess = np.asarray(ess.ToList(), np.int64)
        wall = mfem.intArray()
        self.vfes.GetEssentialTrueDofs(_marker(mfem, self.n_attr, [WALL_ATTR]), wall)
        self.wall_dofs = np.asarray(wall.ToList(), np.int64)
        self.free = np.setdiff1d(np.arange(self.nu + self.np_), self.ess)
        self.dof_xyz = self._dof_coordinates()
        self._fluxes()
        self.seconds_assemble = time.perf_counter() - t0

    @property
    def dofs(self) -> int:
        return int(self.nu + self.np_)

    @property
    def K(self):
        """The saddle-point matrix [[mu lap, -grad], [-div, 0]] (csr), built on first use (the
        Schur-complement Stokes solve never needs it)."""
        if self._K is None:
            import scipy.sparse as sp
            self._K = sp.bmat([[self.A, self.B.T], [self.B, None]], format="csr")
        return self._K

    def pressure_mass(self):
        """(np, np) csr pressure mass matrix (MFEM MassIntegrator on the pressure space)."""
        mfem = self.mfem
        m = mfem.BilinearForm(self.pfes)
        m.AddDomainIntegrator(mfem.MassIntegrator())
        m.Assemble()
        m.Finalize()
        return _scipy(m.SpMat())

    def stokes_schur(self, x):
        """Fill the free entries of x (nu + np,), whose essential velocity entries are set, with
        the Stokes solution by schur_cg_stokes. Returns its info dict, with the relative residual
        of the whole system re-measured with the assembled A and B (not the scalar block)."""
        m = self.nu // 3
        ess_s = self.ess[self.ess < m]
        if not np.array_equal(self.ess, np.concatenate([ess_s, ess_s + m, ess_s + 2 * m])) \
                or self.A[:m, m:].nnz:
            raise ValueError("Schur solve needs byNODES velocity with one essential set per component")
        fs = np.setdiff1d(np.arange(m), ess_s)
        fu = np.concatenate([fs, fs + m, fs + 2 * m])
        xe = np.zeros(self.nu)
        xe[self.ess] = x[:self.nu][self.ess]
        r_u, r_p = -(self.A @ xe)[fu], -(self.B @ xe)
        Bf = self.B[:, fu].tocsr()
        u, p, info = schur_cg_stokes(self.A[:m, :m][fs][:, fs].tocsr(), Bf, self.pressure_mass(),
                                     r_u, r_p, self.mu)
        x[fu], x[self.nu:] = u, p
        full = np.zeros(self.nu)
        full[fu] = u
        res = np.concatenate([(self.A @ full)[fu] + Bf.T @ p - r_u, Bf @ u - r_p])
        info["residual"] = float(np.linalg.norm(res) / (np.linalg.norm(np.r_[r_u, r_p]) or 1.0))
        return info

    def _dof_coordinates(self):
        """(nu / 3, 3) coordinates of the velocity nodes: the geometry evaluated at each element's
        velocity nodes (Gauss-Lobatto, lexicographic) and gathered with the element restriction's
        transpose divided by the node multiplicity (no per-point Python callback)."""
        from tubemesh.lagrange import gauss_lobatto_nodes, hex_basis, hex_ijk
        mfem = self.mfem
        nodes = self.mesh.GetNodes()
        Xe = _evector(mfem, nodes, nodes.FESpace())
        if self.is_tet:
            if self.order_u != self.geometry_order:
                raise ValueError("tetrahedra: velocity order must equal the geometry order")
            Ue = Xe
        else:
            k, g = self.order_u, self.geometry_order
            N = hex_basis(g, gauss_lobatto_nodes(k)[hex_ijk(k)], nodes=gauss_lobatto_nodes(g))
            Ue = np.einsum("qn,exn->exq", N, Xe)
        tet = self.is_tet
        R = self.vfes.GetElementRestriction(mfem.ElementDofOrdering_NATIVE if tet else
                                            mfem.ElementDofOrdering_LEXICOGRAPHIC)
        lv, cnt = mfem.Vector(self.nu), mfem.Vector(self.nu)
        R.MultTranspose(mfem.Vector(np.ascontiguousarray(Ue).ravel()), lv)
        R.MultTranspose(mfem.Vector(np.ones(Ue.size)), cnt)
        return (lv.GetDataArray() / cnt.GetDataArray()).reshape(3, -1).T.copy()

    def _fluxes(self):
        """Linear forms: q_k . u = flux through attribute k; w_k . p / area_k = mean pressure."""
        mfem = self.mfem
        self._one = mfem.ConstantCoefficient(1.0)
        self.flux, self.pmean = {}, {}
        self._keep = []
        for k in [INLET_ATTR] + self.outlets:
            mk = _marker(mfem, self.n_attr, [k])
            lf = mfem.LinearForm(self.vfes)
            lf.AddBoundaryIntegrator(mfem.VectorBoundaryFluxLFIntegrator(self._one), mk)
            lf.Assemble()
            lp = mfem.LinearForm(self.pfes)
            lp.AddBoundaryIntegrator(mfem.BoundaryLFIntegrator(self._one), mk)
            lp.Assemble()
            self._keep += [mk, lf, lp]
            self.flux[k] = lf.GetDataArray().copy()
            w = lp.GetDataArray().copy()
            self.pmean[k] = w / w.sum()

    def dirichlet(self, inflow):
        """(nu,) velocity vector holding the essential values: inflow(xyz (m,3)) -> (m,3) on the
        inlet nodes, zero on the wall nodes (wall last: the rim is no-slip)."""
        X = self.dof_xyz
        m = len(X)
        g = inflow(X).T.ravel()                       # byNODES: all x, then y, then z
        x = np.zeros(self.nu)
        x[self.ess] = g[self.ess]
        x[self.wall_dofs] = 0.0
        assert x.shape[0] == 3 * m
        return x

    def _convection(self, u, rho):
        """N(u) (nu,) and its Jacobian (scipy csr) of rho (u . grad) u, by MFEM's NonlinearForm."""
        mfem = self.mfem
        if getattr(self, "_nl_rho", None) != rho:
            self._rho_c = mfem.ConstantCoefficient(rho)
            self._nl = mfem.NonlinearForm(self.vfes)
            integ = mfem.VectorConvectionNLFIntegrator(self._rho_c)
            # MFEM's default rule (2 k + the curved map's gradient order) has ~3x the points of
            # order 3 k + g - 1, which integrates (u . grad u) . v exactly on affine cells and
            # leaves the curved-map part to the k >= 2 velocity; Newton's cost is this assembly
            geom = self.mesh.GetElementBaseGeometry(0)
            self._ir = mfem.IntRules.Get(geom, 3 * self.order_u + self.geometry_order - 1)
            integ.SetIntRule(self._ir)
            self._keep_integ = integ
            self._nl.AddDomainIntegrator(integ)
            self._nl_rho = rho
        uv = mfem.Vector(u)
        r = mfem.Vector(self.nu)
        self._nl.Mult(uv, r)
        Jm = mfem.Opr2SparseMat(self._nl.GetGradient(uv))
        return r.GetDataArray().copy(), _scipy(Jm)

    def solve(self, g, rho_steps=(), tol=1e-9, max_newton=12):
        """Stokes, then Newton for each density in rho_steps (continuation from the last state).

        g: (nu,) essential values (dirichlet()). Returns a list, Stokes first, of dicts
        {rho, x (nu + np,), iterations, residual (relative), converged, seconds}.
        """
        import scipy.sparse as sp
        t0 = time.perf_counter()
        x = np.zeros(self.nu + self.np_)
        x[:self.nu][self.ess] = g[self.ess]
        f, e = self.free, self.ess
        if self.stokes_solver == "schur":
            info = self.stokes_schur(x)
            st = {"iterations": info["iterations"], "solver": "schur-cg", "residual": info["residual"],
                  "converged": info["converged"] and info["residual"] < 1e-8,
                  "seconds_factor": info["seconds_factor"]}
            if self.verbose:
                warn(f"    Stokes by Schur CG: {info['iterations']} iterations, residual "
                     f"{info['residual']:.1e} (factors {info['seconds_factor']:.1f} s)")
        else:
            x[f] = direct_solve(self.K[f][:, f], -self.K[f][:, e] @ x[e])
            st = {"iterations": 1, "solver": "direct", "residual": 0.0, "converged": True}
        out = [{"rho": 0.0, "x": x.copy(), "seconds": time.perf_counter() - t0, **st}]
        if not rho_steps:
            return out
        K = self.K
        scale = float(np.linalg.norm((K[:, e] @ x[e])[f])) or 1.0   # the Stokes load
        zero_p = sp.csr_matrix((self.np_, self.np_))
        for rho in rho_steps:
            t0 = time.perf_counter()
            ok, it, res = False, 0, float("nan")
            for it in range(max_newton + 1):
                N, Jn = self._convection(x[:self.nu], rho)
                R = K @ x
                R[:self.nu] += N
                res = float(np.linalg.norm(R[f])) / scale
                if self.verbose:
                    warn(f"    rho {rho:.4g} Newton {it}: residual {res:.2e} ({time.perf_counter() - t0:.1f} s)")
                if res <= tol or it == max_newton:
                    ok = res <= tol
                    break
                Jt = K + sp.bmat([[Jn, None], [None, zero_p]], format="csr")
                x[f] -= direct_solve(Jt[f][:, f], R[f])
            out.append({"rho": float(rho), "x": x.copy(), "iterations": it, "residual": res, "converged": ok,
                        "seconds": time.perf_counter() - t0})
            if not ok:       # a diverged step is no start for the next Re: the continuation stops
                break
        return out

    def quantities(self, x):
        """{"flow": {attr: Q}, "pressure": {attr: mean p}} of a solution vector x."""
        u, p = x[:self.nu], x[self.nu:]
        return {"flow": {k: float(v @ u) for k, v in self.flux.items()},
                "pressure": {k: float(v @ p) for k, v in self.pmean.items()}}

    def evectors(self, x):
        """Geometry (ne, 3, n_geo), velocity (ne, 3, n_u) and pressure (ne, 1, n_p) E-vectors."""
        mfem = self.mfem
        nodes = self.mesh.GetNodes()
        Xe = _evector(mfem, nodes, nodes.FESpace())
        Ue = _evector(mfem, mfem.Vector(x[:self.nu]), self.vfes)
        Pe = _evector(mfem, mfem.Vector(x[self.nu:]), self.pfes)
        return Xe, Ue, Pe

    @property
    def geometry_order(self) -> int:
        return int(self.mesh.GetNodes().FESpace().GetMaxElementOrder())

    @property
    def is_tet(self) -> bool:
        return self.mesh.GetElementBaseGeometry(0) == self.mfem.Geometry.TETRAHEDRON


# ------------------------------------------------------------------ post-processing
def volume_l2_error_hex(Xe, Ue, p_geo, p_vel, exact, n_gauss):
    """L2 norm of (u_h - u_exact) and of u_exact over hex elements, by tensor Gauss quadrature.

    Xe, Ue: E-vectors as in wall_samples_hex; exact: (m, 3) points -> (m, 3) velocity.
    Returns (error, norm).
    """
    from tubemesh.lagrange import gauss_legendre_01, gauss_lobatto_nodes, hex_basis, hex_ijk
    t, w = gauss_legendre_01(n_gauss)
    ijk = hex_ijk(n_gauss - 1)                                  # tensor index of the Gauss points
    xi, wq = t[ijk], np.prod(w[ijk], axis=1)                    # (q^3, 3), (q^3,)
    Ng, dNg = hex_basis(p_geo, xi, True, gauss_lobatto_nodes(p_geo))
    Nu = hex_basis(p_vel, xi, nodes=gauss_lobatto_nodes(p_vel))
    detJ = np.abs(np.linalg.det(np.einsum("aqn,exn->eqxa", dNg, Xe)))       # (ne, q^3)
    X = np.einsum("qn,exn->eqx", Ng, Xe).reshape(-1, 3)
    Uh = np.einsum("qn,ein->eqi", Nu, Ue).reshape(-1, 3)
    Ux = exact(X)
    dV = (detJ * wq).ravel()
    return float(np.sqrt(dV @ np.sum((Uh - Ux) ** 2, 1))), float(np.sqrt(dV @ np.sum(Ux ** 2, 1)))


def hex_wall_faces(solver, mesh):
    """(nf, 3) rows (element, axis, side) of the MFEM elements' faces on the HexMesh wall (id 0),
    matched by face centre (MFEM keeps our element order; the match does not rely on it)."""
    from tubemesh.hexmesh import WALL
    from tubemesh.lagrange import equispaced_nodes, lagrange_basis
    Xe = solver.evectors(np.zeros(solver.dofs))[0]
    C = element_face_centres_hex(Xe, solver.geometry_order).reshape(-1, 3)
    p = int(mesh.order)
    phi = lagrange_basis(equispaced_nodes(p), np.array([0.5]))[0]
    F = np.asarray(mesh.boundary_faces)[np.asarray(mesh.boundary_ids) == WALL]
    W = np.einsum("i,j,fjix->fx", phi, phi, mesh.points[F].reshape(len(F), p + 1, p + 1, 3))
    hit = match_points(C, W, 1e-7 * float(np.ptp(mesh.points, axis=0).max()))
    if (hit < 0).any():
        raise RuntimeError(f"{int((hit < 0).sum())} wall faces not found among the elements' faces")
    return np.c_[hit // 6, (hit % 6) // 2, hit % 2]


def wall_summary(samples):
    """Area, mean |WSS| and RMS |WSS| over the wall of a wall_samples_* dict."""
    w = samples["weight"]
    m = np.linalg.norm(samples["wss"], axis=1)
    A = float(w.sum())
    return {"wall_area": A, "wss_mean": float(w @ m / A), "wss_rms": float(np.sqrt(w @ m ** 2 / A))}


def point_values_hex(solver, x, mesh):
    """Velocity (N, 3) and pressure (N,) at the nodes of our order-p HexMesh (for VTU point data):
    each element's fields evaluated at its equispaced nodes (shared nodes get equal values: the
    fields are continuous)."""
    from tubemesh.lagrange import gauss_lobatto_nodes, hex_basis, hex_ijk
    _, Ue, Pe = solver.evectors(x)
    p = int(mesh.order)
    xi = hex_ijk(p) / p
    U = np.einsum("qn,ein->eqi", hex_basis(solver.order_u, xi, nodes=gauss_lobatto_nodes(solver.order_u)), Ue)
    P = np.einsum("qn,en->eq", hex_basis(solver.order_p, xi, nodes=gauss_lobatto_nodes(solver.order_p)), Pe[:, 0])
    vel = np.zeros((mesh.n_points, 3))
    pres = np.zeros(mesh.n_points)
    vel[mesh.cells.ravel()] = U.reshape(-1, 3)
    pres[mesh.cells.ravel()] = P.ravel()
    return vel, pres


def write_solution_vtu(mesh, vel, pres, path):
    """Our Lagrange cells with point data Velocity (N, 3) and Pressure (N,), VTK's XML writer."""
    from tubemesh.vtkio.arrays import to_vtk_array
    from tubemesh.vtkio.hexmesh import hexmesh_to_vtk, write_vtu
    grid = hexmesh_to_vtk(mesh)
    pd = grid.GetPointData()
    pd.AddArray(to_vtk_array(np.ascontiguousarray(vel), "Velocity"))
    pd.AddArray(to_vtk_array(np.ascontiguousarray(pres), "Pressure"))
    pd.SetActiveVectors("Velocity")
    return write_vtu(grid, path)


# ------------------------------------------------------------------ Poiseuille
def solve_mesh(mesh, order_u, order_p, workdir, tag, mu=1.0):
    """Write `mesh` as MSH and assemble a FlowSolver on it; returns the solver."""
    from tubemesh.gmsh_io import write_msh
    path = Path(workdir) / f"{tag}.msh"
    write_msh(mesh, path)
    try:
        return FlowSolver(path, order_u, order_p, mu)
    finally:
        path.unlink()


def poiseuille_case(p, n, workdir, re_steps=(), mu=1.0, u_mean=1.0, n_gauss=None):
    """Poiseuille flow on the cylinder at geometry order p, n elements per block: errors and times."""
    res = Mesher("cylinder").mesh(p, n)
    if not res.ok:
        return {"order": p, "elements_per_block": n, "status": res.status}
    t0 = time.perf_counter()
    s = solve_mesh(res.mesh, p + 1, p, workdir, f"cyl_p{p}_n{n}", mu)
    caps = cap_frames(res.mesh)
    inlet = caps[1]
    g = s.dirichlet(lambda X: parabolic_inflow(X, inlet[0], inlet[1], CYL_R, u_mean))
    D = 2 * CYL_R
    rho = [r * mu / (u_mean * D) for r in re_steps]
    states = s.solve(g, rho)
    x = states[-1]["x"]
    log = [{k: v for k, v in st.items() if k != "x"} for st in states]
    t1 = time.perf_counter()
    ng = n_gauss or (p + 1) + 3
    Xe, Ue, _ = s.evectors(x)
    exact = lambda X: poiseuille(X, CYL_R, u_mean, mu, CYL_L)[0]  # noqa: E731
    l2, norm = volume_l2_error_hex(Xe, Ue, s.geometry_order, s.order_u, exact, ng)
    smp = wall_samples_hex(Xe, Ue, s.geometry_order, s.order_u, hex_wall_faces(s, res.mesh), mu, ng)
    Q = math.pi * CYL_R ** 2 * u_mean
    tau = poiseuille_wss(mu, Q, CYL_R)
    mag = np.linalg.norm(smp["wss"], axis=1)
    w = smp["weight"]
    q = s.quantities(x)
    dp_exact = 8 * mu * u_mean * CYL_L / CYL_R ** 2
    return {"order": p, "elements_per_block": n, "status": "valid", "elements": res.mesh.n_cells,
            "dofs": s.dofs, "velocity_l2": l2 / norm,
            "wss_error": float(np.sqrt(w @ (mag - tau) ** 2 / (w @ np.full_like(w, tau ** 2)))),
            "wss_mean_error": float(abs(w @ mag / w.sum() - tau) / tau),
            "wss_max_error": float(np.abs(mag - tau).max() / tau),
            "dp_error": abs(q["pressure"][INLET_ATTR] - q["pressure"][3] - dp_exact) / dp_exact,
            "flow_error": abs(-q["flow"][INLET_ATTR] - Q) / Q,
            "newton": log, "seconds_assemble": s.seconds_assemble, "seconds": time.perf_counter() - t0,
            "seconds_solve": t1 - t0 - s.seconds_assemble, "mesh": res.mesh, "solver": s, "x": x}


# ------------------------------------------------------------------ Gmsh P2 tetrahedra (peer)
def write_msh22(path, xyz, tets, tris, tri_tags, names):
    """Gmsh MSH 2.2 ASCII of P2 tets (type 11) and boundary P2 triangles (type 9, physical tag
    per triangle), node tags 1..N in row order of xyz (N, 3); tets (nt, 10), tris (nb, 6) 0-based.
    names: {physical tag: name} of the surfaces (volume 'domain' = tag 1 of dim 3)."""
    with open(path, "w") as fh:
        fh.write("$MeshFormat\n2.2 0 8\n$EndMeshFormat\n$PhysicalNames\n%d\n" % (len(names) + 1))
        fh.write('3 1 "domain"\n' + "".join(f'2 {k} "{v}"\n' for k, v in sorted(names.items())))
        fh.write("$EndPhysicalNames\n$Nodes\n%d\n" % len(xyz))
        np.savetxt(fh, np.c_[np.arange(1, len(xyz) + 1), xyz], fmt=["%d", "%.17g", "%.17g", "%.17g"])
        fh.write("$EndNodes\n$Elements\n%d\n" % (len(tris) + len(tets)))
        nb = len(tris)
        np.savetxt(fh, np.c_[np.arange(1, nb + 1), np.full(nb, 9), np.full(nb, 2), tri_tags, tri_tags, tris + 1],
                   fmt="%d")
        nt = len(tets)
        np.savetxt(fh, np.c_[np.arange(nb + 1, nb + nt + 1), np.full(nt, 11), np.full(nt, 2), np.ones(nt, int),
                             np.ones(nt, int), tets + 1], fmt="%d")
        fh.write("$EndElements\n")


def gmsh_p2_tets(ref_mesh, subdivisions, path, threads=1):
    """Gmsh P2 tetrahedra of the domain of `ref_mesh` (a HexMesh), written to `path` (MSH 2.2).

    The boundary is our mesh's boundary triangulated (benchmarks._common.boundary_triangles, s x s
    x 2 triangles per face), one discrete Gmsh surface per boundary tag (wall, inlet, outlet_k:
    physical tags 1, 2, 2 + k as in our MSH); Gmsh fills the volume (Delaunay, sizes from the
    boundary) and makes it second order; the midpoints of wall edges, which Gmsh leaves on the
    flat triangles, are moved onto our curved wall (the same face map at the mean parameter), so
    the peer's geometry is as good as a P2 mesh of that size can be.
    Returns {tets, nodes, seconds, max_snap (largest midpoint move / r)}.
    """
    import gmsh
    from _common import boundary_face_points, boundary_triangles
    t0 = time.perf_counter()
    V, T, tf, tuv = boundary_triangles(ref_mesh, subdivisions)
    tag = np.asarray(ref_mesh.boundary_ids)[tf] + 1
    owner = np.full(len(V), -1)
    owner[T[::-1].ravel()] = np.repeat(tag[::-1], 3)          # each node classified on one surface
    gmsh.initialize()
    try:
        gmsh.option.setNumber("General.Terminal", 0)
        gmsh.option.setNumber("General.NumThreads", threads)
        tags = sorted(set(tag.tolist()))
        for k in tags:                                         # a handful of boundary tags
            gmsh.model.addDiscreteEntity(2, k)
            nodes = np.flatnonzero(owner == k)
            gmsh.model.mesh.addNodes(2, k, nodes + 1, V[nodes].ravel())
            sel = np.flatnonzero(tag == k)
            gmsh.model.mesh.addElementsByType(k, 2, sel + 1, (T[sel] + 1).ravel())
        loop = gmsh.model.geo.addSurfaceLoop(tags)
        vol = gmsh.model.geo.addVolume([loop])
        gmsh.model.geo.synchronize()
        gmsh.option.setNumber("Mesh.MeshSizeExtendFromBoundary", 1)
        gmsh.option.setNumber("Mesh.Algorithm3D", 1)
        gmsh.model.mesh.generate(3)
        gmsh.model.mesh.setOrder(2)
        ntag, xyz, _ = gmsh.model.mesh.getNodes()
        X = xyz.reshape(-1, 3)
        pos = np.empty(int(ntag.max()) + 1, np.int64)
        pos[ntag.astype(np.int64)] = np.arange(len(ntag))
        tets = pos[gmsh.model.mesh.getElementsByType(11, vol)[1].astype(np.int64)].reshape(-1, 10)
        tri_rows, tri_tags = [], []
        for k in tags:
            tri_rows.append(pos[gmsh.model.mesh.getElementsByType(9, k)[1].astype(np.int64)].reshape(-1, 6))
            tri_tags.append(np.full(len(tri_rows[-1]), k))
        tris, tri_tags = np.concatenate(tri_rows), np.concatenate(tri_tags)
    finally:
        gmsh.finalize()
    # Gmsh renumbers the nodes: our boundary vertex -> row of X by position
    vpos = match_points(X, V, 1e-9 * float(np.ptp(V, axis=0).max()))
    if (vpos < 0).any():
        raise RuntimeError("Gmsh moved boundary vertices")
    max_snap = _curve_wall_midpoints(ref_mesh, X, tris, tri_tags, vpos, T, tf, tuv, boundary_face_points)
    write_msh22(path, X, tets, tris, tri_tags, {k: ref_mesh.boundary_names[k - 1] for k in set(tri_tags.tolist())})
    # wall triangle centroids of the curved P2 triangles (the P2 map at (1/3, 1/3): corners -1/9, midpoints 4/9)
    W = tris[tri_tags == WALL_ATTR]
    cen = (4.0 * X[W[:, 3:]].sum(1) - X[W[:, :3]].sum(1)) / 9.0
    return {"tets": len(tets), "nodes": len(X), "seconds": time.perf_counter() - t0, "max_snap": max_snap,
            "wall_centroids": cen}


def _curve_wall_midpoints(ref_mesh, X, tris, tri_tags, vpos, T, tf, tuv, face_points):
    """Move the edge midpoints of Gmsh's wall triangles (rows of X) onto our wall, in place.

    tris (nb, 6) Gmsh P2 triangles (corners 0 1 2, midpoints of 01 12 20); T, tf, tuv our
    triangles (boundary_triangles), vpos our vertex -> row of X. Gmsh keeps the discrete
    surfaces' triangles, so each wall triangle is one of ours (matched by sorted corners).
    Returns the largest move divided by the mean inlet radius scale (0 when nothing moved).
    """
    wall = tri_tags == WALL_ATTR
    G = tris[wall]
    ours = np.sort(vpos[T], axis=1)
    key = lambda a: a[:, 0] * (len(X) + 1) ** 2 + a[:, 1] * (len(X) + 1) + a[:, 2]  # noqa: E731
    order = np.argsort(key(ours))
    hit = order[np.searchsorted(key(ours)[order], key(np.sort(G[:, :3], axis=1)))]
    if not (np.sort(vpos[T[hit]], axis=1) == np.sort(G[:, :3], axis=1)).all():
        raise RuntimeError("Gmsh changed the wall triangles; cannot curve its midpoints")
    # corner c of Gmsh's triangle is corner perm[c] of ours
    perm = np.argmax(G[:, :3, None] == vpos[T[hit]][:, None, :], axis=2)      # (nb, 3)
    uv = np.take_along_axis(tuv[hit], perm[:, :, None], axis=1)               # (nb, 3, 2) in Gmsh's order
    mids = np.array([(0, 1), (1, 2), (2, 0)])
    muv = 0.5 * (uv[:, mids[:, 0]] + uv[:, mids[:, 1]]).reshape(-1, 2)
    new = face_points(ref_mesh, np.repeat(tf[hit], 3), muv)
    rows = G[:, 3:].ravel()
    straight = 0.5 * (X[G[:, mids[:, 0]]] + X[G[:, mids[:, 1]]]).reshape(-1, 3)
    if np.abs(X[rows] - straight).max() > 1e-8 * np.ptp(X, axis=0).max():
        raise RuntimeError("Gmsh's P2 wall midpoints are not the straight midpoints")
    move = float(np.linalg.norm(new - X[rows], axis=1).max()) if len(rows) else 0.0
    X[rows] = new
    return move


def tet_wall_faces(solver, wall_centroids):
    """(nf, 2) rows (element, local face) of the MFEM tets' faces whose centroids are the wall
    triangles' centroids (MFEM may reorder a tet's vertices, so faces are matched by position)."""
    Xe = solver.evectors(np.zeros(solver.dofs))[0]
    C = element_face_centres_tet(Xe).reshape(-1, 3)
    hit = match_points(C, wall_centroids, 1e-7 * float(np.ptp(C, axis=0).max()))
    if (hit < 0).any():
        raise RuntimeError(f"{int((hit < 0).sum())} wall triangles not found among the tets' faces")
    return np.c_[hit // 4, hit % 4]


# ------------------------------------------------------------------ aorta
def flow_quantities(solver, x, samples):
    """Pressure drop, outlet flow split and wall shear of one solution.

    samples: a wall_samples_* dict. Returns {inflow, dp (inlet mean pressure minus the
    flow-weighted mean of the outlets' mean pressures), dp_k, split_k (Q_k / sum of outlet Q),
    wss_mean, wss_rms, wall_area} with k the outlet number (1-based).
    """
    q = solver.quantities(x)
    outs = solver.outlets
    Q = np.array([q["flow"][a] for a in outs])
    P = np.array([q["pressure"][a] for a in outs])
    pin = q["pressure"][INLET_ATTR]
    out = {"inflow": -q["flow"][INLET_ATTR], "dp": float(pin - Q @ P / Q.sum())}
    for i, a in enumerate(outs):
        out[f"dp_{a - INLET_ATTR}"] = float(pin - P[i])
        out[f"split_{a - INLET_ATTR}"] = float(Q[i] / Q.sum())
    out.update(wall_summary(samples))
    return out


def run_flow(solver, inlet, samples_of, re_list, u_mean=1.0):
    """Solve Stokes + Navier-Stokes continuation over re_list on `solver` and measure each state.

    inlet: (centre, normal, radius) of the inlet cap; samples_of: x -> wall_samples dict.
    Returns (list of {re, converged, iterations, seconds, **flow_quantities}, last x).
    """
    c, n, R = inlet
    g = solver.dirichlet(lambda X: parabolic_inflow(X, c, n, R, u_mean))
    D = 2.0 * R
    states = solver.solve(g, [r * solver.mu / (u_mean * D) for r in re_list])
    rows = []
    for re, st in zip([0.0] + list(re_list), states):
        row = {"re": float(re), "converged": st["converged"], "iterations": st["iterations"],
               "seconds": st["seconds"], "residual": st["residual"], "solver": st.get("solver", "newton")}
        row.update(flow_quantities(solver, st["x"], samples_of(st["x"])))
        rows.append(row)
    return rows, states[-1]["x"]


def aorta_hex(mesher, p, n, inlet, re_list, workdir, n_gauss=None, velocity_order=None):
    """Our order-p hex mesh at n elements per block: Taylor-Hood Qk-Q(k-1), k = velocity_order
    (default p + 1; k = p is the isoparametric pair). Returns (row, extra) with extra = (mesh,
    solver, x) of the last state (for the VTU / PNG)."""
    k = p + 1 if velocity_order is None else int(velocity_order)
    t0 = time.perf_counter()                      # meshing counts, as Gmsh's does for the peer
    res = mesher.mesh(p, n)
    row = {"mesh": "tubemesh", "order": p, "velocity_order": k, "elements_per_block": n, "status": res.status}
    if not res.ok:
        return row, None
    s = solve_mesh(res.mesh, k, k - 1, workdir, f"aorta_p{p}_n{n}_q{k}")
    faces = hex_wall_faces(s, res.mesh)
    ng = n_gauss or p + 4

    def samples_of(x):
        Xe, Ue, _ = s.evectors(x)
        return wall_samples_hex(Xe, Ue, s.geometry_order, s.order_u, faces, s.mu, ng)
    row["states"], x = run_flow(s, inlet, samples_of, re_list)
    row.update(elements=res.mesh.n_cells, dofs=s.dofs, seconds_assemble=s.seconds_assemble,
               seconds=time.perf_counter() - t0)
    return row, (res.mesh, s, x)


def aorta_tet(ref_mesh, subdivisions, inlet, re_list, workdir, ns_max_dofs=None):
    """Gmsh P2-P1 tetrahedra of the domain of ref_mesh (gmsh_p2_tets at s = subdivisions);
    Navier-Stokes only when the DOF are at most ns_max_dofs (None: always)."""
    path = Path(workdir) / f"aorta_tet_s{subdivisions}.msh"
    row = {"mesh": "gmsh P2 tets", "order": 2, "elements_per_block": f"s={subdivisions}"}
    t0 = time.perf_counter()
    try:
        info = gmsh_p2_tets(ref_mesh, subdivisions, path)
    except Exception as e:  # noqa: BLE001 - reported, the study goes on
        row["status"] = f"FAILED ({type(e).__name__}: {str(e)[:100]})"
        return row
    row.update(status="valid", elements=info["tets"], seconds_mesh=info["seconds"])
    try:
        s = FlowSolver(path, 2, 1)
        faces = tet_wall_faces(s, info["wall_centroids"])
        if ns_max_dofs is not None and s.dofs > ns_max_dofs:
            re_list = []
        row["states"], _ = run_flow(s, inlet, lambda x: wall_samples_tet(*s.evectors(x)[:2], faces, s.mu), re_list)
    except Exception as e:  # noqa: BLE001 - one failed peer run is a row, the study goes on
        row["status"] = f"FAILED ({type(e).__name__}: {str(e)[:100]})"
        return row
    finally:
        path.unlink()
    row.update(dofs=s.dofs, seconds_assemble=s.seconds_assemble, seconds=time.perf_counter() - t0)
    return row


def velocity_label(r):
    """'Qk' of a run of ours (k the velocity order; rows from before the option: p + 1), '' for the tets."""
    if r["mesh"] != "tubemesh":
        return ""
    return f"Q{r.get('velocity_order', int(r['order']) + 1)}"


def errors_against(rows, ref, re):
    """Per row, its state at Reynolds number re: relative errors of dp and mean WSS and the
    largest relative error of the outlet flow fractions, against ref's state at re (in place)."""
    R = next(s for s in ref["states"] if s["re"] == re)
    for r in rows:
        for st in r.get("states", []):
            if st["re"] != re or not st["converged"]:      # a diverged state has no error to compare
                continue
            st["reference"] = f"p={ref['order']} n={ref['elements_per_block']} {velocity_label(ref)} ({ref['dofs']} DOF)"
            if r is ref:
                continue
            st["dp_error"] = abs(st["dp"] - R["dp"]) / abs(R["dp"])
            st["wss_error"] = abs(st["wss_mean"] - R["wss_mean"]) / R["wss_mean"]
            st["split_error"] = max(abs(st[k] - R[k]) / R[k] for k in _split_keys(R))


def assign_references(rows):
    """For every Re: the reference is our run with the most DOF that has a converged state at that Re."""
    ours = [r for r in rows if r["mesh"] == "tubemesh" and r.get("states")]
    for re in sorted({st["re"] for r in rows for st in r.get("states", [])}):
        with_re = [r for r in ours if any(s["re"] == re and s["converged"] for s in r["states"])]
        if with_re:
            # equal DOF (the same velocity order on two geometries): the higher-order geometry
            errors_against(rows, max(with_re, key=lambda r: (r["dofs"], r["order"])), re)


def _split_keys(st):
    """The outlet flow fractions split_1, split_2, ... of a state (not split_error)."""
    return sorted((k for k in st if k.startswith("split_") and k[6:].isdigit()), key=lambda k: int(k[6:]))


def split_text(st):
    return "/".join(f"{100 * st[k]:.2f}" for k in _split_keys(st))


def report_aorta(rows, out=None):
    """Tables: per Re, every run's dp, split, mean WSS and their errors against the reference."""
    out = out or sys.stdout
    res = sorted({st["re"] for r in rows for st in r.get("states", [])})
    for re in res:
        ref = next((s["reference"] for r in rows for s in r.get("states", []) if s["re"] == re and "reference" in s), "-")
        print(f"\n### aorta1, Re = {re:g} (reference: our run {ref}, the most DOF at this Re)", file=out)
        tab = []
        for r in rows:
            st = next((s for s in r.get("states", []) if s["re"] == re), None)
            if st is None:
                tab.append([r["mesh"], r["order"], velocity_label(r), r["elements_per_block"], r.get("elements", "-"), r.get("dofs", "-"),
                            "-", "-", "-", "-", "-", "-", "-", "-", r.get("status", "")[:40]])
                continue
            tab.append([r["mesh"], r["order"], velocity_label(r), r["elements_per_block"], r["elements"], r["dofs"],
                        fmt(st["dp"], ".5g"), split_text(st), fmt(st["wss_mean"], ".5g"),
                        *(st.get(k, "ref" if st["converged"] else "-") for k in ("dp_error", "split_error", "wss_error")),
                        f"{st['iterations']}{'' if st['converged'] else ' (NOT converged)'}",
                        fmt(r["seconds"], ".1f"), r["status"]])
        print_table(["mesh", "p", "velocity", "n", "elements", "DOF", "dp", "split % (outlets 1..4)", "mean WSS",
                     "dp err", "split err", "WSS err", "Newton it", "seconds", "status"], tab, out)


def matched_dof(rows, re, keys=("dp_error", "split_error", "wss_error")):
    """Peer comparison at matched DOF: for each tet run with a state at `re`, our run with the
    smallest dp error among those with at most 1.1x its DOF. Returns table rows [tet s, tet DOF,
    our p/n, our DOF, then per key: tet error, our error, then the seconds ratio tet / ours]."""
    def state(r):
        return next((s for s in r.get("states", []) if s["re"] == re), None)
    ours = [r for r in rows if r["mesh"] == "tubemesh" and state(r) is not None and "dp_error" in state(r)]
    out = []
    for t in rows:
        st = state(t) if t["mesh"] != "tubemesh" else None
        if st is None or "dp_error" not in st:
            continue
        cand = [r for r in ours if r["dofs"] <= 1.1 * t["dofs"]]
        if not cand:
            continue
        best = min(cand, key=lambda r: state(r)["dp_error"])
        row = [t["elements_per_block"], t["dofs"], f"p{best['order']} n{best['elements_per_block']} {velocity_label(best)}", best["dofs"]]
        for k in keys:
            row += [st[k], state(best)[k]]
        out.append(row + [fmt(t["seconds"] / best["seconds"], ".2f")])
    return out


def report_matched(rows, out=None):
    out = out or sys.stdout
    for re in sorted({st["re"] for r in rows for st in r.get("states", [])}):
        m = matched_dof(rows, re)
        if m:
            print(f"\nmatched DOF, Re = {re:g}: Gmsh P2-P1 tets vs our most accurate run with <= 1.1x their DOF "
                  f"(errors against our reference; seconds = meshing + MSH + MFEM assembly + solves + "
                  f"quantities)", file=out)
            print_table(["tets", "tet DOF", "ours", "our DOF", "tet dp err", "our dp err", "tet split err",
                         "our split err", "tet WSS err", "our WSS err", "seconds tet / ours"], m, out)


def plot_wss_png(mesh, solver, x, path, subdivisions=6):
    """PNG of |WSS| on our wall by VTK offscreen rendering, and the coloured wall (vtkPolyData).

    |WSS| is evaluated on a (s + 1)^2 grid of every wall face (s = subdivisions), each grid cell
    split into two triangles coloured by the mean of its corners. Returns (path, polydata).
    """
    from tubemesh.vtkio.arrays import to_vtk_array
    from tubemesh.vtkio.render import render_png
    from tubemesh.vtkio.surface_io import triangles_to_polydata
    faces = hex_wall_faces(solver, mesh)
    Xe, Ue, _ = solver.evectors(x)
    m = int(subdivisions)
    smp = wall_samples_hex(Xe, Ue, solver.geometry_order, solver.order_u, faces, solver.mu, 2,
                           t=np.linspace(0.0, 1.0, m + 1))
    order = np.argsort(smp["face"], kind="stable")          # face by face, each a (m+1)^2 grid
    P, mag = smp["points"][order], np.linalg.norm(smp["wss"], axis=1)[order]
    g = np.arange((m + 1) ** 2).reshape(m + 1, m + 1)
    q00, q10, q11, q01 = g[:-1, :-1].ravel(), g[:-1, 1:].ravel(), g[1:, 1:].ravel(), g[1:, :-1].ravel()
    local = np.r_[np.c_[q00, q10, q11], np.c_[q00, q11, q01]]
    tris = (local[None] + (np.arange(len(faces)) * (m + 1) ** 2)[:, None, None]).reshape(-1, 3)
    poly = triangles_to_polydata(P, tris)
    poly.GetCellData().AddArray(to_vtk_array(mag[tris].mean(1), "WSS"))
    poly.GetPointData().AddArray(to_vtk_array(mag, "WSS"))
    lo, hi = np.percentile(mag, [1, 99])
    render_png(path, [{"data": poly, "array": "WSS", "range": (float(lo), float(hi)), "subdivision": 0}],
               size=(700, 900))
    return path, poly


def write_outputs(mesh, solver, x, out_dir, stem):
    """VTU with point data Velocity, Pressure on our Lagrange cells; PNG + wall VTP of |WSS|."""
    from tubemesh.vtkio.skeleton_io import write_polydata
    vel, pres = point_values_hex(solver, x, mesh)
    vtu = write_solution_vtu(mesh, vel, pres, Path(out_dir) / f"{stem}.vtu")
    png, wall = plot_wss_png(mesh, solver, x, Path(out_dir) / f"{stem}_wss.png")
    write_polydata(wall, str(Path(out_dir) / f"{stem}_wall_wss.vtp"))
    return vtu, png


# ------------------------------------------------------------------ driver
def poiseuille_study(args, work):
    """Poiseuille table over orders x elements; returns the rows (without solver objects)."""
    rows = []
    for p in args.orders:
        for n in args.elements:
            r = poiseuille_case(p, n, work, re_steps=args.re)
            rows.append({k: v for k, v in r.items() if k not in ("mesh", "solver", "x")})
            print(f"  poiseuille p={p} n={n}: DOF {r.get('dofs')} velocity L2 {fmt(r.get('velocity_l2'))} "
                  f"WSS mean err {fmt(r.get('wss_mean_error'))} ({fmt(r.get('seconds', float('nan')), '.1f')} s)",
                  flush=True)
    print(f"\n## Poiseuille, R = {CYL_R}, L = {CYL_L}, Q(p+1)-Qp, Re = {', '.join(f'{v:g}' for v in [0] + list(args.re))}")
    print_table(["p", "n", "elements", "DOF", "velocity L2 rel", "WSS mean rel", "WSS L2 rel", "WSS max rel",
                 "dp rel", "Q rel", "Newton it", "seconds"],
                [[r["order"], r["elements_per_block"], r.get("elements", "-"), r.get("dofs", "-"),
                  r.get("velocity_l2", float("nan")), r.get("wss_mean_error", float("nan")),
                  r.get("wss_error", float("nan")), r.get("wss_max_error", float("nan")),
                  r.get("dp_error", float("nan")), r.get("flow_error", float("nan")),
                  "/".join(str(s["iterations"]) for s in r.get("newton", [])[1:]) or "-",
                  fmt(r.get("seconds", float("nan")), ".1f")] for r in rows])
    rr = []
    for p in args.orders:
        sel = [r for r in rows if r["order"] == p and "velocity_l2" in r]
        n = [r["elements_per_block"] for r in sel]
        rr.append([p, fmt(-fit_rate(n, [r["velocity_l2"] for r in sel]), ".2f"),
                   fmt(-fit_rate(n, [r["wss_error"] for r in sel]), ".2f"),
                   fmt(-fit_rate(n, [r["wss_mean_error"] for r in sel]), ".2f"), p + 1])
    print("\nrates in h ~ 1/n (last 3 refinements):")
    print_table(["p", "velocity L2", "WSS L2", "WSS mean", "velocity theory (order-p wall)"], rr)
    return rows


def aorta_study(args, work, out_dir):
    """Aorta table: our runs (orders x elements within --max-dofs, NS only up to --ns-max-dofs),
    the Gmsh P2-P1 peer at --peer-sizes, errors against the finest (largest-DOF) run of ours."""
    mesher = Mesher("aorta1")
    if not mesher.available:
        warn("aorta1: SynthAorta case 1 not found (../shared/cases/synthaorta); skipped")
        return None
    geo = mesher.mesh(max(args.orders), 1)
    if not geo.ok:
        warn(f"aorta1: reference geometry p={max(args.orders)} n=1 is {geo.status}; skipped")
        return None
    inlet = cap_frames(geo.mesh)[1]                  # one inflow for every mesh of the domain
    rows, keep = [], None
    from poisson_convergence import estimate_dofs
    runs = [(p, n, p + d) for p in ([] if args.peer_only else args.orders) for n in args.elements
            for d in args.velocity_offsets if p + d >= 2]       # Taylor-Hood needs pressure order >= 1
    for p, n, k in runs:
        est = 3 * estimate_dofs(mesher, k, n) + estimate_dofs(mesher, k - 1, n)
        if est > args.max_dofs:
            rows.append({"mesh": "tubemesh", "order": p, "velocity_order": k, "elements_per_block": n,
                         "dofs": est, "status": f"skipped (~{est} DOF > --max-dofs)"})
            continue
        re = args.re if est <= args.ns_max_dofs else []
        row, extra = aorta_hex(mesher, p, n, inlet, re, work, velocity_order=k)
        rows.append(row)
        st = row.get("states", [{}])[-1]
        print(f"  aorta p={p} n={n} Q{k}: {row['status']} DOF {row.get('dofs')} dp {fmt(st.get('dp'), '.5g')} "
              f"split {split_text(st) if st else '-'} WSS {fmt(st.get('wss_mean'), '.5g')} "
              f"({fmt(row.get('seconds', float('nan')), '.1f')} s)", flush=True)
        if extra is not None and (p, n, k) == (args.plot_order, args.plot_elements, args.plot_order + 1):
            keep = extra
    for s in args.peer_sizes:
        row = aorta_tet(geo.mesh, s, inlet, args.re, work, args.ns_max_dofs)
        rows.append(row)
        st = row.get("states", [{}])[-1]
        print(f"  aorta gmsh P2 tets s={s}: {row['status']} {row.get('elements')} tets DOF {row.get('dofs')} "
              f"dp {fmt(st.get('dp'), '.5g')} WSS {fmt(st.get('wss_mean'), '.5g')} "
              f"({fmt(row.get('seconds', float('nan')), '.1f')} s)", flush=True)
    if args.peer_only:
        return rows
    assign_references(rows)
    report_aorta(rows)
    report_matched(rows)
    if keep is not None:
        vtu, png = write_outputs(*keep, out_dir, f"aorta_p{args.plot_order}_n{args.plot_elements}")
        print(f"\nsolution VTU: {vtu}\nWSS picture: {png}")
    return rows


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--study", nargs="+", default=["poiseuille", "aorta"], choices=["poiseuille", "aorta"])
    ap.add_argument("--orders", nargs="+", type=int, default=None, help="geometry orders p (velocity p + --velocity-offsets)")
    ap.add_argument("--elements", nargs="+", type=int, default=None, help="elements per block n")
    ap.add_argument("--velocity-offsets", nargs="+", type=int, default=[1], choices=[0, 1],
                    help="aorta: velocity order p + offset (1: Q(p+1)-Qp on the order-p mesh; 0: the "
                         "isoparametric Qp-Q(p-1), fewer DOF for the same wall)")
    ap.add_argument("--re", nargs="*", type=float, default=[100.0, 200.0, 300.0],
                    help="Navier-Stokes continuation steps in Re = rho U D / mu (after Stokes)")
    ap.add_argument("--max-dofs", type=int, default=150_000, help="skip aorta runs with more DOF")
    ap.add_argument("--ns-max-dofs", type=int, default=60_000, help="aorta runs above this DOF: Stokes only")
    ap.add_argument("--peer-sizes", nargs="*", type=int, default=[2, 3, 4],
                    help="Gmsh P2 tets: s x s x 2 boundary triangles per face of our p = max(orders), n = 1 mesh")
    ap.add_argument("--peer-only", action="store_true", help="aorta: only the Gmsh tets (merge with --report)")
    ap.add_argument("--plot-order", type=int, default=3)
    ap.add_argument("--plot-elements", type=int, default=1)
    ap.add_argument("--out", default=None, help="directory for VTU, PNG, results.json (default: a temp dir)")
    ap.add_argument("--stokes-solver", choices=["schur", "direct"], default=FlowSolver.stokes_solver,
                    help="Stokes: CG on the pressure Schur complement (exact velocity block) or one direct LU")
    ap.add_argument("--quick", action="store_true", help="Poiseuille at p = 3, n = 1 only (Stokes and NS)")
    ap.add_argument("--report", nargs="+", default=None,
                    help="print the aorta tables of results.json files (rows merged) and stop")
    args = ap.parse_args(argv)
    if args.report:
        rows = [r for path in args.report for r in json.load(open(path))["aorta"]]
        for st in (s for r in rows for s in r.get("states", [])):     # recomputed below
            for k in ("dp_error", "split_error", "wss_error", "reference"):
                st.pop(k, None)
        assign_references(rows)
        report_aorta(rows)
        report_matched(rows)
        return 0
    if not have("mfem.ser"):
        print("mfem is not importable: pip install -e .[flow]", file=sys.stderr)
        return 2
    out_dir = Path(args.out or tempfile.mkdtemp(prefix="flow_"))
    out_dir.mkdir(parents=True, exist_ok=True)
    FlowSolver.stokes_solver = args.stokes_solver
    print(f"linear solver: {solver_name()}, Stokes by {args.stokes_solver}", flush=True)
    t0 = time.perf_counter()
    results = {}
    with tempfile.TemporaryDirectory() as work:
        if args.quick:
            r = poiseuille_case(3, 1, work, re_steps=args.re[-1:])
            st = r["newton"]
            print(f"Stokes + Navier-Stokes (Re {args.re[-1:] or [0]}; Newton {'/'.join(str(s['iterations']) for s in st[1:])}"
                  f" iterations) on {r['elements']} elements, {r['dofs']} DOF, {r['seconds']:.1f} s")
            print(f"velocity L2 relative error {r['velocity_l2']:.3e}; pressure drop {r['dp_error']:.2e}; "
                  f"WSS over the wall: L2 {r['wss_error']:.3e}, max {r['wss_max_error']:.3e} (pointwise, "
                  f"the order-3 wall's own waviness)")
            print(f"poiseuille p=3 n=1 wss relative error: {r['wss_mean_error']:.3e}")
            return 0 if r["wss_mean_error"] < 5e-3 else 1
        if "poiseuille" in args.study:
            a = argparse.Namespace(**vars(args))
            a.orders, a.elements = args.orders or [1, 2, 3], args.elements or [1, 2, 3]
            results["poiseuille"] = poiseuille_study(a, work)
        if "aorta" in args.study:
            a = argparse.Namespace(**vars(args))
            a.orders, a.elements = args.orders or [1, 2, 3, 4], args.elements or [1, 2]
            results["aorta"] = aorta_study(a, work, out_dir)
    with open(out_dir / "results.json", "w") as f:
        json.dump(results, f, indent=1, default=lambda o: o.item() if hasattr(o, "item") else str(o))
    print(f"\nresults: {out_dir / 'results.json'}\ntotal {time.perf_counter() - t0:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
