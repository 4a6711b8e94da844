"""The user options of each stage, once: default, range and one-line doc per option.

Each stage has a frozen dataclass whose fields carry their spec in ``field(metadata=...)``
(see :func:`option`). The filters (``tubemesh.filters._base.TubemeshAlgorithm``: Set/Get),
the ParaView plugin (property decorators) and the CLI (argparse options and their range
checks) are generated from these fields, so a default or a range is written here and nowhere
else (tests/test_options.py compares all of them against the spec).

Metadata keys of a field (all optional but ``doc``):
  doc       one line, shown as CLI help, filter docstring and ParaView tooltip
  lo, hi    range ends (None: unbounded); lo_open / hi_open: open ends; integer: whole numbers
  choices   the allowed values of a string option
  components  a number option that also takes one value per component (elements: 3)
  vtk       the filter / ParaView property name (None: not a filter property)
  none_as   the VTK value standing for the core's None ("automatic" in the docs): -1, 0 or ""
  cli       the command-line flag (None: not on the command line)
  advanced  ParaView shows the property only under the gear button

VTK-free, like the rest of the core, and imports neither tubemesh.blocks nor tubemesh.mesher
(both read their defaults from here), so it adds no import cycle between them.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Optional, Tuple, Union

from .convolution import RADIUS_CONVENTIONS
from .safety import InputError, check_number, range_text

__all__ = ["option", "automatic_elements", "check_option", "help_text", "ReadOptions", "SurfaceOptions", "BlockOptions", "MeshOptions",
           "SkeletonOptions", "WallOptions", "BatchOptions",
           "STAGES"]


#: default quality_floor of mesh_blocks: blocks whose curved elements have a scaled Jacobian
#: below it are softened too (SynthAorta 1-12, n = p = 2: floor 0 -> min SJ 0.001 with 8.9 % of
#: the wall nodes off the surface; 0.05 -> 0.051 with 9.9 %; 0.2 -> 0.200 with 14.9 %)
QUALITY_FLOOR = 0.05
#: how an element's curved wall follows the surface: "gauss-lobatto" (the element's wall edges and
#: faces interpolate the surface at their Gauss-Lobatto points; the mean of the leading geometric
#: error then vanishes on every element, for odd p too, so volume and boundary integrals gain an
#: order: torus volume error h^5 instead of h^4 at p = 3) or "equispaced" (the nodes themselves
#: on the surface, the paper's choice). Identical for p <= 2, where both point sets coincide.
WALL_NODES = ("gauss-lobatto", "equispaced")
#: values of mesh_blocks' fallback, the default first (True = "always", False = "never"): by
#: default a mesh has its whole wall on the surface or is refused naming the block (issue 13);
#: "if-needed" softens the blocks the node optimisation cannot certify instead
FALLBACK_MODES = ("never", "if-needed", "always")
#: default optimise_below of mesh_blocks: elements with a smaller scaled Jacobian seed an
#: optimisation patch (so do all elements not certified valid). 0.5, not 0.3: with more seeds
#: the first round's patches cover the whole port, SynthAorta n = 2, p = 3 cases 1/8/26/37 reach
#: min SJ 0.51-0.52 in one round (0.30-0.42 at 0.3) at 2-3x its time (benchmarks/README.md)
OPTIMISE_BELOW = 0.5
#: default core_turn of mesh_blocks (degrees): interior block edges facing a wall edge bend
#: towards it so that, in a round 5-block cross-section, the centre square's corners open from
#: 90 to 120 degrees and the ring blocks' inner corners close from 135 to 120 (the angles where
#: three blocks meet are then equal; the paper's straight edges keep 90 / 135, scaled Jacobian
#: sin 135 = 0.71 for every ring element at n = 1)
CORE_TURN = 15.0
#: skeleton extraction methods of tubemesh.extraction, the default first: "auto" contracts the
#: mesh and, where the self-check (tubemesh.skeleton_check) fails, takes the minimal paths over
#: the interior Voronoi diagram instead (tubemesh.medial_paths) if they pass it or do better
SKELETON_METHODS = ("auto", "contraction", "voronoi")
#: values of `tubemesh mesh --wall`, the default first
WALL_SURFACES = ("auto", "convolution")
#: elements per block edge (radial, circumferential, axial) when none are given: one per block
#: edge, as in the paper, where the wall is the convolution surface (round cross-sections, which a
#: block's quadratic wall over a quarter of the circumference follows); two around the
#: circumference where it is the patient's lumen, whose sections are not circles (two along the
#: vessel instead help far less: benchmarks/README.md, "Real patient cases", 2026-12-25)
AUTOMATIC_ELEMENTS = {"convolution": (1, 1, 1), "lumen": (1, 2, 1)}
#: grading functions of the mesher (tubemesh.mesher.grading: paper eqs. 10, 11)
GRADING_KINDS = ("quadratic", "cubic")


def _counts(elements) -> str:
    """(1, 2, 1) -> "1 2 1", (1, 1, 1) -> "1": how the command line takes them."""
    return str(elements[0]) if len(set(elements)) == 1 else " ".join(map(str, elements))


def automatic_elements(elements, on_lumen: bool):
    """`elements` (N, (radial, circumferential, axial) or None: automatic) -> what the mesher
    uses: None -> AUTOMATIC_ELEMENTS of the wall (on_lumen: the wall is the patient's lumen)."""
    if elements is not None:
        return elements
    return AUTOMATIC_ELEMENTS["lumen" if on_lumen else "convolution"]


def option(default, doc: str, *, lo=None, hi=None, lo_open=False, hi_open=False, integer=False, choices=None,
           components=1, vtk=None, none_as=None, cli=None, advanced=False):
    """A dataclass field with its spec as metadata (keys: module docstring)."""
    meta = dict(doc=doc, lo=lo, hi=hi, lo_open=lo_open, hi_open=hi_open, integer=integer,
                choices=tuple(choices) if choices is not None else None, components=components,
                vtk=vtk, none_as=none_as, cli=cli, advanced=advanced)
    return field(default=default, metadata=meta)


class _Spec:
    """Shared by the option dataclasses: validate() and lookups by interface name."""

    def validate(self):
        """Check every field against its spec; InputError naming the option. Returns self."""
        for f in dataclasses.fields(self):
            check_option(f, getattr(self, f.name))
        return self

    @classmethod
    def spec_fields(cls, key: str | None = None) -> tuple:
        """The dataclass fields, or only those with metadata[key] set (key "vtk" or "cli")."""
        return tuple(f for f in dataclasses.fields(cls) if key is None or f.metadata.get(key))

    @classmethod
    def defaults(cls) -> dict:
        """{field name: default}."""
        return {f.name: f.default for f in dataclasses.fields(cls)}


def check_option(f: dataclasses.Field, value, label: str | None = None):
    """Refuse a value outside f's spec: InputError naming label (default: the field's name).

    None passes for options whose default is None ("automatic"). An ``elements``-like option
    (integer, tuple default allowed) takes an int or 3 ints. Returns value.
    """
    m, label = f.metadata, label or f.name
    if value is None and f.default is None:
        return value
    if m["choices"] is not None:
        if value not in m["choices"]:
            raise InputError(f"{label} must be one of {', '.join(m['choices'])}, got {value!r}")
        return value
    if isinstance(f.default, bool):
        if not isinstance(value, bool):
            raise InputError(f"{label} must be true or false, got {value!r}")
        return value
    if "str" in str(f.type):
        if not isinstance(value, str):
            raise InputError(f"{label} must be a string, got {value!r}")
        return value
    if m["components"] > 1:              # one value for all, or one per component
        values = value if isinstance(value, tuple) else (value,)
        try:
            for v in values:
                check_number(label, v, m["lo"], m["hi"], m["lo_open"], m["hi_open"], m["integer"])
        except InputError:
            values = ()
        if len(values) not in (1, m["components"]):
            raise InputError(f"{label} takes N or {m['components']} counts >= {m['lo']}, got {value}") from None
        return value
    return check_number(label, value, m["lo"], m["hi"], m["lo_open"], m["hi_open"], m["integer"])


def help_text(f: dataclasses.Field, default=dataclasses.MISSING) -> str:
    """The field's doc with its range and default, e.g. for --help."""
    m = f.metadata
    default = f.default if default is dataclasses.MISSING else default
    parts = [m["doc"]]
    if m["lo"] is not None or m["hi"] is not None:
        parts.append(range_text(m["lo"], m["hi"], m["lo_open"], m["hi_open"], m["integer"]))
    if default is not None and not isinstance(default, bool):
        parts.append(f"default {default}")
    return "; ".join(parts)


# ---------------------------------------------------------------------------------- stages
@dataclass(frozen=True)
class ReadOptions(_Spec):
    """How a skeleton is read (CLI skeleton-based commands; the skeleton-based filters)."""

    radius_array: Optional[str] = option(
        None, "radius point array of the skeleton (default: try Radius, radius, radii, Radii, "
        "MaximumInscribedSphereRadius)", vtk="RadiusArrayName", none_as="", cli="--radius-array", advanced=True)
    repair: bool = option(False, "repair the skeleton instead of refusing it: zero / NaN radii interpolated from "
                          "the neighbours, duplicate points (an SWC child at its parent's place) merged; a "
                          "warning lists what changed", vtk="Repair", cli="--repair")


@dataclass(frozen=True)
class SurfaceOptions(_Spec):
    """The convolution surface (tubemesh.convolution, pipeline.convolution_surface)."""

    iso: float = option(0.1, "iso value C of the convolution surface; smaller blends less at junctions "
                        "(closer to the skeleton radii), larger gives rounder junctions",
                        lo=0.0, hi=2.0, lo_open=True, hi_open=True, vtk="IsoValue", cli="--iso")
    quadrature_order: int = option(10, "Clenshaw-Curtis intervals per skeleton segment for the convolution "
                                   "integral (more: smoother field on long segments, slower)",
                                   lo=2, integer=True, vtk="QuadratureOrder")
    sample_spacing: float = option(0.0, "spacing of the sampled field grid, a length in the skeleton's units "
                                   "(0: a quarter of the smallest radius; contouring error ~ spacing^2 / radius)",
                                   lo=0.0, vtk="SampleSpacing", cli="--spacing")
    branch_radius: str = option("own", "radius of a branch segment at its junction end: its own ('own', closest "
                                "to segmented geometry) or the junction point's ('linear')",
                                choices=RADIUS_CONVENTIONS, vtk="BranchRadius", advanced=True)
    open_ends: bool = option(True, "the surface the mesher fills (skeleton ends extended, cut flat and closed at "
                             "the inlet/outlet planes); off: the field of the skeleton as given, rounded ends",
                             vtk="OpenEnds")
    project_points: bool = option(False, "move the contour points onto the exact surface (Newton projection; "
                                  "points that do not converge keep their contoured place)", vtk="ProjectPoints")


@dataclass(frozen=True)
class BlockOptions(_Spec):
    """The coarse hex block structure (tubemesh.blocks.builder)."""

    core_ratio: float = option(0.55, "half-diagonal of the central square block of a cross-section, as a "
                               "fraction of the radius", lo=0.1, hi=0.9, vtk="CoreRatio")
    min_spacing: float = option(0.5, "skeleton points closer than this many radii (arc length) to the previous "
                                "kept point get no cross-section (0 keeps every point; endpoints are always kept)",
                                lo=0.0, vtk="MinSpacing", cli="--min-spacing")
    min_angle: float = option(60.0, "degrees; two branches leaving a junction at a smaller angle get their "
                              "junction moved to where their tubes separate (a junction whose blocks fold tries "
                              "other angles by itself)", lo=0.0, hi=180.0, hi_open=True,
                              vtk="MinAngle", cli="--min-angle")
    inlet: Optional[int] = option(None, "skeleton endpoint that is the inlet (BoundaryId 1; automatic: the "
                                  "endpoint with the largest radius)", lo=0, integer=True,
                                  vtk="Inlet", none_as=-1, cli="--inlet")


@dataclass(frozen=True)
class MeshOptions(_Spec):
    """The graded high-order hex mesh (tubemesh.mesher.mesh_blocks)."""

    order: int = option(2, "element order p; each element has (p + 1)^3 nodes (Gmsh .msh: 1..9)",
                        lo=1, hi=10, integer=True, vtk="Order", cli="--order")
    elements: Union[None, int, Tuple[int, int, int]] = option(
        None, "elements per block edge: N, or radial circumferential axial (automatic: "
        f"{_counts(AUTOMATIC_ELEMENTS['convolution'])}, and {_counts(AUTOMATIC_ELEMENTS['lumen'])} when the wall "
        "is the patient's lumen, whose cross-sections are not circles)", lo=1, integer=True, components=3,
        vtk="ElementsPerBlock", none_as=0, cli="--elements")
    grading: float = option(0.0, "grading m of the radial element layers; m > 0 thins the layers at the wall "
                            "(boundary layers), m < 0 thickens them", lo=-1.0, hi=1.0, lo_open=True, hi_open=True,
                            vtk="Grading", cli="--grading")
    grading_kind: str = option("quadratic", "grading function: quadratic (paper eq. 10) or cubic (eq. 11)",
                               choices=GRADING_KINDS, vtk="GradingKind", cli="--grading-kind")
    geometry_order: Optional[int] = option(None, "order of the wall-surface representation the nodes are "
                                           "placed on (automatic: max(order, 4))",
                                           lo=1, integer=True, vtk="GeometryOrder", none_as=0,
                                           cli="--geometry-order", advanced=True)
    wall_nodes: str = option(WALL_NODES[0], "each element's wall interpolates the surface at its Gauss-Lobatto "
                             "points (volume error h^(2p)) or at its equispaced nodes (the nodes on the surface); "
                             "the same for order <= 2", choices=WALL_NODES, vtk="WallNodes", cli="--wall-nodes",
                             advanced=True)
    core_turn: float = option(CORE_TURN, "degrees by which the interior block edges facing a curved wall edge "
                              "bend towards it at their ends (15: a cross-section's five blocks meet at 120 "
                              "degrees; 0: straight, as in the paper)", lo=0.0, hi=30.0, vtk="CoreTurn",
                              cli="--core-turn", advanced=True)
    optimise: bool = option(True, "the node optimisation: nodes move around elements that are not certified "
                            "valid or below optimise_below, the wall stays on the surface (off: the plain curved "
                            "mesh, even if elements are invalid)", cli="--no-optimise")
    optimise_below: float = option(OPTIMISE_BELOW, "scaled Jacobian below which the node optimisation works on "
                                   "an element's neighbourhood (elements not certified valid always are)",
                                   lo=0.0, hi=1.0, cli="--optimise-below")
    fallback: str = option(FALLBACK_MODES[0], "the softening fallback, where blocks keep only part of their wall "
                           "curvature to stay valid (their wall nodes leave the surface; reported): never (the whole "
                           "wall on the surface, or exit 1 naming the block the node optimisation cannot certify), "
                           "if-needed (soften only there, with a warning), always (instead of optimising)",
                           choices=FALLBACK_MODES, cli="--fallback")
    quality_floor: float = option(QUALITY_FLOOR, "for the fallback: the minimum scaled Jacobian it aims for",
                                  lo=0.0, hi=1.0, cli="--quality-floor")


@dataclass(frozen=True)
class SkeletonOptions(_Spec):
    """Skeleton extraction from a surface or image (``tubemesh skeleton``, SkeletonFromSurface);
    spacing and prune_length are also the defaults of tubemesh.extraction.ExtractionOptions."""

    target_triangles: int = option(10000, "surfaces with more triangles are decimated to about this many before "
                                   "the contraction (radii still come from the full surface; 0: never)",
                                   lo=0, integer=True, vtk="TargetTriangles", cli="--target-triangles")
    spacing: float = option(1.0, "distance between consecutive skeleton points, in local vessel radii",
                            lo=0.0, lo_open=True, vtk="Spacing", cli="--spacing")
    prune_length: float = option(1.0, "terminal branches sticking out of their parent by less than this many "
                                 "local radii are removed as contraction artefacts", lo=0.0,
                                 vtk="PruneLength", cli="--prune-length")
    method: str = option(SKELETON_METHODS[0], "how the skeleton is found: auto (mesh contraction, and where its "
                         "self-check fails minimal paths over the interior Voronoi diagram), contraction, or "
                         "voronoi (like VMTK's centerlines; trees only, no loops)", choices=SKELETON_METHODS,
                         vtk="Method", cli="--method")
    threshold: Optional[float] = option(None, "images: iso-value of the vessel boundary (automatic: 0.5 for a "
                                        "label image, integers 0..N, every label > 0 inside; 0 for a level set)",
                                        vtk="Threshold", cli="--threshold")
    label: Optional[int] = option(None, "label images: extract the region with this label (automatic: "
                                  "use the threshold)", integer=True, vtk="Label", none_as=-1, cli="--label")
    largest: bool = option(False, "images: keep only the largest connected piece of the segmentation (default: "
                           "every piece gets its skeleton; the summary lists the pieces kept and dropped)",
                           vtk="LargestPiece", cli="--largest")


@dataclass(frozen=True)
class WallOptions(_Spec):
    """Which surface the mesh wall lies on (``tubemesh mesh``; tubemesh.pipeline.mesh_skeleton)."""

    wall: str = option(WALL_SURFACES[0], "which surface the wall nodes lie on: auto (the patient's lumen when "
                       "the input is a surface or image, or --lumen is given; else the convolution surface) or "
                       "convolution (always the convolution surface of the skeleton)", choices=WALL_SURFACES,
                       vtk="WallSurface", cli="--wall")
    lumen: Optional[str] = option(None, "the patient's lumen: a surface file (STL, VTP, ...) or segmentation "
                                  "image of the vessel the skeleton came from; the wall nodes go onto it (a smooth "
                                  "moving-least-squares fit, tubemesh.lumen) instead of onto the convolution "
                                  "surface, which still shapes the blocks", cli="--lumen")


@dataclass(frozen=True)
class BatchOptions(_Spec):
    """How ``tubemesh batch`` relates its cases (tubemesh.batch.mesh_many)."""

    consistent: bool = option(False, "skeletons of the same topology (junctions and ends, branches matched in "
                              "order from the inlet) get the same blocks and node numbering, so their meshes share "
                              "one cells array (tubemesh.cohort); the summary says each case's topology class and "
                              "flags a case meshed on its own", cli="--consistent")


#: every stage's spec, for the tests and documentation
STAGES = (ReadOptions, SurfaceOptions, BlockOptions, MeshOptions, WallOptions, SkeletonOptions, BatchOptions)
