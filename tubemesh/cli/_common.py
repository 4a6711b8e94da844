"""Helpers shared by the skeleton-based subcommands."""
from __future__ import annotations

from pathlib import Path

from ..safety import one_line
from . import InputError


def add_skeleton_args(p):
    p.add_argument("skeleton", help="skeleton file (.vtp/.vtk polylines with a radius array, .swc, .csv, .json)")
    p.add_argument("--radius-array", default=None, help="name of the radius point array (default: Radius, "
                   "radius, radii, MaximumInscribedSphereRadius)")
    p.add_argument("--iso", type=float, default=0.1, help="iso value C of the convolution surface, in (0, 2); "
                   "smaller blends less at junctions (default 0.1)")


def add_block_args(p):
    p.add_argument("--inlet", type=int, default=None, help="skeleton endpoint that is the inlet "
                   "(default: the endpoint with the largest radius)")
    p.add_argument("--min-spacing", type=float, default=0.5,
                   help="minimum cross-section spacing along a branch, in radii (default 0.5)")
    p.add_argument("--min-angle", type=float, default=60.0,
                   help="branches closer than this angle (degrees) at a junction get a split junction (default 60)")
    p.add_argument("--curved-placement", action="store_true",
                   help="place the interior block vertices near junctions for the curved (order-2) blocks, "
                        "so fewer blocks need the mesher's validity fallback (slower: seconds per junction-rich case)")


def block_options(args) -> dict:
    opts = {"inlet": args.inlet, "min_spacing": args.min_spacing, "min_angle": args.min_angle}
    if getattr(args, "curved_placement", False):
        opts["curved_placement"] = {}
    return opts


def load_skeleton(args, progress):
    from ..skeleton import SkeletonError
    from ..vtkio.skeleton_io import read_skeleton
    path = Path(args.skeleton)
    if not path.exists():
        raise InputError(f"{path}: no such file")
    if not 0 < args.iso < 2:
        raise InputError(f"--iso must be in (0, 2), got {args.iso}")
    with progress.stage("read skeleton"):
        try:
            sk = read_skeleton(path, radius_array=args.radius_array).validate()
        except SkeletonError as exc:
            raise InputError(prefixed(path, exc)) from None
    if sk.n_components > 1:
        progress.message(f"{path}: {sk.n_components} disconnected parts, meshed one by one into one mesh")
    return sk


def prefixed(path, exc) -> str:
    """The exception's line, prefixed by the file unless it already names it."""
    msg = one_line(exc)
    return msg if msg.startswith(str(path)) else f"{path}: {msg}"


def surface_and_blocks(sk, args, progress):
    """Convolution surface and block structure, as stages; builder errors -> InputError."""
    from .. import pipeline
    from ..blocks import BlockStructureError
    with progress.stage("surface"):
        surface = pipeline.convolution_surface(sk, args.iso)
    with progress.stage("blocks"):
        try:
            bs = pipeline.block_structure(sk, surface, **block_options(args))
        except BlockStructureError as exc:
            raise InputError(str(exc)) from None
    return surface, bs
