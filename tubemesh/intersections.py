"""Self-intersections of a curved hex mesh's boundary: walls that cross between nodes.

Every element can be valid (det J > 0) while two parts of the boundary cross each other, e.g.
the walls of the first blocks of two branches leaving a junction close together. This module
finds such crossings on the curved boundary (numpy + scipy only).

Method
------
1. Each boundary quad of order p (all boundary ids, caps included) is evaluated with its
   Lagrange basis on an (s+1) x (s+1) lattice of reference points (s = ``samples`` sub-intervals
   per quad edge) and split into 2 s^2 flat triangles.
2. Broad phase, per quad: the bounding sphere (centre = middle of the quad's sample AABB) of
   its sample points encloses all its triangles. Quad pairs whose spheres and AABBs overlap come
   from a cKDTree on the quad centres (``query_pairs`` within twice the largest radius);
   pairs that share a mesh node (neighbours touch legitimately) or are the same quad are
   dropped. Then, inside each remaining quad pair, the triangle pairs whose AABBs overlap.
3. Exact phase: a separating-axis test on the surviving triangle pairs, vectorised: the two
   normals, the 9 edge x edge cross products and the 6 in-plane edge normals (complete for
   coplanar triangles too). Triangles are closed sets: a touching pair counts as intersecting.

Accuracy: the flat triangles deviate from the curved quads by ``chord_error`` (reported, in
mesh length units); crossings or gaps shallower than that can be missed or invented. Pairs of
quads that share a node are never tested (a fold between neighbouring quads is not seen here).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np
from scipy.sparse import csr_matrix
from scipy.spatial import cKDTree

from .lagrange import equispaced_nodes, lagrange_basis, quad_ij

DEFAULT_SAMPLES = 4
_CHUNK = 1 << 18        # triangle pairs per vectorised exact-test block
_QCHUNK = 1 << 21       # triangle pairs per vectorised triangle-AABB block (~ 2 MB of bools)


# ----------------------------------------------------------------------------- sampling
@lru_cache(maxsize=32)
def _sampling(p: int, s: int):
    """Basis at the (s+1)^2 lattice points and at the 2 s^2 triangle centroids, and the
    triangles' lattice indices: (B (m, (p+1)^2), Bc (2 s^2, (p+1)^2), tri (2 s^2, 3) int)."""
    t = np.linspace(0.0, 1.0, s + 1)
    v, u = np.meshgrid(t, t, indexing="ij")
    u, v = u.ravel(), v.ravel()                              # u fastest, like quad_ij
    a, b = np.meshgrid(np.arange(s), np.arange(s), indexing="xy")
    v00 = (a + (s + 1) * b).ravel()
    v10, v01 = v00 + 1, v00 + s + 1
    v11 = v01 + 1
    tri = np.concatenate([np.c_[v00, v10, v11], np.c_[v00, v11, v01]])
    uc, vc = u[tri].mean(1), v[tri].mean(1)
    nodes, ij = equispaced_nodes(p), quad_ij(p)

    def basis(x, y):
        return lagrange_basis(nodes, x)[:, ij[:, 0]] * lagrange_basis(nodes, y)[:, ij[:, 1]]

    out = (basis(u, v), basis(uc, vc), tri)
    for arr in out:
        arr.setflags(write=False)
    return out


def _evaluate(points, faces, B):
    """points (N, 3), faces (nq, n), B (m, n) -> (nq, m, 3) surface points."""
    X = points[faces]                                        # (nq, n, 3)
    nq, n, _ = X.shape
    return (B @ X.transpose(1, 0, 2).reshape(n, 3 * nq)).reshape(-1, nq, 3).transpose(1, 0, 2)


def boundary_quads(cells, order) -> np.ndarray:
    """(nq, (p+1)^2) int: the faces of hex cells (tubemesh order) that belong to one cell only,
    in ij order (orientation not normalised). For meshes read without their boundary file."""
    cells = np.asarray(cells)
    p = int(order)
    r = np.arange(p + 1)
    j, i = np.meshgrid(r, r, indexing="ij")
    i, j = i.ravel(), j.ravel()
    faces = []
    for ax in range(3):                                     # 6 local faces, ij lattices
        a, b = [x for x in range(3) if x != ax]
        for side in (0, p):
            lat = np.zeros((len(i), 3), int)
            lat[:, ax], lat[:, a], lat[:, b] = side, i, j
            faces.append(lat[:, 0] + (p + 1) * (lat[:, 1] + (p + 1) * lat[:, 2]))
    local = np.stack(faces)                                 # (6, (p+1)^2)
    F = cells[:, local].reshape(-1, local.shape[1])         # (6 nc, (p+1)^2)
    corners = [0, p, (p + 1) * p, (p + 1) ** 2 - 1]
    key = np.sort(F[:, corners], axis=1)
    _, inv, counts = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    return F[counts[inv.reshape(-1)] == 1]


def _faces_and_ids(mesh):
    if getattr(mesh, "boundary_faces", None) is not None:
        faces = np.asarray(mesh.boundary_faces)
        ids = np.zeros(len(faces), np.int64) if mesh.boundary_ids is None else np.asarray(mesh.boundary_ids)
        return faces, ids
    faces = boundary_quads(mesh.cells, mesh.order)
    return faces, np.full(len(faces), -1, np.int64)        # -1: boundary of unknown kind


@dataclass(frozen=True, eq=False)
class BoundaryTriangles:
    """Flat triangles that sample the curved boundary.

    vertices: (nt, 3, 3) float, triangle corners (mesh length unit).
    quad: (nt,) int, boundary quad (row of mesh.boundary_faces) each triangle samples.
    per_quad: triangles per quad (2 s^2); triangle t belongs to quad t // per_quad.
    chord_error: max distance between a triangle's centroid and the curved quad at the same
        reference point (a measure of how far the flat triangles are from the curved boundary).
    """

    vertices: np.ndarray
    quad: np.ndarray
    per_quad: int
    chord_error: float


def boundary_triangles(mesh, samples: int = DEFAULT_SAMPLES) -> BoundaryTriangles:
    """Evaluate every boundary quad of ``mesh`` (a HexMesh) on an s x s sub-grid
    (s = ``samples`` >= 1 sub-intervals per quad edge) and split it into 2 s^2 triangles.

    Uses mesh.boundary_faces (all boundary ids) or, if absent, the faces that belong to one
    element only.
    """
    faces, _ = _faces_and_ids(mesh)
    return _triangles(np.asarray(mesh.points, float), faces, int(mesh.order), int(samples))[0]


def _triangles(points, faces, p, s):
    if s < 1:
        raise ValueError(f"samples must be >= 1, got {s}")
    B, Bc, tri = _sampling(p, s)
    S = _evaluate(points, faces, B)                          # (nq, m, 3)
    V = S[:, tri]                                            # (nq, nt, 3, 3)
    if len(faces):
        C = _evaluate(points, faces, Bc)                    # (nq, nt, 3) curved centroids
        chord = float(np.sqrt(((C - V.mean(2)) ** 2).sum(-1)).max())
    else:
        chord = 0.0
    nt = len(tri)
    bt = BoundaryTriangles(vertices=V.reshape(-1, 3, 3), quad=np.repeat(np.arange(len(faces)), nt),
                           per_quad=nt, chord_error=chord)
    return bt, S, V


# ----------------------------------------------------------------------------- exact test
def triangles_intersect(A, B) -> np.ndarray:
    """Separating-axis test of triangle pairs (closed triangles: touching counts).

    A, B: (M, 3, 3) float, triangle corners. Returns (M,) bool, True where A[k] and B[k] share
    at least one point. Axes tried: both normals, the 9 edge x edge cross products and the 6
    in-plane edge normals (these decide coplanar pairs). Degenerate (zero) axes never separate.
    """
    A = np.asarray(A, float).reshape(-1, 3, 3)
    B = np.asarray(B, float).reshape(-1, 3, 3)
    out = np.empty(len(A), bool)
    for s in range(0, len(A), _CHUNK // 4):
        out[s:s + _CHUNK // 4] = _sat(A[s:s + _CHUNK // 4], B[s:s + _CHUNK // 4])
    return out


def _sat(A, B):
    # shift to the pair's first vertex: smaller numbers, less cancellation
    o = A[:, :1]
    A, B = A - o, B - o
    eA = A[:, [1, 2, 0]] - A                                 # (M, 3, 3) edges
    eB = B[:, [1, 2, 0]] - B
    nA = np.cross(eA[:, 0], eA[:, 1])                        # (M, 3)
    nB = np.cross(eB[:, 0], eB[:, 1])
    axes = np.concatenate([
        nA[:, None], nB[:, None],
        np.cross(eA[:, :, None], eB[:, None, :]).reshape(-1, 9, 3),
        np.cross(nA[:, None], eA), np.cross(nB[:, None], eB)], axis=1)   # (M, 17, 3)
    pA = np.einsum("mkx,mvx->mkv", axes, A)                  # (M, 17, 3)
    pB = np.einsum("mkx,mvx->mkv", axes, B)
    sep = (pA.max(-1) < pB.min(-1)) | (pB.max(-1) < pA.min(-1))
    return ~sep.any(-1)


# ----------------------------------------------------------------------------- result
@dataclass(frozen=True, eq=False)
class SelfIntersections:
    """Boundary self-intersections of a mesh.

    quad_pairs: (k, 2) int, rows of mesh.boundary_faces whose curved surfaces cross, a < b.
    boundary_ids: (k, 2) int, their boundary ids (0 wall, 1 inlet, 1 + j outlet j; -1 unknown).
    block_ids: (k, 2) int, BlockId of the element owning each quad (-1 without BlockId).
    elements: (k, 2) int, the owning elements.
    points: (k, 3) float, an approximate location of each crossing (mean of the crossing
        triangles' corners).
    triangle_pairs: (t, 2) int, crossing triangles (indices into boundary_triangles().vertices).
    skeleton_points: (k, 2) int, block_point of the blocks (only with ``blocks``; else -1).
    samples, chord_error: the sampling (see boundary_triangles).
    boundary_names: names of the boundary ids.
    """

    quad_pairs: np.ndarray
    boundary_ids: np.ndarray
    block_ids: np.ndarray
    elements: np.ndarray
    points: np.ndarray
    triangle_pairs: np.ndarray
    skeleton_points: np.ndarray
    samples: int
    chord_error: float
    boundary_names: tuple = field(default=("wall", "inlet"))

    @property
    def count(self) -> int:
        """Number of crossing boundary quad pairs."""
        return len(self.quad_pairs)

    def __bool__(self) -> bool:
        return self.count > 0

    def _name(self, i) -> str:
        i = int(i)
        if 0 <= i < len(self.boundary_names):
            return self.boundary_names[i]
        return "boundary" if i < 0 else f"boundary {i}"

    def block_pairs(self) -> list:
        """[(block_a, block_b, n quad pairs, point (3,)), ...] one per crossing block pair,
        most crossings first."""
        if not self.count:
            return []
        key = np.sort(self.block_ids, axis=1)
        uniq, first, inv, counts = np.unique(key, axis=0, return_index=True, return_inverse=True,
                                             return_counts=True)
        order = np.argsort(-counts, kind="stable")
        return [(int(uniq[g, 0]), int(uniq[g, 1]), int(counts[g]), self.points[first[g]]) for g in order]

    def message(self, limit: int = 4) -> str:
        """One line naming the crossing blocks (skeleton points if known) and where."""
        if not self.count:
            return "boundary: no self-intersections"
        parts = []
        key = np.sort(self.block_ids, axis=1)
        for a, b, n, x in self.block_pairs()[:limit]:
            row = int(np.flatnonzero((key[:, 0] == a) & (key[:, 1] == b))[0])
            names = "/".join(sorted({self._name(i) for i in self.boundary_ids[row]}))
            what = f"blocks {a}/{b}" if a >= 0 else f"elements {self.elements[row, 0]}/{self.elements[row, 1]}"
            sp = self.skeleton_points[row]
            if (sp >= 0).any():
                what += f" (skeleton points {sp[0]}/{sp[1]})"
            parts.append(f"{what}, {names}, {n} quad pair{'s' if n > 1 else ''} near "
                         f"({x[0]:.4g}, {x[1]:.4g}, {x[2]:.4g})")
        more = len(self.block_pairs()) - limit
        tail = f"; and {more} more block pairs" if more > 0 else ""
        return (f"boundary self-intersections: {self.count} pair{'s' if self.count > 1 else ''} of boundary quads "
                f"cross between nodes: " + "; ".join(parts) + tail)

    def summary(self) -> dict:
        """JSON-friendly: count, block pairs with points, samples, chord_error."""
        return {"count": self.count, "samples": self.samples, "chord_error": self.chord_error,
                "block_pairs": [{"blocks": [a, b], "quad_pairs": n, "point": [float(v) for v in x]}
                                for a, b, n, x in self.block_pairs()]}


# ----------------------------------------------------------------------------- search
def _share_node(faces, pa, pb, chunk=1 << 15):
    """(k,) bool: quads pa[i] and pb[i] have a mesh node in common."""
    out = np.empty(len(pa), bool)
    for s in range(0, len(pa), chunk):
        Fa, Fb = faces[pa[s:s + chunk]], faces[pb[s:s + chunk]]
        out[s:s + chunk] = (Fa[:, :, None] == Fb[:, None, :]).any((1, 2))
    return out


def _candidate_quads(S, faces):
    """Quad pairs (k, 2), a < b, whose sample spheres and AABBs overlap and that share no node."""
    lo, hi = S.min(1), S.max(1)                              # (nq, 3)
    c = 0.5 * (lo + hi)
    R = np.sqrt(((S - c[:, None]) ** 2).sum(-1)).max(1)      # (nq,)
    scale = max(float(np.abs(S).max()), 1.0) if S.size else 1.0
    slack = 1e-9 * scale
    if len(S) < 2:
        return np.zeros((0, 2), np.int64)
    pairs = cKDTree(c).query_pairs(2.0 * float(R.max()) + slack, output_type="ndarray").astype(np.int64)
    if not len(pairs):
        return pairs.reshape(0, 2)
    a, b = pairs[:, 0], pairs[:, 1]
    d = np.sqrt(((c[a] - c[b]) ** 2).sum(1))
    keep = d <= R[a] + R[b] + slack
    keep &= ((lo[a] <= hi[b] + slack) & (lo[b] <= hi[a] + slack)).all(1)
    a, b = a[keep], b[keep]
    keep = ~_share_node(faces, a, b)
    a, b = a[keep], b[keep]
    sw = a > b
    a[sw], b[sw] = b[sw], a[sw]
    return np.c_[a, b]


def _candidate_triangles(V, qp, slack):
    """Triangle pairs (t, 2) (global indices) in the quad pairs qp whose AABBs overlap."""
    nt = V.shape[1]
    tlo, thi = V.min(2), V.max(2)                            # (nq, nt, 3)
    out = []
    step = max(1, _QCHUNK // (nt * nt))                      # quad pairs per block
    for s in range(0, len(qp), step):
        a, b = qp[s:s + step, 0], qp[s:s + step, 1]
        ok = np.ones((len(a), nt, nt), bool)
        for x in range(3):
            ok &= tlo[a, :, None, x] <= thi[b, None, :, x] + slack
            ok &= tlo[b, None, :, x] <= thi[a, :, None, x] + slack
        k, ta, tb = np.nonzero(ok)
        out.append(np.c_[a[k] * nt + ta, b[k] * nt + tb])
    return np.concatenate(out) if out else np.zeros((0, 2), np.int64)


def face_owners(cells, n_points, quads):
    """(len(quads),) int: the element containing all nodes of each quad (-1 if none)."""
    nc, npc = cells.shape
    if not len(quads):
        return np.zeros(0, np.int64)
    A = csr_matrix((np.ones(cells.size), (np.repeat(np.arange(nc), npc), cells.ravel())), shape=(nc, n_points))
    k, n = quads.shape
    Q = csr_matrix((np.ones(quads.size), (np.repeat(np.arange(k), n), quads.ravel())), shape=(k, n_points))
    C = (Q @ A.T).tocsr()                                    # (k, nc) shared node counts
    own = np.asarray(C.argmax(axis=1)).ravel()
    full = np.asarray(C.max(axis=1).todense()).ravel() >= n - 0.5
    return np.where(full, own, -1).astype(np.int64)


def self_intersections(mesh, samples: int = DEFAULT_SAMPLES, blocks=None, brute_force: bool = False
                       ) -> SelfIntersections:
    """Pairs of boundary quads of ``mesh`` (HexMesh) whose curved surfaces cross.

    samples: sub-intervals per quad edge (2 s^2 triangles per quad, see boundary_triangles).
    blocks: optional BlockStructure of the mesh; adds the skeleton point of each block.
    brute_force: test every triangle pair of non-neighbouring quads (for tests; O(nt^2)).
    Pairs of the same quad or of quads sharing a mesh node are not tested.
    """
    points = np.asarray(mesh.points, float)
    faces, ids = _faces_and_ids(mesh)
    bt, S, V = _triangles(points, faces, int(mesh.order), int(samples))
    nt = bt.per_quad
    if brute_force:
        T = len(bt.vertices)
        i, j = np.triu_indices(T, 1)
        qa, qb = i // nt, j // nt
        keep = qa != qb
        i, j = i[keep], j[keep]
        keep = ~_share_node(faces, i // nt, j // nt)
        tp = np.c_[i[keep], j[keep]]
    else:
        qp = _candidate_quads(S, faces)
        scale = max(float(np.abs(S).max()), 1.0) if S.size else 1.0
        tp = _candidate_triangles(V, qp, 1e-9 * scale)
    W = bt.vertices
    hit = triangles_intersect(W[tp[:, 0]], W[tp[:, 1]]) if len(tp) else np.zeros(0, bool)
    tp = tp[hit]
    qpairs = np.sort(tp // nt, axis=1)
    quad_pairs = (np.unique(qpairs, axis=0) if len(tp) else np.zeros((0, 2))).reshape(-1, 2).astype(np.int64)
    # location: mean of the corners of all crossing triangle pairs of each quad pair
    if len(tp):
        _, inv = np.unique(qpairs, axis=0, return_inverse=True)
        inv = inv.reshape(-1)
        corners = 0.5 * (W[tp[:, 0]].mean(1) + W[tp[:, 1]].mean(1))
        pts = np.stack([np.bincount(inv, corners[:, x]) for x in range(3)], 1) / np.bincount(inv)[:, None]
    else:
        pts = np.zeros((0, 3))
    elements = face_owners(np.asarray(mesh.cells), len(points), faces[quad_pairs.ravel()]).reshape(-1, 2)
    bid = (mesh.cell_data or {}).get("BlockId")
    if bid is not None and len(elements):
        bid = np.asarray(bid).reshape(len(mesh.cells), -1)[:, 0]
        block_ids = np.where(elements >= 0, bid[np.maximum(elements, 0)], -1).astype(np.int64)
    else:
        block_ids = np.full(elements.shape, -1, np.int64)
    skel = np.full(block_ids.shape, -1, np.int64)
    if blocks is not None and getattr(blocks, "block_point", None) is not None and len(block_ids):
        bp = np.asarray(blocks.block_point)
        skel = np.where(block_ids >= 0, bp[np.maximum(block_ids, 0)], -1).astype(np.int64)
    return SelfIntersections(quad_pairs=quad_pairs, boundary_ids=ids[quad_pairs].reshape(-1, 2),
                             block_ids=block_ids, elements=elements, points=pts, triangle_pairs=np.sort(tp, axis=1),
                             skeleton_points=skel, samples=int(samples), chord_error=bt.chord_error,
                             boundary_names=tuple(getattr(mesh, "boundary_names", ()) or ()))
