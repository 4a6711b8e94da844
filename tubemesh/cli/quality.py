"""`tubemesh quality MESH.vtu [--json] [--strict]`: element quality of a hex mesh file.

Prints min / p5 / median / max of scaled_jacobian, min_det_j, jacobian_ratio and skewness
(definitions in tubemesh.quality) and the verdicts of the validity certificate (Bernstein
bounds of det J, tubemesh.validity): certified valid, certified invalid (det J <= 0 found) and
uncertain. Also checks that the curved boundary does not cross itself between nodes
(tubemesh.intersections; a warning names the blocks). Exit codes: 0 ok, 1 with --strict if any
element is not certified valid (invalid or uncertain) or the boundary crosses itself (the same
test as `tubemesh mesh --strict`), 2 bad input (missing file, not an unstructured grid, non-hex
cells, a file VTK cannot parse).
"""
from __future__ import annotations

import math
from pathlib import Path

from . import InputError, Progress, add_common, emit


def register(subparsers):
    p = subparsers.add_parser(
        "quality", help="element quality of a hex / Lagrange-hex mesh (.vtu or legacy .vtk)",
        description=__doc__.split("\n\n", 1)[1])
    p.add_argument("mesh", metavar="MESH.vtu", help="VTK unstructured grid of hexahedra (.vtu, .vtk)")
    p.add_argument("--strict", action="store_true",
                   help="exit 1 if any element is not certified valid (invalid or uncertain) or the boundary "
                        "crosses itself (as mesh --strict)")
    add_common(p)
    p.set_defaults(func=run)
    return p


def _finite(x):
    return x if isinstance(x, float) and math.isfinite(x) else (None if isinstance(x, float) else x)


def run(args) -> int:
    path = Path(args.mesh)
    if not path.is_file():
        raise InputError(f"no such mesh file: {path}")
    progress = Progress(args.quiet)
    from ..hexmesh import MeshError  # vtk is imported only when the command runs
    from ..intersections import self_intersections
    from ..quality import METRICS, element_quality, quality_report, validity_warning
    from ..vtkio.arrays import points_of
    from ..vtkio.hexmesh import read_vtu, vtk_to_hexmesh
    from .mesh import crossing_warning
    with progress.stage("read"):
        try:
            grid = read_vtu(path)
            mesh = vtk_to_hexmesh(grid)           # cells in tubemesh order and cell arrays (BlockId)
            cells, p = mesh.cells, mesh.order
        except (MeshError, ValueError, OSError) as exc:
            raise InputError(f"{path.name}: {str(exc).splitlines()[0] if str(exc) else type(exc).__name__}")
    with progress.stage("quality"):
        q = element_quality(points_of(grid), cells, p)
    with progress.stage("intersections"):
        crossings = self_intersections(mesh)      # boundary = faces of one element only
    rep = quality_report(q)
    summary = {"mesh": str(path), **rep, "wall_self_intersections": crossings.count, "seconds": progress.seconds}
    if args.json:
        summary = {k: ({m: _finite(v) for m, v in val.items()} if isinstance(val, dict) and k != "seconds"
                       else _finite(val)) for k, val in summary.items()}   # strict JSON: -inf -> null
        emit(summary, True)
    else:
        print(f"mesh: {path}  elements: {rep['elements']}  order: {rep['order']}  certified valid: "
              f"{rep['certified_valid']}  invalid: {rep['certified_invalid']}  uncertain: {rep['uncertain']}  "
              f"jacobian_ratio_min: {rep['jacobian_ratio_min']:.6g}")
        print(f"{'metric':<16}{'min':>12}{'p5':>12}{'median':>12}{'max':>12}")
        for m in METRICS:
            s = rep[m]
            print(f"{m:<16}" + "".join(f"{s[k]:>12.6g}" for k in ("min", "p5", "median", "max")))
    if crossings.count:
        crossing_warning(crossings)
    if q.n_invalid:
        progress.warning(validity_warning(q))
    if args.strict and (rep["invalid"] or crossings.count):
        progress.message(f"{rep['invalid']} element(s) not certified valid, {crossings.count} boundary "
                         "self-intersection(s) (--strict)")
        return 1
    return 0
