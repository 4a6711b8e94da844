"""Skeleton transformations that give the block structure a better topology.

The convolution surface is always built from the user's skeleton; these only change where
junction cubes go.

* Small angles (paper Fig. 9): two branches that leave a junction at a small angle stay fused
  until their tubes separate. The junction of that pair is moved downstream to just before the
  separation, so that from the new junction the two branches leave almost side by side (a
  large angle that a cube face can take) and the old junction keeps a single stem.
"""
from __future__ import annotations

import numpy as np

from ..skeleton import Skeleton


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
                       max_rounds: int = 12):
    """Move junctions of small-angle branch pairs downstream to where the tubes separate.

    min_angle: degrees; pairs of branches closer than this at a junction are split.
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
            if angle >= min_angle:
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


def subdivide_junction_edges(skeleton: Skeleton, spacing: float = 0.5):
    """Split every edge at a junction into pieces of at most spacing * (branch radius).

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
    for a, b in sk.edges.tolist():
        ja, jb = deg[a] >= 3, deg[b] >= 3
        if ja == jb:
            edges.append((a, b))
            continue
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
