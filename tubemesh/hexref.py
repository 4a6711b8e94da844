"""The reference hexahedron, defined once: corners, faces and edges of the unit cube [0, 1]^3.

Blocks (blocks.structure), elements (hexmesh, mesher), the Gmsh and VTK writers all number a
hex's corners this way (VTK_HEXAHEDRON order); gmsh_io only reorders edges and faces into
Gmsh's own listing.
"""
from __future__ import annotations

import numpy as np

#: (8, 3) int: corner c as (i, j, k) in {0, 1}^3, canonical (VTK linear hexahedron) order.
CORNERS = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0],
                    [0, 0, 1], [1, 0, 1], [1, 1, 1], [0, 1, 1]])
#: (6, 4) int: faces in order i=0, i=1, j=0, j=1, k=0, k=1; corners listed so that the normal points out.
FACES = np.array([[0, 4, 7, 3], [1, 2, 6, 5], [0, 1, 5, 4], [3, 7, 6, 2], [0, 3, 2, 1], [4, 5, 6, 7]])
#: (12, 2) int: the edges, as corner pairs running in the +i, +j or +k direction.
EDGES = np.array([[0, 1], [3, 2], [4, 5], [7, 6],     # i-edges
                  [0, 3], [1, 2], [4, 7], [5, 6],     # j-edges
                  [0, 4], [1, 5], [3, 7], [2, 6]])    # k-edges
#: For each corner, its three neighbouring corners in right-handed order (VTK hex convention).
CORNER_NEIGHBOURS = ((1, 3, 4), (2, 0, 5), (3, 1, 6), (0, 2, 7), (7, 5, 0), (4, 6, 1), (5, 7, 2), (6, 4, 3))


def corner_nodes(p: int) -> np.ndarray:
    """(8,) int: the corners' positions among the (p + 1)^3 nodes of an order-p element in ijk
    order (i fastest, lagrange.hex_ijk)."""
    ijk = CORNERS * p
    return ijk[:, 0] + (p + 1) * (ijk[:, 1] + (p + 1) * ijk[:, 2])
