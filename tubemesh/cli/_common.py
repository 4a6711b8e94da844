"""Helpers shared by the skeleton-based subcommands: arguments, their checks (run before any
work), reading the skeleton, the surface and blocks in the local frame, and atomic writes."""
from __future__ import annotations

from pathlib import Path

from ..options import BlockOptions, ReadOptions, SurfaceOptions
from ..safety import atomic_outputs, check_output_path, one_line
from . import InputError
from ._options import add_options, check_options, options_of

#: the spec fields (tubemesh.options) the skeleton-based commands take, by stage
READ_CLI = ("radius_array", "repair")
SURFACE_CLI = ("iso",)
BLOCK_CLI = ("inlet", "min_spacing", "min_angle")


def add_skeleton_args(p):
    p.add_argument("skeleton", help="skeleton file (.vtp/.vtk polylines with a radius array, .swc, .csv, .json); "
                                    "`tubemesh mesh` and `tubemesh surface` also take a vessel surface or segmentation "
                                    "image (its skeleton is extracted first, and the wall goes on it)")
    add_options(p, ReadOptions, READ_CLI)
    add_options(p, SurfaceOptions, SURFACE_CLI)


def add_block_args(p):
    add_options(p, BlockOptions, BLOCK_CLI)
    p.add_argument("--curved-placement", action="store_true",
                   help="place the interior block vertices near junctions for the curved (order-2) blocks, "
                        "so fewer blocks need the mesher's validity fallback (slower: seconds per junction-rich case)")


def check_skeleton_args(args):
    """Refuse bad skeleton-reading options (exit 2) before anything is read."""
    if not Path(args.skeleton).is_file():
        raise InputError(f"{args.skeleton}: no such file")
    if args.radius_array is not None and not args.radius_array.strip():
        raise InputError("--radius-array must name a point array, got an empty string")
    check_options(args, SurfaceOptions, SURFACE_CLI)


def check_block_args(args):
    """Refuse bad block options (exit 2). --min-spacing is in radii: dimensionless, so it keeps its
    meaning in the local frame."""
    check_options(args, BlockOptions, BLOCK_CLI)


def block_options(args) -> dict:
    """Builder keywords of the parsed block options (BlockOptions fields, --curved-placement)."""
    opts = options_of(args, BlockOptions, BLOCK_CLI)
    if getattr(args, "curved_placement", False):
        opts["curved_placement"] = {}
    if getattr(args, "cohort", None) is not None:    # set by tubemesh.batch --consistent, not a flag
        opts["cohort"] = args.cohort
    return opts


def output_paths(args, kind, what, boundary=False) -> list:
    """The output file (and its <stem>_boundary.vtu if boundary) checked before any work: known
    extension for the kind written (tubemesh.formats), writable directory, not the input."""
    out = check_output_path(args.output, kind, inputs=[args.skeleton], what=what)
    if not boundary:
        return [out]
    return [out, check_output_path(boundary_path(out), "grid", inputs=[args.skeleton], what="boundary grid")]


def boundary_path(out) -> Path:
    out = Path(out)
    return out.with_name(out.stem + "_boundary.vtu")


def load_skeleton(args, progress):
    from ..repair import checked_skeleton
    from ..skeleton import SkeletonError
    from ..vtkio.skeleton_io import read_skeleton
    path = Path(args.skeleton)
    check_skeleton_args(args)
    with progress.stage("read skeleton"):
        try:
            sk, report = checked_skeleton(read_skeleton(path, radius_array=args.radius_array), args.repair)
        except SkeletonError as exc:
            raise InputError(prefixed(path, exc)) from None
    if report.changed:
        progress.warning(f"{path}: {report.message()}")
    if sk.n_components > 1:
        progress.message(f"{path}: {sk.n_components} disconnected parts, meshed one by one into one mesh")
    return sk


def prefixed(path, exc) -> str:
    """The exception's line, prefixed by the file unless it already names it."""
    msg = one_line(exc)
    return msg if msg.startswith(str(path)) else f"{path}: {msg}"


def surface_and_blocks(sk, args, progress):
    """(frame, surface, blocks) in the skeleton's local frame (pipeline.local_surface_and_blocks),
    as stages; builder errors -> InputError. frame.mesh_to_world gives world coordinates."""
    from .. import pipeline
    from ..blocks import BlockStructureError
    try:
        frame, surface, bs = pipeline.local_surface_and_blocks(sk, args.iso, stage=progress.stage,
                                                               **block_options(args))
    except BlockStructureError as exc:
        raise InputError(str(exc)) from None
    if bs.n_blocks == 0:
        raise InputError(f"{args.skeleton}: {pipeline.EMPTY_BLOCKS}")
    return frame, surface, bs


def mesh_stages(sk, args, progress, mesh_options: dict):
    """pipeline.mesh_skeleton (the one orchestration) as CLI stages: block structure errors ->
    InputError (exit 2); a ValidityError (--fallback never) propagates. Returns the MeshResult."""
    from .. import pipeline
    from ..blocks import BlockStructureError
    try:
        return pipeline.mesh_skeleton(sk, iso=args.iso, block_options=block_options(args), stage=progress.stage,
                                      notify=progress.message, **mesh_options)
    except BlockStructureError as exc:
        msg = str(exc)
        raise InputError(f"{args.skeleton}: {msg}" if msg == pipeline.EMPTY_BLOCKS else msg) from None


def write_all(writers):
    """writers: [(path, write(tmp_path))]. Every file is written to a temporary in its folder
    first; only when all are complete are they renamed into place (safety.atomic_outputs), so a
    failed run leaves every earlier file as it was."""
    with atomic_outputs(*[path for path, _ in writers]) as temps:
        for (_, write), tmp in zip(writers, temps):
            write(tmp)
