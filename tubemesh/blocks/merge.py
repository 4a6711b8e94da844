"""Disconnected skeletons: one block structure per connected part, merged into one."""
from __future__ import annotations

import numpy as np

from .structure import BlockStructure


def merge_block_structures(parts, point_maps) -> BlockStructure:
    """Concatenate block structures of disjoint skeleton parts.

    parts: list of BlockStructure; point_maps: per part, (n_part_points,) int, the index in the
    whole skeleton of each of the part's skeleton points. Boundary ids are renumbered: 0 wall,
    then the caps of part 0 (inlet, outlet_1, ...), then those of part 1 named part2_inlet,
    part2_outlet_1, ... Block branch ids are offset so they stay unique.
    """
    verts, blocks, faces, ids, names = [], [], [], [], ["wall"]
    bpoint, bseg, bbranch, ends, kinds = [], [], [], [-1], []
    nv = nbr = 0
    for k, (bs, pmap) in enumerate(zip(parts, point_maps)):
        verts.append(bs.vertices)
        blocks.append(bs.blocks + nv)
        faces.append(bs.boundary_faces + nv)
        remap = np.zeros(len(bs.boundary_names), np.int64)
        for i, name in enumerate(bs.boundary_names[1:], start=1):
            remap[i] = len(names)
            names.append(name if k == 0 else f"part{k + 1}_{name}")
            ends.append(int(pmap[bs.endpoint_of_boundary[i]]))
        ids.append(remap[bs.boundary_ids])
        bpoint.append(np.where(bs.block_point >= 0, pmap[np.maximum(bs.block_point, 0)], -1))
        bseg.append(np.full(bs.n_blocks, -1))      # edge ids of a part are not the whole skeleton's
        bbranch.append(np.where(bs.block_branch >= 0, bs.block_branch + nbr, -1))
        kinds.append(bs.info.get("block_axis_kind", np.ones((bs.n_blocks, 3), np.int8)))
        nv += bs.n_vertices
        nbr += int(bs.block_branch.max()) + 1 if bs.n_blocks else 0
    return BlockStructure(np.concatenate(verts), np.concatenate(blocks), np.concatenate(faces),
                          np.concatenate(ids), tuple(names), np.concatenate(bpoint), np.concatenate(bseg),
                          np.concatenate(bbranch), np.asarray(ends),
                          info={"block_axis_kind": np.concatenate(kinds), "components": len(parts)})
