"""`tubemesh demo [-o DIR]`: the whole pipeline on the aortic-arch skeleton shipped in the package."""
from __future__ import annotations

import json
from pathlib import Path

from ..options import MeshOptions
from ..safety import check_writable_dir
from . import InputError, Progress, add_common, emit
from ._common import write_all
from ._options import add_options, check_options, options_of

#: the MeshOptions fields the demo takes, and its own defaults for them (an order-3 mesh)
DEMO_CLI = ("order", "elements", "grading")
DEMO_DEFAULTS = {"order": 3, "elements": 2, "grading": 0.3}


def register(subparsers):
    p = subparsers.add_parser(
        "demo", help="run the whole pipeline on the bundled aorta example",
        description="Skeleton -> convolution surface -> block structure -> order-3 hex mesh -> quality, "
                    "on a synthetic aortic arch with three branches shipped with tubemesh. Writes "
                    "skeleton.vtp, surface.vtp, blocks.vtu, mesh.vtu, mesh_boundary.vtu, mesh.msh, "
                    "quality.json and mesh.png into DIR.")
    p.add_argument("-o", "--output", default="tubemesh_demo", help="output folder (default tubemesh_demo)")
    p.add_argument("--example", default="aorta_demo", choices=("aorta_demo", "bifurcation_demo"))
    add_options(p, MeshOptions, DEMO_CLI, defaults=DEMO_DEFAULTS)
    p.add_argument("--no-picture", action="store_true", help="skip the offscreen PNG")
    add_common(p)
    p.set_defaults(func=run)


def example_path(name: str) -> Path:
    path = Path(__file__).resolve().parents[1] / "data" / f"{name}.csv"
    if not path.exists():
        raise InputError(f"bundled example {path} is missing from the installation")
    return path


def check_demo_args(args) -> Path:
    """Options and the output folder before any work (exit 2): the folder may exist (a
    directory) or be created under a writable one."""
    check_options(args, MeshOptions, DEMO_CLI)
    out = Path(args.output)
    if out.exists() and not out.is_dir():
        raise InputError(f"-o {out}: is a file, not a folder")
    existing = next(p for p in [out, *out.parents] if p.exists() or p == Path("."))
    check_writable_dir(existing, option=f"-o {out}")
    return out


def run(args):
    from .. import pipeline
    from ..intersections import self_intersections
    from ..quality import element_quality, quality_report, validity_counts, validity_warning
    from ..vtkio.skeleton_io import read_skeleton
    from .mesh import crossing_warning, optimisation_summary
    progress = Progress(args.quiet)
    out = check_demo_args(args)
    with progress.stage("skeleton"):
        sk = read_skeleton(example_path(args.example)).validate()
    result = pipeline.mesh_skeleton(sk, stage=progress.stage, **options_of(args, MeshOptions, DEMO_CLI))
    mesh, bs, fallback = result.mesh, result.blocks, result.report
    with progress.stage("quality"):
        q = element_quality(mesh)
        report = quality_report(q)
        crossings = self_intersections(mesh, blocks=bs)
        report["wall_self_intersections"] = crossings.count
    with progress.stage("write"):                # every file lands, or none (and no earlier one changes)
        out.mkdir(parents=True, exist_ok=True)
        write_all(demo_writers(out, sk, bs, mesh, q, report, picture=not args.no_picture, surface=result.surface))
    picture = None if args.no_picture else out / "mesh.png"
    summary = {"output": str(out), "skeleton": sk.summary(), "blocks": bs.n_blocks, "elements": mesh.n_cells,
               "nodes": mesh.n_points, "order": mesh.order, "min_scaled_jacobian": float(q.scaled_jacobian.min()),
               "invalid_elements": int(q.n_invalid), **validity_counts(q),
               "wall_self_intersections": crossings.count, "optimisation": optimisation_summary(fallback),
               "picture": str(picture) if picture else None,
               "seconds": progress.seconds}
    emit(summary, args.json)
    if q.n_invalid:
        progress.warning(validity_warning(q))
    if crossings.count:
        crossing_warning(crossings)
    return 0


def demo_writers(out: Path, sk, bs, mesh, q, report, picture=True, surface=None) -> list:
    """[(path, write(tmp_path))] of every demo file. surface.vtp is contoured as the
    ConvolutionSurfaceSource filter does (vtkio.contour), from surface (the pipeline's
    frame.WorldSurface, so it is built once) if given."""
    from ..gmsh_io import HEX_TYPES
    from ..options import SurfaceOptions
    from ..vtkio.blocks_io import blocks_to_vtk
    from ..vtkio.contour import contour_skeleton
    from ..vtkio.errors import one_line_errors
    from ..vtkio.hexmesh import write_vtu
    from ..vtkio.skeleton_io import write_polydata, write_skeleton
    from .mesh import mesh_writers
    with one_line_errors("surface"):
        contour = contour_skeleton(sk, SurfaceOptions(), surface=surface)
    writers = [(out / "skeleton.vtp", lambda tmp: write_skeleton(sk, tmp)),
               (out / "surface.vtp", lambda tmp: write_polydata(contour.surface, tmp)),
               (out / "blocks.vtu", lambda tmp: write_vtu(blocks_to_vtk(bs), tmp)),
               *mesh_writers(mesh, out / "mesh.vtu")]
    if mesh.order in HEX_TYPES:
        writers += mesh_writers(mesh, out / "mesh.msh")
    writers.append((out / "quality.json",
                    lambda tmp: Path(tmp).write_text(json.dumps(report, indent=2, default=float))))
    if picture:
        writers.append((out / "mesh.png", lambda tmp: _picture(mesh, q, tmp)))
    return writers


def _picture(mesh, q, path):
    from ..vtkio.arrays import to_vtk_array
    from ..vtkio.hexmesh import hexmesh_to_vtk
    from ..vtkio.render import render_png
    grid = hexmesh_to_vtk(mesh)
    grid.GetCellData().AddArray(to_vtk_array(q.scaled_jacobian, "ScaledJacobian"))
    render_png(path, [{"data": grid, "array": "ScaledJacobian", "range": (0, 1)}])
