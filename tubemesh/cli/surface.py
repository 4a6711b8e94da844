"""`tubemesh surface INPUT -o SURFACE.vtp`: the convolution iso-surface of a skeleton, or the
fitted lumen the mesh wall goes on when the input is a vessel surface or segmentation image."""
from __future__ import annotations

from pathlib import Path

from ..options import SurfaceOptions, WallOptions
from ..safety import check_output_path
from . import InputError, Progress, add_common, emit
from ._common import add_skeleton_args, check_skeleton_args, output_paths, write_all
from ._options import add_options, check_options, options_of

#: --field with the fitted lumen (refused before any work where --lumen says so)
FIELD_REFUSAL = "--field: the fitted lumen has no sampled field; add --wall convolution"


def register(subparsers):
    p = subparsers.add_parser("surface", help="convolution surface of a skeleton, or the fitted lumen of a surface",
                              description="Sample the radius-controlled convolution field of a skeleton "
                                          "on a grid and contour it (VTP/STL/VTK by extension). A vessel "
                                          "surface or segmentation image as input (or --lumen) gives the "
                                          "fitted lumen the mesh wall goes on instead (`tubemesh mesh`): the "
                                          "input's triangles with their wall vertices on the fit, point array "
                                          "FitOffset (how far each moved, outward > 0); --wall convolution "
                                          "gives the convolution surface of its extracted skeleton.")
    add_skeleton_args(p)
    p.add_argument("-o", "--output", required=True, help="surface file (.vtp, .stl, .vtk)")
    add_options(p, SurfaceOptions, ("sample_spacing",))
    add_options(p, WallOptions, ("wall", "lumen"))
    p.add_argument("--field", default=None, help="also write the sampled field as .vti (convolution surface only)")
    add_common(p)
    p.set_defaults(func=run)


def check_surface_args(args) -> list:
    """Options and output paths before any work (exit 2): --spacing is a world length, >= 0."""
    check_skeleton_args(args)
    check_options(args, SurfaceOptions, ("sample_spacing",))
    check_options(args, WallOptions, ("wall", "lumen"))
    if args.lumen is not None and not Path(args.lumen).is_file():
        raise InputError(f"--lumen {args.lumen}: no such file")
    if args.field and args.lumen is not None and args.wall != "convolution":
        raise InputError(FIELD_REFUSAL)
    outs = output_paths(args, "polydata", "surface")
    if args.field:
        outs.append(check_output_path(args.field, "image", inputs=[args.skeleton], what="sampled field",
                                      option="--field"))
    return outs


def run(args):
    from ..vtkio.skeleton_io import write_polydata
    from .mesh import read_lumen, skeleton_and_lumen
    progress = Progress(args.quiet)
    outs = check_surface_args(args)
    sk, lumen = skeleton_and_lumen(args, progress)
    if lumen is not None and args.field:
        raise InputError(FIELD_REFUSAL)
    if lumen is not None:
        surf, field, wall = _fitted_lumen(sk, read_lumen(lumen, progress), progress), None, "lumen"
    else:
        (surf, field), wall = _convolution(sk, args, progress), "convolution"
    writers = [(outs[0], lambda tmp: write_polydata(surf, tmp))]
    if field is not None and args.field:
        from ..vtkio.image import write_image
        writers.append((outs[1], lambda tmp: write_image(field, tmp)))
    with progress.stage("write"):
        write_all(writers)
    emit({"output": args.output, "surface": wall, "triangles": surf.GetNumberOfCells(),
          "points": surf.GetNumberOfPoints(), "seconds": progress.seconds}, args.json)
    return 0


def _convolution(sk, args, progress) -> tuple:
    """(surface polydata, sampled field image) of the skeleton's convolution surface."""
    from ..vtkio.contour import contour_skeleton
    from ..vtkio.errors import one_line_errors
    with progress.stage("surface"):
        # samples and contours in the local frame; an empty surface is an error there, not an output
        with one_line_errors(str(args.skeleton)):
            c = contour_skeleton(sk, options_of_surface(args))
    return c.surface, c.field


def _fitted_lumen(sk, triangles, progress):
    """Polydata of pipeline.fitted_lumen: the lumen's triangles on the fit, point array FitOffset."""
    from .. import pipeline
    from ..vtkio.arrays import to_vtk_array
    from ..vtkio.surface_io import triangles_to_polydata
    with progress.stage("lumen"):
        v, offset = pipeline.fitted_lumen(sk, *triangles)
    surf = triangles_to_polydata(v, triangles[1])
    surf.GetPointData().AddArray(to_vtk_array(offset, "FitOffset"))
    return surf


def options_of_surface(args) -> SurfaceOptions:
    """The SurfaceOptions of the parsed arguments (--iso, --spacing; the spec's defaults otherwise)."""
    return SurfaceOptions(**options_of(args, SurfaceOptions, ("iso", "sample_spacing")))
