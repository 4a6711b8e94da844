"""`tubemesh surface SKELETON -o SURFACE.vtp`: the convolution iso-surface of a skeleton."""
from __future__ import annotations

from ..options import SurfaceOptions
from ..safety import check_output_path
from . import Progress, add_common, emit
from ._common import add_skeleton_args, check_skeleton_args, load_skeleton, output_paths, write_all
from ._options import add_options, check_options, options_of


def register(subparsers):
    p = subparsers.add_parser("surface", help="convolution surface of a skeleton as triangles",
                              description="Sample the radius-controlled convolution field of a skeleton "
                                          "on a grid and contour it (VTP/STL/VTK by extension).")
    add_skeleton_args(p)
    p.add_argument("-o", "--output", required=True, help="surface file (.vtp, .stl, .vtk)")
    add_options(p, SurfaceOptions, ("sample_spacing",))
    p.add_argument("--field", default=None, help="also write the sampled field as .vti")
    add_common(p)
    p.set_defaults(func=run)


def check_surface_args(args) -> list:
    """Options and output paths before any work (exit 2): --spacing is a world length, >= 0."""
    check_skeleton_args(args)
    check_options(args, SurfaceOptions, ("sample_spacing",))
    outs = output_paths(args, "polydata", "surface")
    if args.field:
        outs.append(check_output_path(args.field, "image", inputs=[args.skeleton], what="sampled field",
                                      option="--field"))
    return outs


def run(args):
    from ..vtkio.contour import contour_skeleton
    from ..vtkio.errors import one_line_errors
    from ..vtkio.image import write_image
    from ..vtkio.skeleton_io import write_polydata
    progress = Progress(args.quiet)
    outs = check_surface_args(args)
    sk = load_skeleton(args, progress)
    with progress.stage("surface"):
        # samples and contours in the local frame; an empty surface is an error there, not an output
        with one_line_errors(str(args.skeleton)):
            c = contour_skeleton(sk, options_of_surface(args))
        surf = c.surface
    writers = [(outs[0], lambda tmp: write_polydata(surf, tmp))]
    if args.field:
        writers.append((outs[1], lambda tmp: write_image(c.field, tmp)))
    with progress.stage("write"):
        write_all(writers)
    emit({"output": args.output, "triangles": surf.GetNumberOfCells(), "points": surf.GetNumberOfPoints(),
          "seconds": progress.seconds}, args.json)
    return 0


def options_of_surface(args) -> SurfaceOptions:
    """The SurfaceOptions of the parsed arguments (--iso, --spacing; the spec's defaults otherwise)."""
    return SurfaceOptions(**options_of(args, SurfaceOptions, ("iso", "sample_spacing")))
