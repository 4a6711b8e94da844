"""`tubemesh demo [-o DIR]`: the whole pipeline on the aortic-arch skeleton shipped in the package."""
from __future__ import annotations

import json
from pathlib import Path

from . import InputError, Progress, add_common, emit


def register(subparsers):
    p = subparsers.add_parser(
        "demo", help="run the whole pipeline on the bundled aorta example",
        description="Skeleton -> convolution surface -> block structure -> order-3 hex mesh -> quality, "
                    "on a synthetic aortic arch with three branches shipped with tubemesh. Writes "
                    "skeleton.vtp, surface.vtp, blocks.vtu, mesh.vtu, mesh_boundary.vtu, mesh.msh, "
                    "quality.json and mesh.png into DIR.")
    p.add_argument("-o", "--output", default="tubemesh_demo", help="output folder (default tubemesh_demo)")
    p.add_argument("--example", default="aorta_demo", choices=("aorta_demo", "bifurcation_demo"))
    p.add_argument("--order", type=int, default=3)
    p.add_argument("--elements", type=int, default=2)
    p.add_argument("--grading", type=float, default=0.3)
    p.add_argument("--no-picture", action="store_true", help="skip the offscreen PNG")
    add_common(p)
    p.set_defaults(func=run)


def example_path(name: str) -> Path:
    path = Path(__file__).resolve().parents[1] / "data" / f"{name}.csv"
    if not path.exists():
        raise InputError(f"bundled example {path} is missing from the installation")
    return path


def run(args):
    from .. import pipeline
    from ..filters.convolution_source import ConvolutionSurfaceSource
    from ..quality import element_quality, quality_report, validity_counts, validity_warning
    from ..vtkio.blocks_io import blocks_to_vtk
    from ..vtkio.hexmesh import hexmesh_to_vtk, write_vtu
    from ..vtkio.skeleton_io import read_skeleton, skeleton_to_polydata, write_polydata, write_skeleton
    from ..intersections import self_intersections
    from .mesh import crossing_warning, optimisation_summary, write_mesh
    progress = Progress(args.quiet)
    out = Path(args.output)
    out.mkdir(parents=True, exist_ok=True)
    with progress.stage("skeleton"):
        sk = read_skeleton(example_path(args.example)).validate()
        write_skeleton(sk, out / "skeleton.vtp")
    with progress.stage("surface"):
        surface = pipeline.convolution_surface(sk)
        src = ConvolutionSurfaceSource()
        src.SetInputDataObject(0, skeleton_to_polydata(sk))
        src.Update()
        write_polydata(src.GetOutputDataObject(0), out / "surface.vtp")
    with progress.stage("blocks"):
        bs = pipeline.block_structure(sk, surface)
        write_vtu(blocks_to_vtk(bs), out / "blocks.vtu")
    with progress.stage("mesh"):
        from ..mesher import mesh_blocks
        fallback = {}
        mesh = mesh_blocks(bs, surface, order=args.order, elements=args.elements, grading=args.grading,
                           report=fallback)
        write_mesh(mesh, out / "mesh.vtu")
        if mesh.order <= 9:
            write_mesh(mesh, out / "mesh.msh")
    with progress.stage("quality"):
        q = element_quality(mesh)
        report = quality_report(q)
        crossings = self_intersections(mesh, blocks=bs)
        report["wall_self_intersections"] = crossings.count
        (out / "quality.json").write_text(json.dumps(report, indent=2, default=float))
    picture = None
    if not args.no_picture:
        with progress.stage("picture"):
            from ..vtkio.arrays import to_vtk_array
            from ..vtkio.render import render_png
            grid = hexmesh_to_vtk(mesh)
            grid.GetCellData().AddArray(to_vtk_array(q.scaled_jacobian, "ScaledJacobian"))
            picture = out / "mesh.png"
            render_png(picture, [{"data": grid, "array": "ScaledJacobian", "range": (0, 1)}])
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
