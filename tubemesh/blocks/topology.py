"""Skeleton transformations that give the block structure a better topology.

The convolution surface is always built from the user's skeleton; these only change where
junction cubes go.

* Small angles (paper Fig. 9): two branches that leave a junction at a small angle stay fused
  until their tubes separate. The junction of that pair is moved downstream to just before the
  separation, so that from the new junction the two branches leave almost side by side (a
  large angle that a cube face can take) and the old junction keeps a single stem.
* Close junctions (paper Fig. 10): a branch between two junctions too short for a
  cross-section makes the builder glue their cubes face to face; a cube glued on two
  neighbouring faces cannot be built, so such a junction and the junctions glued to it are
  merged into one junction (merge_junction_clusters).
* Crowded junctions: a cube has six faces, so a junction of more branches (the user's, or a
  merged cluster) becomes a row of junctions glued face to face along one axis, each taking the
  branches its faces meet best (split_crowded_junctions).
"""
from __future__ import annotations

from functools import lru_cache

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from ..skeleton import MAX_JUNCTION_DEGREE, Skeleton
from .structure import BlockStructureError


def _arclength(P):
    return np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(P, axis=0), axis=1))]


def _interp(chain_pts, chain_r, s, t):
    """Point and radius at arc length t along a polyline (clamped)."""
    t = np.clip(t, 0, s[-1])
    p = np.c_[[np.interp(t, s, chain_pts[:, a]) for a in range(3)]].T
    return p, np.interp(t, s, chain_r)


def _chains_at(sk: Skeleton, x: int):
    """Chains (point ids) leaving junction x, each starting at x."""
    out = []
    for c in sk.branches:
        if c[0] == x:
            out.append(c)
        if c[-1] == x and c[0] != x:
            out.append(c[::-1])
    return out


def split_small_angles(skeleton: Skeleton, min_angle: float = 60.0, separation: float = 1.05,
                       max_rounds: int = 12, per_junction: dict | None = None):
    """Move junctions of small-angle branch pairs downstream to where the tubes separate.

    min_angle: degrees; pairs of branches closer than this at a junction are split.
    per_junction: {input junction point: degrees} overriding min_angle there (blocks.adapt
        picks them where a junction's blocks fail).
    Returns (skeleton, origin): the new skeleton and, per new point, the index of the point of
    the input skeleton it came from (a moved junction maps to its original junction).
    """
    sk = skeleton
    origin = np.arange(sk.n_points)
    for _ in range(max_rounds):
        change = None
        for x in sk.junctions:
            x = int(x)
            chains = _chains_at(sk, x)
            if len(chains) < 3:
                continue
            rx = sk.radii[x]
            dirs, data = [], []
            for c in chains:
                P, R = sk.points[c], sk.radii[c]
                s = _arclength(P)
                p, _ = _interp(P, R, s, min(1.5 * rx, s[-1]))
                dirs.append((p[0] - sk.points[x]) / max(np.linalg.norm(p[0] - sk.points[x]), 1e-300))
                data.append((c, P, R, s))
            dirs = np.asarray(dirs)
            cos = np.clip(dirs @ dirs.T, -1, 1)
            np.fill_diagonal(cos, -2)
            a, b = np.unravel_index(np.argmax(cos), cos.shape)
            angle = np.degrees(np.arccos(cos[a, b]))
            if angle >= (per_junction or {}).get(int(origin[x]), min_angle):
                continue
            ca, Pa, Ra, sa = data[a]
            cb, Pb, Rb, sb = data[b]
            L = min(sa[-1], sb[-1])
            t = np.linspace(0, L, 200)
            pa, ra = _interp(Pa, Ra, sa, t)
            pb, rb = _interp(Pb, Rb, sb, t)
            sep = np.linalg.norm(pa - pb, axis=1) >= separation * (ra + rb)
            if not sep.any():
                continue
            tstar = t[np.argmax(sep)]
            # first chain points at or beyond the separation, not the chain start
            ia = int(np.searchsorted(sa, tstar))
            ib = int(np.searchsorted(sb, tstar))
            if ia >= len(ca) or ib >= len(cb) or ia == 0 or ib == 0:
                continue
            bis = dirs[a] + dirs[b]
            bis /= np.linalg.norm(bis)
            rnew = max(Ra[ia], Rb[ib])
            half = np.radians(angle) / 2
            depth = max(tstar * np.cos(half) - rnew, 0.35 * tstar)
            change = (x, ca, cb, ia, ib, sk.points[x] + depth * bis, rnew)
            break
        if change is None:
            return sk, origin
        x, ca, cb, ia, ib, pnew, rnew = change
        drop = set(ca[1:ia].tolist()) | set(cb[1:ib].tolist())
        new_id = sk.n_points
        edges = [tuple(e) for e in sk.edges.tolist()
                 if not ({e[0], e[1]} & drop)
                 and not (x in e and (ca[1] in e or cb[1] in e))]
        edges += [(x, new_id), (new_id, int(ca[ia])), (new_id, int(cb[ib]))]
        pts = np.r_[sk.points, pnew[None]]
        rad = np.r_[sk.radii, rnew]
        org = np.r_[origin, origin[x]]
        keep = np.array([i not in drop for i in range(len(pts))])
        renum = -np.ones(len(pts), np.int64)
        renum[keep] = np.arange(keep.sum())
        e = renum[np.asarray(edges)]
        sk = Skeleton(pts[keep], rad[keep], e, name=skeleton.name)
        origin = org[keep]
    return sk, origin


#: subdivide_junction_edges: a branch of two edges from a junction to an endpoint gets its second
#: edge split too when the first ends within this many of its radii of the junction: where that
#: first point is not yet clear of the junction, the cap would be the branch's only cross-section
#: and one block would run from the junction's flare to the cap (benchmarks/README.md, issue 13)
SECOND_EDGE_DEPTH = 4.0


def subdivide_junction_edges(skeleton: Skeleton, spacing: float = 0.5, depth: float = SECOND_EDGE_DEPTH):
    """Split every edge at a junction into pieces of at most spacing * (branch radius); on a
    branch of two edges from a junction to an endpoint, the second edge too where the first
    ends within depth radii of the junction.

    Sparse skeletons (SynthAorta: one point 1.3 junction radii out) otherwise leave no room to
    place the first cross-section of a branch where it just clears the junction; the inserted
    points carry the branch's own radius (the convolution surface's convention at junctions).
    Returns (skeleton, origin) as split_small_angles, inserted points mapping to the branch point.
    """
    sk = skeleton
    deg = sk.degree
    pts, rad, origin = [sk.points], [sk.radii], [np.arange(sk.n_points)]
    edges = []
    n = sk.n_points
    # second edges: (q, endpoint) where q (degree 2) lies within depth radii of a junction
    u, v = np.concatenate([sk.edges, sk.edges[:, ::-1]]).T          # every edge both ways
    near = np.zeros(sk.n_points, bool)
    near[v[(deg[u] >= 3) & (deg[v] == 2)
           & (np.linalg.norm(sk.points[v] - sk.points[u], axis=1) < depth * sk.radii[v])]] = True
    on = near[u] & (deg[v] == 1)
    # {second edge (sorted ends): its end nearer the junction}
    second = dict(zip(map(tuple, np.sort(np.c_[u[on], v[on]], axis=1).tolist()), u[on].tolist()))
    for a, b in sk.edges.tolist():
        ja, jb = deg[a] >= 3, deg[b] >= 3
        near = second.get((min(a, b), max(a, b)))
        if near is not None:
            j, q = (a, b) if near == a else (b, a)
        elif ja == jb:
            edges.append((a, b))
            continue
        else:
            j, q = (a, b) if ja else (b, a)
        L = float(np.linalg.norm(sk.points[q] - sk.points[j]))
        k = int(np.ceil(L / (spacing * sk.radii[q]))) - 1
        if k <= 0:
            edges.append((a, b))
            continue
        t = np.arange(1, k + 1)[:, None] / (k + 1)
        pts.append(sk.points[j] + t * (sk.points[q] - sk.points[j]))
        rad.append(np.full(k, sk.radii[q]))
        origin.append(np.full(k, q))
        chain = [j] + list(range(n, n + k)) + [q]
        edges.extend(zip(chain[:-1], chain[1:]))
        n += k
    if n == sk.n_points:
        return sk, np.arange(sk.n_points)
    return Skeleton(np.concatenate(pts), np.concatenate(rad), np.asarray(edges), name=sk.name), np.concatenate(origin)


#: split_crowded_junctions: half the link between the two cubes a crowded junction becomes, in
#: junction radii (a link of 2 * 0.8 r is glued face to face, cube size min(r, GLUED_FRACTION *
#: link) = 0.96 r; of 0.5 / 0.65 / 0.8 / 1.0 / 1.25, 0.8 gave the best blocks on stars of 7-10
#: branches, benchmarks in the commit message)
SPLIT_OFFSET = 0.8
#: ... the arc length along each branch, in junction radii, of the point its direction is taken to
SPLIT_REACH = 1.5


def _half_sphere(m):
    """(m, 3) unit vectors spread evenly over the half-sphere z > 0 (Fibonacci lattice)."""
    k = np.arange(m) + 0.5
    z = 1.0 - k / m
    phi = np.pi * (3.0 - np.sqrt(5.0)) * k
    rho = np.sqrt(1.0 - z * z)
    return np.c_[rho * np.cos(phi), rho * np.sin(phi), z]


@lru_cache(maxsize=1)
def _box_frames(normals=400, twists=6):
    """(normals * twists, 3, 3) read-only rotations, columns (e1, e2, n): n over a half-sphere
    (~9 degrees apart), e1 turned about n over a quarter turn in 15 degree steps (a row of cubes
    along n is the row along -n, and the same after a quarter turn about n)."""
    N = _half_sphere(normals)
    u = _unit(np.cross(N, np.eye(3)[np.argmin(np.abs(N), axis=1)]))
    v = np.cross(N, u)
    t = np.linspace(0, np.pi / 2, twists, endpoint=False)[None, :, None]
    e1 = np.cos(t) * u[:, None] + np.sin(t) * v[:, None]
    e2 = np.cross(np.broadcast_to(N[:, None], e1.shape), e1)
    frames = np.stack([e1, e2, np.broadcast_to(N[:, None], e1.shape)], axis=-1).reshape(-1, 3, 3)
    frames.setflags(write=False)
    return frames


def _edge_chains(sk: Skeleton, x: int):
    """Chains leaving junction x, one per edge at x (a loop through x twice, once each way)."""
    out = []
    for c in sk.branches:
        if c[0] == x:
            out.append(c)
        if c[-1] == x:
            out.append(c[::-1])
    return out


def cube_row_split(tips, weights, offset: float = SPLIT_OFFSET):
    """Which cube of a row of glued cubes each branch of a crowded junction leaves from.

    tips: (k, 3) a point of each branch, the junction at the origin, in junction radii;
    weights: (k,) (the builder's: the branch radius). The row has the fewest cubes m that give
    the k branches a face each (4 m + 2 >= k: four side faces per cube and the two end faces;
    m = 2 up to 10 branches), centred at (2 i - m + 1) * offset * n, i = 0..m-1, so that
    neighbours are 2 * offset apart and each is glued to its neighbours on opposite faces.
    Returns (frame (3, 3) rotation, columns e1, e2, n; cube (k,) int, the cube i of each
    branch): of the frames _box_frames, the one with the best one-to-one assignment of branches
    to faces, maximising sum w cos(direction from the cube's centre, face normal) as
    junction.orient_cube does for one cube.
    """
    from scipy.optimize import linear_sum_assignment
    tips, weights = np.asarray(tips, float), np.asarray(weights, float)
    m = max(2, int(np.ceil((len(tips) - 2) / 4)))
    R = _box_frames()
    e1, e2, n = R[:, :, 0], R[:, :, 1], R[:, :, 2]
    sides = [e1, -e1, e2, -e2]
    cube = np.r_[0, np.repeat(np.arange(m), 4), m - 1]                          # (4 m + 2,) per face
    normals = np.stack([-n] + sides * m + [n], axis=1)                          # (q, 4 m + 2, 3)
    centres = (2 * cube - m + 1)[None, :, None] * offset * n[:, None]
    d = _unit(tips[None, :, None] - centres[:, None])                           # (q, k, 4 m + 2, 3)
    gain = np.einsum("qkfi,qfi->qkf", d, normals) * weights[None, :, None]
    best, pick = -np.inf, None
    for q in range(len(R)):                  # one small assignment per candidate frame (2400: ~0.1 s)
        rows, cols = linear_sum_assignment(-gain[q])
        score = gain[q][rows, cols].sum()
        if score > best:
            best, pick = score, (q, cols)
    q, cols = pick
    return R[q], cube[cols]


def split_crowded_junctions(skeleton: Skeleton, offset: float = SPLIT_OFFSET, reach: float = SPLIT_REACH):
    """Split every junction of more than MAX_JUNCTION_DEGREE branches into a row of glued junctions.

    A junction cube has six faces. The k branches of a crowded junction x (point X, radius r)
    are shared between a row of m cubes along a direction n (cube_row_split: m = 2 for up to 10
    branches; the frame and the sharing whose faces best meet the branch directions, taken from
    X to the point at arc length reach * r along each branch). Cube i is a junction at
    X + (2 i - m + 1) * offset * r * n of radius r (x itself is cube 0) with its branches, and
    link edges 2 * offset * r long join neighbours (short: the builder glues their cubes face to
    face). The convolution surface stays the user's: only where the cubes go changes.

    offset, reach: in junction radii.
    Returns (skeleton, origin, frames): origin as split_small_angles' (the new points map to the
    junction they were split from); frames {junction point id: (3, 3) rotation}, the frame of
    each row, for its cubes (the builder orients them alike, so that their glued faces match).
    """
    sk = skeleton
    origin = np.arange(sk.n_points)
    frames = {}
    while (sk.degree > MAX_JUNCTION_DEGREE).any():
        x = int(np.flatnonzero(sk.degree > MAX_JUNCTION_DEGREE)[0])
        X, r = sk.points[x], float(sk.radii[x])
        chains = _edge_chains(sk, x)
        tips = []
        for c in chains:
            s = _arclength(sk.points[c])
            tips.append(_interp(sk.points[c], sk.radii[c], s, min(reach * r, s[-1]))[0][0])
        frame, cube = cube_row_split((np.asarray(tips) - X) / r, sk.radii[[c[1] for c in chains]], offset)
        m = int(cube.max()) + 1
        ids = np.r_[x, sk.n_points + np.arange(m - 1)]                  # cube i -> its junction point
        edges = sk.edges.copy()
        for c, i in zip(chains, cube):                                  # the edge from x to c[1] leaves cube i
            at = np.flatnonzero(((edges == x) & (edges[:, ::-1] == c[1])).any(axis=1))
            edges[at] = np.where(edges[at] == x, ids[i], edges[at])
        centres = X + (2 * np.arange(m) - m + 1)[:, None] * offset * r * frame[:, 2]
        points = np.r_[sk.points, centres[1:]]
        points[x] = centres[0]
        sk = Skeleton(points, np.r_[sk.radii, np.full(m - 1, r)], np.r_[edges, np.c_[ids[:-1], ids[1:]]],
                      name=sk.name)
        origin = np.r_[origin, np.full(m - 1, origin[x])]
        frames.update({int(j): frame for j in ids})
    return sk, origin, frames


#: Cube size limits (cube_sizes, used by the builder): a cube takes at most this
#: fraction of the distance to another junction, or to a junction it is glued to.
CUBE_FRACTION, GLUED_FRACTION = 0.42, 0.6


def cube_sizes(sk: Skeleton, glued=()):
    """(n_points,) float, cube size at each junction (0 elsewhere) as the builder sets it: the
    radius, limited to CUBE_FRACTION times the distance to any other junction and
    GLUED_FRACTION times the distance to a junction it is glued to (glued: pairs of points)."""
    J = sk.junctions
    size = np.zeros(sk.n_points)
    size[J] = sk.radii[J]
    glued = {frozenset(map(int, p)) for p in glued}
    tree = cKDTree(sk.points[J])
    for a, near in zip(J.tolist(), tree.query_ball_point(sk.points[J], sk.radii[J] / CUBE_FRACTION)):
        for b in J[near].tolist():
            if b != a:
                f = GLUED_FRACTION if frozenset((a, b)) in glued else CUBE_FRACTION
                size[a] = min(size[a], f * float(np.linalg.norm(sk.points[a] - sk.points[b])))
    return size


def _unit(v):
    """Unit vectors of v (..., 3) (zero rows stay zero)."""
    v = np.asarray(v, float)
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.where(n > 0, n, 1.0)


def _samples(sk: Skeleton, chain, samples=16):
    """Points of a chain leaving a junction (chain[0]) where the builder may put cross-sections:
    the points that subdivide_junction_edges will insert on the first edge (radius of the
    branch point, as it gives them), then the chain's own points; and on the last edge too when
    the chain ends at another junction. Returns (Q (k, 3), radii (k,), unit tangents (k, 3))."""
    P, R = sk.points[chain], sk.radii[chain]
    t = np.linspace(0, 1, samples + 2)[1:-1, None]
    far_junction = sk.degree[chain[-1]] >= 3
    if len(chain) == 2 and far_junction:      # a direct edge between junctions is not subdivided
        Q, RQ = P[1:], R[1:]
    else:
        Q = np.r_[P[0] + t * (P[1] - P[0]), P[1:]]
        RQ = np.r_[np.full(samples, R[1]), R[1:]]
        if far_junction:
            Q = np.r_[Q[:-1], P[-2] + t * (P[-1] - P[-2]), Q[-1:]]
            RQ = np.r_[RQ[:-1], np.full(samples, R[-2]), RQ[-1:]]
    tang = _unit(np.gradient(np.r_[P[:1], Q], axis=0))[1:]
    return Q, RQ, tang


def discs_clear(Q, RQ, tang, axes, separation):
    """(len(Q),) bool: the disc of radius RQ (len(Q),) normal to the unit tangent tang (len(Q), 3)
    at each point Q (len(Q), 3), sampled by 12 ring points, stays separation * r away from each
    of the axes, polylines (points (k, 3), radii (k,)) with r interpolated along them. The one
    test of whether a point near a junction is clear of the other branches there (the builder
    gives it a cross-section, topology asks whether a glued chain has room for one)."""
    a = np.eye(3)[np.argmin(np.abs(tang), axis=1)]
    e1 = _unit(np.cross(tang, a))
    e2 = np.cross(tang, e1)
    th = np.linspace(0, 2 * np.pi, 12, endpoint=False)
    ring = Q[:, None] + RQ[:, None, None] * (np.cos(th)[None, :, None] * e1[:, None]
                                             + np.sin(th)[None, :, None] * e2[:, None])
    ring = ring.reshape(-1, 3)
    ok = np.ones(len(Q), bool)
    for Qo, Ro in axes:
        qa, ab = Qo[:-1], np.diff(Qo, axis=0)
        u = np.clip(np.einsum("pij,ij->pi", ring[:, None] - qa[None], ab)
                    / np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-300), 0, 1)
        d = np.linalg.norm(ring[:, None] - (qa[None] + u[..., None] * ab[None]), axis=2)
        rq = Ro[:-1][None] * (1 - u) + Ro[1:][None] * u
        ok &= (d >= separation * rq).all(axis=1).reshape(len(Q), -1).all(axis=1)
    return ok


def _separated(sk: Skeleton, Q, RQ, tang, x, chain, branches_at, separation):
    """discs_clear of the discs at Q against every other branch at junction x (the subdivided
    first piece of each carries the branch's radius)."""
    key = tuple(chain.tolist())
    axes = []
    for o in branches_at[int(x)]:
        if tuple(o.tolist()) in (key, key[::-1]):
            continue
        Ro = sk.radii[o].copy()
        Ro[0] = Ro[1]
        axes.append((sk.points[o], Ro))
    return discs_clear(Q, RQ, tang, axes, separation)


def _clears(sk: Skeleton, chain, size, depth, separation, branches_at):
    """True if some point of a junction-to-junction chain would get a cross-section from the
    builder: at distance >= depth * size + 0.5 * its radius from both junctions and separated
    (_separated) from the other branches at both."""
    if len(chain) <= 2:
        return False   # a direct edge between junctions is not subdivided: no room
    Q, RQ, tang = _samples(sk, chain)
    Q, RQ, tang = Q[:-1], RQ[:-1], tang[:-1]          # not the far junction itself
    a, b = int(chain[0]), int(chain[-1])
    ok = ((np.linalg.norm(Q - sk.points[a], axis=1) >= depth * size[a] + 0.5 * RQ)
          & (np.linalg.norm(Q - sk.points[b], axis=1) >= depth * size[b] + 0.5 * RQ))
    for x in (a, b):
        if ok.any():
            ok[ok] = _separated(sk, Q[ok], RQ[ok], tang[ok], x, chain, branches_at, separation)
    return bool(ok.any())


def _short_links(sk: Skeleton, depth, separation, glue_factor):
    deg = sk.degree
    chains = [c for c in sk.branches if deg[c[0]] >= 3 and deg[c[-1]] >= 3 and c[0] != c[-1]]
    branches_at = {int(x): _chains_at(sk, int(x)) for x in sk.junctions}
    if not chains:
        return [], np.zeros(0, bool), cube_sizes(sk), branches_at
    size = np.zeros(sk.n_points)
    size[sk.junctions] = sk.radii[sk.junctions]
    cand = [c for c in chains if not _clears(sk, c, size, depth, separation, branches_at)]
    size = cube_sizes(sk, [(c[0], c[-1]) for c in cand])
    L = np.array([np.linalg.norm(np.diff(sk.points[c], axis=0), axis=1).sum() for c in chains])
    short = np.array([not _clears(sk, c, size, depth, separation, branches_at) for c in chains])
    ends = np.array([[c[0], c[-1]] for c in chains])
    return chains, short & (L <= glue_factor * size[ends].sum(axis=1)), size, branches_at


def short_links(skeleton: Skeleton, depth: float | None = None, separation: float = 1.05,
                glue_factor: float = 1.5):
    """Branches between two different junctions that are too short for a cross-section.

    Mirrors the builder's gluing: a branch is a candidate when none of its points would get a
    cross-section (_clears) with cube size = radius; the sizes are then limited as the builder
    does (CUBE_FRACTION, GLUED_FRACTION of the distances to other junctions), and a candidate is
    short when still none of its points would get a section and its arc length is <=
    glue_factor times the sum of the two cube sizes. The builder glues the cubes of such a pair.
    depth: where a port sits, in cube sizes (default JunctionGeometry.port_depth);
    separation: the builder's option of that name.
    Returns (chains, short): the junction-to-junction chains (point ids, both ends included) and
    a (k,) bool mask.
    """
    from .junction import JunctionGeometry
    depth = JunctionGeometry.port_depth if depth is None else depth
    chains, short, _, _ = _short_links(skeleton, depth, separation, glue_factor)
    return chains, short


def _glue_conflicts(sk: Skeleton, chains, short, size, depth, separation, branches_at):
    """Junctions the builder cannot glue: glued (short links) on two neighbouring cube faces.

    The cube is oriented as the builder does (junction.orient_cube; targets: the far junction of
    a glued branch, else the first point that clears the cube and the other branches; weights:
    radius of the branch's first point). Three or more glued branches always conflict.
    Returns a sorted list of junction point ids.
    """
    from .junction import orient_cube
    glued = {}
    for c, s in zip(chains, short):
        if s:
            glued.setdefault(int(c[0]), set()).add(tuple(c.tolist()))
            glued.setdefault(int(c[-1]), set()).add(tuple(c[::-1].tolist()))
    out = []
    for x, mine in sorted(glued.items()):
        if len(mine) < 2 or sk.degree[x] > MAX_JUNCTION_DEGREE:
            continue        # a crowded junction (a merged cluster) is split afterwards, not oriented here
        if len(mine) > 2:
            out.append(x)
            continue
        X = sk.points[x]
        dirs, weights, is_glued = [], [], []
        for o in branches_at[x]:
            g = tuple(o.tolist()) in mine
            if g:
                tgt = sk.points[o[-1]]
            else:
                Q, RQ, tang = _samples(sk, o)
                ok = np.linalg.norm(Q - X, axis=1) >= depth * size[x] + 0.5 * RQ
                if ok.any():
                    ok[ok] = _separated(sk, Q[ok], RQ[ok], tang[ok], x, o, branches_at, separation)
                tgt = Q[np.argmax(ok)] if ok.any() else sk.points[o[-1]]
            dirs.append(_unit(tgt - X))
            weights.append(sk.radii[o[1]])
            is_glued.append(g)
        _, faces = orient_cube(np.asarray(dirs), np.asarray(weights))
        axes = set((faces[np.asarray(is_glued)] // 2).tolist())
        if len(axes) > 1:
            out.append(x)
    return out


def merge_junction_clusters(skeleton: Skeleton, depth: float | None = None, separation: float = 1.05,
                            glue_factor: float = 1.5, max_degree: int | None = None,
                            radius: str = "mean", names=None, max_rounds: int = 4):
    """Merge close junctions that the builder cannot glue into one junction (paper Fig. 10).

    Two junctions joined by a short branch (short_links) get their cubes glued face to face by
    the builder. That works for a pair and for a chain glued on opposite faces of each cube
    (SynthAorta's arch: merging those instead fails all 50 cases), but not for a cube glued on
    two neighbouring faces (_glue_conflicts). Each such junction and the junctions it is glued
    to (clusters sharing a junction are one) become one junction at the radius-weighted
    centroid of the members (radius below); the short branches between members
    are dropped, every other branch at a member is reconnected to the new point, and its
    leading points within the merged radius of the new point are dropped (they lie inside the
    merged cube; the branch then leaves straight from it). Repeated (max_rounds) while merged
    junctions make new conflicts.
    A cluster is left unmerged (the builder then reports it) when a branch that is not short
    joins two of its members (it would become a loop) or when two of its branches would become
    one edge.

    depth, separation, glue_factor: the short-branch criterion of short_links.
    max_degree: a merged junction with more branches raises BlockStructureError naming the
        cluster's skeleton points (None: any; the builder splits a merged junction of more than
        MAX_JUNCTION_DEGREE branches with split_crowded_junctions).
    radius: of the merged junction: "mean" (radius-weighted, sum r^2 / sum r) or "max". The
        largest member's radius gives a cube too big for the thin branches of the smaller
        members: of 16 hand-built clusters (a junction with two close child bifurcations), 14
        build valid blocks with "mean", 4 with "max"; of the 60 random trees of
        tests/core/test_blocks_property.py's generator, 44 and 45 (the merged ones at min
        corner SJ 0.18 / 0.25 with "mean", 0.14 / 0.08 / 0.008 with "max").
    names: (n,) int, the number each point is named by in errors (the user's numbering when the
        skeleton was already transformed; default its index).
    Returns (skeleton, origin) as split_small_angles; a merged junction maps to its member of
    largest radius (the lowest index among equals).
    """
    from .junction import JunctionGeometry
    depth = JunctionGeometry.port_depth if depth is None else depth
    if radius not in ("mean", "max"):
        raise ValueError(f"radius must be 'mean' or 'max', not {radius!r}")
    sk = skeleton
    origin = np.arange(sk.n_points)
    names = origin if names is None else np.asarray(names)
    for _ in range(max_rounds):
        if len(sk.junctions) < 3:
            break
        chains, short, size, branches_at = _short_links(sk, depth, separation, glue_factor)
        if short.sum() < 2:
            break
        bad = _glue_conflicts(sk, chains, short, size, depth, separation, branches_at)
        if not bad:
            break
        new, o = _merge(sk, chains, short, bad, names[origin], max_degree, radius)
        if new is None:
            break
        sk, origin = new, origin[o]
    return sk, origin


def _merge(sk: Skeleton, chains, short, bad, names, max_degree, radius_rule):
    """One round of merge_junction_clusters: (skeleton, origin), or (None, None) if no cluster
    could be merged."""
    J = sk.junctions
    jid = -np.ones(sk.n_points, np.int64)
    jid[J] = np.arange(len(J))
    short_keys = {tuple(c.tolist()) for c, s in zip(chains, short) if s}
    # a conflicting junction with the junctions glued to it; groups sharing a junction join
    pairs = np.array([[c[0], c[-1]] for c, s in zip(chains, short)
                      if s and (int(c[0]) in bad or int(c[-1]) in bad)], np.int64).reshape(-1, 2)
    g = coo_matrix((np.ones(len(pairs)), (jid[pairs[:, 0]], jid[pairs[:, 1]])), shape=(len(J), len(J)))
    _, lab = connected_components(g, directed=False)
    clusters = [J[lab == c] for c in np.unique(lab[jid[bad]])]
    in_cluster = np.zeros(sk.n_points, bool)
    in_cluster[np.concatenate(clusters)] = True
    branches = sk.branches
    alias = np.arange(sk.n_points + len(clusters))   # merged members -> their new point
    drop = np.zeros(sk.n_points, bool)
    edges = {tuple(sorted(e)) for e in sk.edges.tolist()}
    new_pts, new_rad, new_org = [], [], []
    for members in clusters:
        mset = set(members.tolist())
        r = sk.radii[members]
        centre = (r[:, None] * sk.points[members]).sum(axis=0) / r.sum()
        radius = float(r.max()) if radius_rule == "max" else float((r * r).sum() / r.sum())
        inner, outer, loop = [], [], False   # short branches; branches leaving (oriented out)
        for c in branches:
            a, b = int(c[0]), int(c[-1])
            if a in mset and b in mset:
                if tuple(c.tolist()) in short_keys:
                    inner.append(c)
                else:
                    loop = True          # would close a loop at the merged junction
            elif a in mset or b in mset:
                outer.append(c if a in mset else c[::-1])
        if loop:
            continue
        if max_degree is not None and len(outer) > max_degree:
            raise BlockStructureError(
                f"junctions at skeleton points {sorted(set(names[members].tolist()))} are within a cube's size of "
                f"each other (a cluster of close junctions) and merged would be one junction of {len(outer)} "
                f"branches; at most {max_degree} are supported: move them apart or remove side branches in the "
                "skeleton")
        new_id = sk.n_points + len(new_pts)
        rm, add, gone = [], [], []
        for c in outer:
            # leading points inside the merged cube go (never the far end, nor on a branch to
            # another cluster, whose far side may drop points too)
            k = 1
            while k < len(c) - 1 and not in_cluster[c[-1]] and np.linalg.norm(sk.points[c[k]] - centre) < radius:
                rm.append(int(c[k]))
                k += 1
            add.append((new_id, int(c[k])))
            gone.append(c[:k + 1])
        if len({(a, int(alias[b])) for a, b in add}) < len(add):
            continue   # two branches would become one edge: leave the cluster to the builder
        for c in inner + gone:
            edges -= {tuple(sorted(e)) for e in zip(c[:-1].tolist(), c[1:].tolist())}
        edges |= set(add)
        for c in inner:
            drop[c[1:-1]] = True
        drop[rm] = True
        drop[members] = True
        alias[members] = new_id
        new_pts.append(centre)
        new_rad.append(radius)
        new_org.append(int(members[np.argmax(r)]))
    if not new_pts:
        return None, None
    pts = np.r_[sk.points, np.asarray(new_pts)]
    rad = np.r_[sk.radii, np.asarray(new_rad)]
    org = np.r_[np.arange(sk.n_points), np.asarray(new_org, np.int64)]
    keep = np.r_[~drop, np.ones(len(new_pts), bool)]
    # a direct edge between two merged clusters is listed once
    e = np.unique(np.sort(alias[np.asarray(sorted(edges), np.int64)], axis=1), axis=0)
    renum = -np.ones(len(pts), np.int64)
    renum[keep] = np.arange(keep.sum())
    return Skeleton(pts[keep], rad[keep], renum[e], name=sk.name), org[keep]


#: overlapping_branches: tubes closer than this fraction of r_p + r_q (centre to centre) overlap
OVERLAP_FRACTION = 0.8
#: ... unless both points lie within this many (r_p + r_q), plus 1.5 junction radii, of one
#: junction, where branches leaving it at a small angle still share their tube
OVERLAP_NEAR_JUNCTION = 3.0


def overlapping_branches(sk: Skeleton):
    """The first pair of points (ids in sk) of different branches whose tubes overlap away from
    the junctions (the surface of such a skeleton joins vessels the skeleton keeps apart, so
    no mesh of it has the skeleton's topology), or None.

    Junction points are not tested; pairs within OVERLAP_NEAR_JUNCTION of a common junction are
    exempt (fused small-angle branches; the builder splits them).
    """
    label = -np.ones(sk.n_points, np.int64)
    for k, c in enumerate(sk.branches):
        label[c[1:-1]] = k
        label[c[[0, -1]][sk.degree[c[[0, -1]]] < 3]] = k
    P, R = sk.points, sk.radii
    pairs = cKDTree(P).query_pairs(2.0 * OVERLAP_FRACTION * R.max(), output_type="ndarray")
    if not len(pairs):
        return None
    a, b = pairs[:, 0], pairs[:, 1]
    rs = R[a] + R[b]
    hit = (label[a] >= 0) & (label[b] >= 0) & (label[a] != label[b])
    hit &= np.linalg.norm(P[a] - P[b], axis=1) < OVERLAP_FRACTION * rs
    a, b, rs = a[hit], b[hit], rs[hit]
    J = sk.junctions
    if len(a) and len(J):
        reach = OVERLAP_NEAR_JUNCTION * rs[:, None] + 1.5 * R[J][None]
        near = ((np.linalg.norm(P[a][:, None] - P[J][None], axis=2) < reach)
                & (np.linalg.norm(P[b][:, None] - P[J][None], axis=2) < reach)).any(axis=1)
        a, b = a[~near], b[~near]
    return (int(a[0]), int(b[0])) if len(a) else None
