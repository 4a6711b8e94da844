"""The whole pipeline in plain Python: skeleton -> surface -> blocks -> mesh -> quality.

Filters and the CLI call these; they hold no logic of their own.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from .options import MeshOptions, SurfaceOptions
from .skeleton import Skeleton

DEFAULT_ISO = SurfaceOptions.iso
#: mesh_skeleton's refusal of a skeleton that gives no blocks
EMPTY_BLOCKS = "the block structure is empty"
#: rebuilds of the blocks, adapted where the node optimisation could not certify the curved mesh
#: (mesh_skeleton): with 4, 12 of the 54 random trees it refused mesh with the wall on the surface
#: (tests/core/hostile_trees.py; benchmarks/README.md, hostile trees); with 10, 15 more, after 5-9:
#: 131 of 160 (a refusal costs up to 11 builds and meshes)
BLOCK_RETRIES = 10


def convolution_surface(skeleton: Skeleton, iso: float = DEFAULT_ISO,
                        quadrature_order: int = SurfaceOptions.quadrature_order, **kw):
    """Convolution surface of a skeleton whose ends are extended, so caps cut an open tube.

    Each end gets a straight extension of END_EXTENSION kernel supports (lambda = r / rho*) at
    its radius. Any extension of at least one support gives the field of an endless tube on the
    whole inner side of the cap plane (the kernel reaches lambda); the half support beyond is
    margin for points just past the plane. Longer extensions only add a phantom tube beyond the
    cap, whose field raises the surface of any vessel passing there (benchmarks/README.md,
    issue 13: the descending aorta's beside the ascending one).
    """
    from .convolution import ConvolutionSurface, rho_star
    return ConvolutionSurface(skeleton.extended_ends(END_EXTENSION / rho_star(iso)), iso=iso,
                              quadrature_order=quadrature_order, **kw)


END_EXTENSION = 1.5  # kernel supports beyond each endpoint (see convolution_surface)


def beyond_caps(skeleton: Skeleton, points, iso: float = DEFAULT_ISO):
    """(n,) float, > 0 where a point lies beyond a cap plane, in its end's extension.

    For endpoint e (outward direction d_e, radius r_e, kernel support l_e = r_e / rho*) the
    value is min(t, L_e - t, 1.5 l_e - rho) with t the distance past the cap plane, rho the
    distance from the extension's axis and L_e its length plus l_e: positive only inside the
    short cylinder that the extended end adds, so other vessels passing the cap plane nearby
    are untouched. The maximum over endpoints is returned; clip a surface at 0 to get the
    domain the mesh fills.
    """
    import numpy as np

    from .convolution import rho_star
    x = np.asarray(points, float).reshape(-1, 3)
    ends, d = skeleton.end_directions()
    out = np.full(len(x), -np.inf)
    for e, de in zip(ends, d):  # loop over skeleton endpoints, array work inside
        lam = skeleton.radii[e] / rho_star(iso)
        v = x - skeleton.points[e]
        t = v @ de
        rho = np.linalg.norm(v - t[:, None] * de, axis=1)
        out = np.maximum(out, np.minimum(np.minimum(t, (END_EXTENSION + 1) * lam - t), 1.5 * lam - rho))
    return out


def block_structure(skeleton: Skeleton, surface=None, iso: float = DEFAULT_ISO, **kw):
    """Block structure of a skeleton, projected onto its convolution surface (built if None).

    A disconnected skeleton gets one block structure per connected part (all on the surface of
    the whole skeleton), merged into one; info["components"] says how many. An `inlet` option
    then refers to the first part.
    """
    import numpy as np

    from .blocks.builder import build_block_structure
    from .blocks.merge import merge_block_structures
    if surface is None:
        surface = convolution_surface(skeleton, iso)
    if skeleton.n_components <= 1:
        return build_block_structure(skeleton, surface, **kw)
    parts, maps = [], []
    for c in range(skeleton.n_components):
        keep = np.flatnonzero(skeleton.component_labels == c)
        opts = dict(kw) if c == 0 else {**kw, "inlet": None}
        if c == 0 and kw.get("inlet") is not None:
            opts["inlet"] = int(np.flatnonzero(keep == kw["inlet"])[0]) if kw["inlet"] in keep else -1
        parts.append(build_block_structure(skeleton.component(c), surface, **opts))
        maps.append(keep)
    return merge_block_structures(parts, maps).validate()


def local_surface_and_blocks(skeleton: Skeleton, iso: float = DEFAULT_ISO, seconds: dict | None = None,
                             stage=None, **block_options):
    """(frame, surface, blocks) of a skeleton, computed in its local frame (tubemesh.frame).

    surface and blocks are in local coordinates (mesh them with mesher.mesh_blocks, then
    frame.mesh_to_world the result); block options are dimensionless (radii, degrees) and pass
    unchanged. Results are invariant to translating and uniformly scaling the skeleton.
    seconds: optional dict, filled with the seconds of the "surface" and "blocks" stages.
    stage: optional callable name -> context manager wrapped around each stage (CLI progress).
    """
    from contextlib import nullcontext

    from .frame import LocalFrame
    seconds = {} if seconds is None else seconds
    stage = stage or (lambda name: nullcontext())
    frame = LocalFrame.of(skeleton)
    local = frame.skeleton(skeleton)
    t = time.perf_counter()
    with stage("surface"):
        surface = convolution_surface(local, iso)
    seconds["surface"] = time.perf_counter() - t
    t = time.perf_counter()
    with stage("blocks"):
        blocks = block_structure(local, surface, **block_options)
    seconds["blocks"] = time.perf_counter() - t
    return frame, surface, blocks


@dataclass(frozen=True)
class MeshResult:
    """What mesh_skeleton returns, all in world coordinates.

    mesh: HexMesh; blocks: BlockStructure; surface: frame.WorldSurface (its .local is the
    ConvolutionSurface in the skeleton's local frame); seconds: {stage: s} ("surface", "blocks",
    "mesh"); report: mesh_blocks' report (node optimisation, fallback; lengths in world units);
    wall: frame.WorldSurface the wall nodes were put on (the convolution surface, or the
    patient's lumen), None when not known; skeleton: the Skeleton the blocks were built on (with
    a lumen, its ends moved into the lumen's cap planes: blocks.block_point indexes it).
    Unpacks as (mesh, blocks, surface, seconds), as mesh_skeleton's former tuple did.
    """

    mesh: object
    blocks: object
    surface: object
    seconds: dict
    report: dict = field(default_factory=dict)
    wall: object = None
    skeleton: object = None

    def __iter__(self):
        return iter((self.mesh, self.blocks, self.surface, self.seconds))


def lumen_surface(frame, local_skeleton, vertices, faces):
    """LumenSurface of a triangle surface given in world coordinates (open ends capped for the
    orientation), in frame's local coordinates (where the blocks and the mesher work), without
    the flat caps at the skeleton's ends (tubemesh.lumen.end_cap_faces)."""
    from .extraction import InsideTest, cap_boundary_loops
    from .lumen import LumenSurface, end_cap_faces
    v, f, _, _ = cap_boundary_loops(frame.to_local(np.asarray(vertices, float)), faces)
    return LumenSurface(v, f, InsideTest(v, f), wall=~end_cap_faces(v, f, local_skeleton))


def fitted_lumen(skeleton: Skeleton, vertices, faces) -> tuple:
    """The fitted lumen the mesh wall goes on, shown on the input's own triangles: (vertices
    (n, 3) with every vertex of a wall triangle moved onto the LumenSurface of (vertices (n, 3),
    faces (m, 3)) by Newton projection (the flat caps' inner vertices and any vertex whose
    projection does not converge stay), offset (n,) the distance each vertex moved, in the
    input's unit; positive outward). skeleton: the input's, same unit and frame."""
    from .extraction import cap_boundary_loops
    from .frame import LocalFrame
    from .lumen import end_cap_faces
    frame = LocalFrame.of(skeleton)
    local_sk = frame.skeleton(skeleton)
    lumen = lumen_surface(frame, local_sk, vertices, faces)
    v = frame.to_local(np.asarray(vertices, float))
    f = np.asarray(faces, np.int64)
    vc, fc, _, _ = cap_boundary_loops(v, f)       # as lumen_surface saw them (open loops capped)
    wall = np.zeros(len(v), bool)
    wall[f[~end_cap_faces(vc, fc, local_sk)[:len(f)]].ravel()] = True
    moved = v.copy()
    pr = lumen.project_to_surface(v[wall], strict=False)
    moved[np.flatnonzero(wall)[pr.converged]] = pr.points[pr.converged]
    _, g = lumen.value_and_gradient(v)
    outward = -np.einsum("ij,ij->i", moved - v, g) / np.maximum(np.linalg.norm(g, axis=1), 1e-300)
    return frame.to_world(moved), outward * frame.scale


def mesh_skeleton(skeleton: Skeleton, order: int = MeshOptions.order, elements=MeshOptions.elements,
                  grading: float = MeshOptions.grading, grading_kind: str = MeshOptions.grading_kind,
                  geometry_order=None, iso: float = DEFAULT_ISO, block_options: dict | None = None, progress=None,
                  stage=None, report: dict | None = None, lumen: tuple | None = None, notify=None,
                  **mesh_options) -> MeshResult:
    """Skeleton -> MeshResult (mesh, blocks, surface, seconds, report): the one orchestration the
    mesher filter, `tubemesh mesh` and `tubemesh demo` call.

    Computed in the skeleton's local frame (local_surface_and_blocks), returned in world
    coordinates. block_options: builder keywords (BlockOptions fields); mesh_options: further
    keywords of mesh_blocks (wall_nodes, fallback, quality_floor, optimise, timings, ...).
    progress: mesh_blocks' callable(stage, fraction); stage: optional callable name -> context
    manager around the "surface", "blocks" and "mesh" stages (CLI progress). report: optional dict
    filled as mesh_blocks fills it (also returned as result.report). lumen: optional
    (vertices (n, 3), faces (m, 3)) of the patient's closed lumen surface, in the skeleton's
    unit and frame: the wall nodes go onto it (tubemesh.lumen.LumenSurface) instead of the
    convolution surface, which still shapes the blocks, and the skeleton's ends are put in its
    cap planes first (tubemesh.extraction.caps.ends_in_cap_planes; point ids keep their
    meaning). An empty block structure raises BlockStructureError.
    Where the node optimisation cannot certify the curved elements of some blocks with the wall
    on the surface (ValidityError, the default fallback "never"), the blocks are built again
    adapted there (blocks.adapt.after_mesh_refusal: that block's section dropped, its port
    turned or made plain, its cube shrunk) and meshed again, up to BLOCK_RETRIES times;
    report["block_retries"] counts them, report["block_adaptations"] lists the final blocks'
    adaptations; the last ValidityError propagates (also when a rebuild cannot be built or meshed
    for another reason). notify: optional callable(text) told of each rebuild (a refusal can
    cost BLOCK_RETRIES + 1 builds and meshes: minutes on a large tree).
    """
    from contextlib import nullcontext

    from .blocks import BlockStructureError
    from .blocks.adapt import after_mesh_refusal
    from .frame import WorldSurface
    from .mesher import MeshingError, ValidityError, mesh_blocks
    seconds, report = {}, ({} if report is None else report)
    stage = stage or (lambda name: nullcontext())
    skeleton.validate()
    if lumen is not None:
        # the mesh's inlet and outlets in the lumen's cap planes (a centerline made elsewhere
        # stops short of them; an extracted skeleton is there already and stays as it is)
        from .extraction.caps import ends_in_cap_planes
        skeleton = ends_in_cap_planes(skeleton, *lumen)[0].validate()
    block_options = dict(block_options or {})
    lumen_wall, retries, refusal = None, 0, None
    while True:
        built = {}
        try:
            frame, surface, blocks = local_surface_and_blocks(skeleton, iso, built, stage=stage, **block_options)
        except BlockStructureError:
            if refusal is None:
                raise
            raise refusal from None     # a rebuild that cannot be built: the mesher's refusal stands
        for k, v in built.items():
            seconds[k] = seconds.get(k, 0.0) + v
        if blocks.n_blocks == 0:
            raise BlockStructureError(EMPTY_BLOCKS)
        if lumen is not None and lumen_wall is None:
            with stage("lumen"):
                lumen_wall = lumen_surface(frame, frame.skeleton(skeleton), *lumen)
        wall = surface if lumen is None else lumen_wall
        t = time.perf_counter()
        try:
            with stage("mesh"):
                mesh = mesh_blocks(blocks, wall, order=order, elements=elements, grading=grading,
                                   grading_kind=grading_kind, geometry_order=geometry_order, progress=progress,
                                   report=report, guide=None if lumen is None else surface, **mesh_options)
            break
        except ValidityError as exc:
            adapt = None if retries == BLOCK_RETRIES or not exc.blocks.size else after_mesh_refusal(
                blocks, exc.blocks, block_options.get("nested_ports", False), block_options.get("cohort") is not None)
            if retries:
                exc.args = (f"{exc.args[0]} (the blocks were rebuilt {retries} times, adapted where "
                            "the mesh failed: " + "; ".join(blocks.info.get("adaptations", [])) + ")",)
            if adapt is None:
                raise
            block_options["adaptations"], retries, refusal = adapt, retries + 1, exc
            if notify is not None:
                notify(f"mesh refused ({exc.where or 'not certified valid'}): building the blocks again, "
                       f"adapted there (rebuild {retries} of at most {BLOCK_RETRIES})")
        except MeshingError:
            if refusal is None:
                raise
            raise refusal from None     # a rebuild whose wall cannot be placed: the same
        finally:
            seconds["mesh"] = seconds.get("mesh", 0.0) + time.perf_counter() - t
    report.update(block_retries=retries, block_adaptations=list(blocks.info.get("adaptations", [])))
    frame.report_to_world(report)
    world = WorldSurface(surface, frame)
    return MeshResult(frame.mesh_to_world(mesh), frame.mesh_to_world(blocks), world, seconds, report,
                      world if wall is surface else WorldSurface(wall, frame), skeleton)
