"""BlockStructure: the coarse conforming hexahedral decomposition of a vessel."""
from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from ..hexref import CORNER_NEIGHBOURS, CORNERS, EDGES, FACES  # noqa: F401  (re-exported)

#: The reference hex (corners in VTK linear-hexahedron order, faces i=0, i=1, j=0, j=1, k=0, k=1
#: with outward normals, edges along +i, +j, +k): tubemesh.hexref, re-exported here.
_CORNER_EDGES = list(CORNER_NEIGHBOURS)


class BlockStructureError(ValueError):
    """A block structure that cannot be built or is not conforming; names the skeleton point."""


@dataclass(eq=False)
class BlockStructure:
    """Coarse hex blocks of a vessel.

    vertices: (nv, 3) float, block corners; wall vertices lie on the surface.
    blocks: (nb, 8) int, corners in CORNERS order, positive volume.
    boundary_faces: (nf, 4) int, boundary quads, outward normal (right-hand rule).
    boundary_ids: (nf,) int, 0 wall, 1 inlet, 1 + k outlet k.
    boundary_names: tuple of names indexed by boundary id.
    block_point: (nb,) int, skeleton point the block belongs to (junction or cross-section), -1 none.
    block_segment: (nb,) int, skeleton edge the block spans, -1 for junction blocks.
    block_branch: (nb,) int, branch id (index into Skeleton.branches), -1 for junction blocks.
    endpoint_of_boundary: (len(boundary_names),) int, skeleton endpoint of each cap id (-1 for wall).
    """

    vertices: np.ndarray
    blocks: np.ndarray
    boundary_faces: np.ndarray
    boundary_ids: np.ndarray
    boundary_names: tuple
    block_point: np.ndarray
    block_segment: np.ndarray
    block_branch: np.ndarray
    endpoint_of_boundary: np.ndarray = field(default=None)
    info: dict = field(default_factory=dict)

    @property
    def n_blocks(self) -> int:
        return len(self.blocks)

    @property
    def n_vertices(self) -> int:
        return len(self.vertices)

    # ------------------------------------------------------------- topology
    @cached_property
    def face_topology(self):
        """(faces (nF, 4) int as first seen, block_face (nb, 6) int face id, owners (nF, 2) int).

        Faces are matched by their sorted vertex ids in one np.unique; owners[:, 1] is -1 on the
        boundary.
        """
        bf = self.blocks[:, FACES]                         # (nb, 6, 4)
        key = np.sort(bf.reshape(-1, 4), axis=1)
        uniq, first, inv, counts = np.unique(key, axis=0, return_index=True, return_inverse=True, return_counts=True)
        inv = inv.reshape(-1)
        if (counts > 2).any():
            f = np.flatnonzero(counts > 2)[0]
            blocks = np.flatnonzero(inv == f) // 6
            raise BlockStructureError(f"block face {uniq[f].tolist()} is shared by {counts[f]} blocks {blocks.tolist()}")
        owners = -np.ones((len(uniq), 2), dtype=np.int64)
        order = np.argsort(inv, kind="stable")
        starts = np.searchsorted(inv[order], np.arange(len(uniq)))
        owners[:, 0] = order[starts] // 6
        two = counts == 2
        owners[two, 1] = order[starts[two] + 1] // 6
        return bf.reshape(-1, 4)[first], inv.reshape(-1, 6), owners

    @cached_property
    def edge_topology(self):
        """(edges (nE, 2) int with edges[:,0] < edges[:,1], block_edge (nb, 12) int edge id)."""
        be = np.sort(self.blocks[:, EDGES].reshape(-1, 2), axis=1)
        uniq, inv = np.unique(be, axis=0, return_inverse=True)
        return uniq, inv.reshape(-1, 12)

    @cached_property
    def wall_vertex(self) -> np.ndarray:
        """(nv,) bool, vertex lies on a wall face."""
        w = np.zeros(self.n_vertices, bool)
        w[self.boundary_faces[self.boundary_ids == 0].ravel()] = True
        return w

    def block_volumes(self) -> np.ndarray:
        """(nb,) float, volume of each trilinear block (8-point Gauss)."""
        from ..lagrange import gauss_legendre_01
        g, w = gauss_legendre_01(2)
        X = self.vertices[self.blocks]                     # (nb, 8, 3)
        vol = np.zeros(self.n_blocks)
        for a in range(2):
            for b in range(2):
                for c in range(2):
                    vol += w[a] * w[b] * w[c] * np.linalg.det(_trilinear_jacobian(X, (g[a], g[b], g[c])))
        return vol

    def trilinear_valid(self) -> np.ndarray:
        """(nb,) bool: each trilinear block certified valid, det J > 0 everywhere in it (the
        Bernstein certificate of tubemesh.validity at order 1). Positive corners do not imply
        it: a twisted block folds between them (a hostile tree's blocks at corner scaled
        Jacobian 0.37-0.44 fold to -0.02 of their largest det J mid-face, and every curved mesh
        of them with them)."""
        from ..hexref import corner_nodes
        from ..validity import VALID, certify
        cells = np.empty_like(self.blocks)
        cells[:, corner_nodes(1)] = self.blocks
        return certify(self.vertices, cells, 1).validity == VALID

    def corner_scaled_jacobian(self) -> np.ndarray:
        """(nb,) float, min over the 8 corners of det(e1, e2, e3) / (|e1||e2||e3|) of the three
        edges at the corner (the linear-hex scaled Jacobian of vtkMeshQuality)."""
        X = self.vertices[self.blocks]
        sj = np.full(self.n_blocks, np.inf)
        for c, (a, b, d) in enumerate(_CORNER_EDGES):
            e1, e2, e3 = X[:, a] - X[:, c], X[:, b] - X[:, c], X[:, d] - X[:, c]
            det = np.einsum("ij,ij->i", e1, np.cross(e2, e3))
            norm = np.linalg.norm(e1, axis=1) * np.linalg.norm(e2, axis=1) * np.linalg.norm(e3, axis=1)
            sj = np.minimum(sj, det / np.maximum(norm, 1e-300))
        return sj

    def validate(self, tol: float = 1e-12) -> "BlockStructure":
        """Check conformity, closure, orientation and tags; raise BlockStructureError."""
        nv = self.n_vertices
        if self.blocks.ndim != 2 or self.blocks.shape[1] != 8:
            raise BlockStructureError(f"blocks have shape {self.blocks.shape}, expected (nb, 8)")
        if self.blocks.min() < 0 or self.blocks.max() >= nv:
            raise BlockStructureError("a block refers to a vertex that does not exist")
        if (np.sort(self.blocks, axis=1)[:, 1:] == np.sort(self.blocks, axis=1)[:, :-1]).any():
            b = np.flatnonzero((np.diff(np.sort(self.blocks, axis=1), axis=1) == 0).any(1))[0]
            raise BlockStructureError(f"block {b} repeats a corner (skeleton point {self.block_point[b]})")
        used = np.zeros(nv, bool)
        used[self.blocks.ravel()] = True
        if not used.all():
            raise BlockStructureError(f"vertex {np.flatnonzero(~used)[0]} belongs to no block")
        from scipy.spatial import cKDTree
        scale = np.ptp(self.vertices, axis=0).max()
        pairs = cKDTree(self.vertices).query_pairs(1e-9 * scale, output_type="ndarray")
        if len(pairs):
            raise BlockStructureError(f"vertices {pairs[0].tolist()} coincide{self._near(pairs[0])}")
        faces, block_face, owners = self.face_topology
        bnd = np.flatnonzero(owners[:, 1] < 0)
        bkey = np.unique(np.sort(faces[bnd], axis=1), axis=0)
        tkey = np.sort(self.boundary_faces, axis=1)
        tu, tc = np.unique(tkey, axis=0, return_counts=True)
        if (tc > 1).any():
            raise BlockStructureError(f"boundary face {tu[tc > 1][0].tolist()} is tagged more than once")
        if len(tu) != len(bkey) or not (tu == bkey).all():
            raise BlockStructureError(f"{len(bkey)} faces have one block but {len(tu)} boundary faces are tagged")
        # watertight: each boundary edge in exactly two boundary faces, used once in each direction
        he = np.stack([self.boundary_faces, np.roll(self.boundary_faces, -1, axis=1)], -1).reshape(-1, 2)
        ek, ec = np.unique(np.sort(he, axis=1), axis=0, return_counts=True)
        if (ec != 2).any():
            raise BlockStructureError(f"boundary edge {ek[ec != 2][0].tolist()} is in {ec[ec != 2][0]} boundary faces "
                                      f"(not watertight){self._near(ek[ec != 2][0])}")
        dk, dc = np.unique(he, axis=0, return_counts=True)
        if (dc != 1).any():
            raise BlockStructureError(f"boundary faces around edge {dk[dc != 1][0].tolist()} are not consistently "
                                      f"oriented{self._near(dk[dc != 1][0])}")
        vol = self.block_volumes()
        if (vol <= tol * scale ** 3).any():
            b = np.flatnonzero(vol <= tol * scale ** 3)[0]
            raise BlockStructureError(f"block {b} (skeleton point {self.block_point[b]}) has volume {vol[b]:.3g} <= 0")
        sj = self.corner_scaled_jacobian()
        if (sj <= 0).any():
            b = int(np.argmin(sj))
            raise BlockStructureError(
                f"{int((sj <= 0).sum())} blocks are inverted at a corner; worst: block {b} near skeleton point "
                f"{self.block_point[b]} (scaled Jacobian {sj[b]:.3g})")
        if self.boundary_ids.min() < 0 or self.boundary_ids.max() >= len(self.boundary_names):
            raise BlockStructureError("a boundary id has no name")
        return self

    def _near(self, vertex_ids) -> str:
        """' near skeleton point(s) ...' for an error message about some vertices."""
        b = np.flatnonzero(np.isin(self.blocks, vertex_ids).any(1))
        pts = sorted({int(p) for p in self.block_point[b] if p >= 0})
        return f" near skeleton point {', '.join(map(str, pts))}" if pts else ""

    def summary(self) -> dict:
        return {"blocks": self.n_blocks, "vertices": self.n_vertices,
                "boundary": {n: int((self.boundary_ids == i).sum()) for i, n in enumerate(self.boundary_names)}}


def _trilinear_jacobian(X, xi):
    """X: (nb, 8, 3) corners; xi: (3,) reference point in [0,1]^3 -> (nb, 3, 3) dX/dxi (columns)."""
    c = CORNERS
    r, s, t = xi
    f = [np.where(c[:, a] == 1, xi[a], 1 - xi[a]) for a in range(3)]
    df = [np.where(c[:, a] == 1, 1.0, -1.0) for a in range(3)]
    dN = np.stack([df[0] * f[1] * f[2], f[0] * df[1] * f[2], f[0] * f[1] * df[2]])   # (3, 8)
    return np.einsum("bkx,ak->bxa", X, dN)
