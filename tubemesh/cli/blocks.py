"""`tubemesh blocks SKELETON -o BLOCKS.vtu`: the coarse hex block structure."""
from __future__ import annotations

from . import Progress, add_common, emit
from ._common import (
    add_block_args,
    add_skeleton_args,
    check_block_args,
    check_skeleton_args,
    load_skeleton,
    output_paths,
    surface_and_blocks,
    write_all,
)


def register(subparsers):
    p = subparsers.add_parser("blocks", help="coarse conforming hex block structure of a skeleton",
                              description="Junction cubes, 5-block cross-sections and caps, wall vertices "
                                          "on the convolution surface. Writes the blocks (.vtu) and "
                                          "their tagged boundary quads (<output>_boundary.vtu).")
    add_skeleton_args(p)
    add_block_args(p)
    p.add_argument("-o", "--output", required=True, help="block file (.vtu, or legacy .vtk)")
    add_common(p)
    p.set_defaults(func=run)


def run(args):
    from ..vtkio.blocks_io import block_boundary_to_vtk, blocks_to_vtk
    from ..vtkio.hexmesh import write_vtu
    progress = Progress(args.quiet)
    check_skeleton_args(args)
    check_block_args(args)
    out, boundary = output_paths(args, "grid", "block structure", boundary=True)
    sk = load_skeleton(args, progress)
    frame, _, bs = surface_and_blocks(sk, args, progress)
    bs = frame.mesh_to_world(bs)
    with progress.stage("write"):                # blocks and their boundary land together
        write_all([(out, lambda tmp: write_vtu(blocks_to_vtk(bs), tmp)),
                   (boundary, lambda tmp: write_vtu(block_boundary_to_vtk(bs), tmp))])
    sj = bs.corner_scaled_jacobian()
    emit({"output": str(out), **bs.summary(), "min_scaled_jacobian": float(sj.min()),
          "seconds": progress.seconds}, args.json)
    return 0
