"""Curve skeletons with a radius per point: the input of every meshing stage.

A skeleton is an undirected graph embedded in R^3. Points with three or more
neighbours are *junctions*, points with one neighbour are *endpoints*; chains of
degree-2 points between those are *branches*. Cycles are allowed.

Everything here is numpy/scipy only. VTK readers live in :mod:`tubemesh.vtkio`.
"""
from __future__ import annotations

import csv
import json
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

#: branches one junction cube takes (one per face); blocks.topology.split_crowded_junctions
#: shares the branches of a junction with more between a row of glued cubes
MAX_JUNCTION_DEGREE = 6

#: Point-array names that hold the radius, in the order they are tried.
RADIUS_ARRAY_NAMES = ("Radius", "radius", "radii", "Radii", "MaximumInscribedSphereRadius")


#: ends the refusals that tubemesh.repair.repair_skeleton would have fixed
REPAIR_HINT = "--repair (filters: Repair) fixes it"


class SkeletonError(ValueError):
    """A skeleton that cannot be meshed; the message names the point or edge."""


@dataclass(frozen=True, eq=False)
class Skeleton:
    """Curve skeleton.

    points: (n, 3) float, positions (any length unit; the mesh keeps it).
    radii:  (n,) float, vessel radius at each point, same unit, > 0.
    edges:  (m, 2) int, undirected segments between point indices.
    """

    points: np.ndarray
    radii: np.ndarray
    edges: np.ndarray
    name: str = field(default="skeleton")

    def __post_init__(self):
        object.__setattr__(self, "points", np.ascontiguousarray(self.points, dtype=float).reshape(-1, 3))
        object.__setattr__(self, "radii", np.ascontiguousarray(self.radii, dtype=float).reshape(-1))
        object.__setattr__(self, "edges", np.ascontiguousarray(self.edges, dtype=np.int64).reshape(-1, 2))

    # ------------------------------------------------------------------ graph
    @property
    def n_points(self) -> int:
        return len(self.points)

    @property
    def n_edges(self) -> int:
        return len(self.edges)

    @cached_property
    def degree(self) -> np.ndarray:
        """(n,) int, number of edges at each point."""
        return np.bincount(self.edges.ravel(), minlength=self.n_points)

    @cached_property
    def junctions(self) -> np.ndarray:
        """Indices of points with >= 3 neighbours."""
        return np.flatnonzero(self.degree >= 3)

    @cached_property
    def endpoints(self) -> np.ndarray:
        """Indices of points with exactly one neighbour."""
        return np.flatnonzero(self.degree == 1)

    @cached_property
    def neighbours(self) -> list:
        """neighbours[i]: (deg_i,) int array of the points adjacent to i, sorted by edge id."""
        e = self.edges
        src = np.concatenate([e[:, 0], e[:, 1]])
        dst = np.concatenate([e[:, 1], e[:, 0]])
        order = np.lexsort((np.concatenate([np.arange(len(e))] * 2), src))
        src, dst = src[order], dst[order]
        splits = np.searchsorted(src, np.arange(1, self.n_points))
        return np.split(dst, splits)

    @cached_property
    def component_labels(self) -> np.ndarray:
        """(n,) int, connected-component label of each point."""
        return connected_components(self._adjacency(), directed=False)[1]

    @property
    def n_components(self) -> int:
        return int(self.component_labels.max()) + 1 if self.n_points else 0

    @cached_property
    def n_cycles(self) -> int:
        """Number of independent cycles (edges - points + components)."""
        return int(self.n_edges - self.n_points + self.n_components)

    @cached_property
    def branches(self) -> list:
        """Chains of point indices between junctions/endpoints (both ends included).

        A cycle without any junction or endpoint is returned as one chain that starts
        and ends at its lowest point index.
        """
        deg = self.degree
        nbrs = self.neighbours
        is_node = deg != 2
        used = np.zeros(self.n_edges, dtype=bool)
        edge_id = {}
        for k, (a, b) in enumerate(self.edges):
            edge_id.setdefault((a, b), k)
            edge_id.setdefault((b, a), k)
        chains = []

        def walk(start, nxt):
            chain = [start]
            prev, cur = start, nxt
            used[edge_id[(prev, cur)]] = True
            while not is_node[cur] and cur != start:
                chain.append(cur)
                a, b = nbrs[cur]
                step = b if a == prev else a
                if used[edge_id[(cur, step)]]:
                    break
                prev, cur = cur, step
                used[edge_id[(prev, cur)]] = True
            chain.append(cur)
            return chain

        for s in np.flatnonzero(is_node):
            for t in nbrs[s]:
                if not used[edge_id[(s, t)]]:
                    chains.append(walk(int(s), int(t)))
        for k in np.flatnonzero(~used):  # pure loops
            if used[k]:
                continue
            s = int(self.edges[k].min())
            chains.append(walk(s, int(nbrs[s][0])))
        return [np.asarray(c, dtype=np.int64) for c in chains]

    def _adjacency(self):
        n = self.n_points
        e = self.edges
        return coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(n, n)).tocsr()

    def component(self, label: int) -> "Skeleton":
        """The sub-skeleton of one connected component, points renumbered."""
        keep = np.flatnonzero(self.component_labels == label)
        new = -np.ones(self.n_points, dtype=np.int64)
        new[keep] = np.arange(len(keep))
        emask = np.isin(self.edges[:, 0], keep)
        return Skeleton(self.points[keep], self.radii[keep], new[self.edges[emask]], name=f"{self.name}[{label}]")

    def components(self) -> list:
        return [self.component(c) for c in range(self.n_components)]

    @property
    def bounds(self) -> np.ndarray:
        """(2, 3) float, min and max corner of the points padded by their radii."""
        r = self.radii[:, None]
        return np.array([(self.points - r).min(0), (self.points + r).max(0)])

    def summary(self) -> dict:
        return {
            "points": self.n_points,
            "edges": self.n_edges,
            "junctions": int(len(self.junctions)),
            "endpoints": int(len(self.endpoints)),
            "components": self.n_components,
            "cycles": self.n_cycles,
            "max_degree": int(self.degree.max()) if self.n_points else 0,
            "radius_range": [float(self.radii.min()), float(self.radii.max())] if self.n_points else [],
        }

    # ------------------------------------------------------------- validation
    def validate(self, coincident_tol: float = 1e-3) -> "Skeleton":
        """Raise :class:`SkeletonError` naming the first bad point or edge; return self.

        coincident_tol: two points closer than coincident_tol * min(radius) are coincident.
        Any number of branches may meet at a point (the block builder splits a junction of more
        than MAX_JUNCTION_DEGREE into glued ones).
        """
        p, r, e = self.points, self.radii, self.edges
        if p.shape[0] == 0:
            raise SkeletonError("skeleton has no points")
        if r.shape != (p.shape[0],):
            raise SkeletonError(f"radii has shape {r.shape}, expected ({p.shape[0]},)")
        if e.shape[0] == 0:
            raise SkeletonError("skeleton has no edges")
        bad = np.flatnonzero(~np.isfinite(p).all(1))
        if bad.size:
            raise SkeletonError(f"skeleton point {bad[0]} has a non-finite coordinate {p[bad[0]].tolist()}")
        bad = np.flatnonzero(~np.isfinite(r))
        if bad.size:
            raise SkeletonError(f"skeleton point {bad[0]} has a non-finite radius {r[bad[0]]}; {REPAIR_HINT} "
                                "(radius from its neighbours)")
        bad = np.flatnonzero(r <= 0)
        if bad.size:
            raise SkeletonError(f"skeleton point {bad[0]} has radius {r[bad[0]]:g} <= 0; {REPAIR_HINT} "
                                "(radius from its neighbours)")
        bad = np.flatnonzero((e < 0).any(1) | (e >= len(p)).any(1))
        if bad.size:
            raise SkeletonError(f"edge {bad[0]} {e[bad[0]].tolist()} refers to a point that does not exist")
        bad = np.flatnonzero(e[:, 0] == e[:, 1])
        if bad.size:
            raise SkeletonError(f"edge {bad[0]} joins skeleton point {e[bad[0], 0]} to itself; {REPAIR_HINT}")
        key = np.sort(e, axis=1)
        _, first, counts = np.unique(key, axis=0, return_index=True, return_counts=True)
        if (counts > 1).any():
            k = np.sort(first[counts > 1])[0]
            dup = np.flatnonzero((key == key[k]).all(1))
            raise SkeletonError(f"edges {dup.tolist()} both join skeleton points {key[k].tolist()} (duplicate edge); "
                                f"{REPAIR_HINT}")
        pairs = cKDTree(p).query_pairs(coincident_tol * float(r.min()), output_type="ndarray")
        if len(pairs):
            a, b = sorted(pairs[np.lexsort(pairs.T[::-1])][0])
            raise SkeletonError(f"skeleton points {a} and {b} coincide at {p[a].tolist()}; {REPAIR_HINT} "
                                "(merges them)")
        deg = self.degree
        bad = np.flatnonzero(deg == 0)
        if bad.size:
            raise SkeletonError(f"skeleton point {bad[0]} is isolated (no edge)")
        return self

    # ------------------------------------------------------------ conversions
    @classmethod
    def from_polylines(cls, points, radii, lines, merge_tol: float | None = None, name="skeleton") -> "Skeleton":
        """Build a skeleton from polylines that may repeat shared parts (VMTK centerlines: one
        line per inlet -> outlet path, overlapping up to each bifurcation).

        points: (n, 3) float; radii: (n,) float; lines: list of (k,) int index arrays.
        merge_tol: a point of a later line closer than merge_tol * radius to an earlier line's
        centerline is that line's point (None: tubemesh.centerlines.MERGE_TOL, 0.1); see
        tubemesh.centerlines.merge_centerline_paths. Points used by no line are dropped.
        """
        from .centerlines import MERGE_TOL, merge_centerline_paths
        points = np.asarray(points, float).reshape(-1, 3)
        radii = np.asarray(radii, float).reshape(-1)
        n = len(points)
        bad = np.flatnonzero(~np.isfinite(points).all(1))
        if bad.size:
            raise SkeletonError(f"skeleton point {bad[0]} has a non-finite coordinate {points[bad[0]].tolist()}")
        lines = [np.asarray(line, dtype=np.int64) for line in lines]
        for k, line in enumerate(lines):
            if line.size and (line.min() < 0 or line.max() >= n):
                bad = line[(line < 0) | (line >= n)][0]
                raise SkeletonError(f"polyline {k} refers to point {bad}, but there are {n} points (0..{n - 1})")
        used, edges = merge_centerline_paths(points, radii, lines, MERGE_TOL if merge_tol is None else merge_tol)
        return cls(points[used], radii[used], np.searchsorted(used, edges), name=name)

    def end_directions(self, window: float = 0.75):
        """(endpoints (k,) int, unit outward directions (k, 3)): the chord over the last
        window * radius of arc length of each end branch (robust to a kinked last segment)."""
        ends = self.endpoints
        d = np.zeros((len(ends), 3))
        where = {int(e): k for k, e in enumerate(ends)}
        for c in self.branches:
            for chain in (c, c[::-1]):
                k = where.get(int(chain[-1]))
                if k is None:
                    continue
                P = self.points[chain[::-1]]
                s = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(P, axis=0), axis=1))]
                h = min(window * self.radii[chain[-1]], s[-1])
                back = np.array([np.interp(h, s, P[:, i]) for i in range(3)])
                d[k] = P[0] - back
        return ends, d / np.linalg.norm(d, axis=1, keepdims=True)

    def extended_ends(self, factor: float = 3.0) -> "Skeleton":
        """A copy with one extra point beyond every endpoint, factor * radius further along the
        end direction (same radius). A convolution surface of the extended skeleton stays a
        tube up to and past the endpoint, so the cap plane at the endpoint cuts it cleanly
        instead of meeting the rounded end of the field."""
        ends, d = self.end_directions()
        if len(ends) == 0:
            return self
        new = self.points[ends] + factor * self.radii[ends, None] * d
        ids = self.n_points + np.arange(len(ends))
        return Skeleton(np.r_[self.points, new], np.r_[self.radii, self.radii[ends]],
                        np.r_[self.edges, np.c_[ends, ids]], name=self.name)

    def to_dict(self) -> dict:
        return {"points": self.points.tolist(), "radii": self.radii.tolist(), "edges": self.edges.tolist()}


# ---------------------------------------------------------------- plain formats
def read_swc(path) -> Skeleton:
    """SWC: `id type x y z radius parent` per line, '#' comments, parent -1 for roots."""
    rows = []
    for lineno, line in enumerate(Path(path).read_text().splitlines(), 1):
        line = line.strip()
        if line and not line.startswith("#"):
            vals = _numbers(line.split(), path, lineno)
            if len(vals) < 7:
                raise SkeletonError(f"{path}: line {lineno}: an SWC row needs 7 columns "
                                    f"(id type x y z radius parent), got {len(vals)}")
            rows.append(vals[:7])
    if not rows:
        raise SkeletonError(f"{path}: no SWC rows")
    a = np.asarray(rows)
    ids = _indices(a[:, 0], f"{path}: SWC row")
    parents = _indices(a[:, 6], f"{path}: SWC row")
    index = {int(i): k for k, i in enumerate(ids)}
    edges = [(index[int(par)], k) for k, par in enumerate(parents) if par >= 0 and int(par) in index]
    return Skeleton(a[:, 2:5], a[:, 5], np.asarray(edges, np.int64).reshape(-1, 2), name=Path(path).stem)


def _numbers(fields, path, lineno) -> list:
    """The floats of one text row; SkeletonError naming the file, line and field otherwise."""
    try:
        return [float(v) for v in fields if v.strip() != ""]
    except ValueError:
        bad = next(v for v in fields if v.strip() and not _is_float(v))
        raise SkeletonError(f"{path}: line {lineno}: {bad.strip()!r} is not a number") from None


def _is_float(v) -> bool:
    try:
        float(v)
        return True
    except ValueError:
        return False


def _indices(values, what: str) -> np.ndarray:
    """Point indices as int64, refusing non-integers (an edge 0.5 is an error, not point 0).

    values: (m,) or (m, k) numbers; what names the rows in the message ("x.csv: CSV edge")."""
    a = np.asarray(values, dtype=float)
    flat = a.ravel()
    bad = np.flatnonzero(~np.isfinite(flat) | (flat != np.round(flat)))
    if bad.size:
        row = bad[0] // a.shape[1] if a.ndim == 2 else bad[0]
        raise SkeletonError(f"{what} {row}: {flat[bad[0]]:g} is not an integer point index")
    return a.astype(np.int64)


def write_swc(skeleton: Skeleton, path) -> None:
    """SWC needs a forest: edges that close a cycle are dropped (with a comment)."""
    from scipy.sparse.csgraph import breadth_first_order
    parent = -np.ones(skeleton.n_points, dtype=np.int64)
    adj = skeleton._adjacency()
    for c in range(skeleton.n_components):
        root = int(np.flatnonzero(skeleton.component_labels == c)[0])
        _, pred = breadth_first_order(adj, root, directed=False)
        sel = pred >= 0
        parent[sel] = pred[sel]
    with open(path, "w") as f:
        f.write("# written by tubemesh: id type x y z radius parent\n")
        for i, (p, r) in enumerate(zip(skeleton.points, skeleton.radii)):
            par = parent[i] + 1 if parent[i] >= 0 else -1
            f.write(f"{i + 1} 0 {p[0]:.17g} {p[1]:.17g} {p[2]:.17g} {r:.17g} {par}\n")


def read_json(path) -> Skeleton:
    """JSON object with keys points (n,3), radii (n,), edges (m,2) (integers)."""
    try:
        d = json.loads(Path(path).read_text())
    except json.JSONDecodeError as exc:
        raise SkeletonError(f"{path}: not valid JSON ({exc})") from None
    if not isinstance(d, dict):
        raise SkeletonError(f"{path}: the JSON top level is a {type(d).__name__}; a skeleton is an object "
                            "with keys points, radii, edges")
    missing = [k for k in ("points", "radii", "edges") if k not in d]
    if missing:
        raise SkeletonError(f"{path}: JSON skeleton needs keys points, radii, edges; missing {missing}")
    shapes = {"points": (-1, 3), "radii": (-1,), "edges": (-1, 2)}
    arrays = {}
    for key, shape in shapes.items():
        try:
            a = np.asarray(d[key], dtype=float)
        except (TypeError, ValueError):
            raise SkeletonError(f"{path}: JSON {key} must be an array of numbers of shape "
                                f"{'(n, ' + str(shape[1]) + ')' if len(shape) > 1 else '(n,)'}") from None
        if a.ndim != len(shape) or (len(shape) > 1 and a.shape[1] != shape[1]):
            raise SkeletonError(f"{path}: JSON {key} has shape {a.shape}, expected "
                                f"{'(n, ' + str(shape[1]) + ')' if len(shape) > 1 else '(n,)'}")
        arrays[key] = a
    edges = _indices(arrays["edges"], f"{path}: JSON edge").reshape(-1, 2)
    return Skeleton(arrays["points"], arrays["radii"], edges, name=Path(path).stem)


def write_json(skeleton: Skeleton, path) -> None:
    Path(path).write_text(json.dumps(skeleton.to_dict()))


def read_csv(path) -> Skeleton:
    """CSV with a header. Point rows: `x,y,z,radius[,parent]`; or two files' worth in one:
    rows with columns `x,y,z,radius` and, after a line `edges`, rows `a,b` (0-based integers)."""
    text = Path(path).read_text().splitlines()
    pts, edges, parents = [], [], []
    mode = "points"
    for lineno, row in enumerate(csv.reader(text), 1):
        if not row or row[0].strip().startswith("#"):
            continue
        head = row[0].strip().lower()
        if head in ("x", "edges", "a", "source"):
            mode = "edges" if head in ("edges", "a", "source") else "points"
            continue
        vals = _numbers(row, path, lineno)
        if mode == "points" and len(vals) < 4:
            raise SkeletonError(f"{path}: line {lineno}: a point row needs x,y,z,radius, got {len(vals)} columns")
        if mode == "edges" and len(vals) != 2:
            raise SkeletonError(f"{path}: line {lineno}: an edge row needs 2 columns a,b, got {len(vals)}")
        if mode == "points":
            pts.append(vals[:4])
            if len(vals) > 4:
                parents.append(vals[4])
        else:
            edges.append(vals)
    a = np.asarray(pts, float)
    if a.ndim != 2 or a.shape[1] < 4:
        raise SkeletonError(f"{path}: CSV skeleton needs columns x,y,z,radius")
    edges = _indices(edges, f"{path}: CSV edge").reshape(-1, 2)
    if not len(edges) and parents:
        parents = _indices(parents, f"{path}: CSV point")
        edges = np.asarray([[p, k] for k, p in enumerate(parents) if p >= 0], np.int64).reshape(-1, 2)
    return Skeleton(a[:, :3], a[:, 3], edges, name=Path(path).stem)


def write_csv(skeleton: Skeleton, path) -> None:
    with open(path, "w") as f:
        f.write("x,y,z,radius\n")
        for p, r in zip(skeleton.points, skeleton.radii):
            f.write(f"{p[0]:.17g},{p[1]:.17g},{p[2]:.17g},{r:.17g}\n")
        f.write("edges\n")
        for a, b in skeleton.edges:
            f.write(f"{a},{b}\n")


def read_plain(path, **options) -> Skeleton:
    """Read a skeleton file chosen by its extension (tubemesh.formats, kind "skeleton"); options
    (radius_array, merge_tol) reach the formats that take them (.vtp/.vtk, read through vtkio)."""
    from . import formats
    try:
        fmt = formats.find(path, "skeleton", "read")
    except ValueError as exc:
        raise SkeletonError(str(exc)) from None
    return fmt.read(path, **options)


# ------------------------------------------------------------ synthetic shapes
def straight_tube(n_segments: int = 25, length: float = 25.0, radius=1.0) -> Skeleton:
    """A straight tube along +z: n_segments + 1 points; radius scalar or (start, end)."""
    z = np.linspace(0.0, length, n_segments + 1)
    pts = np.c_[np.zeros_like(z), np.zeros_like(z), z]
    r = np.broadcast_to(np.linspace(*np.broadcast_to(radius, (2,)), n_segments + 1), z.shape)
    e = np.c_[np.arange(n_segments), np.arange(1, n_segments + 1)]
    return Skeleton(pts, r, e, name="straight_tube")


def star_junction(directions, lengths=6.0, radii=1.0, points_per_branch=6, name="star") -> Skeleton:
    """A junction at the origin with one straight branch per direction.

    directions: (k, 3) float; lengths: scalar or (k,); radii: scalar (all) or (k + 1,) with the
    junction radius first, then one radius per branch.
    """
    d = np.asarray(directions, float)
    d = d / np.linalg.norm(d, axis=1, keepdims=True)
    k = len(d)
    lengths = np.broadcast_to(np.asarray(lengths, float), (k,))
    radii = np.broadcast_to(np.asarray(radii, float), (k + 1,)) if np.ndim(radii) else np.full(k + 1, float(radii))
    pts, rad, edges = [np.zeros(3)], [radii[0]], []
    for b in range(k):
        t = np.linspace(0, lengths[b], points_per_branch + 1)[1:]
        base = len(pts)
        pts.extend(t[:, None] * d[b])
        rad.extend(np.full(len(t), radii[b + 1]))
        edges.append([0, base])
        edges.extend([[base + i, base + i + 1] for i in range(len(t) - 1)])
    return Skeleton(np.asarray(pts), np.asarray(rad), np.asarray(edges), name=name)
