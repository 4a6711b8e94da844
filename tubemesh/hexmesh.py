"""HexMesh: the conforming high-order hexahedral mesh that the mesher produces."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .hexref import corner_nodes
from .lagrange import hex_ijk

WALL, INLET = 0, 1  # boundary ids; outlet k (1-based) has id 1 + k


class MeshError(ValueError):
    """An invalid mesh; the message names the element or node."""


@dataclass(eq=False)
class HexMesh:
    """Conforming Lagrange hexahedral mesh of one order.

    points: (N, 3) float, node coordinates.
    cells: (nc, (p+1)^3) int, node ids in tubemesh ijk order (i fastest, see lagrange.py).
    order: p >= 1.
    cell_data: name -> (nc, ...) arrays, at least "BlockId" and "BranchId".
    boundary_faces: (nf, (p+1)^2) int, boundary quads in ij order, normal i x j outward.
    boundary_ids: (nf,) int, 0 wall, 1 inlet, 1 + k outlet k.
    boundary_names: names indexed by boundary id ("wall", "inlet", "outlet_1", ...).
    """

    points: np.ndarray
    cells: np.ndarray
    order: int
    cell_data: dict = field(default_factory=dict)
    boundary_faces: np.ndarray = None
    boundary_ids: np.ndarray = None
    boundary_names: tuple = ("wall", "inlet")

    @property
    def n_cells(self) -> int:
        return len(self.cells)

    @property
    def n_points(self) -> int:
        return len(self.points)

    def validate(self) -> "HexMesh":
        p = self.order
        if self.cells.ndim != 2 or self.cells.shape[1] != (p + 1) ** 3:
            raise MeshError(f"cells have shape {self.cells.shape}, expected (nc, {(p + 1) ** 3}) for order {p}")
        if self.cells.min() < 0 or self.cells.max() >= self.n_points:
            raise MeshError("a cell refers to a node that does not exist")
        if not np.isfinite(self.points).all():
            bad = np.flatnonzero(~np.isfinite(self.points).all(1))[0]
            raise MeshError(f"node {bad} has a non-finite coordinate")
        used = np.zeros(self.n_points, bool)
        used[self.cells.ravel()] = True
        if not used.all():
            raise MeshError(f"node {np.flatnonzero(~used)[0]} belongs to no element")
        for name, arr in self.cell_data.items():
            if len(arr) != self.n_cells:
                raise MeshError(f"cell array {name} has {len(arr)} values for {self.n_cells} elements")
        return self

    def corner_cells(self) -> np.ndarray:
        """(nc, 8) int, the corner node ids in VTK linear-hex order."""
        return self.cells[:, corner_nodes(self.order)]

    def summary(self) -> dict:
        out = {"elements": self.n_cells, "nodes": self.n_points, "order": self.order}
        if self.boundary_ids is not None:
            out["boundary"] = {n: int((self.boundary_ids == i).sum()) for i, n in enumerate(self.boundary_names)}
        return out


def node_ijk(p: int) -> np.ndarray:
    """Alias of lagrange.hex_ijk for readers of this module."""
    return hex_ijk(p)
