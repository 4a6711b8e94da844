"""What every extraction step shares: its errors and its options (tubemesh.extraction)."""
from __future__ import annotations

from dataclasses import dataclass

from ..options import SkeletonOptions
from ..skeleton import SkeletonError


class ExtractionError(SkeletonError):
    """The surface cannot be turned into a skeleton; the message says why and what to change."""


class _SingleCluster(ExtractionError):
    """The contracted vertices fell into one cluster (see :func:`_tree_graph`)."""


@dataclass
class ExtractionOptions:
    """Parameters of :func:`skeleton_from_triangles` (all lengths relative to the local radius).

    spacing:        distance between consecutive output skeleton points, in local radii.
    prune_length:   terminal branches that stick out of their parent vessel by less than
                    prune_length local radii are removed as contraction artefacts.
    merge_length:   junctions closer than merge_length times their radius are merged.
    cluster_size:   radius of the clusters of contracted vertices, in local radii.
    max_iterations: contraction iterations at most.
    area_ratio:     contraction stops once area / initial area falls below this.
    s_l:            growth factor of the contraction weight per iteration.
    wl0_factor:     initial contraction weight, times 1 / (10 sqrt(mean triangle area)).
    junction_ball:  branch points closer to a junction than junction_ball times its radius are
                    replaced by a straight segment before resampling.
    max_turn:       points where the skeleton turns by more than this many degrees are smoothed.
    path_cluster_size: cluster size (local radii) used to thin the minimal paths into a tree.
    extend_ends:    track endpoints of closed ends on until their inscribed sphere touches the
                    end cap (contraction leaves them short of it).
    sliver_max_cot: if the contraction (cotangents clamped to [0, 5]) collapses the surface into
                    a single cluster, it is redone with each triangle's exact cotangents scaled
                    to at most this magnitude (see :func:`cotangent_laplacian`, obtuse="scale").
                    So it is too if it kept less than min_length_kept of the surface's length
                    (5-95 % range along the main axis; see :func:`_length_kept`).
    keep_cycles:    keep genus-many cycles (True) or always return a tree (False).
    center:         re-centre the resampled points in their local cross-sections (area centroid
                    of the face centroids in a thin slab). Off by default: it pulls the medial
                    points off the axis near junctions and in coarse or curved tubes, and which
                    face centroids fall into the slab depends on how the quads are split
                    (benchmarks/skeleton_sensitivity.py: SynthAorta 003 with VTK 9.2's
                    triangulation 0.20 local radii from the authors' axis with it, 0.07 without).
    method:         "auto", "contraction" or "voronoi" (see :func:`skeleton_from_triangles`).
    """

    spacing: float = SkeletonOptions.spacing              # the user options' defaults (tubemesh.options)
    prune_length: float = SkeletonOptions.prune_length
    merge_length: float = 0.5
    cluster_size: float = 1.5
    max_iterations: int = 30
    area_ratio: float = 1e-4
    s_l: float = 2.0
    keep_cycles: bool = True
    center: bool = False
    wl0_factor: float = 1.0
    junction_ball: float = 1.0
    max_turn: float = 40.0
    path_cluster_size: float = 0.5
    extend_ends: bool = True
    sliver_max_cot: float = 1000.0
    min_length_kept: float = 0.5
    few_clusters: int = 6
    short_cluster_size: float = 1.0
    method: str = SkeletonOptions.method
