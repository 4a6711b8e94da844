"""`tubemesh mesh SKELETON -o OUT.vtu`: the graded high-order hex mesh of a skeleton."""
from __future__ import annotations

from pathlib import Path

from ..options import MeshOptions, WallOptions
from . import InputError, Progress, add_common, emit
from ._common import (
    add_block_args,
    add_skeleton_args,
    boundary_path,
    check_block_args,
    check_skeleton_args,
    load_skeleton,
    mesh_stages,
    output_paths,
    write_all,
)
from ._options import add_options, check_options, options_of

#: the MeshOptions fields `tubemesh mesh` takes (in --help order)
MESH_CLI = ("order", "elements", "grading", "grading_kind", "geometry_order", "wall_nodes", "core_turn",
            "optimise_below", "fallback", "quality_floor", "optimise")


def register(subparsers):
    p = subparsers.add_parser(
        "mesh", help="graded conforming high-order hex mesh of a skeleton",
        description="Skeleton -> convolution surface -> block structure -> Lagrange hex mesh. "
                    "OUT.vtu gets VTK_LAGRANGE_HEXAHEDRON cells (BlockId, BranchId) and "
                    "OUT_boundary.vtu the tagged boundary quads (wall, inlet, outlet_k); an OUT "
                    "ending in .msh writes Gmsh MSH 4.1 with physical groups instead.",
        epilog="example: tubemesh mesh aorta.vtp -o aorta.vtu --order 3 --elements 2 --grading 0.5")
    add_skeleton_args(p)
    add_block_args(p)
    p.add_argument("-o", "--output", required=True, help="mesh file (.vtu, .vtk legacy 5.1, or .msh)")
    add_options(p, MeshOptions, MESH_CLI)
    add_options(p, WallOptions, ("wall", "lumen"))
    p.add_argument("--strict", action="store_true",
                   help="exit 1 and write nothing if any element is not certified valid (invalid or uncertain) "
                        "or the boundary crosses itself")
    add_common(p)
    p.set_defaults(func=run)


def check_mesh_args(args) -> list:
    """Every option and the output path(s), before any work: exit 2 naming the option."""
    from ..gmsh_io import HEX_TYPES
    check_skeleton_args(args)
    check_block_args(args)
    check_options(args, MeshOptions, MESH_CLI)
    check_options(args, WallOptions, ("wall", "lumen"))
    if args.lumen is not None and not Path(args.lumen).is_file():
        raise InputError(f"--lumen {args.lumen}: no such file")
    msh = Path(args.output).suffix.lower() == ".msh"
    if msh and args.order not in HEX_TYPES:    # refused now, not after minutes of meshing
        raise InputError(f"--order {args.order}: Gmsh .msh has hexahedra of order "
                         f"{min(HEX_TYPES)}..{max(HEX_TYPES)} only; write .vtu for order {args.order}")
    return output_paths(args, "mesh", "mesh", boundary=not msh)


def run(args):
    progress = Progress(args.quiet)
    summary, code = mesh_summary(args, progress)
    emit(summary, args.json)
    return code


def mesh_summary(args, progress) -> tuple:
    """Mesh one skeleton as `tubemesh mesh` does (checks, stages, atomic write, warnings on stderr):
    (summary dict, exit code 0 or 1). Bad input raises (InputError etc., exit 2 in main); a
    ValidityError refusal is exit code 1 with the summary's "error"."""
    from ..intersections import self_intersections
    from ..mesher.core import ValidityError
    from ..quality import element_quality, validity_counts
    from ..wall_fidelity import mesh_wall_deviation
    out = check_mesh_args(args)[0]
    sk, lumen = skeleton_and_lumen(args, progress)
    mesh_options = options_of(args, MeshOptions, MESH_CLI)
    if lumen is not None:
        mesh_options["lumen"] = read_lumen(lumen, progress)
    try:
        result = mesh_stages(sk, args, progress, mesh_options)
    except ValidityError as exc:
        # a refusal, not a usage error: the block and skeleton point, and nothing written
        Progress.warning(f"tubemesh mesh: {exc}")
        return {"output": None, "error": str(exc), "seconds": progress.seconds}, 1
    mesh, bs, report = result.mesh, result.blocks, result.report
    if mesh.n_cells == 0:
        raise InputError(f"{args.skeleton}: the mesh has no elements; nothing written")
    with progress.stage("quality"):
        q = element_quality(mesh)
    with progress.stage("intersections"):
        crossings = self_intersections(mesh, blocks=bs)
    with progress.stage("wall deviation"):
        strays = mesh_wall_deviation(mesh, result.wall, bs.block_point, result.skeleton.radii,
                                     mesh_options.get("wall_nodes", MeshOptions.wall_nodes))
    failed = args.strict and bool(q.n_invalid or crossings.count)
    if not failed:               # --strict never writes a mesh it fails (an earlier file is kept)
        with progress.stage("write"):
            write_mesh(mesh, out)
    summary = {"output": None if failed else str(out), "blocks": bs.n_blocks, "elements": mesh.n_cells, "nodes": mesh.n_points,
               "order": mesh.order, "elements_per_block": report.get("elements_per_block"),
               "wall": "lumen" if "lumen" in mesh_options else "convolution",
               "min_scaled_jacobian": float(q.scaled_jacobian.min()),
               "invalid_elements": int(q.n_invalid), **validity_counts(q),
               "wall_self_intersections": crossings.count, "wall_deviation": strays.summary(), **mesh.summary(),
               "optimisation": optimisation_summary(report), "fallback": fallback_summary(report),
               "seconds": progress.seconds}
    if getattr(args, "cohort", None) is not None:    # a cohort's cases share their cells: say which
        import hashlib

        import numpy as np
        summary["cells_sha1"] = hashlib.sha1(np.ascontiguousarray(mesh.cells, np.int64).tobytes()).hexdigest()
    report_warnings(report, q, crossings, progress)
    deviation_warning(strays, bs, mesh.order)
    if failed:
        progress.warning(f"--strict: {out} not written")
    return summary, 1 if failed else 0


def skeleton_and_lumen(args, progress) -> tuple:
    """(Skeleton, lumen file or None). A surface or segmentation image as input gets its skeleton
    extracted first (the defaults of `tubemesh skeleton`, its warnings printed) and, with --wall
    auto, is the lumen the wall goes on; --lumen names one for a skeleton input."""
    from .skeleton import extracted, read_input_stage
    path = Path(args.skeleton)
    lumen = args.lumen
    if path.suffix.lower() in (".swc", ".csv", ".json"):
        return load_skeleton(args, progress), (None if args.wall == "convolution" else lumen)
    data, kind = read_input_stage(path, progress)
    if kind in ("skeleton", "centerline"):
        return load_skeleton(args, progress), (None if args.wall == "convolution" else lumen)
    sk, _ = extracted(data, path, progress)
    return sk, (None if args.wall == "convolution" else (lumen or path))


def read_lumen(path, progress) -> tuple:
    """(vertices, faces) of the --lumen surface or image, all its triangles (the fit needs them)."""
    from ..vtkio.surface_io import load_triangles
    with progress.stage("read lumen"):
        try:
            return load_triangles(Path(path), 0)
        except (OSError, ValueError) as exc:
            raise InputError(f"--lumen {path}: {exc}") from None


def report_warnings(fallback, q, crossings, progress):
    """The fallback, validity and crossing lines on stderr (warnings even with --quiet)."""
    from ..quality import validity_warning
    if fallback.get("optimisation_failed"):
        Progress.warning(f"the node optimisation could not certify every element "
                         f"({fallback['optimisation_failed'].splitlines()[0]}); this mesh uses the softening "
                         f"fallback instead ({fallback.get('fallback_blocks', 0)} blocks, wall nodes off the surface by up "
                         f"to {fallback.get('max_wall_offset', 0):.3g}); without --fallback if-needed it is refused")
    elif fallback.get("fallback_blocks"):
        progress.message(fallback_message(fallback))
    if q.n_invalid:
        progress.warning(validity_warning(q))
    if crossings.count:
        crossing_warning(crossings)


#: curved wall faces farther than this share of their vessel radius from the surface between
#: their interpolation points are reported on stderr (a tube's order-2 faces stray < 1 %; linear
#: faces are chords, 35 % of the radius over a quarter circle, and are not reported)
DEVIATION_WARNING = 0.1


def deviation_warning(strays, blocks, order):
    """One stderr line when curved wall faces stray from the surface between their interpolation
    points by more than DEVIATION_WARNING of the radius (printed even with --quiet)."""
    rel = strays.relative
    over = int((rel > DEVIATION_WARNING).sum())
    if not over or order < 2:
        return
    w = strays.worst()
    b = int(strays.block[w])
    where = f" in block {b} (skeleton point {int(blocks.block_point[b])})" if b >= 0 else ""
    Progress.warning(f"the wall leaves the surface between its interpolation points on {over} face"
                     f"{'s' if over > 1 else ''} (> {DEVIATION_WARNING:.0%} of the radius): up to "
                     f"{strays.distance[w]:.3g} ({rel[w]:.0%} of the radius {strays.radius[w]:.3g}){where}")


def crossing_warning(crossings):
    """One stderr line, printed even with --quiet: a mesh whose walls cross is never silent."""
    Progress.warning(crossings.message())


def optimisation_summary(report: dict) -> dict:
    """The node optimisation's part of the mesher report: rounds, elements in the patches, nodes
    moved, largest move, iterations, the start that certified every element (coarse / bent /
    straight: tubemesh.mesher.core), how many starts were tried before it (restarts), the coarse
    level's own optimisation when a coarse start won (coarse), worst
    element, why it failed if the fallback took over, and how often the blocks were rebuilt
    adapted where it failed (block_retries, block_adaptations: pipeline.mesh_skeleton) (JSON-friendly)."""
    keys = ("optimise_rounds", "optimised_elements", "optimise_moved_nodes", "optimise_max_move",
            "optimise_iterations", "optimise_start", "optimise_restarts", "optimise_coarse", "worst_element",
            "optimisation_failed", "block_retries", "block_adaptations")
    return {k.removeprefix("optimise_"): report[k] for k in keys if k in report}


def fallback_summary(report: dict) -> dict:
    """The validity fallback's part of the mesher report without per-block arrays (JSON-friendly)."""
    return {k: v for k, v in report.items()
            if not hasattr(v, "__len__") and not k.startswith(("optimise", "block_")) and k != "worst_element"}


def fallback_message(report: dict) -> str:
    return (f"note: {report['fallback_blocks']} blocks keep only part of their wall curvature to stay valid; "
            f"{report.get('moved_wall_nodes', 0)} of {report.get('wall_nodes', 0)} wall nodes are off the surface "
            f"by up to {report.get('max_wall_offset', 0):.3g} (use --quality-floor 0 for the least, "
            "or the default --fallback never: the node optimisation keeps the wall on the surface)")


def mesh_writers(mesh, out) -> list:
    """[(path, write(tmp_path))] for a mesh (tubemesh.formats, kind "mesh"): a Gmsh .msh with
    physical groups, or the VTU / legacy VTK mesh and its <stem>_boundary.vtu (which land
    together, see write_all)."""
    from .. import formats
    out = Path(out)
    fmt = formats.find(out, "mesh", "write")
    writers = [(out, lambda tmp: fmt.write(mesh, tmp))]
    if with_boundary_file(out):
        from ..vtkio.hexmesh import boundary_to_vtk, write_vtu
        writers.append((boundary_path(out), lambda tmp: write_vtu(boundary_to_vtk(mesh), tmp)))
    return writers


def with_boundary_file(out) -> bool:
    """A mesh written by VTK (a "grid" format: .vtu, .vtk) gets its boundary quads in
    <stem>_boundary.vtu; a .msh holds them as physical groups."""
    from .. import formats
    return formats.suffix_of(out) in formats.FORMATS["grid"]


def write_mesh(mesh, out: Path):
    """Write the mesh's file(s) atomically (mesh_writers, write_all)."""
    write_all(mesh_writers(mesh, out))
