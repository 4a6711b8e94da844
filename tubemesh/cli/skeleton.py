"""`tubemesh skeleton INPUT -o SKELETON.vtp`: skeleton with radii from a surface or image."""
from __future__ import annotations

from pathlib import Path

from . import InputError, Progress, add_common, emit


def register(subparsers):
    p = subparsers.add_parser(
        "skeleton", help="skeleton with radii from a vessel surface, segmentation image or centerline",
        description="Surface (STL, VTP, VTK, OBJ, PLY, VTU boundary) or segmentation image (MHA, NIfTI, "
                    "NRRD, VTI) -> curve skeleton with a Radius array by mesh contraction. VMTK "
                    "centerlines (lines + radius array) are passed through.")
    p.add_argument("input", help="surface, image or centerline file")
    p.add_argument("-o", "--output", required=True, help="skeleton file (.vtp, .vtk, .swc, .csv, .json)")
    p.add_argument("--target-triangles", type=int, default=10000,
                   help="decimate larger surfaces to about this many triangles (0: never; default 10000)")
    p.add_argument("--spacing", type=float, default=1.0, help="point spacing in local radii (default 1)")
    p.add_argument("--prune-length", type=float, default=1.0,
                   help="remove terminal branches sticking out less than this many radii (default 1)")
    p.add_argument("--threshold", type=float, default=None, help="iso-value for images (level set: 0)")
    p.add_argument("--label", type=int, default=None, help="label value to extract from a label image")
    add_common(p)
    p.set_defaults(func=run)
    return p


def run(args):
    from ..filters.skeleton_from_surface import extract_skeleton, is_centerline
    from ..skeleton import SkeletonError
    from ..vtkio.skeleton_io import read_polydata, write_skeleton
    from ..vtkio.surface_io import is_image_file, read_image, read_surface

    progress = Progress(args.quiet)
    path = Path(args.input)
    if not path.exists():
        raise InputError(f"{path}: no such file")
    if args.spacing <= 0:
        raise InputError(f"--spacing must be > 0 (got {args.spacing})")
    info = {}
    with progress.stage("read"):
        if is_image_file(path):
            data = read_image(path)
            kind = "image"
        else:
            data = read_polydata(path) if path.suffix.lower() in (".vtp", ".vtk") else None
            if data is not None and is_centerline(data):
                kind = "centerline"
            else:
                data = read_surface(path)
                kind = "surface"
    with progress.stage("skeleton" if kind != "centerline" else "centerline"):
        try:
            sk = extract_skeleton(data, args.target_triangles, args.spacing, args.prune_length,
                                  args.threshold, args.label, info=info, name=path.stem)
        except SkeletonError as exc:
            raise InputError(str(exc)) from None
    with progress.stage("write"):
        write_skeleton(sk, args.output)
    summary = {"input": str(path), "kind": kind, "output": str(args.output), **sk.summary()}
    summary.update({k: v for k, v in info.items() if k != "area_history"})
    summary["seconds"] = progress.seconds
    emit(summary, args.json)
    return 0
