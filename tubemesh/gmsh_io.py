"""Gmsh MSH 4.1 writer for HexMesh (pure Python; ASCII or binary), no gmsh needed at run time.

Element types: hexahedra 5, 12, 92..98 for p = 1..9 and quadrilaterals 3, 10, 36, 37, 38, 47, 48,
49, 50 for p = 1..9. Gmsh orders the nodes of a high-order cell as corners, edge nodes (edges in
gmsh's fixed order, each from its first to its second vertex), face nodes (each face as a quad of
order p - 2 oriented by the face's vertex list), then the interior as a cell of order p - 2,
recursively. :func:`gmsh_hex_ijk` / :func:`gmsh_quad_ij` generate those positions; the tests
check them against ``gmsh.model.mesh.getElementProperties``.

Physical groups: the volume "domain" (dim 3, tag 1) and one surface group per boundary id
(dim 2, tag id + 1, named after ``mesh.boundary_names``: wall, inlet, outlet_1, ...).
"""
from __future__ import annotations

from functools import lru_cache

import numpy as np

from .hexref import CORNERS

HEX_TYPES = {1: 5, 2: 12, 3: 92, 4: 93, 5: 94, 6: 95, 7: 96, 8: 97, 9: 98}
QUAD_TYPES = {1: 3, 2: 10, 3: 36, 4: 37, 5: 38, 6: 47, 7: 48, 8: 49, 9: 50, 10: 51}

#: Gmsh lists the reference hex's edges and faces (tubemesh.hexref) in its own order and
#: orientation: edge (a, b) runs from corner a, face (a, b, c, d) has its nodes' u axis a -> b.
_HEX_EDGES = [(0, 1), (0, 3), (0, 4), (1, 2), (1, 5), (2, 3), (2, 6), (3, 7), (4, 5), (4, 7), (5, 6), (6, 7)]
_HEX_FACES = [(0, 3, 2, 1), (0, 1, 5, 4), (0, 4, 7, 3), (1, 2, 6, 5), (2, 3, 7, 6), (4, 5, 6, 7)]


@lru_cache(maxsize=None)
def _quad_order(p: int) -> tuple:
    """Gmsh order of the nodes of a quad of order p as (a, b) integer positions in [0, p]^2."""
    if p == 0:
        return ((0, 0),)
    out = [(0, 0), (p, 0), (p, p), (0, p)]
    out += [(a, 0) for a in range(1, p)]
    out += [(p, b) for b in range(1, p)]
    out += [(a, p) for a in range(p - 1, 0, -1)]
    out += [(0, b) for b in range(p - 1, 0, -1)]
    if p >= 2:
        out += [(a + 1, b + 1) for a, b in _quad_order(p - 2)]
    return tuple(out)


@lru_cache(maxsize=None)
def _hex_order(p: int) -> tuple:
    """Gmsh order of the nodes of a hex of order p as (i, j, k) integer positions in [0, p]^3."""
    if p == 0:
        return ((0, 0, 0),)
    C = CORNERS * p
    out = [tuple(c) for c in C]
    for a, b in _HEX_EDGES:
        d = (C[b] - C[a]) // p
        out += [tuple(C[a] + t * d) for t in range(1, p)]
    if p >= 2:
        for f in _HEX_FACES:
            A = C[f[0]]
            u = (C[f[1]] - A) // p
            v = (C[f[3]] - A) // p
            out += [tuple(A + (a + 1) * u + (b + 1) * v) for a, b in _quad_order(p - 2)]
        out += [(i + 1, j + 1, k + 1) for i, j, k in _hex_order(p - 2)]
    return tuple(out)


def gmsh_hex_ijk(p: int) -> np.ndarray:
    """((p+1)^3, 3) int, (i, j, k) of gmsh hex node n (reference coordinate (i / p) * 2 - 1)."""
    return np.array(_hex_order(p), dtype=np.int64)


def gmsh_quad_ij(p: int) -> np.ndarray:
    """((p+1)^2, 2) int, (i, j) of gmsh quad node n."""
    return np.array(_quad_order(p), dtype=np.int64)


def hex_permutation(p: int) -> np.ndarray:
    """((p+1)^3,) int: gmsh node n is tubemesh node perm[n] (cells[:, perm] is gmsh order)."""
    ijk = gmsh_hex_ijk(p)
    return ijk[:, 0] + (p + 1) * (ijk[:, 1] + (p + 1) * ijk[:, 2])


def quad_permutation(p: int) -> np.ndarray:
    """((p+1)^2,) int: gmsh quad node n is tubemesh quad node perm[n]."""
    ij = gmsh_quad_ij(p)
    return ij[:, 0] + (p + 1) * ij[:, 1]


def _bbox(x):
    return (*x.min(0), *x.max(0)) if len(x) else (0.0,) * 6


def write_msh(mesh, path, binary: bool = False) -> None:
    """Write `mesh` (HexMesh, order 1..9) as Gmsh MSH 4.1 to `path`.

    Nodes are numbered 1..N in mesh order and all belong to the volume entity; elements:
    hexahedra 1..nc in mesh order, then the boundary quads grouped by boundary id.
    """
    p = int(mesh.order)
    if p not in HEX_TYPES:
        raise ValueError(f"Gmsh has no hexahedron of order {p} (supported 1..9)")
    pts = np.asarray(mesh.points, float)
    N, nc = len(pts), mesh.n_cells
    cells = np.asarray(mesh.cells)[:, hex_permutation(p)] + 1
    bids = np.asarray(mesh.boundary_ids if mesh.boundary_ids is not None else np.empty(0, int))
    bfaces = (np.asarray(mesh.boundary_faces)[:, quad_permutation(p)] + 1) if len(bids) else np.empty((0, (p + 1) ** 2), int)
    names = list(mesh.boundary_names)
    present = [int(b) for b in np.unique(bids)]
    blocks = [(b, bfaces[bids == b]) for b in present]
    n_el = nc + len(bfaces)

    if not binary:
        with open(path, "w") as fh:
            w = fh.write
            w("$MeshFormat\n4.1 0 8\n$EndMeshFormat\n")
            w(f"$PhysicalNames\n{1 + len(present)}\n")
            w('3 1 "domain"\n')
            for b in present:
                w(f'2 {b + 1} "{names[b] if b < len(names) else f"boundary_{b}"}"\n')
            w("$EndPhysicalNames\n")
            w(f"$Entities\n0 0 {len(present)} 1\n")
            for b, q in blocks:
                bb = _bbox(pts[np.unique(q) - 1])
                w(f"{b + 1} " + " ".join(f"{v:.16g}" for v in bb) + f" 1 {b + 1} 0\n")
            w("1 " + " ".join(f"{v:.16g}" for v in _bbox(pts)) + f" 1 1 {len(present)} "
              + " ".join(str(b + 1) for b in present) + "\n")
            w("$EndEntities\n")
            w(f"$Nodes\n1 {N} 1 {N}\n3 1 0 {N}\n")
            np.savetxt(fh, np.arange(1, N + 1), fmt="%d")
            np.savetxt(fh, pts, fmt="%.17g")
            w("$EndNodes\n")
            w(f"$Elements\n{1 + len(blocks)} {n_el} 1 {n_el}\n")
            w(f"3 1 {HEX_TYPES[p]} {nc}\n")
            np.savetxt(fh, np.c_[np.arange(1, nc + 1), cells], fmt="%d")
            tag = nc
            for b, q in blocks:
                w(f"2 {b + 1} {QUAD_TYPES[p]} {len(q)}\n")
                np.savetxt(fh, np.c_[np.arange(tag + 1, tag + len(q) + 1), q], fmt="%d")
                tag += len(q)
            w("$EndElements\n")
        return

    i4, u8, f8 = np.dtype("<i4"), np.dtype("<u8"), np.dtype("<f8")
    with open(path, "wb") as fh:
        def t(s):
            fh.write(s.encode())
        t("$MeshFormat\n4.1 1 8\n")
        fh.write(np.array([1], i4).tobytes())
        t("\n$EndMeshFormat\n")
        t(f"$PhysicalNames\n{1 + len(present)}\n3 1 \"domain\"\n")
        for b in present:
            t(f'2 {b + 1} "{names[b] if b < len(names) else f"boundary_{b}"}"\n')
        t("$EndPhysicalNames\n$Entities\n")
        fh.write(np.array([0, 0, len(present), 1], u8).tobytes())
        for b, q in blocks:
            fh.write(np.array([b + 1], i4).tobytes())
            fh.write(np.array(_bbox(pts[np.unique(q) - 1]), f8).tobytes())
            fh.write(np.array([1], u8).tobytes() + np.array([b + 1], i4).tobytes())
            fh.write(np.array([0], u8).tobytes())
        fh.write(np.array([1], i4).tobytes() + np.array(_bbox(pts), f8).tobytes())
        fh.write(np.array([1], u8).tobytes() + np.array([1], i4).tobytes())
        fh.write(np.array([len(present)], u8).tobytes() + np.array([b + 1 for b in present], i4).tobytes())
        t("\n$EndEntities\n$Nodes\n")
        fh.write(np.array([1, N, 1, N], u8).tobytes())
        fh.write(np.array([3, 1, 0], i4).tobytes() + np.array([N], u8).tobytes())
        fh.write(np.arange(1, N + 1, dtype=u8).tobytes())
        fh.write(np.ascontiguousarray(pts, f8).tobytes())
        t("\n$EndNodes\n$Elements\n")
        fh.write(np.array([1 + len(blocks), n_el, 1, n_el], u8).tobytes())
        fh.write(np.array([3, 1, HEX_TYPES[p]], i4).tobytes() + np.array([nc], u8).tobytes())
        fh.write(np.ascontiguousarray(np.c_[np.arange(1, nc + 1), cells], u8).tobytes())
        tag = nc
        for b, q in blocks:
            fh.write(np.array([2, b + 1, QUAD_TYPES[p]], i4).tobytes() + np.array([len(q)], u8).tobytes())
            fh.write(np.ascontiguousarray(np.c_[np.arange(tag + 1, tag + len(q) + 1), q], u8).tobytes())
            tag += len(q)
        t("\n$EndElements\n")
