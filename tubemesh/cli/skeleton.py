"""`tubemesh skeleton INPUT -o SKELETON.vtp`: skeleton with radii from a surface or image."""
from __future__ import annotations

from pathlib import Path

from .. import formats
from ..options import ReadOptions, SkeletonOptions
from ..safety import check_output_path
from . import InputError, Progress, add_common, emit
from ._common import READ_CLI
from ._options import add_options, check_options

SKELETON_CLI = ("method", "target_triangles", "spacing", "prune_length", "threshold", "label", "largest")


def register(subparsers):
    p = subparsers.add_parser(
        "skeleton", help="skeleton with radii from a vessel surface, segmentation image or centerline",
        description="Surface (STL, VTP, VTK, OBJ, PLY, VTU boundary) or segmentation image (MHA, NIfTI, "
                    "NRRD, VTI) -> curve skeleton with a Radius array by mesh contraction. Skeleton "
                    "files (SWC, CSV, JSON) and centerlines (VTP/VTK lines + radius array; VMTK's "
                    "one line per path is merged into one tree) are passed through with the checks "
                    "every skeleton gets (--repair fixes zero/NaN radii and duplicate points).")
    p.add_argument("input", help="surface, image, centerline or skeleton file")
    p.add_argument("-o", "--output", required=True, help="skeleton file (.vtp, .vtk, .swc, .csv, .json)")
    add_options(p, SkeletonOptions, ("method", "target_triangles", "spacing", "prune_length"))
    add_options(p, ReadOptions, READ_CLI)                    # for a centerline or skeleton file
    add_options(p, SkeletonOptions, ("threshold", "label", "largest"))
    p.add_argument("--strict", action="store_true",
                   help="exit 1 and write nothing if the skeleton's self-check fails (points or chords "
                        "outside the surface, surface more than a radius from the skeleton's tube, an open "
                        "end without an endpoint)")
    add_common(p)
    p.set_defaults(func=run)
    return p


def check_skeleton_command_args(args):
    """Options and output path before any work (exit 2)."""
    if not Path(args.input).is_file():
        raise InputError(f"{args.input}: no such file")
    check_options(args, SkeletonOptions, SKELETON_CLI)
    check_options(args, ReadOptions, READ_CLI)
    if args.radius_array is not None and not args.radius_array.strip():
        raise InputError("--radius-array must name a point array, got an empty string")
    return check_output_path(args.output, "skeleton", inputs=[args.input], what="skeleton")


def read_input(path):
    """(data, kind) of a surface, image, centerline or skeleton file: kind "skeleton" (data a
    Skeleton, not yet checked) for SWC / CSV / JSON, "centerline" (vtkPolyData) for polylines
    without polygons, whatever their arrays (without a radius array that is the error, not "the
    surface has no polygons"), "image" (vtkImageData), "surface" (vtkPolyData triangles)."""
    from ..vtkio.extraction_io import is_centerline
    from ..vtkio.skeleton_io import read_polydata, read_skeleton
    from ..vtkio.surface_io import is_image_file, read_image, read_surface
    if is_image_file(path):
        return read_image(path), "image"
    if formats.suffix_of(path) in formats.suffixes("skeleton", "read") and \
            formats.suffix_of(path) not in formats.FORMATS["polydata"]:
        return read_skeleton(path), "skeleton"
    data = read_polydata(path) if path.suffix.lower() in (".vtp", ".vtk") else None
    if data is not None and (is_centerline(data) or (data.GetNumberOfLines() and not data.GetNumberOfPolys())):
        return data, "centerline"
    return read_surface(path), "surface"


def read_input_stage(path, progress) -> tuple:
    """read_input in the "read" stage: (data, kind); a file that is no skeleton input exits 2
    naming it."""
    from ..skeleton import SkeletonError
    from ._common import prefixed
    with progress.stage("read"):
        try:
            return read_input(path)
        except SkeletonError as exc:
            raise InputError(prefixed(path, exc)) from None


def extracted(data, path, progress, **options) -> tuple:
    """(Skeleton, info) extracted from a surface or image (vtkio.extraction_io.extract_skeleton
    with these options) in the "skeleton" stage, its warnings printed; a failure exits 2 naming
    the file."""
    from ..skeleton import SkeletonError
    from ..vtkio.extraction_io import extract_skeleton
    from ._common import prefixed
    info = {}
    with progress.stage("skeleton"):
        try:
            sk = extract_skeleton(data, info=info, name=path.stem, **options)
        except SkeletonError as exc:
            raise InputError(prefixed(path, exc)) from None
    for text in info.pop("warnings", []):
        progress.warning(f"{path}: {text}")
    return sk, info


def passed_through(data, kind, args, path, progress):
    """(Skeleton, summary entries) of a skeleton file or centerline: the checks every skeleton
    gets, after the repair if --repair (its changes a warning and "repaired" in the summary)."""
    from ..repair import checked_skeleton
    from ..vtkio.skeleton_io import polydata_to_skeleton
    sk = data if kind == "skeleton" else polydata_to_skeleton(data, args.radius_array, name=path.stem)
    sk, report = checked_skeleton(sk, args.repair)
    if report.changed:
        progress.warning(f"{path}: {report.message()}")
    return sk, ({"repaired": report.summary()} if args.repair else {})


def run(args):
    from ..skeleton import SkeletonError
    from ..vtkio.skeleton_io import write_skeleton
    from ._common import prefixed, write_all

    progress = Progress(args.quiet)
    path = Path(args.input)
    out = check_skeleton_command_args(args)
    data, kind = read_input_stage(path, progress)
    if kind in ("skeleton", "centerline"):
        with progress.stage(kind):
            try:
                sk, info = passed_through(data, kind, args, path, progress)
            except SkeletonError as exc:
                raise InputError(prefixed(path, exc)) from None
    else:
        sk, info = extracted(data, path, progress, target_triangles=args.target_triangles, spacing=args.spacing,
                             prune_length=args.prune_length, threshold=args.threshold, label=args.label,
                             largest=args.largest, method=args.method)
    failed = args.strict and info.get("check_passed") is False
    if not failed:             # --strict never writes a skeleton that fails its check
        with progress.stage("write"):
            write_all([(out, lambda tmp: write_skeleton(sk, tmp))])
    summary = {"input": str(path), "kind": kind, "output": None if failed else str(args.output), **sk.summary()}
    summary.update({k: v for k, v in info.items() if k != "area_history"})
    summary["seconds"] = progress.seconds
    emit(summary, args.json)
    if failed:
        progress.warning(f"--strict: the skeleton's self-check failed; {out} not written")
    return 1 if failed else 0
