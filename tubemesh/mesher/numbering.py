"""Element counts per block axis and the global node numbering of the high-order mesh.

No coordinate merging: nodes are numbered topologically, in this order

1. the block vertices (ids 0 .. nv - 1, the BlockStructure vertex ids),
2. the inner nodes of every unique block edge (``edge_topology``), in the canonical direction
   from the smaller to the larger vertex id,
3. the inner nodes of every unique block face (``face_topology``), on the canonical face grid:
   with the face's first-seen corners (c0, c1, c2, c3), u runs c0 -> c1 and v runs c0 -> c3,
   inner node (u, v) (1-based) gets offset + (u - 1) + (Nu - 2) (v - 1),
4. the interior nodes of every block.

Each block's local node grid (N0, N1, N2) is mapped onto these ids with vectorised index
arithmetic: edges may run reversed, faces may be rotated or flipped (determined from the
positions of the canonical corners among the block's local face corners).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from ..hexref import CORNERS, EDGES, FACES

#: Local block edges per axis (indices into EDGES).
AXIS_EDGES = np.array([[0, 1, 2, 3], [4, 5, 6, 7], [8, 9, 10, 11]])


def parse_elements(elements) -> tuple:
    """int n or (radial, circumferential, axial) -> (nr, nc, na) positive ints."""
    if np.isscalar(elements):
        n = (int(elements),) * 3
    else:
        n = tuple(int(e) for e in elements)
        if len(n) != 3:
            raise ValueError(f"elements must be an int or (radial, circumferential, axial), got {elements!r}")
    if min(n) < 1:
        raise ValueError(f"elements per block must be >= 1, got {elements!r}")
    return n


def edge_classes(block_edge: np.ndarray, n_edges: int) -> np.ndarray:
    """(nE,) int class label: the 4 parallel edges of each block axis are in one class.

    block_edge: (nb, 12) int edge ids (EDGES order).
    """
    e = block_edge[:, AXIS_EDGES]                            # (nb, 3, 4)
    a = np.repeat(e[..., :1], 3, axis=2).ravel()
    b = e[..., 1:].ravel()
    g = coo_matrix((np.ones(len(a), np.int8), (a, b)), shape=(n_edges, n_edges))
    return connected_components(g, directed=False)[1]


def edge_counts(edges: np.ndarray, block_edge: np.ndarray, wall_vertex: np.ndarray, elements,
                axis_kind: np.ndarray | None = None) -> np.ndarray:
    """(nE,) int number of elements along every unique edge.

    A class of parallel edges counts as radial if one of its edges has exactly one wall vertex
    (count elements[0]); otherwise each block axis in the class votes with its kind from
    axis_kind ((nb, 3) int8: 0 radial, 1 circumferential, 2 axial); without axis_kind every
    non-radial class gets the circumferential count. Conflicting votes take the largest count.
    """
    n = np.array(parse_elements(elements))
    nE = len(edges)
    if (n == n[0]).all():
        return np.full(nE, n[0], dtype=np.int64)
    cls = edge_classes(block_edge, nE)
    ncls = cls.max() + 1 if nE else 0
    one_wall = wall_vertex[edges].sum(1) == 1
    count = np.zeros(ncls, dtype=np.int64)
    np.maximum.at(count, cls[one_wall], n[0])
    if axis_kind is not None:
        kind = np.asarray(axis_kind).astype(np.int64)        # (nb, 3)
        votes = np.broadcast_to(n[kind][:, :, None], block_edge[:, AXIS_EDGES].shape)
        vote = np.zeros(ncls, dtype=np.int64)
        np.maximum.at(vote, cls[block_edge[:, AXIS_EDGES]].ravel(), votes.ravel())
        count = np.maximum(count, vote)
    count[count == 0] = n[1]
    return count[cls]


@dataclass
class BlockGroup:
    """Blocks with the same node grid shape.

    shape: (N0, N1, N2) nodes per block axis; blocks: (ng,) block indices;
    ids: (ng, N0, N1, N2) int global node ids of each block's node grid (C order, k fastest).
    """

    shape: tuple
    blocks: np.ndarray
    ids: np.ndarray


@dataclass
class Numbering:
    """Global node numbering.

    n_nodes: total node count. edge_N: (nE,) nodes per unique edge. face_N: (nF, 2) canonical
    (Nu, Nv). block_N: (nb, 3) nodes per block axis. *_offset: first id of the inner nodes of each
    edge / face / block interior. groups: list of BlockGroup.
    """

    n_nodes: int
    edge_N: np.ndarray
    face_N: np.ndarray
    block_N: np.ndarray
    edge_offset: np.ndarray
    face_offset: np.ndarray
    block_offset: np.ndarray
    groups: list = field(default_factory=list)


class EdgeLookup:
    """Vectorised vertex pair -> unique edge id (edges sorted as in edge_topology)."""

    def __init__(self, edges: np.ndarray, n_vertices: int):
        self.nv = int(n_vertices)
        self.keys = edges[:, 0].astype(np.int64) * self.nv + edges[:, 1]

    def __call__(self, a, b) -> np.ndarray:
        a, b = np.asarray(a, np.int64), np.asarray(b, np.int64)
        key = np.minimum(a, b) * self.nv + np.maximum(a, b)
        idx = np.searchsorted(self.keys, key)
        idx = np.minimum(idx, len(self.keys) - 1)
        if not (self.keys[idx] == key).all():
            raise KeyError("vertex pair is not a block edge")
        return idx


def number_nodes(bs, edge_n: np.ndarray, p: int) -> Numbering:
    """Number all nodes of the order-p mesh with edge_n elements along each unique edge."""
    edges, block_edge = bs.edge_topology
    faces, block_face, owners = bs.face_topology
    nv = bs.n_vertices
    edge_N = np.asarray(edge_n, np.int64) * p + 1
    block_N = edge_N[block_edge[:, AXIS_EDGES[:, 0]]]            # (nb, 3)
    lookup = EdgeLookup(edges, nv)
    face_N = np.stack([edge_N[lookup(faces[:, 0], faces[:, 1])],
                       edge_N[lookup(faces[:, 0], faces[:, 3])]], 1)
    ne_in = edge_N - 2
    nf_in = (face_N[:, 0] - 2) * (face_N[:, 1] - 2)
    nb_in = np.prod(block_N - 2, axis=1)
    edge_offset = nv + np.concatenate([[0], np.cumsum(ne_in)[:-1]]).astype(np.int64)
    f0 = nv + ne_in.sum()
    face_offset = f0 + np.concatenate([[0], np.cumsum(nf_in)[:-1]]).astype(np.int64)
    b0 = f0 + nf_in.sum()
    block_offset = b0 + np.concatenate([[0], np.cumsum(nb_in)[:-1]]).astype(np.int64)
    n_nodes = int(b0 + nb_in.sum())
    num = Numbering(n_nodes, edge_N, face_N, block_N, edge_offset, face_offset, block_offset)

    shapes, inv = np.unique(block_N, axis=0, return_inverse=True)
    inv = inv.reshape(-1)
    for g, shape in enumerate(shapes):
        bg = np.flatnonzero(inv == g)
        num.groups.append(BlockGroup(tuple(int(s) for s in shape), bg,
                                     _block_ids(bs, num, bg, tuple(int(s) for s in shape),
                                                block_edge, faces, block_face)))
    return num


def _block_ids(bs, num, bg, shape, block_edge, faces, block_face):
    N = np.array(shape)
    ng = len(bg)
    blk = bs.blocks[bg]                                          # (ng, 8)
    ids = np.empty((ng,) + shape, dtype=np.int64)
    # interior, i fastest
    inner = N - 2
    if inner.min() > 0:
        k, j, i = np.meshgrid(*(np.arange(n) for n in inner[::-1]), indexing="ij")
        local = (i + inner[0] * (j + inner[1] * k)).transpose(2, 1, 0)   # (I, J, K)
        ids[:, 1:-1, 1:-1, 1:-1] = num.block_offset[bg][:, None, None, None] + local[None]
    # faces
    for lf in range(6):
        fa = lf // 2
        a, b = [x for x in range(3) if x != fa]
        Na, Nb = N[a], N[b]
        if Na < 3 or Nb < 3:
            continue
        f = block_face[bg, lf]                                    # (ng,)
        canon = faces[f]                                          # (ng, 4)
        loc_v = blk[:, FACES[lf]]                                 # (ng, 4)
        P = CORNERS[FACES[lf]][:, [a, b]]                         # (4, 2)

        def pos(c):
            idx = np.argmax(loc_v == canon[:, c:c + 1], axis=1)
            return P[idx]                                          # (ng, 2)
        O, U, V = pos(0), pos(1), pos(3)
        dU, dV = U - O, V - O
        Oc = O * np.array([Na - 1, Nb - 1])
        la, lb = np.meshgrid(np.arange(1, Na - 1), np.arange(1, Nb - 1), indexing="ij")
        Ra = la[None] - Oc[:, 0, None, None]
        Rb = lb[None] - Oc[:, 1, None, None]
        u = Ra * dU[:, 0, None, None] + Rb * dU[:, 1, None, None]
        v = Ra * dV[:, 0, None, None] + Rb * dV[:, 1, None, None]
        Nu = num.face_N[f, 0]
        fid = num.face_offset[f][:, None, None] + (u - 1) + (Nu[:, None, None] - 2) * (v - 1)
        sl = [slice(None)] * 4
        sl[1 + fa] = 0 if lf % 2 == 0 else -1
        sl[1 + a] = slice(1, -1)
        sl[1 + b] = slice(1, -1)
        ids[tuple(sl)] = fid
    # edges
    for k in range(12):
        a = k // 4
        Na = N[a]
        if Na < 3:
            continue
        s, e = EDGES[k]
        eid = block_edge[bg, k]
        fwd = blk[:, s] < blk[:, e]
        t = np.arange(1, Na - 1)
        loc = np.where(fwd[:, None], t[None] - 1, Na - 2 - t[None])
        sl = [slice(None)] + [int(c) * (n - 1) for c, n in zip(CORNERS[s], N)]
        sl[1 + a] = slice(1, -1)
        ids[tuple(sl)] = num.edge_offset[eid][:, None] + loc
    # corners
    for c in range(8):
        ids[(slice(None),) + tuple(int(x) * (n - 1) for x, n in zip(CORNERS[c], N))] = blk[:, c]
    return ids


def edge_grid_ids(num: Numbering, edges: np.ndarray, eids: np.ndarray) -> np.ndarray:
    """(len(eids), N) global ids of the nodes of unique edges (all with the same N), canonical."""
    N = int(num.edge_N[eids[0]])
    out = np.empty((len(eids), N), dtype=np.int64)
    out[:, 0] = edges[eids, 0]
    out[:, -1] = edges[eids, 1]
    out[:, 1:-1] = num.edge_offset[eids][:, None] + np.arange(N - 2)[None]
    return out


def oriented_edge_ids(num: Numbering, lookup: EdgeLookup, edges, a, b, N) -> np.ndarray:
    """(n, N) ids of the nodes of edges from vertex a to vertex b (arrays), in that direction."""
    eid = lookup(a, b)
    g = edge_grid_ids(num, edges, eid) if len(eid) else np.empty((0, N), np.int64)
    rev = np.asarray(a) > np.asarray(b)
    g[rev] = g[rev, ::-1]
    return g


def face_grid_ids(num: Numbering, lookup: EdgeLookup, edges, faces, fids: np.ndarray) -> np.ndarray:
    """(n, Nu, Nv) global ids of unique faces (all with the same (Nu, Nv)) on the canonical grid."""
    Nu, Nv = (int(x) for x in num.face_N[fids[0]])
    c = faces[fids]
    out = np.empty((len(fids), Nu, Nv), dtype=np.int64)
    out[:, :, 0] = oriented_edge_ids(num, lookup, edges, c[:, 0], c[:, 1], Nu)
    out[:, :, -1] = oriented_edge_ids(num, lookup, edges, c[:, 3], c[:, 2], Nu)
    out[:, 0, :] = oriented_edge_ids(num, lookup, edges, c[:, 0], c[:, 3], Nv)
    out[:, -1, :] = oriented_edge_ids(num, lookup, edges, c[:, 1], c[:, 2], Nv)
    if Nu > 2 and Nv > 2:
        u, v = np.meshgrid(np.arange(Nu - 2), np.arange(Nv - 2), indexing="ij")
        out[:, 1:-1, 1:-1] = num.face_offset[fids][:, None, None] + u[None] + (Nu - 2) * v[None]
    return out


def element_template(shape, p: int) -> np.ndarray:
    """(ne, (p+1)^3) flat indices into a block node grid of `shape` (C order) for each element.

    Elements in i-fastest order; nodes in tubemesh order (i fastest).
    """
    N = np.array(shape)
    n = (N - 1) // p
    r = np.arange(p + 1)
    c, b, a = np.meshgrid(r, r, r, indexing="ij")
    a, b, c = a.ravel(), b.ravel(), c.ravel()                   # tubemesh order
    e2, e1, e0 = np.meshgrid(np.arange(n[2]), np.arange(n[1]), np.arange(n[0]), indexing="ij")
    e0, e1, e2 = e0.ravel(), e1.ravel(), e2.ravel()             # i fastest
    I = e0[:, None] * p + a[None]
    J = e1[:, None] * p + b[None]
    K = e2[:, None] * p + c[None]
    return (I * N[1] + J) * N[2] + K


def face_template(shape, lf: int, p: int) -> np.ndarray:
    """(nq, (p+1)^2) flat grid indices of the order-p quads on local face lf, outward ij order."""
    N = np.array(shape)
    c0, c1, _, c3 = FACES[lf]
    dU = CORNERS[c1] - CORNERS[c0]
    dV = CORNERS[c3] - CORNERS[c0]
    au, av = int(np.flatnonzero(dU)[0]), int(np.flatnonzero(dV)[0])
    nu, nv = (N[au] - 1) // p, (N[av] - 1) // p
    r = np.arange(p + 1)
    bb, aa = np.meshgrid(r, r, indexing="ij")
    aa, bb = aa.ravel(), bb.ravel()
    ev, eu = np.meshgrid(np.arange(nv), np.arange(nu), indexing="ij")
    eu, ev = eu.ravel(), ev.ravel()
    U = eu[:, None] * p + aa[None]
    V = ev[:, None] * p + bb[None]
    O = CORNERS[c0] * (N - 1)
    X = O[None, None, :] + U[..., None] * dU + V[..., None] * dV      # (nq, (p+1)^2, 3)
    return (X[..., 0] * N[1] + X[..., 1]) * N[2] + X[..., 2]
