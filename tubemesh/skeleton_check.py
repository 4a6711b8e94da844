"""Does a skeleton describe the surface it was extracted from? The self-check of extraction.

Four questions, each answered from the geometry alone (no expected anatomy needed):

* **inside**: are the skeleton's points, and the chords between them, inside the surface?
  A chord across empty space is a skeleton that cuts a bend or jumps between branches.
* **coverage**: does the tube of the skeleton's radii reach every part of the surface? A
  surface patch farther than one local radius from that tube is a lost branch (or a sac, such
  as an aneurysm), or a flattened or bulging side that round cross-sections cannot follow.
  Measured as a share of the surface's area; each connected patch is told apart by its
  normals: a branch or a sac encloses (its outward normals point all round and cancel), a
  flattened or bulging side is one-sided (so is the stub of a lost branch shorter than ~3
  radii: mostly its cap), and the warning says which.
* **caps**: does every open end (boundary loop) of the surface end in a skeleton endpoint?
* **loops**: does the skeleton have as many cycles as the surface has handles (its genus, from
  the Euler characteristic)? A lost loop (a circle of Willis meshed as a tree) or a false one
  (two branches glued by the extraction) changes the anatomy without leaving the surface.

Units: any length unit; distances are relative to the local radius.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from .skeleton import Skeleton

__all__ = ["SkeletonCheck", "check_skeleton", "tube_excess", "UNCOVERED_LIMIT"]

#: surface farther than this many local radii from the skeleton's tube is uncovered
UNCOVERED_RADII = 1.0
#: a skeleton passes if less than this share of the surface area is uncovered (issue 14)
UNCOVERED_LIMIT = 0.01
#: chords are tested at points this many local radii apart
CHORD_STEP = 0.25
#: each surface point looks at this many nearest tube samples for the smallest excess
NEAREST = 16
#: a point outside the surface by less than this share of its radius is on the wall (a thin
#: branch's segment grazing its parent's wall where it leaves it), not outside
WALL_TOLERANCE = 0.25
#: an uncovered patch is one-sided (a flattened or bulging side, not a lost branch) when
#: |sum of its area-weighted outward unit normals| / its area is at least this. A tube's cancel:
#: branches cut to a third of their length measured 0.03-0.36 (iliac, five-outlet SV tree,
#: side-branch SV surfaces); the side-branch SV case's flattened 2:1 trunk 0.74; a hemisphere
#: (a sac's dome) is 0.5, a whole sac less
ONE_SIDED = 0.5
#: uncovered patches smaller than this share of the surface are not reported one by one
PATCH_MIN_SHARE = 0.001


@dataclass
class SkeletonCheck:
    """Result of :func:`check_skeleton`.

    points_outside:  skeleton points outside the surface.
    chords_outside:  edges with a sample point outside the surface (points excluded).
    uncovered_share: share of the surface area farther than one local radius from the tube.
    uncovered_at:    (3,) float, the uncovered surface point farthest from the tube, or None.
    first_outside:   (3,) float, a skeleton point or chord sample outside, or None.
    caps, caps_attached: open ends of the surface and how many end in a skeleton endpoint.
    surface_loops: handles (genus) of the closed surface, or None: not checked;
    skeleton_cycles: independent cycles of the skeleton.
    tube_like_share: the part of uncovered_share in enclosing patches (lost branches, sacs);
        the rest is one-sided (flattened or bulging sides; see ONE_SIDED).
    tube_like_at: (3,) float, the point of a tube-like patch farthest from the tube, or None.
    """

    points_outside: int
    chords_outside: int
    uncovered_share: float
    uncovered_at: np.ndarray | None = None
    first_outside: np.ndarray | None = None
    caps: int = 0
    caps_attached: int = 0
    surface_loops: int | None = None
    skeleton_cycles: int = 0
    tube_like_share: float = 0.0
    tube_like_at: np.ndarray | None = None

    @property
    def ok(self) -> bool:
        return not self.problems()

    def problems(self) -> list:
        """One sentence per failed check, naming where (in the surface's unit)."""
        out = []
        if self.points_outside or self.chords_outside:
            at = _where(self.first_outside)
            out.append(f"{self.points_outside} skeleton points and {self.chords_outside} segments lie outside "
                       f"the surface{at}")
        if self.uncovered_share >= UNCOVERED_LIMIT:
            one_sided = self.uncovered_share - self.tube_like_share
            kinds = [f"{100 * self.tube_like_share:.1f} % in enclosing patches (a lost branch, or a sac?)"
                     f"{_where(self.tube_like_at)}" if self.tube_like_share >= PATCH_MIN_SHARE else "",
                     f"{100 * one_sided:.1f} % in one-sided patches (a flattened or bulging side that round "
                     "cross-sections cannot follow, where the skeleton may be right, or a short lost branch?)" if one_sided >= PATCH_MIN_SHARE
                     else ""]
            out.append(f"{100 * self.uncovered_share:.1f} % of the surface is more than {UNCOVERED_RADII:g} local "
                       f"radius from the skeleton's tube{_where(self.uncovered_at)}: "
                       + ", ".join(k for k in kinds if k))
        if self.caps_attached < self.caps:
            out.append(f"{self.caps - self.caps_attached} of the surface's {self.caps} open ends have no "
                       "skeleton endpoint")
        if self.surface_loops is not None and self.surface_loops != self.skeleton_cycles:
            out.append(f"the surface has {self.surface_loops} loop(s) (handles) and the skeleton "
                       f"{self.skeleton_cycles} cycle(s): a loop was lost, or a false one made where vessels touch")
        return out

    def summary(self) -> dict:
        return dict(points_outside=self.points_outside, chords_outside=self.chords_outside,
                    uncovered_share=round(float(self.uncovered_share), 5),
                    uncovered_tube_like_share=round(float(self.tube_like_share), 5), surface_loops=self.surface_loops,
                    skeleton_cycles=self.skeleton_cycles, check_passed=self.ok,
                    check_problems=self.problems())


def _where(point) -> str:
    if point is None:
        return ""
    return " (near " + ", ".join(f"{c:.4g}" for c in point) + ")"


def _tube_samples(skeleton: Skeleton, step: float = CHORD_STEP) -> tuple:
    """Points along every edge at most step local radii apart, with their linearly
    interpolated radius: (points (s, 3), radii (s,), edge (s,) int, at_end (s,) bool)."""
    p, r, e = skeleton.points, skeleton.radii, skeleton.edges
    a, b = p[e[:, 0]], p[e[:, 1]]
    length = np.linalg.norm(b - a, axis=1)
    r_min = np.maximum(np.minimum(r[e[:, 0]], r[e[:, 1]]), 1e-300)
    pieces = np.maximum(1, np.ceil(length / (step * r_min)).astype(np.int64))
    edge = np.repeat(np.arange(len(e)), pieces + 1)
    start = np.repeat(np.cumsum(pieces + 1) - (pieces + 1), pieces + 1)
    t = (np.arange(len(edge)) - start) / pieces[edge]
    pts = a[edge] + t[:, None] * (b - a)[edge]
    rad = (1 - t) * r[e[edge, 0]] + t * r[e[edge, 1]]
    return pts, rad, edge, (t == 0) | (t == 1)


def tube_excess(skeleton: Skeleton, points, tube=None) -> np.ndarray:
    """(k,) float: how far each of points (k, 3) lies outside the tube of the skeleton's radii
    (distance to the nearest sampled tube point minus its radius), over that radius; <= 0
    inside. The nearest of NEAREST samples in the sense of the excess is used, so a point
    beside a thick vessel is not judged by a thin branch that happens to be closer.
    tube: the skeleton's _tube_samples if already computed."""
    samples, rad, _, _ = _tube_samples(skeleton) if tube is None else tube
    k = min(NEAREST, len(samples))
    dist, idx = cKDTree(samples).query(np.asarray(points, float), k=k)
    dist, idx = dist.reshape(len(points), k), idx.reshape(len(points), k)
    rel = (dist - rad[idx]) / rad[idx]
    return rel.min(axis=1)


def check_skeleton(skeleton: Skeleton, vertices, faces, inside, distance, caps: int = 0,
                   caps_attached: int = 0, exempt=(), surface_loops: int | None = None) -> SkeletonCheck:
    """Check skeleton (in the unit of vertices) against the triangle surface vertices (n, 3)
    float, faces (m, 3) int; inside: callable (k, 3) -> (k,) bool for the closed surface;
    distance: callable (k, 3) -> (k,) float, distance to the surface; caps / caps_attached:
    the surface's open ends and how many the extraction attached; exempt: indices of skeleton
    points not tested for being inside (the centres of open ends' caps, on the cap itself);
    surface_loops: the genus of the capped surface (tested against the skeleton's cycles)."""
    v = np.asarray(vertices, float)
    f = np.asarray(faces, np.int64)
    def off_surface(points, radii):
        out = ~inside(points)
        out[out] = distance(points[out]) > WALL_TOLERANCE * radii[out]
        return out

    out_pts = off_surface(skeleton.points, skeleton.radii)
    out_pts[np.asarray(exempt, np.int64)] = False
    tube = _tube_samples(skeleton)
    samples, rad, edge, at_end = tube
    chord_out_s = off_surface(samples[~at_end], rad[~at_end])
    chord_out = np.zeros(len(skeleton.edges), bool)
    chord_out[np.unique(edge[~at_end][chord_out_s])] = True
    chord_out[np.any(out_pts[skeleton.edges], axis=1)] = False
    first = (skeleton.points[np.argmax(out_pts)] if out_pts.any()
             else samples[~at_end][np.argmax(chord_out_s)] if chord_out_s.any() else None)
    corners = v[f]
    centroid = corners.mean(axis=1)
    normal2 = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])    # 2 area n
    area = 0.5 * np.linalg.norm(normal2, axis=1)
    excess = tube_excess(skeleton, centroid, tube)
    far = excess > UNCOVERED_RADII
    total = max(area.sum(), 1e-300)
    share = float(area[far].sum() / total)
    at = centroid[np.argmax(excess)] if far.any() else None
    tube_like = _tube_like(f, centroid, normal2, area, far, inside)
    tube_share = float(area[tube_like].sum() / total)
    tube_at = centroid[tube_like][np.argmax(excess[tube_like])] if tube_like.any() else None
    return SkeletonCheck(int(out_pts.sum()), int(chord_out.sum()), share, at, first, int(caps), int(caps_attached),
                         surface_loops, int(skeleton.n_cycles), tube_share, tube_at)


def _tube_like(faces, centroid, normal2, area, far, inside) -> np.ndarray:
    """(m,) bool: the far triangles (far: (m,) bool) in patches (connected by shared vertices)
    whose area-weighted outward normals cancel below ONE_SIDED of their area (tubes: lost
    branches). faces (m, 3) int, centroid (m, 3), normal2 (m, 3) = 2 area n, area (m,) float;
    inside: the closed surface's inside test, which turns each normal outward."""
    from .extraction.surface_mesh import outward  # (the extraction package imports this module)
    idx = np.flatnonzero(far)
    out = np.zeros(len(faces), bool)
    if not len(idx):
        return out
    ids, local = np.unique(faces[idx], return_inverse=True)
    incidence = coo_matrix((np.ones(local.size), (np.repeat(np.arange(len(idx)), 3), local.ravel())),
                           shape=(len(idx), len(ids))).tocsr()
    n_patches, patch = connected_components(incidence @ incidence.T, directed=False)
    # a tenth of the triangle's size off it, along the normal: summed per patch, 2 x the
    # area-weighted outward normal
    normal2 = outward(centroid[idx], normal2[idx], 0.1 * np.sqrt(area[idx]), inside)
    flux = np.stack([np.bincount(patch, normal2[:, k], n_patches) for k in range(3)], axis=1)
    patch_area = np.bincount(patch, area[idx], n_patches)
    aligned = np.linalg.norm(flux, axis=1) / np.maximum(2 * patch_area, 1e-300)
    out[idx] = aligned[patch] < ONE_SIDED
    return out
