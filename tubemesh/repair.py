"""Repair of skeletons as users bring them: zero / NaN radii and duplicate points.

SWC trees from tracing tools often hold radius 0 (untraced), NaN, or a child written at its
parent's position (a zero-length edge); centerline exports repeat points. Skeleton.validate()
refuses all of these naming the point; :func:`repair_skeleton` (``--repair``, the filters'
``Repair``) fixes them and says what it changed (:class:`RepairReport`):

- points that coincide (closer than coincident_tol times the smallest valid radius) become one,
  the lowest index; edges between them vanish, duplicate edges become one;
- a bad radius (not finite or <= 0) is interpolated from the valid radii of its neighbours
  along the skeleton: linear in arc length between the nearest valid points of a chain,
  constant beyond the last valid one (harmonic interpolation with edge weights 1 / length).

Pure numpy / scipy. Indices in the report are those of the skeleton given (file order).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.sparse.linalg import spsolve

from .centerlines import coincident_representatives
from .skeleton import Skeleton, SkeletonError

#: at most this many changes are listed one by one in RepairReport.message()
LISTED = 5


@dataclass(frozen=True)
class RepairReport:
    """What repair_skeleton changed, in the input's point indices.

    radius_points: (k,) int, points whose radius was replaced; old_radii, new_radii: (k,) float.
    merged: (j, 2) int, rows (removed point, point it became); positions: (j, 3) float, where.
    dropped_edges: int, edges that vanished (between merged points, or duplicates).
    """

    radius_points: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    old_radii: np.ndarray = field(default_factory=lambda: np.zeros(0))
    new_radii: np.ndarray = field(default_factory=lambda: np.zeros(0))
    merged: np.ndarray = field(default_factory=lambda: np.zeros((0, 2), np.int64))
    positions: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    dropped_edges: int = 0

    def validate(self) -> "RepairReport":
        k, j = len(self.radius_points), len(self.merged)
        if self.old_radii.shape != (k,) or self.new_radii.shape != (k,):
            raise ValueError(f"RepairReport: {k} radius points but radii of shapes {self.old_radii.shape}, "
                             f"{self.new_radii.shape}")
        if self.merged.shape != (j, 2) or self.positions.shape != (j, 3):
            raise ValueError(f"RepairReport: merged {self.merged.shape} and positions {self.positions.shape} "
                             "must be (j, 2) and (j, 3)")
        if not np.all(np.isfinite(self.new_radii) & (self.new_radii > 0)):
            raise ValueError("RepairReport: a repaired radius is not a positive number")
        return self

    @property
    def changed(self) -> bool:
        return bool(len(self.radius_points) or len(self.merged) or self.dropped_edges)

    def summary(self) -> dict:
        """For the CLI's JSON summary: counts and the changes themselves."""
        return {"radii_replaced": {int(p): [_number(o), float(n)] for p, o, n in
                                   zip(self.radius_points, self.old_radii, self.new_radii)},
                "points_merged": {int(a): int(b) for a, b in self.merged},
                "edges_dropped": int(self.dropped_edges)}

    def message(self) -> str:
        """One line: what changed, the first LISTED changes of each kind by point."""
        parts = []
        if len(self.radius_points):
            items = [f"{p} ({o:g} -> {n:.4g})" for p, o, n in
                     zip(self.radius_points[:LISTED], self.old_radii, self.new_radii)]
            more = f" and {len(self.radius_points) - LISTED} more" if len(self.radius_points) > LISTED else ""
            parts.append(f"radius of skeleton point{'s' * (len(items) > 1)} {', '.join(items)}{more} "
                         "interpolated from the neighbours")
        if len(self.merged):
            items = [f"{a} into {b}" for a, b in self.merged[:LISTED]]
            more = f" and {len(self.merged) - LISTED} more" if len(self.merged) > LISTED else ""
            parts.append(f"duplicate point{'s' * (len(items) > 1)} merged: {', '.join(items)}{more}")
        if self.dropped_edges:
            parts.append(f"{self.dropped_edges} duplicate or zero-length edge{'s' * (self.dropped_edges > 1)} dropped")
        return "repaired the skeleton: " + "; ".join(parts) if parts else "nothing to repair"


def _number(x):
    """A radius for the JSON summary: the number, or None for NaN / inf (not valid JSON)."""
    return float(x) if np.isfinite(x) else None


def checked_skeleton(skeleton: Skeleton, repair: bool = False) -> tuple:
    """(Skeleton, RepairReport): the skeleton as every stage takes it, repaired first if repair
    (an empty report otherwise), then validated (SkeletonError naming the point; the messages of
    what repair fixes say so)."""
    report = RepairReport()
    if repair:
        skeleton, report = repair_skeleton(skeleton)
    return skeleton.validate(), report


def repair_skeleton(skeleton: Skeleton, coincident_tol: float = 1e-3) -> tuple:
    """(repaired Skeleton, RepairReport): duplicate points merged, then bad radii interpolated.

    coincident_tol: as Skeleton.validate's, times the smallest valid radius. Raises
    SkeletonError when a connected part has no valid radius at all (nothing to interpolate from).
    """
    merged_sk, merged, positions, dropped = merge_duplicate_points(skeleton, coincident_tol)
    radii, fixed = interpolate_bad_radii(merged_sk)
    kept = np.flatnonzero(~np.isin(np.arange(skeleton.n_points), merged[:, 0]))  # merged_sk's points
    report = RepairReport(kept[fixed], merged_sk.radii[fixed], radii[fixed], merged, positions, dropped)
    return Skeleton(merged_sk.points, radii, merged_sk.edges, name=skeleton.name), report.validate()


def merge_duplicate_points(skeleton: Skeleton, coincident_tol: float = 1e-3) -> tuple:
    """(Skeleton, merged (j, 2) int, positions (j, 3), dropped edges int): coincident points become
    the lowest index of their group (keeping a valid radius of the group if it has one), edges
    remapped, self-loops and duplicate edges dropped."""
    p, r, e = skeleton.points, skeleton.radii, skeleton.edges
    valid = np.isfinite(r) & (r > 0)
    scale = r[valid].min() if valid.any() else 1.0
    rep = coincident_representatives(p, coincident_tol * scale)
    # the group's radius: the largest valid one (a zero-radius duplicate must not win)
    best = np.where(valid, r, -np.inf)
    group_r = np.full(len(p), -np.inf)
    np.maximum.at(group_r, rep, best)
    radii = np.where(np.isfinite(group_r[rep]), group_r[rep], r)
    gone = np.flatnonzero(rep != np.arange(len(p)))
    kept = np.flatnonzero(rep == np.arange(len(p)))
    new_index = np.searchsorted(kept, rep)
    edges = np.sort(new_index[e], axis=1) if len(e) else e
    edges = np.unique(edges[edges[:, 0] != edges[:, 1]], axis=0) if len(e) else e
    out = Skeleton(p[kept], radii[kept], edges, name=skeleton.name)
    return out, np.c_[gone, rep[gone]].astype(np.int64), p[gone], int(len(e) - len(edges))


def interpolate_bad_radii(skeleton: Skeleton) -> tuple:
    """(radii (n,), fixed (k,) int): radii that are not finite or <= 0 replaced by the harmonic
    interpolation of the valid ones over the edge graph, weights 1 / edge length: along a chain
    that is linear in arc length between the nearest valid radii, and the last valid radius
    beyond the end of a chain. SkeletonError if a part has bad radii and no valid one."""
    r = skeleton.radii.copy()
    bad = ~(np.isfinite(r) & (r > 0))
    fixed = np.flatnonzero(bad)
    if not fixed.size:
        return r, fixed
    n, e = skeleton.n_points, skeleton.edges
    lengths = np.linalg.norm(skeleton.points[e[:, 1]] - skeleton.points[e[:, 0]], axis=1)
    w = 1.0 / np.maximum(lengths, 1e-300)
    W = coo_matrix((np.r_[w, w], (np.r_[e[:, 0], e[:, 1]], np.r_[e[:, 1], e[:, 0]])), shape=(n, n)).tocsr()
    _, part = connected_components(W, directed=False)
    orphan = np.setdiff1d(part[bad], part[~bad])
    if orphan.size:
        k = fixed[np.isin(part[fixed], orphan)][0]
        raise SkeletonError(f"skeleton point {k} has radius {r[k]:g} and no point connected to it has a valid "
                            "radius to interpolate from; give the radii in the file")
    L = coo_matrix((np.asarray(W.sum(1)).ravel(), (np.arange(n), np.arange(n))), shape=(n, n)).tocsr() - W
    # Dirichlet problem: L_bb x_b = -L_bg r_g (a bad point's radius is the weighted mean of its neighbours')
    L_bb = L[fixed][:, fixed].tocsc()
    rhs = -(L[fixed][:, np.flatnonzero(~bad)] @ r[~bad])
    r[fixed] = np.atleast_1d(spsolve(L_bb, rhs))
    return r, fixed
