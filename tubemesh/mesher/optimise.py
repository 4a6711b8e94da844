"""High-order node optimisation: untangle and improve curved elements with the wall kept on the surface.

Method (after Toulorge et al. JCP 2013 / Gmsh's HighOrderMeshOptimizer for the patches and the
fixed patch boundary, NekMesh's regularised determinant for inverted starts, TMOP's shape
metric 303 for the distortion measure):

- Patches: the elements to fix (not certified valid, or below a scaled-Jacobian target) and
  `layers` rings of node neighbours. Nodes shared with elements outside the patch are fixed, so
  every element outside keeps its exact geometry.
- Unknowns: every other node of the patch moves in its own frame: interior nodes freely, wall
  nodes in the tangent plane of the surface, cap nodes in their cap plane, rim nodes (wall and
  cap) along the tangent of the rim curve. Every evaluation projects the moved wall nodes onto
  the surface (rim nodes within their cap plane), so the objective sees them where they will be;
  after each solve the frames are rebuilt at the new positions (a box bounds each move).
- The element is written in its interpolation nodes (`nodes_1d`: the Gauss-Lobatto points the
  mesher puts on the surface for p >= 3), so "the wall is on the surface" is a constraint on
  unknowns, not on a derived quantity; the same polynomial, re-expressed at the equispaced
  nodes at the end.
- Objective: sum over the patch's elements and sample points of mu^2, mu = |T|_F^2 /
  (3 sigma^(2/3)) - 1 (TMOP 303), T = A W^-1 with A = dx/dxi and W = diag of the straight
  (trilinear) element's column lengths at that point: 0 exactly where the curved element is
  orthogonal with the straight element's aspect ratio (scaled Jacobian 1), so graded wall layers
  are not pushed toward cubes. sigma = (tau + sqrt(tau^2 + 4 delta^2)) / 2 with tau = det T keeps
  the energy finite for inverted starts (untangling phase, delta from the worst tau) and becomes
  a barrier (delta tiny) once every sample is positive. Plus SIZE_WEIGHT x (rho + 1/rho)/2 - 1,
  rho = sigma / the straight element's tau (the Jacobian ratio Gmsh's optimiser bounds): the
  shape term alone is scale-invariant and let sliding wall nodes crush a wall face to a sliver.
  Samples: p + 1 Gauss-Lobatto points per axis in a first round; more, with the equispaced nodes,
  in later ones.
- In the elements an earlier round left not certified valid (a fold that hid between the
  samples): a penalty on the Bernstein coefficients of det J themselves (the certificate's
  bound; _CoefficientBarrier), so the optimiser sees what the acceptance test sees.
- Analytic gradient, vectorised over elements and samples (one matrix product per sample set);
  a projected L-BFGS in the box of allowed moves, unknowns Jacobi-scaled. Acceptance is the
  caller's: the Bernstein certificate (tubemesh.validity).
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import scipy.sparse as sp

from .. import bernstein
from ..hexref import CORNERS, EDGES
from ..lagrange import (
    equispaced_nodes,
    gauss_lobatto_nodes,
    hex_basis,
    hex_ijk,
    lagrange_basis,
)
from ..surface import project_in_plane
from .lbfgs import minimise_in_box

#: node kinds of NodeConstraints.kind
FIXED, FREE, WALL, CAP, RIM = 0, 1, 2, 3, 4
#: minimise_in_box iterations per solve, solves (frames rebuilt at the new positions) per call
MAX_ITER = 100
SOLVES = 2
#: largest move of a node per solve, in units of its local element size / p
MOVE_BOX = 3.0
#: relative energy decrease per iteration (over STALL iterations) below which a solve stops
FTOL = 1e-5
#: default sample points per axis of the objective: p + this Gauss-Lobatto points (corners included)
SAMPLES_BEYOND_ORDER = 1
#: samples per call of shape_energy: its ~100 temporaries then stay in cache (3x faster than
#: one call over a whole patch of 40k samples)
SAMPLE_CHUNK = 8192
#: delta of the regularised determinant once every sample is positive (barrier phase)
BARRIER_DELTA = 1e-6
#: weight of the size term (Jacobian ratio to the straight element) beside the shape term:
#: the shape metric alone is scale-invariant, so the wall nodes' sliding could shrink an
#: element's wall face to a sliver at no cost (SynthAorta 2, n = 2, p = 3: an edge 4.6 -> 0.3)
SIZE_WEIGHT = 0.1
#: weight of the scaled-Jacobian barrier (sj_barrier_energy) beside the shape term (whose sum
#: is normalised to a mean per sample, the barrier's is not: it dominates near its floor); its
#: floor as a share of the patch's worst sampled scaled Jacobian at the start of a solve (0.95
#: gave a lower minimum on SynthAorta at n = 1, p = 2 and n = 2, p = 3: benchmarks/README.md);
#: its samples, p + BARRIER_SAMPLES_BEYOND_ORDER Gauss-Lobatto points per axis and the
#: equispaced nodes (on the shape term's p + 1 the barrier folded elements between them), or the
#: certificate's (3p)^3 grid (sj_dense)
SJ_BARRIER_WEIGHT = 1.0
SJ_FLOOR_SHARE = 0.8
BARRIER_SAMPLES_BEYOND_ORDER = 2
#: Bernstein coefficients of det J (relative to the straight element's mean det J) below
#: COEFF_TARGET are penalised with BARRIER_WEIGHT in the elements an earlier round left not
#: certified valid: the certificate's own bound, so the fold cannot hide between samples (with
#: samples alone SynthAorta 2, 7, 9, 12, 15 at n = 2, p = 3 ended with positive samples and a
#: fold between them; with the barrier they certify; 0.02 and 0.1 gave alike minima)
COEFF_TARGET = 0.1
BARRIER_WEIGHT = 10.0
#: smallest straight-element tau a size target may ask for
TAU_TARGET_FLOOR = 0.05


@dataclass
class NodeConstraints:
    """How each node may move.

    kind: (N,) int8, FIXED / FREE / WALL (on the surface) / CAP (in its cap plane) / RIM (on the
        surface and in its cap plane).
    normal: (N, 3) float, unit cap-plane normal of CAP and RIM nodes (zero rows elsewhere).
    """

    kind: np.ndarray
    normal: np.ndarray

    def validate(self) -> NodeConstraints:
        k = np.asarray(self.kind)
        if k.ndim != 1 or self.normal.shape != (len(k), 3):
            raise ValueError(f"constraints: kind {k.shape} and normal {self.normal.shape} do not match")
        bad = np.flatnonzero((k < FIXED) | (k > RIM))
        if bad.size:
            raise ValueError(f"constraints: node {bad[0]} has unknown kind {k[bad[0]]}")
        plane = np.isin(k, (CAP, RIM))
        ln = np.linalg.norm(self.normal[plane], axis=1)
        if plane.any() and np.abs(ln - 1.0).max() > 1e-6:
            raise ValueError(f"constraints: cap node {np.flatnonzero(plane)[np.argmax(np.abs(ln - 1))]} "
                             f"has no unit plane normal")
        return self


@dataclass
class OptimisationReport:
    """What an optimisation did: elements in the patches, nodes moved, largest move (length),
    minimise_in_box iterations, and the worst sampled tau = det T (module docstring) before/after."""

    patch_elements: int = 0
    moved_nodes: int = 0
    max_move: float = 0.0
    iterations: int = 0
    worst_before: float = np.nan
    worst_after: float = np.nan


def sample_axis(p: int, samples: int) -> np.ndarray:
    """1-D sample points of the objective: `samples` Gauss-Lobatto points, with samples > p + 1
    also the p + 1 equispaced nodes (where tubemesh.quality measures the scaled Jacobian),
    sorted, unique. (p + 1 points alone: the cheapest set, a first round's.)"""
    t = gauss_lobatto_nodes(samples - 1)
    if samples > p + 1:
        t = np.concatenate([t, equispaced_nodes(p)])
    t = np.sort(t)
    return t[np.concatenate([[True], np.diff(t) > 1e-12])]


@lru_cache(maxsize=32)
def _tables(p: int, lobatto: bool, samples: int) -> tuple:
    """Derivative tables of the order-p hex written in its interpolation nodes: D (3, Q, n)
    (dN_n/dxi_a at the Q sample points of sample_axis, n = (p+1)^3 in tubemesh order) and C
    (3, Q, 8), the same for the trilinear corner element (corners in corner_index order).
    samples = 0: the certificate's (3p)^3 grid (bernstein.sample_nodes(3p - 1), axes k, j, i)."""
    t = bernstein.sample_nodes(3 * p - 1) if samples == 0 else sample_axis(p, samples)
    k, j, i = np.meshgrid(t, t, t, indexing="ij")
    xi = np.c_[i.ravel(), j.ravel(), k.ravel()]
    D = hex_basis(p, xi, derivative=True, nodes=gauss_lobatto_nodes(p) if lobatto else None)[1]
    C = hex_basis(1, xi, derivative=True)[1]
    for a in (D, C):
        a.setflags(write=False)
    return D, C


@lru_cache(maxsize=16)
def _node_maps(p: int) -> tuple:
    """(n, n) matrices between an order-p hex's values at the Gauss-Lobatto nodes and at the
    equispaced nodes (to_nodes: Gauss-Lobatto -> equispaced; from_nodes: its inverse)."""
    ijk = hex_ijk(p)
    m = lagrange_basis(gauss_lobatto_nodes(p), equispaced_nodes(p))     # (p+1, p+1)
    to_nodes = m[ijk[:, None, 0], ijk[None, :, 0]] * m[ijk[:, None, 1], ijk[None, :, 1]] \
        * m[ijk[:, None, 2], ijk[None, :, 2]]
    out = (to_nodes, np.linalg.inv(to_nodes))
    for a in out:
        a.setflags(write=False)
    return out


def corner_index(p: int) -> np.ndarray:
    """(8,) positions of the corner nodes in the tubemesh order, in the order of the trilinear
    element's nodes (hex_ijk(1): i fastest)."""
    c = hex_ijk(1) * p
    return c[:, 0] + (p + 1) * (c[:, 1] + (p + 1) * c[:, 2])


def cofactors(A: np.ndarray) -> tuple:
    """Cofactor columns of Jacobians and their determinants.

    A: (3, 3, m), A[x, a] = column a's component x. Returns (k0, k1, k2), each a tuple of three
    (m,) components x of d det / d column a (k0 = col1 x col2, k1 = col2 x col0, k2 = col0 x
    col1), and det (m,)."""
    (a0, b0, c0), (a1, b1, c1), (a2, b2, c2) = A                   # columns a, b, c
    k0 = (b1 * c2 - b2 * c1, b2 * c0 - b0 * c2, b0 * c1 - b1 * c0)
    k1 = (c1 * a2 - c2 * a1, c2 * a0 - c0 * a2, c0 * a1 - c1 * a0)
    k2 = (a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0)
    return (k0, k1, k2), a0 * k0[0] + a1 * k0[1] + a2 * k0[2]


def shape_energy(A: np.ndarray, inv_lengths: np.ndarray, delta: float, inv_tau_target=None) -> tuple:
    """Shape distortion of Jacobians against diagonal targets, and its derivative.

    A: (3, 3, m) dx/dxi, A[x, a] = dx_x/dxi_a; inv_lengths: (3, m) inverse target column
    lengths; delta: regularisation of the determinant; inv_tau_target: None or (m,) 1 / the
    target tau (the straight element's).
    Returns mu (m,) = |T|^2 / (3 sigma^(2/3)) - 1, dmu/dA (3, 3, m), tau = det T (m,); with
    inv_tau_target also the size distortion s (m,) = (rho + 1/rho) / 2 - 1, rho = sigma /
    tau_target (the Jacobian ratio to the straight element's, as Gmsh's optimiser bounds it),
    and ds/dA (3, 3, m).
    """
    T = A * inv_lengths[None]
    (k0, k1, k2), tau = cofactors(T)
    root = np.sqrt(tau * tau + 4.0 * delta * delta)
    # sigma = (tau + root) / 2 without the cancellation for tau << -delta (= 2 delta^2 / (root - tau) for tau < 0)
    sigma = np.where(tau >= 0, 0.5 * (tau + root), 2.0 * delta * delta / (root + np.abs(tau)))
    I1 = (T * T).reshape(9, -1).sum(0)
    s23 = np.cbrt(sigma)
    s23 = 1.0 / (s23 * s23)
    mu = I1 * s23 * (1.0 / 3.0) - 1.0
    c_t = (2.0 / 3.0) * s23
    c_k = (1.0 / 9.0) * I1 * s23 / sigma * (1.0 + tau / root)
    # dT[x, a] = (c_t T[x, a] - c_k k_a[x]) / L_a, each product written in place (out=: the
    # same operations, one copy fewer each)
    dT = np.empty_like(T)
    ks = (k0, k1, k2)
    for x in range(3):
        for a in range(3):
            t = c_t * T[x, a]
            t -= c_k * ks[a][x]
            np.multiply(t, inv_lengths[a], out=dT[x, a])
    if inv_tau_target is None:
        return mu, dT, tau
    rho = sigma * inv_tau_target
    size = 0.5 * (rho + 1.0 / rho) - 1.0
    ds_dtau = 0.5 * (1.0 - 1.0 / (rho * rho)) * inv_tau_target * 0.5 * (1.0 + tau / root)
    dS = np.empty_like(T)
    for x in range(3):
        for a in range(3):
            np.multiply(ds_dtau * ks[a][x], inv_lengths[a], out=dS[x, a])
    return mu, dT, tau, size, dS


def scaled_jacobians(A: np.ndarray) -> np.ndarray:
    """(m,) scaled Jacobian det A / (|a0| |a1| |a2|) of Jacobians A (3, 3, m), A[x, a]."""
    _, det = cofactors(A)
    return det / np.sqrt((A * A).sum(0)).prod(0)


def sj_barrier_energy(A: np.ndarray, floor: float, target: float) -> tuple:
    """Log barrier on the scaled Jacobian of the samples below a target, and its derivative.

    A: (3, 3, m) dx/dxi; floor < target: scaled Jacobians. Every sample with sj < target costs
    log((sj - floor) / (target - floor))^2 (Gmsh's barrier on the Jacobian ratio, here on the
    quality measure itself): infinite at the floor, so the worst sample cannot fall below it, and
    steepest for the worst samples, so a patch's sum cannot buy its neighbours' shape with its
    worst element. Returns (f, df/dA (3, 3, m), the worst sample's scaled Jacobian); f = inf where a
    sample is at or below the floor.
    """
    (k0, k1, k2), det = cofactors(A)
    n2 = (A * A).sum(0)                                              # (3, m) column lengths^2
    sj = det / np.sqrt(n2).prod(0)
    worst = float(sj.min())
    low = sj < target
    dA = np.zeros_like(A)
    if not low.any():
        return 0.0, dA, worst
    if worst <= floor:
        return np.inf, dA, worst
    g = np.zeros_like(sj)
    g[low] = np.log((sj[low] - floor) / (target - floor))
    dsj = np.zeros_like(sj)
    dsj[low] = 2.0 * g[low] / (sj[low] - floor) * sj[low]
    inv_det = np.where(low, 1.0 / np.where(low, det, 1.0), 0.0)
    for a, k in enumerate((k0, k1, k2)):
        for x in range(3):
            dA[x, a] = dsj * (k[x] * inv_det - A[x, a] / n2[a])
    return float((g * g).sum()), dA, worst


def patch_of(cells: np.ndarray, n_points: int, seeds: np.ndarray, layers: int) -> np.ndarray:
    """(nc,) bool: the seed elements and `layers` rings of elements sharing a node with them."""
    nc, nn = cells.shape
    inc = sp.csr_matrix((np.ones(cells.size, bool), (np.repeat(np.arange(nc), nn), cells.ravel())),
                        shape=(nc, n_points))
    on = np.zeros(nc, bool)
    on[seeds] = True
    for _ in range(layers):
        nodes = inc.T @ on
        on = (inc @ nodes) > 0
    return on


class _Samples:
    """Sample points of the objective in a set of the patch's elements, all with one table:
    one matrix product per evaluation for all of them."""

    def __init__(self, cells, D, C, corner, Y, slot, weight):
        """cells (k, n) local ids; D (3, Q, n), C (3, Q, 8) from _tables; Y local positions;
        slot (n_local,) index of each moving node (-1: fixed); weight per sample."""
        k, n = cells.shape
        Q = D.shape[1]
        self.Q, self.weight = Q, weight
        self.cellsT = np.ascontiguousarray(cells.T)                     # (n, k)
        self.Dm = np.ascontiguousarray(D.reshape(3 * Q, n))             # rows (a, q)
        self.DmT = np.ascontiguousarray(self.Dm.T)
        # straight element's column lengths at the samples: the target W
        Lc = np.einsum("ecx,aqc->xaqe", Y[cells[:, corner]], C)
        self.inv_lengths = 1.0 / np.maximum(np.linalg.norm(Lc, axis=0), 1e-300).reshape(3, Q * k)
        # the straight element's tau at the samples: the size target (floored: a straight
        # element folded at a sample must not ask the curved one to fold too)
        self.det_straight = np.linalg.det(Lc.transpose(2, 3, 0, 1)).reshape(Q * k)   # (q, element) order
        self.inv_tau_target = 1.0 / np.maximum(self.det_straight * self.inv_lengths.prod(0), TAU_TARGET_FLOOR)
        s = slot[self.cellsT].ravel()                                   # (node, element) order
        keep = s >= 0
        self.scatter = sp.csr_matrix((np.ones(int(keep.sum())), (s[keep], np.flatnonzero(keep))),
                                     shape=(int(slot.max()) + 1, n * k))

    def sensitivity(self):
        """(m,) sum over the samples of |dT/dx|^2 per moving node (for the Jacobi scaling)."""
        n, k = self.cellsT.shape
        D2 = self.Dm * self.Dm
        il2 = (self.inv_lengths ** 2).reshape(3 * self.Q, k)
        return self.scatter @ (D2.T @ il2).reshape(n * k)

    def jacobians(self, Y):
        """(3, 3, Q k) dx/dxi at every sample, A[x, a], samples in (q, element) order."""
        n, k = self.cellsT.shape
        A = self.Dm @ Y[self.cellsT].reshape(n, 3 * k)        # (3Q, 3k): [(a, q), (e, x)]
        return A.reshape(3, self.Q, k, 3).transpose(3, 0, 1, 2).reshape(3, 3, self.Q * k)

    def energy(self, Y, delta):
        """Sum of weight mu^2, its gradient (m, 3) on the moving nodes, the worst tau."""
        A = self.jacobians(Y)
        m = A.shape[-1]
        w = self.weight
        mu, tau, size = np.empty(m), np.empty(m), np.empty(m)
        dA = None if m <= SAMPLE_CHUNK else np.empty_like(A)
        for s in range(0, m, SAMPLE_CHUNK):
            c = slice(s, s + SAMPLE_CHUNK)
            mu[c], dT, tau[c], size[c], dS = shape_energy(A[..., c], self.inv_lengths[:, c], delta,
                                                          self.inv_tau_target[c])
            # d f / dA = 2 w mu dmu/dA + w SIZE_WEIGHT ds/dA, chunk by chunk while it is in cache
            dT *= 2.0 * w * mu[c]
            dT += (w * SIZE_WEIGHT) * dS
            if dA is None:
                dA = dT
            else:
                dA[..., c] = dT
        f = w * float((mu * mu).sum() + SIZE_WEIGHT * size.sum())
        return f, self.to_nodes(dA), float(tau.min())

    def to_nodes(self, dA):
        """d f / d (moving node positions) (m, 3) from d f / dA (3, 3, Q k) at the samples."""
        n, k = self.cellsT.shape
        dA = dA.reshape(3, 3, self.Q, k).transpose(1, 2, 3, 0).reshape(3 * self.Q, k * 3)
        gX = self.DmT @ dA                                   # (n, 3k): [node, (e, x)]
        return self.scatter @ gX.reshape(n * k, 3)


class _CoefficientBarrier(_Samples):
    """A penalty on the Bernstein coefficients of det J of a set of elements: the certificate's
    own lower bound (tubemesh.validity), so a fold cannot hide between samples.

    det J is sampled on the certificate's (3p)^3 Chebyshev-Lobatto grid (D, C from _tables with
    samples=0), transformed per axis to its coefficients b, and each coefficient below
    COEFF_TARGET x the element's straight det J (its mean |det| over the grid) costs
    BARRIER_WEIGHT (COEFF_TARGET - b / det_straight)^2: C1, bounded for tangled starts."""

    def __init__(self, cells, D, C, corner, Y, slot, weight):
        super().__init__(cells, D, C, corner, Y, slot, weight)
        self.n = round(np.cbrt(self.Q))                      # 3p coefficients per axis
        self.M = bernstein.from_samples(self.n - 1)
        self.MT = np.ascontiguousarray(self.M.T)
        k = cells.shape[0]
        self.inv_scale = 1.0 / np.maximum(np.abs(self.det_straight.reshape(self.Q, k)).mean(0), 1e-300)   # (k,)

    def coefficients(self, Y):
        """(n, n, n, k) Bernstein coefficients of det J / straight det, and the cofactors of the
        Jacobians at the grid (3 columns of 3 (Q k,) components)."""
        k = self.cellsT.shape[1]
        cof, det = cofactors(self.jacobians(Y))
        return bernstein.per_axis(self.M, det.reshape(self.n, self.n, self.n, k)) * self.inv_scale, cof

    def energy(self, Y, delta):
        """Penalty, its gradient (m, 3), the smallest relative coefficient (delta unused: the
        coefficients are not regularised)."""
        b, cof = self.coefficients(Y)
        viol = np.maximum(COEFF_TARGET - b, 0.0)
        f = BARRIER_WEIGHT * float((viol * viol).sum())
        db = (-2.0 * BARRIER_WEIGHT) * viol * self.inv_scale
        dd = bernstein.per_axis(self.MT, db).reshape(-1)    # adjoint of the transform: d f / d det
        dA = np.array([[cof[a][x] for a in range(3)] for x in range(3)]) * dd    # [x, a]
        return f, self.to_nodes(dA), float(b.min())


class _ScaledJacobianBarrier(_Samples):
    """The barrier on the scaled Jacobian (sj_barrier_energy) at a set of elements' samples (D, C
    from _tables: BARRIER_SAMPLES_BEYOND_ORDER, or the certificate's grid). target fixed, floor
    set per solve from the worst sample."""

    def __init__(self, cells, D, C, corner, Y, slot, target):
        super().__init__(cells, D, C, corner, Y, slot, SJ_BARRIER_WEIGHT)
        self.target = float(target)
        self.set_floor(Y)

    def set_floor(self, Y):
        """Floor at SJ_FLOOR_SHARE x the worst sample's scaled Jacobian at Y (which is > 0)."""
        self.floor = SJ_FLOOR_SHARE * float(scaled_jacobians(self.jacobians(Y)).min())

    def energy(self, Y, delta):
        """Weighted barrier, its gradient (m, 3), the worst sample's scaled Jacobian."""
        f, dA, worst = sj_barrier_energy(self.jacobians(Y), self.floor, self.target)
        if not np.isfinite(f):
            return np.inf, np.zeros((self.scatter.shape[0], 3)), worst
        return self.weight * f, self.to_nodes(self.weight * dA), worst


class _Problem:
    """The unknowns of one optimisation: moving nodes, their frames and move boxes, on the
    patch's own node numbering (so no evaluation touches the rest of the mesh)."""

    def __init__(self, Y, cells, elems, kind, normal, tables, dense_tables, corner, h, dense=None):
        ids, local = np.unique(cells[elems], return_inverse=True)
        self.ids = ids                                      # global id of each local node
        self.cells = local.reshape(len(elems), -1)          # (ne, n) local ids
        ne = len(elems)
        # nodes of the patch that also belong to an element outside it are fixed
        outside = np.ones(len(cells), bool)
        outside[elems] = False
        touch = np.zeros(len(Y), bool)
        touch[cells[outside].ravel()] = True
        mv = (kind[ids] != FIXED) & ~touch[ids]
        self.move = np.flatnonzero(mv)                      # local ids of the moving nodes
        g = ids[self.move]
        self.kind, self.normal, self.h = kind[g], normal[g], h[g]
        self.Y = Y[ids].copy()
        slot = np.full(len(ids), -1, np.int64)
        slot[self.move] = np.arange(len(self.move))
        self.slot = slot
        D, C = tables
        weight = 1.0 / (ne * D.shape[1])
        self.sets = [_Samples(self.cells, D, C, corner, self.Y, slot, weight)]
        # dense samples in the elements that an earlier round left not certified valid
        if dense is not None and len(dense):
            pos = np.full(len(cells), -1, np.int64)
            pos[elems] = np.arange(ne)
            de = pos[np.asarray(dense)]
            de = np.unique(de[de >= 0])
            if de.size:
                self.sets.append(_CoefficientBarrier(self.cells[de], *dense_tables, corner, self.Y, slot, weight))
        # Jacobi scaling of the unknowns: a node's move in units of 1 / |dT/dx| (how strongly the
        # samples around it react), so nodes shared by many elements and interior nodes step alike
        self.scale = 1.0 / np.sqrt(np.maximum(self.sets[0].sensitivity(), 1e-300))

    def frames(self, surface):
        """(m, 3, 3) orthonormal move frames (rows e_0, e_1, e_2) and (m, 3) bounds per row."""
        m = len(self.move)
        E = np.tile(np.eye(3), (m, 1, 1))
        free = np.ones((m, 3))
        wall = np.isin(self.kind, (WALL, RIM))
        if wall.any():
            _, g = surface.value_and_gradient(self.Y[self.move[wall]])
            n = g / np.maximum(np.linalg.norm(g, axis=1, keepdims=True), 1e-300)
            E[wall] = _frame_with_normal(n)
            free[wall, 2] = 0.0                             # no move along the surface normal
        cap = self.kind == CAP
        if cap.any():
            E[cap] = _frame_with_normal(self.normal[cap])
            free[cap, 2] = 0.0
        rim = self.kind == RIM
        if rim.any():
            # the rim tangent: in the cap plane and in the tangent plane of the surface
            t = np.cross(self.normal[rim], E[rim, 2])
            t /= np.maximum(np.linalg.norm(t, axis=1, keepdims=True), 1e-300)
            E[rim, 0] = t
            E[rim, 1] = np.cross(E[rim, 2], t)
            free[rim, 1] = 0.0
        return E, free

    def positions(self, E, v, surface=None, tol=None):
        """Local node positions with the moving nodes at Y + scale v E (v (m, 3)); with a surface,
        the wall nodes then projected onto it (rim nodes within their cap plane), so the
        objective sees them where they will be (a move in the tangent plane alone leaves the
        surface by |v|^2 / 2R, enough to fold a thin wall layer)."""
        Y = self.Y.copy()
        Y[self.move] += self.scale[:, None] * np.einsum("ma,max->mx", v, E)
        if surface is not None:
            Y, _ = _restore(self, Y, surface, tol)
        return Y

    def energy(self, Y, delta, E):
        """Objective, its gradient in the frame variables (m, 3), and the worst tau (or relative
        Bernstein coefficient of det J, where the barrier holds elements: < 0 means folded)."""
        f, g, worst = 0.0, 0.0, np.inf
        for part in self.sets:
            fp, gp, wp = part.energy(Y, delta)
            f, g, worst = f + fp, g + gp, min(worst, wp)
        gv = self.scale[:, None] * np.einsum("max,mx->ma", E, g)
        return f, gv, worst


def _frame_with_normal(n: np.ndarray) -> np.ndarray:
    """(m, 3, 3) orthonormal rows (t1, t2, n) for unit normals n (m, 3)."""
    a = np.where(np.abs(n[:, :1]) < 0.9, np.array([[1.0, 0.0, 0.0]]), np.array([[0.0, 1.0, 0.0]]))
    t1 = np.cross(n, a)
    t1 /= np.linalg.norm(t1, axis=1, keepdims=True)
    return np.stack([t1, np.cross(n, t1), n], axis=1)


def _restore(problem, Y, surface, tol):
    """Project the moving wall nodes back onto the surface (rim nodes within their cap plane).
    Returns the positions and (m,) bool: nodes that reached it."""
    return put_on_surface(Y, problem.move, problem.kind, problem.normal, problem.h, surface, tol)


def put_on_surface(Y, ids, kind, normal, h, surface, tol):
    """Project the nodes ids (m,) of Y (N, 3) of kind WALL onto the surface and those of kind
    RIM onto it within their cap plane (normal (m, 3), steps up to h (m,)); other kinds stay.
    Y is changed in place; returns Y and (m,) bool: nodes that reached the surface."""
    ok = np.ones(len(ids), bool)
    wall = kind == WALL
    if wall.any():
        idx = ids[wall]
        pr = surface.project_to_surface(Y[idx], tol=tol, max_iter=40, strict=False)
        Y[idx] = pr.points
        ok[wall] = pr.converged
    rim = kind == RIM
    if rim.any():
        idx = ids[rim]
        x, good, _ = project_in_plane(surface, Y[idx], normal[rim], tol, max_step=h[rim])
        Y[idx] = x
        ok[rim] = good
    return Y, ok


def to_interpolation_nodes(points, cells, p, lobatto):
    """Node positions re-expressed at the interpolation nodes of each element (same polynomial):
    (N, 3), consistent across elements because the 1-D maps fix the end points."""
    if not lobatto or p < 3:
        return np.array(points, float)
    from_nodes = _node_maps(p)[1]
    Y = np.array(points, float)
    Y[cells] = np.einsum("mn,enx->emx", from_nodes, Y[cells])
    return Y


def from_interpolation_nodes(Y, cells, p, lobatto, nodes):
    """Inverse of to_interpolation_nodes, written only for the given node ids."""
    if not lobatto or p < 3:
        return Y[nodes]
    to_nodes = _node_maps(p)[0]
    X = np.empty_like(Y)
    X[cells] = np.einsum("mn,enx->emx", to_nodes, Y[cells])
    return X[nodes]


def node_sizes(points, cells, p) -> np.ndarray:
    """(N,) local length per node: the smallest mean edge length / p of the straight elements
    around it (0 for nodes of no given cell). The mean, not the shortest edge: blocks at a
    junction can have a nearly collapsed edge, which must not freeze their other nodes."""
    X = points[cells[:, corner_index(p)]]
    # the 12 block edges (VTK corner order) as pairs of trilinear (i fastest) corners
    tri = CORNERS @ np.array([1, 2, 4])
    edges = np.linalg.norm(X[:, tri[EDGES[:, 1]]] - X[:, tri[EDGES[:, 0]]], axis=2)
    size = edges.mean(1) / p
    h = np.full(len(points), np.inf)
    np.minimum.at(h, cells.ravel(), np.repeat(size, cells.shape[1]))
    return np.where(np.isfinite(h), h, 0.0)


def optimise_nodes(points, cells, order, constraints: NodeConstraints, surface, elements, tol,
                   lobatto=True, samples=None, max_iter=MAX_ITER, solves=SOLVES, dense=None, sj_target=None,
                   sj_dense=False):
    """Move the free nodes of the given patch elements to untangle them and improve their shape.

    points: (N, 3) equispaced node positions; cells: (nc, (p+1)^3) tubemesh order; order: p;
    constraints: NodeConstraints; surface: ImplicitSurface (value_and_gradient,
    project_to_surface, iso); elements: (ne,) int, the patch; tol: |f - iso| projection
    tolerance; lobatto: the wall interpolates the surface at Gauss-Lobatto points (p >= 3);
    samples: Gauss-Lobatto sample points per axis (default p + SAMPLES_BEYOND_ORDER; the
    equispaced nodes are sampled too); dense: None or (k,) elements whose Bernstein
    coefficients of det J are held up besides (_CoefficientBarrier; those an earlier round left
    not certified valid: a fold that hides between the samples of one round is seen by the next);
    sj_target: None or the target of a barrier on the scaled Jacobian at samples of the patch
    (_ScaledJacobianBarrier; its floor SJ_FLOOR_SHARE x the worst at the start of each solve),
    for patches that are already valid; sj_dense: its samples on the certificate's (3p)^3 grid
    instead of p + BARRIER_SAMPLES_BEYOND_ORDER points per axis.
    Returns (points (N, 3), OptimisationReport). Nodes outside the patch are untouched.
    """
    p = int(order)
    cells = np.asarray(cells)
    elements = np.asarray(elements, np.int64)
    rep = OptimisationReport(patch_elements=len(elements))
    if len(elements) == 0:
        return np.array(points, float), rep
    lob = bool(lobatto and p >= 3)
    D, C = _tables(p, lob, int(samples or p + SAMPLES_BEYOND_ORDER))
    Dd, Cd = _tables(p, lob, 0)
    Y = to_interpolation_nodes(np.asarray(points, float), cells[elements], p, lobatto)
    h = MOVE_BOX * node_sizes(Y, cells[elements], p)
    pr = _Problem(Y, cells, elements, constraints.kind, constraints.normal, (D, C), (Dd, Cd), corner_index(p), h,
                  dense)
    if len(pr.move) == 0:
        return np.array(points, float), rep
    Y0 = pr.Y.copy()
    barrier = None
    if sj_target is not None:
        tables = (Dd, Cd) if sj_dense else _tables(p, lob, p + BARRIER_SAMPLES_BEYOND_ORDER)
        barrier = _ScaledJacobianBarrier(pr.cells, *tables, corner_index(p), pr.Y, pr.slot, sj_target)
        if barrier.floor > 0:                                       # a barrier needs a valid start
            pr.sets.append(barrier)
        else:
            barrier = None
    for solve in range(solves):
        E, free = pr.frames(surface)
        _, _, worst = pr.energy(pr.Y, BARRIER_DELTA, E)
        if solve == 0:
            rep.worst_before = worst
        delta = BARRIER_DELTA if worst > 0 else float(np.sqrt(1e-8 + 0.04 * worst * worst))
        if barrier is not None:
            barrier.set_floor(pr.Y)
        m = len(pr.move)

        def fun(v, E=E, delta=delta, m=m):
            f, g, _ = pr.energy(pr.positions(E, v.reshape(m, 3), surface, tol), delta, E)
            return f, g.ravel()

        box = (free * (pr.h / pr.scale)[:, None]).ravel()
        res = minimise_in_box(fun, np.zeros(3 * m), -box, box, max_iter, FTOL)
        rep.iterations += int(res.nit)
        Yn, ok = _restore(pr, pr.positions(E, res.x.reshape(m, 3)), surface, tol)
        if not ok.all():
            # keep the nodes that could not be put back on the surface where they were
            bad = pr.move[~ok]
            Yn[bad] = pr.Y[bad]
        _, _, worst = pr.energy(Yn, BARRIER_DELTA, E)
        step = np.linalg.norm(Yn[pr.move] - pr.Y[pr.move], axis=1)
        pr.Y = Yn
        if worst > 0 and step.max() < 1e-3 * max(pr.h.min(), 1e-300):
            break
    rep.worst_after = worst
    moved = np.linalg.norm(pr.Y[pr.move] - Y0[pr.move], axis=1)
    rep.moved_nodes = int((moved > 0).sum())
    rep.max_move = float(moved.max())
    out = np.array(points, float)
    out[pr.ids[pr.move]] = from_interpolation_nodes(pr.Y, pr.cells, p, lobatto, pr.move)
    return out, rep


def boundary_constraints(n_points, boundary_faces, boundary_ids, points) -> NodeConstraints:
    """NodeConstraints of a mesh from its tagged boundary quads: nodes of wall quads (id 0) WALL,
    of cap quads (id > 0) CAP with the cap's plane normal (mean of its quads' corner normals),
    on both RIM; all others FREE."""
    bf = np.asarray(boundary_faces)
    bid = np.asarray(boundary_ids)
    kind = np.full(n_points, FREE, np.int8)
    normal = np.zeros((n_points, 3))
    wall = np.zeros(n_points, bool)
    wall[bf[bid == 0].ravel()] = True
    cap = bid > 0
    on_cap = np.zeros(n_points, bool)
    if cap.any():
        q = round(np.sqrt(bf.shape[1])) - 1
        c = bf[cap][:, [0, q, q * (q + 1) + q, q * (q + 1)]]
        X = points[c]
        nq = np.cross(X[:, 2] - X[:, 0], X[:, 3] - X[:, 1])
        tags = bid[cap]
        acc = np.zeros((tags.max() + 1, 3))
        np.add.at(acc, tags, nq)
        acc /= np.maximum(np.linalg.norm(acc, axis=1, keepdims=True), 1e-300)
        ids = bf[cap]
        on_cap[ids.ravel()] = True
        normal[ids.ravel()] = np.repeat(acc[tags], ids.shape[1], axis=0)
    kind[wall] = WALL
    kind[on_cap] = CAP
    kind[wall & on_cap] = RIM
    return NodeConstraints(kind=kind, normal=normal).validate()
