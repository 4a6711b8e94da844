"""`tubemesh blocks SKELETON -o BLOCKS.vtu`: the coarse hex block structure."""
from __future__ import annotations

from pathlib import Path

from . import InputError, Progress, add_common, emit
from ._common import add_block_args, add_skeleton_args, load_skeleton, surface_and_blocks


def register(subparsers):
    p = subparsers.add_parser("blocks", help="coarse conforming hex block structure of a skeleton",
                              description="Junction cubes, 5-block cross-sections and caps, wall vertices "
                                          "on the convolution surface. Writes the blocks (.vtu) and "
                                          "their tagged boundary quads (<output>_boundary.vtu).")
    add_skeleton_args(p)
    add_block_args(p)
    p.add_argument("-o", "--output", required=True, help="block file (.vtu)")
    add_common(p)
    p.set_defaults(func=run)


def run(args):
    from ..vtkio.blocks_io import block_boundary_to_vtk, blocks_to_vtk
    from ..vtkio.hexmesh import write_vtu
    progress = Progress(args.quiet)
    sk = load_skeleton(args, progress)
    surface, bs = surface_and_blocks(sk, args, progress)
    out = Path(args.output)
    with progress.stage("write"):
        write_vtu(blocks_to_vtk(bs), out)
        write_vtu(block_boundary_to_vtk(bs), out.with_name(out.stem + "_boundary.vtu"))
    sj = bs.corner_scaled_jacobian()
    emit({"output": str(out), **bs.summary(), "min_scaled_jacobian": float(sj.min()),
          "seconds": progress.seconds}, args.json)
    return 0
