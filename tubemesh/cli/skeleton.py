"""`tubemesh skeleton INPUT -o SKELETON.vtp`: skeleton with radii from a surface or image."""
from __future__ import annotations

from pathlib import Path

from ..options import ReadOptions, SkeletonOptions
from ..safety import check_output_path
from . import InputError, Progress, add_common, emit
from ._options import add_options, check_options

SKELETON_CLI = ("method", "target_triangles", "spacing", "prune_length", "threshold", "label")


def register(subparsers):
    p = subparsers.add_parser(
        "skeleton", help="skeleton with radii from a vessel surface, segmentation image or centerline",
        description="Surface (STL, VTP, VTK, OBJ, PLY, VTU boundary) or segmentation image (MHA, NIfTI, "
                    "NRRD, VTI) -> curve skeleton with a Radius array by mesh contraction. VMTK "
                    "centerlines (lines + radius array) are passed through.")
    p.add_argument("input", help="surface, image or centerline file")
    p.add_argument("-o", "--output", required=True, help="skeleton file (.vtp, .vtk, .swc, .csv, .json)")
    add_options(p, SkeletonOptions, ("method", "target_triangles", "spacing", "prune_length"))
    add_options(p, ReadOptions, ("radius_array",))           # for a centerline
    add_options(p, SkeletonOptions, ("threshold", "label"))
    add_common(p)
    p.set_defaults(func=run)
    return p


def check_skeleton_command_args(args):
    """Options and output path before any work (exit 2)."""
    if not Path(args.input).is_file():
        raise InputError(f"{args.input}: no such file")
    check_options(args, SkeletonOptions, SKELETON_CLI)
    if args.radius_array is not None and not args.radius_array.strip():
        raise InputError("--radius-array must name a point array, got an empty string")
    return check_output_path(args.output, "skeleton", inputs=[args.input], what="skeleton")


def read_input(path):
    """(data, kind) of a surface, image or centerline file. Polylines without polygons are a
    centerline, whatever their arrays: without a radius array that is the error (not "the
    surface has no polygons")."""
    from ..vtkio.extraction_io import is_centerline
    from ..vtkio.skeleton_io import read_polydata
    from ..vtkio.surface_io import is_image_file, read_image, read_surface
    if is_image_file(path):
        return read_image(path), "image"
    data = read_polydata(path) if path.suffix.lower() in (".vtp", ".vtk") else None
    if data is not None and (is_centerline(data) or (data.GetNumberOfLines() and not data.GetNumberOfPolys())):
        return data, "centerline"
    return read_surface(path), "surface"


def run(args):
    from ..skeleton import SkeletonError
    from ..vtkio.extraction_io import extract_skeleton
    from ..vtkio.skeleton_io import polydata_to_skeleton, write_skeleton
    from ._common import prefixed, write_all

    progress = Progress(args.quiet)
    path = Path(args.input)
    out = check_skeleton_command_args(args)
    info = {}
    with progress.stage("read"):
        data, kind = read_input(path)
    with progress.stage("skeleton" if kind != "centerline" else "centerline"):
        try:
            if kind == "centerline":
                sk = polydata_to_skeleton(data, args.radius_array, name=path.stem).validate()
            else:
                sk = extract_skeleton(data, args.target_triangles, args.spacing, args.prune_length,
                                      args.threshold, args.label, info=info, name=path.stem,
                                      method=args.method)
        except SkeletonError as exc:
            raise InputError(prefixed(path, exc)) from None
    with progress.stage("write"):
        write_all([(out, lambda tmp: write_skeleton(sk, tmp))])
    summary = {"input": str(path), "kind": kind, "output": str(args.output), **sk.summary()}
    summary.update({k: v for k, v in info.items() if k != "area_history"})
    summary["seconds"] = progress.seconds
    emit(summary, args.json)
    return 0
