"""Diagnostics of how well a block structure takes the curved wall (for builder tuning).

The mesher keeps inner block edges straight and inner faces transfinite (paper Sec. 3.4), so a
block folds when curving its wall face moves the wall too far relative to the block's size or
when the bilinear wall face is oblique to the surface. These functions measure that per block.
"""
from __future__ import annotations

import numpy as np

from ..hexref import FACES
from ..surface import ImplicitSurface


class _Everywhere(ImplicitSurface):
    """f = iso everywhere: every point counts as on the surface, so nothing is projected."""

    iso = 0.0

    def value_and_gradient(self, points):
        x = np.asarray(points, float).reshape(-1, 3)
        return np.zeros(len(x)), np.tile([1.0, 0.0, 0.0], (len(x), 1))


def wall_face_alignment(bs, surface) -> tuple:
    """Cosine between each wall face's bilinear corner normal and the outward surface normal.

    Returns (faces (nw,) index into bs.boundary_faces of the wall faces, cos (nw, 4) at the four
    corners). 1 = the face is tangent to the surface there; <= 0.5 (60 degrees) typically folds
    when curved; < 0 the face is inverted relative to the surface.
    """
    wall = np.flatnonzero(np.asarray(bs.boundary_ids) == 0)
    q = np.asarray(bs.boundary_faces)[wall]
    X = bs.vertices[q]                                            # (nw, 4, 3)
    nxt, prv = np.roll(X, -1, axis=1), np.roll(X, 1, axis=1)
    n = np.cross(nxt - X, prv - X)                                # corner normals, outward
    _, g = surface.value_and_gradient(X.reshape(-1, 3))
    g = -g.reshape(X.shape)                                       # f > iso inside: -grad outward
    c = np.einsum("fkx,fkx->fk", n, g) / np.maximum(np.linalg.norm(n, axis=2) * np.linalg.norm(g, axis=2), 1e-300)
    return wall, c


def curved_block_report(bs, surface, order: int = 2, elements: int = 1, **mesh_options) -> dict:
    """Per-block quality of the curved mesh against the straight blocks.

    Returns dict of (nb,) arrays: ``scaled_jacobian`` (min over the block's elements of the
    order-p mesh), ``linear_scaled_jacobian`` (the trilinear block), ``wall_alignment`` (min
    corner cosine of the block's wall faces, 1 where it has none), ``wall_shift`` (largest
    distance of a node from its straight-block position / the depth of the block below the wall:
    its shortest edge with exactly one wall vertex, else its shortest edge), and
    ``invalid`` (block indices whose curved elements are invalid). Measured on SynthAorta 1-10
    (n = 2, p = 2, 1620 blocks): no block with wall_shift < 1 or wall_alignment >= 0.9 was
    invalid; 79 of the 140 blocks with wall_shift >= 1 and 43 of the 60 with wall_alignment < 0.5
    were (all at junction ports).
    """
    from ..quality import element_quality
    from .core import mesh_blocks
    mesh_options = {"fallback": False, **mesh_options}       # the plain curved mesh
    nb = bs.n_blocks
    curved = mesh_blocks(bs, surface, order=order, elements=elements, **mesh_options)
    straight = mesh_blocks(bs, _Everywhere(), order=order, elements=elements, **mesh_options)
    qc = element_quality(curved)
    ql = element_quality(mesh_blocks(bs, surface, order=1, elements=1))
    bid = curved.cell_data["BlockId"]
    sj = np.full(nb, np.inf)
    np.minimum.at(sj, bid, qc.scaled_jacobian)
    shift = np.linalg.norm(curved.points[curved.cells] - straight.points[straight.cells], axis=2).max(1)
    bshift = np.zeros(nb)
    np.maximum.at(bshift, bid, shift)
    a = bs.blocks[:, [0, 3, 4, 7, 0, 1, 4, 5, 0, 1, 2, 3]]
    b = bs.blocks[:, [1, 2, 5, 6, 3, 2, 7, 6, 4, 5, 6, 7]]
    L = np.linalg.norm(bs.vertices[a] - bs.vertices[b], axis=2)            # (nb, 12)
    w = bs.wall_vertex
    into = w[a] ^ w[b]                                                      # edges leaving the wall
    depth = np.where(into.any(1), np.where(into, L, np.inf).min(1), L.min(1))
    wall, c = wall_face_alignment(bs, surface)
    align = np.ones(nb)
    key = {tuple(k): i for i, k in enumerate(np.sort(np.asarray(bs.boundary_faces)[wall], axis=1).tolist())}
    faces = np.sort(bs.blocks[:, FACES], axis=2)                  # (nb, 6, 4)
    for b, lf in zip(*np.nonzero(np.ones((nb, 6), bool))):         # nb * 6 dictionary look-ups
        i = key.get(tuple(faces[b, lf].tolist()))
        if i is not None:
            align[b] = min(align[b], c[i].min())
    return {"scaled_jacobian": sj, "linear_scaled_jacobian": ql.scaled_jacobian, "wall_alignment": align,
            "wall_shift": bshift / np.maximum(depth, 1e-300), "invalid": np.flatnonzero(sj <= 0)}
