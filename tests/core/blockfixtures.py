"""Hand-built block structures for mesher tests (no dependency on the block builder).

tube_blocks: a tube of 5-block cross-sections (centre square + 4 around it), wall faces tagged 0,
first cap 1 (inlet), last cap 2 (outlet_1). Cross-section vertex order: 4 inner square corners at
angles 45 + 90 q degrees, then 4 outer vertices on the circle of radius r at the same angles.
Centre block local axes: (circumferential, circumferential, axial); outer blocks: (radial,
circumferential, axial).
"""
from __future__ import annotations

import numpy as np

from tubemesh.blocks.structure import FACES, BlockStructure
from tubemesh.surface import CylinderSurface, TorusSurface


def tube_blocks(centres, e_a, e_b, radius, side=0.55) -> BlockStructure:
    """Tube along the polyline `centres` (ns, 3); e_a, e_b: (ns, 3) cross-section frame with
    e_a x e_b along the tube direction; radius: float or (ns,); side: square side / radius."""
    centres, e_a, e_b = (np.asarray(x, float) for x in (centres, e_a, e_b))
    ns = len(centres)
    r = np.broadcast_to(np.asarray(radius, float), (ns,))
    ang = np.deg2rad(45 + 90 * np.arange(4))
    h = side / 2 * np.sqrt(2)                     # inner corner distance / radius
    loc = np.concatenate([h * np.c_[np.cos(ang), np.sin(ang)], np.c_[np.cos(ang), np.sin(ang)]])  # (8, 2)
    V = (centres[:, None] + r[:, None, None] * (loc[None, :, :1] * e_a[:, None] + loc[None, :, 1:] * e_b[:, None]))
    V = V.reshape(-1, 3)
    blocks, bf, bid, bpoint = [], [], [], []
    for s in range(ns - 1):
        o0, o1 = 8 * s, 8 * (s + 1)
        inn = [0, 1, 2, 3]
        blocks.append([o0 + i for i in inn] + [o1 + i for i in inn])
        for q in range(4):
            q1 = (q + 1) % 4
            bot = [q, 4 + q, 4 + q1, q1]
            blocks.append([o0 + i for i in bot] + [o1 + i for i in bot])
        bpoint += [s] * 5
    blocks = np.array(blocks)
    nb = len(blocks)
    for b in range(nb):
        if b % 5:                                # outer block: face i=1 on the wall
            bf.append(blocks[b, FACES[1]]); bid.append(0)
        if b < 5:
            bf.append(blocks[b, FACES[4]]); bid.append(1)
        if b >= nb - 5:
            bf.append(blocks[b, FACES[5]]); bid.append(2)
    kind = np.tile(np.array([[1, 1, 2], [0, 1, 2], [0, 1, 2], [0, 1, 2], [0, 1, 2]], np.int8), (ns - 1, 1))
    return BlockStructure(vertices=V, blocks=blocks, boundary_faces=np.array(bf), boundary_ids=np.array(bid),
                          boundary_names=("wall", "inlet", "outlet_1"), block_point=np.array(bpoint),
                          block_segment=np.array(bpoint), block_branch=np.zeros(nb, np.int64),
                          endpoint_of_boundary=np.array([-1, 0, ns - 1]),
                          info={"block_axis_kind": kind}).validate()


def straight_tube(n_segments=25, radius=1.0, length=None, side=0.55):
    """(BlockStructure, CylinderSurface): tube along z from 0 to length (default 2 r per segment)."""
    length = 2.0 * radius * n_segments if length is None else length
    z = np.linspace(0, length, n_segments + 1)
    c = np.c_[np.zeros_like(z), np.zeros_like(z), z]
    ex = np.tile([1.0, 0, 0], (len(z), 1))
    ey = np.tile([0, 1.0, 0], (len(z), 1))
    return tube_blocks(c, ex, ey, radius, side), CylinderSurface(radius)


def torus_tube(n_segments=4, major=4.0, minor=1.0, angle=np.pi / 2, side=0.55):
    """(BlockStructure, TorusSurface, exact volume): torus section phi in [0, angle]."""
    phi = np.linspace(0, angle, n_segments + 1)
    e_rho = np.c_[np.cos(phi), np.sin(phi), np.zeros_like(phi)]
    e_z = np.tile([0, 0, 1.0], (len(phi), 1))
    c = major * e_rho
    bs = tube_blocks(c, e_z, e_rho, minor, side)
    return bs, TorusSurface(major, minor), angle * major * np.pi * minor ** 2


def cube_block(size=1.0):
    """A single cube block, all faces tagged 1 (no wall, nothing to project)."""
    V = size * np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0, 0, 1], [1, 0, 1], [1, 1, 1], [0, 1, 1]], float)
    blocks = np.arange(8)[None]
    return BlockStructure(vertices=V, blocks=blocks, boundary_faces=blocks[0, FACES], boundary_ids=np.ones(6, int),
                          boundary_names=("wall", "inlet"), block_point=np.zeros(1, int),
                          block_segment=np.zeros(1, int), block_branch=np.zeros(1, int)).validate()
