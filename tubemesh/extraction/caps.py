"""The input's inlet and outlet planes, and skeleton ends placed in them (tubemesh.extraction
step 5): the mesh ends at the plane through each endpoint normal to its end direction, so an
endpoint at the cap's centroid with the cap's normal as end direction puts the mesh's inlet and
outlet sections in the input's cap planes.

A cap is either an open end's boundary loop (plane fitted to the loop's points) or a flat cap
face of a closed surface, found near each endpoint as the plane that the most triangle area
lies in (a consensus over seed triangles, so noisy caps of tetrahedral-mesh exteriors, whose
normals scatter by 10-20 deg, are found as well as exactly flat ones). Rounded closed ends have
no such plane and keep :func:`tubemesh.extraction.ends._reach_closed_ends`.

Units: any length unit (the input's); tolerances are in local radii.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..skeleton import Skeleton

#: a flat cap is looked for within this many radii of an endpoint ...
CAP_SEARCH = 3.0
#: ... among triangles whose normal is within acos(CAP_FACING) of the end direction (the wall
#: near an end faces sideways; a cap cut at up to 60 deg to the vessel still counts)
CAP_FACING = 0.5
#: a triangle lies in a candidate plane if its centroid is within CAP_THICKNESS radii of it and
#: its normal within acos(CAP_NORMAL) of the plane's normal (SimVascular exteriors: caps 2-6 %
#: of their size out of plane, normals scattered up to ~25 deg)
CAP_THICKNESS, CAP_NORMAL = 0.06, np.cos(np.radians(30.0))
#: a plane is a cap if at least this share of pi r^2 lies in it (a dome's flattest patch holds a
#: few percent; a cap at least the vessel's section)
CAP_MIN_AREA = 0.4
#: ... and if its centroid is within this many radii of the end's axis line (a flat patch of a
#: neighbouring vessel or of the far side of a bend is not this end's cap)
CAP_LATERAL = 1.0
#: seed triangles tried per endpoint
CAP_SEEDS = 300
#: the end is blended from the cap plane back over this many radii (a straight piece of
#: END_STRAIGHT radii along the cap normal, then a cubic to the old skeleton), so the end
#: direction the blocks take (the chord over the last 0.75 radii) is the cap normal and the
#: turn from the vessel's axis is spread over a few radii
END_BLEND, END_STRAIGHT = 3.0, 1.0


@dataclass(frozen=True)
class Cap:
    """A plane an end of the input lies in: centroid (3,) and outward unit normal (3,), in the
    input's unit and frame; area of the cap face (0 for an open end's loop)."""

    centroid: np.ndarray
    normal: np.ndarray
    area: float = 0.0

    def validate(self) -> "Cap":
        if self.centroid.shape != (3,) or self.normal.shape != (3,) or not np.isfinite(self.centroid).all():
            raise ValueError("a cap needs a finite centroid (3,) and normal (3,)")
        if abs(np.linalg.norm(self.normal) - 1.0) > 1e-9:
            raise ValueError("a cap's normal must be a unit vector")
        return self


def loop_normals(vertices, boundary_edges, labels, centroids) -> np.ndarray:
    """(k, 3) unit normals of the least-squares planes of k boundary loops: the smallest
    principal axis of each loop's edge midpoints about its centroid (k, 3), edge-length weighted
    (boundary_edges (b, 2) int, labels (b,) loop of each edge; see surface_mesh.boundary_loops).
    The sign is arbitrary (oriented by the caller)."""
    v = np.asarray(vertices, float)
    mid = 0.5 * (v[boundary_edges[:, 0]] + v[boundary_edges[:, 1]])
    w = np.linalg.norm(v[boundary_edges[:, 1]] - v[boundary_edges[:, 0]], axis=1)
    rel = mid - centroids[labels]
    cov = np.zeros((len(centroids), 3, 3))
    np.add.at(cov, labels, w[:, None, None] * rel[:, :, None] * rel[:, None, :])
    return np.linalg.eigh(cov)[1][:, :, 0]          # eigenvalues ascending: the plane's normal


def flat_cap(centroids, normals, areas, point, direction, radius) -> Cap | None:
    """The flat cap of the end at point (3,) with outward direction (3,) and radius, or None.

    centroids, normals, areas: (m, 3), (m, 3) unit, (m,) of the surface's triangles. The cap is
    the plane, among those of CAP_SEEDS seed triangles near the end, that holds the most
    triangle area (within CAP_THICKNESS radii, normals within 30 deg), refitted twice to its
    triangles (area-weighted centroid, smallest principal axis); None if it holds less than
    CAP_MIN_AREA pi r^2 (a rounded end)."""
    rel = centroids - point
    near = (np.einsum("ij,ij->i", rel, rel) < (CAP_SEARCH * radius) ** 2) & (np.abs(normals @ direction) > CAP_FACING)
    idx = np.flatnonzero(near)
    if len(idx) == 0:
        return None
    c, n, a = centroids[idx], normals[idx], areas[idx]
    seeds = idx[:: max(1, len(idx) // CAP_SEEDS)] if len(idx) > CAP_SEEDS else idx
    sn, sc = normals[seeds], centroids[seeds]
    # (seeds, m): is triangle j in seed i's plane?
    height = sn @ c.T - np.einsum("sd,sd->s", sn, sc)[:, None]
    inside = (np.abs(height) < CAP_THICKNESS * radius) & (np.abs(sn @ n.T) > CAP_NORMAL)
    best = int(np.argmax(inside.astype(float) @ a))
    member = inside[best]
    for _ in range(2):                      # refit the plane to its triangles, take them again
        w = a[member]
        centre = (w[:, None] * c[member]).sum(axis=0) / w.sum()
        d = c[member] - centre
        normal = np.linalg.eigh((w[:, None, None] * d[:, :, None] * d[:, None, :]).sum(axis=0))[1][:, 0]
        normal = normal if normal @ direction > 0 else -normal
        member = (np.abs((c - centre) @ normal) < CAP_THICKNESS * radius) & (np.abs(n @ normal) > CAP_NORMAL)
        if not member.any():
            return None
    area = float(a[member].sum())
    w = a[member]
    centre = (w[:, None] * c[member]).sum(axis=0) / w.sum()
    off = centre - point
    if area < CAP_MIN_AREA * np.pi * radius ** 2 or np.linalg.norm(off - (off @ direction) * direction) > CAP_LATERAL * radius:
        return None
    return Cap(centre, normal, area).validate()


def _end_chain(sk: Skeleton, end: int) -> np.ndarray:
    """The skeleton point ids from endpoint end to the other end of its branch."""
    chain = next(ch for ch in sk.branches if end in (ch[0], ch[-1]))
    return np.asarray(chain if chain[0] == end else chain[::-1], np.int64)


def _hermite(a, ta, b, tb, t):
    """(len(t), 3) points of the cubic Hermite curve from a (3,) with tangent ta to b with
    tangent tb (tangents scaled by the chord) at parameters t (k,) in [0, 1]."""
    t = np.asarray(t, float)[:, None]
    chord = np.linalg.norm(b - a)
    h00, h10, h01, h11 = 2 * t**3 - 3 * t**2 + 1, t**3 - 2 * t**2 + t, -2 * t**3 + 3 * t**2, t**3 - t**2
    return h00 * a + h10 * chord * ta + h01 * b + h11 * chord * tb


def _end_on_cap(sk: Skeleton, end: int, cap: Cap):
    """The blend that puts endpoint end at cap.centroid with the cap's normal as its end
    direction: (ids (q,) of the points along it from the base towards the end, existing ones
    first, then number_new of new ones (numbered from len(sk.points) by the caller), their
    positions (q, 3) and radii (q,), number_new, the endpoint's radius, the base's id), or None where the
    branch is too short to blend. The existing points between the base and the end are reused
    in their order, so every skeleton id keeps its meaning (an --inlet given by id, say)."""
    chain = _end_chain(sk, end)
    p, r = sk.points[chain], float(sk.radii[end])
    depth = (cap.centroid - p) @ cap.normal                       # below the cap plane: > 0
    deep = np.flatnonzero(depth[1:] >= END_BLEND * r) + 1
    k = int(deep[0]) if len(deep) else int(np.argmax(depth[1:])) + 1
    straight = END_STRAIGHT * r
    if depth[k] < straight + 0.5 * r:
        return None
    base, tip = p[k], cap.centroid - straight * cap.normal
    after = p[k + 1] if k + 1 < len(p) else p[k]
    t_base = p[k - 1] - after
    t_base /= max(np.linalg.norm(t_base), 1e-300)
    steps = np.linalg.norm(np.diff(p[:k + 1], axis=0), axis=1)
    reuse = chain[1:k][::-1]                                      # from the base towards the end
    needed = max(1, int(round(np.linalg.norm(tip - base) / max(np.median(steps), 1e-300))))
    n = max(needed, len(reuse))
    curve = _hermite(base, t_base, tip, cap.normal, np.arange(1, n + 1) / n)   # its last point: tip
    arc = np.cumsum(np.linalg.norm(np.diff(np.vstack([base, curve, cap.centroid]), axis=0), axis=1))
    radii = sk.radii[chain[k]] + (r - sk.radii[chain[k]]) * arc / arc[-1]
    return reuse, curve, radii[:-1], n - len(reuse), radii[-1], int(chain[k])


def ends_on_caps(sk: Skeleton, caps: dict) -> tuple:
    """(Skeleton, set of the endpoints moved) with each endpoint e of caps ({e: Cap}) at its
    cap's centroid and its last END_STRAIGHT radii along the cap's normal, blended back into the old skeleton by a cubic over
    END_BLEND radii below the cap plane (the points there moved onto it, more appended where
    the branch's spacing needs them; radii interpolated from the blend's start to the end).
    Every point keeps its id. Ends on branches too short to blend, or whose blend would meet
    another end's (a short tube), are left as they are (not in the returned set)."""
    points, radii, edges = sk.points.copy(), sk.radii.copy(), [sk.edges]
    drop_edges, touched, done, count = [], set(), set(), len(sk.points)
    for end, cap in caps.items():                      # the skeleton's few endpoints
        out = _end_on_cap(sk, int(end), cap)
        if out is None:
            continue
        reuse, curve, curve_r, n_new, end_r, base = out
        mine = set(reuse.tolist()) | {int(end), base}
        if mine & touched:                            # a short tube: the other end's blend is here
            continue
        touched |= mine
        done.add(int(end))
        ids = np.r_[reuse, count + np.arange(n_new)].astype(np.int64)
        points = np.vstack([points, np.zeros((n_new, 3))])
        radii = np.r_[radii, np.zeros(n_new)]
        points[ids], radii[ids] = curve, curve_r
        points[end], radii[end] = cap.centroid, end_r
        if n_new:        # the new points go between the last reused one (or the base) and the end
            last = int(reuse[-1]) if len(reuse) else int(_end_chain(sk, int(end))[1])
            drop_edges.append((min(last, int(end)), max(last, int(end))))
            path = np.r_[last, ids[len(reuse):], end]
            edges.append(np.c_[path[:-1], path[1:]])
        count += n_new
    e = np.vstack(edges)
    if drop_edges:
        key = np.sort(e, axis=1)
        gone = (key[:, None, :] == np.asarray(drop_edges)[None]).all(axis=2).any(axis=1)
        e = e[~gone]
    return Skeleton(points, radii, e, name=sk.name), done


def _placed(sk: Skeleton, end: int, direction, cap: Cap) -> bool:
    """Is endpoint end already in cap's plane (at its centroid, along its normal)?"""
    r = sk.radii[end]
    return bool(np.linalg.norm(sk.points[end] - cap.centroid) < 1e-3 * r and direction @ cap.normal > np.cos(1e-2))


@dataclass(frozen=True)
class CapCandidates:
    """What ends_in_cap_planes looks for caps in, computed once per surface: the open ends'
    boundary loops (centres (k, 3), unit normals (k, 3), sign arbitrary) and the triangles'
    centroids (m, 3), unit normals (m, 3) and areas (m,)."""

    loop_centres: np.ndarray
    loop_normals: np.ndarray
    centroids: np.ndarray
    normals: np.ndarray
    areas: np.ndarray

    def validate(self) -> "CapCandidates":
        if self.loop_centres.shape != self.loop_normals.shape:
            raise ValueError(f"{len(self.loop_centres)} loop centres but {len(self.loop_normals)} loop normals")
        m = len(self.centroids)
        if self.normals.shape != (m, 3) or self.areas.shape != (m,):
            raise ValueError(f"{m} triangle centroids but normals {self.normals.shape}, areas {self.areas.shape}")
        return self


def cap_candidates(vertices, faces) -> CapCandidates:
    """CapCandidates of the triangle surface vertices (n, 3), faces (m, 3)."""
    from .surface_mesh import boundary_loops, cap_boundary_loops
    v, f = np.asarray(vertices, float), np.asarray(faces, np.int64)
    vc, _, centre_ids, _ = cap_boundary_loops(v, f)
    centres = vc[centre_ids]
    b, lab = boundary_loops(f, len(v))
    loop_n = loop_normals(v, b, lab, centres) if len(centres) else np.zeros((0, 3))
    corners = v[f]
    cross = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
    area = 0.5 * np.linalg.norm(cross, axis=1)
    normal = cross / np.maximum(2.0 * area, 1e-300)[:, None]
    return CapCandidates(centres, loop_n, corners.mean(axis=1), normal, area).validate()


def ends_in_cap_planes(sk: Skeleton, vertices, faces, candidates: CapCandidates | None = None) -> tuple:
    """(Skeleton, {endpoint id: Cap} of the ends in their cap planes) with the ends of sk put in the cap
    planes of the triangle surface vertices (n, 3), faces (m, 3) (same unit and frame) by
    ends_on_caps: an open end's boundary loop (centroid and least-squares plane) within
    CAP_SEARCH radii of the endpoint and CAP_LATERAL of its axis, else a flat cap face
    (flat_cap). Ends already there, rounded ends and ends too short to blend are left alone (only
    the first are in the returned dict). candidates: cap_candidates(vertices, faces), when the
    caller places several skeletons' ends on one surface."""
    ends, directions = sk.end_directions()
    if len(ends) == 0:
        return sk, {}
    c = cap_candidates(vertices, faces) if candidates is None else candidates
    centres, loop_n, centroid, normal, area = c.loop_centres, c.loop_normals, c.centroids, c.normals, c.areas
    caps, moved = {}, {}                             # in their plane already / to be moved
    for end, d in zip(ends, directions):             # the skeleton's few endpoints
        p, r = sk.points[end], sk.radii[end]
        cap = None
        if len(centres):
            off = centres - p
            lateral = np.linalg.norm(off - np.outer(off @ d, d), axis=1)
            ok = np.flatnonzero((np.linalg.norm(off, axis=1) < CAP_SEARCH * r) & (lateral < CAP_LATERAL * r))
            if len(ok):
                j = int(ok[np.argmin(np.linalg.norm(off[ok], axis=1))])
                cap = Cap(centres[j], loop_n[j] if loop_n[j] @ d > 0 else -loop_n[j]).validate()
        if cap is None:
            cap = flat_cap(centroid, normal, area, p, d, r)
        if cap is not None:
            (caps if _placed(sk, int(end), d, cap) else moved)[int(end)] = cap
    out, done = ends_on_caps(sk, moved)
    return out, {**caps, **{e: moved[e] for e in done}}
