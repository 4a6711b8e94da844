"""How far a curved mesh wall strays from its surface between the points where it meets it.

The mesher puts each wall face on the surface at its interpolation points (Gauss-Lobatto points
for p >= 3, else the nodes); between them the face is a polynomial and may leave the surface,
e.g. where those points bunch up on the surface or straddle a fold of it. Certified-valid
elements say nothing about this, so it is measured on its own: at the midpoints of the face's
grid of interpolation points (the cells of that grid, where a polynomial that meets the surface
at the grid strays most), by the first-order distance |f - C| / |grad f| of the implicit
surface (one evaluation per point; exact to first order for small deviations; the few samples
it puts farther than a quarter of their face's size are projected onto the surface instead, as
the estimate grows without bound where |grad f| vanishes).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .lagrange import equispaced_nodes, gauss_lobatto_nodes, lagrange_basis

#: samples whose first-order distance exceeds this share of their face's size (the sum of its
#: diagonals) are projected onto the surface instead
FAR_OFF = 0.25


@dataclass
class WallDeviation:
    """Per wall face of a mesh, the largest distance of the face from the surface.

    faces: (k,) int, indices into the mesh's boundary_faces of the wall faces measured.
    distance: (k,) float, first-order distance |f - C| / |grad f| at the face's sample points,
        the largest per face (length unit of the mesh).
    radius: (k,) float, local vessel radius of each face (the radius of its block's skeleton
        point), NaN where unknown.
    block: (k,) int, block of each face's element, -1 where unknown.
    """

    faces: np.ndarray
    distance: np.ndarray
    radius: np.ndarray
    block: np.ndarray

    def validate(self) -> "WallDeviation":
        k = len(self.faces)
        if self.distance.shape != (k,) or self.radius.shape != (k,) or self.block.shape != (k,):
            raise ValueError(f"wall deviation: {k} faces but distance {self.distance.shape}, "
                             f"radius {self.radius.shape}, block {self.block.shape}")
        if (self.distance < 0).any():
            raise ValueError(f"wall deviation: face {self.faces[np.argmin(self.distance)]} has a negative distance")
        return self

    @property
    def relative(self) -> np.ndarray:
        """(k,) distance / radius (NaN where the radius is unknown)."""
        return self.distance / self.radius

    def worst(self) -> int:
        """Position (into faces) of the face farthest off relative to its radius (absolute where
        no radius is known); -1 without faces."""
        if len(self.faces) == 0:
            return -1
        rel = self.relative
        key = np.where(np.isfinite(rel), rel, -np.inf)
        return int(np.argmax(key)) if np.isfinite(key).any() else int(np.argmax(self.distance))

    def summary(self) -> dict:
        """JSON-friendly: the largest distance, relative and absolute, and faces beyond a tenth of
        their radius."""
        if len(self.faces) == 0:
            return {"max": 0.0, "max_relative": 0.0, "faces_over_tenth_radius": 0}
        rel = self.relative
        return {"max": float(self.distance.max()),
                "max_relative": float(np.nanmax(rel)) if np.isfinite(rel).any() else None,
                "faces_over_tenth_radius": int((rel > 0.1).sum())}


def sample_parameters(order: int, lobatto: bool) -> np.ndarray:
    """(p,) face parameters per axis: midpoints of consecutive interpolation points (Gauss-Lobatto
    for lobatto and p >= 3, else equispaced)."""
    t = gauss_lobatto_nodes(order) if (lobatto and order >= 3) else equispaced_nodes(order)
    return 0.5 * (t[:-1] + t[1:])


def wall_deviation(points, boundary_faces, boundary_ids, order, surface, radius_of_face=None,
                   block_of_face=None, lobatto: bool = True, chunk: int = 4096) -> WallDeviation:
    """Distance of each wall face (boundary id 0) from `surface` between its interpolation points.

    points: (N, 3) float node positions; boundary_faces: (nf, (p+1)^2) int, ij order (i
    fastest); boundary_ids: (nf,) int; order: p; surface: ImplicitSurface (value_and_gradient,
    iso); radius_of_face: None or (nf,) float local radius per boundary face; block_of_face: None
    or (nf,) int block per boundary face (-1 unknown); lobatto: the wall
    interpolates the surface at Gauss-Lobatto points (the mesher's default for p >= 3).
    """
    p = int(order)
    pts = np.asarray(points, float)
    bf = np.asarray(boundary_faces)
    wall = np.flatnonzero(np.asarray(boundary_ids) == 0)
    t = sample_parameters(p, lobatto)
    V = lagrange_basis(equispaced_nodes(p), t)                           # (p, p+1)
    dist = np.empty(len(wall))
    for s in range(0, len(wall), chunk):
        X = pts[bf[wall[s:s + chunk]]].reshape(-1, p + 1, p + 1, 3)       # [face, j, i]
        Y = np.einsum("aj,bi,fjix->fabx", V, V, X).reshape(len(X), -1, 3)
        f, g = surface.value_and_gradient(Y.reshape(-1, 3))
        d = (np.abs(f - surface.iso) / np.maximum(np.linalg.norm(g, axis=1), 1e-300)).reshape(len(X), -1)
        # far off (beyond FAR_OFF face sizes) the first-order estimate is unreliable (|grad f| -> 0
        # outside the kernels' support): those few samples are projected onto the surface
        size = np.linalg.norm(X[:, -1, -1] - X[:, 0, 0], axis=1) + np.linalg.norm(X[:, 0, -1] - X[:, -1, 0], axis=1)
        far = np.argwhere(d > FAR_OFF * size[:, None])
        if len(far):
            y = Y[far[:, 0], far[:, 1]]
            pr = surface.project_to_surface(y, tol=1e-9 * float(size.max()), max_iter=60, strict=False)
            d[far[:, 0], far[:, 1]] = np.where(pr.converged, np.linalg.norm(pr.points - y, axis=1),
                                               d[far[:, 0], far[:, 1]])
        dist[s:s + chunk] = d.max(1)
    rad = np.full(len(wall), np.nan) if radius_of_face is None else np.asarray(radius_of_face, float)[wall]
    blk = np.full(len(wall), -1, np.int64) if block_of_face is None else np.asarray(block_of_face, np.int64)[wall]
    return WallDeviation(faces=wall, distance=dist, radius=rad, block=blk).validate()


def mesh_wall_deviation(mesh, surface, block_point=None, point_radii=None, wall_nodes: str = "gauss-lobatto"
                        ) -> WallDeviation:
    """wall_deviation of a HexMesh, with each face's radius from its block's skeleton point.

    mesh: HexMesh (cell_data "BlockId" for the radii); surface: the ImplicitSurface its wall was
    put on, in the mesh's coordinates; block_point: None or (nb,) int skeleton point per block
    (BlockStructure.block_point); point_radii: None or (n,) float skeleton radii in the mesh's
    unit; wall_nodes: the mesher's wall_nodes option ("gauss-lobatto" or "equispaced").
    """
    from .intersections import face_owners
    bf, ids = np.asarray(mesh.boundary_faces), np.asarray(mesh.boundary_ids)
    radius = block = None
    bid = (mesh.cell_data or {}).get("BlockId")
    if bid is not None and len(bf):
        own = face_owners(np.asarray(mesh.cells), len(mesh.points), bf)
        bid = np.asarray(bid).reshape(mesh.n_cells, -1)[:, 0]
        block = np.where(own >= 0, bid[np.maximum(own, 0)], -1)
        if block_point is not None and point_radii is not None:
            bp = np.where(block >= 0, np.asarray(block_point)[np.maximum(block, 0)], -1)
            radius = np.where(bp >= 0, np.asarray(point_radii, float)[np.maximum(bp, 0)], np.nan)
    return wall_deviation(mesh.points, bf, ids, mesh.order, surface, radius, block,
                          lobatto=wall_nodes == "gauss-lobatto")
