"""The skeleton's ends: tracked to closed ends, attached to open ends' caps, carried to the
cap, end radii, and the branch resampling that keeps them (tubemesh.extraction step 5)."""
from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from ..skeleton import Skeleton
from .base import ExtractionOptions
from .graph import _Graph, _resample_chain, _smooth_chain


def _extend_ends(g: _Graph, cap_set, radius_fn, inside, samples, stree, max_steps=400):
    """Closed ends: contraction leaves endpoints short of the (closed) vessel end. Track each
    endpoint that is not an open-end cap centre further along its vessel (steps of half a
    radius, re-centred in the normal plane) while the vessel goes on; like VMTK's centerlines
    it stops where the inscribed sphere touches the end (the nearest wall point lies ahead).
    Returns (number extended, cap point set)."""
    sk = g.skeleton()
    new_caps = set(cap_set)
    count = 0
    tail_drop = np.zeros(len(g.points), bool)
    for end in sk.endpoints:
        if int(end) in cap_set:
            continue
        chain = next(ch for ch in sk.branches if end in (ch[0], ch[-1]))
        if chain[0] != end:
            chain = chain[::-1]
        if len(chain) < 2:
            continue
        # an end pressed against the wall (a contracted vertex that never left it) cannot be
        # tracked on: drop the tail whose radius is below half the branch's median, track on
        # from the first point clear of the wall
        r_ch = radius_fn(g.points[chain])
        clear = np.flatnonzero(r_ch[:-1] >= 0.5 * np.median(r_ch))
        if len(clear) and clear[0] > 0:
            tail_drop[chain[:clear[0]]] = True
            chain = chain[clear[0]:]
            end = chain[0]
        p = g.points[end].copy()
        r0 = float(radius_fn(p)[0])
        # direction from a point about two radii back
        back = chain[1:]
        dist = np.linalg.norm(g.points[back] - p, axis=1)
        k = int(np.argmax(dist >= 2 * r0)) if (dist >= 2 * r0).any() else len(back) - 1
        t = p - g.points[back[k]]
        if np.linalg.norm(t) == 0:
            continue
        t /= np.linalg.norm(t)
        track = []
        r_prev = r0
        for _ in range(max_steps):
            step = 0.5 * r_prev
            q = p + step * t
            if not inside(q[None])[0]:
                break
            # re-centre q in the plane normal to t (ascent of the distance to the surface)
            d, j = stree.query(q)
            h = 0.25 * d
            for _ in range(8):
                u = q - samples[j]
                u -= np.dot(u, t) * t
                nu = np.linalg.norm(u)
                if nu == 0:
                    break
                cand = q + h * u / nu
                d2, j2 = stree.query(cand)
                if d2 > d and inside(cand[None])[0]:
                    q, d, j = cand, d2, j2
                else:
                    h *= 0.5
            # stop like VMTK where the inscribed sphere touches the end: the nearest wall point
            # lies ahead, or the vessel suddenly narrows
            ahead = np.dot(samples[j] - q, t) / max(d, 1e-300)
            if ahead > 0.5 or d < 0.6 * r_prev:
                break
            t_new = q - p
            t_new = 0.5 * t + 0.5 * t_new / max(np.linalg.norm(t_new), 1e-300)
            t = t_new / max(np.linalg.norm(t_new), 1e-300)
            track.append(q)
            p, r_prev = q, d
        if not track:
            continue
        pts = np.vstack(track)
        base = len(g.points)
        g.points = np.vstack([g.points, pts])
        ids = np.concatenate([[end], base + np.arange(len(pts))])
        g.edges = np.vstack([g.edges, np.c_[ids[:-1], ids[1:]]])
        count += 1
    if tail_drop.any():
        keep = np.ones(len(g.points), bool)  # the tracks were appended after the old points
        keep[: len(tail_drop)] = ~tail_drop
        new = g.compact(keep)
        new_caps = set(int(new[i]) for i in new_caps)
    return count, new_caps


def _end_radii(p, e, radii, cap_nodes):
    """Endpoints on a closed end: distance to the surface there is the distance to the cap.
    Walking in from each such endpoint, points whose arclength from the end is below their
    radius take the radius of the first point beyond (whose sphere no longer touches the cap).
    Open-end cap centres (cap_nodes on an open surface) keep their rim distance."""
    r = radii.copy()
    sk = Skeleton(p, np.maximum(r, 1e-300), e)
    open_caps = set(int(c) for c in cap_nodes)
    deg = sk.degree
    for ch in sk.branches:
        for chain in (ch, ch[::-1]):
            end = int(chain[0])
            if deg[end] != 1 or end in open_caps and r[end] > 0.8 * r[chain[1]]:
                continue
            s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(p[chain], axis=0), axis=1))])
            ok = np.flatnonzero(s >= r[chain])
            ok = ok[ok > 0]
            if len(ok):
                k = int(ok[0])
                r[chain[:k]] = r[chain[k]]
    return r


def _attach_caps(g: _Graph, cap_pts, cap_r, diag):
    """Open ends: make each cap centre the endpoint of the nearest terminal branch (points of
    that branch within 0.75 cap radii of the centre are dropped). Returns (number attached,
    set of the cap points' indices in g)."""
    attached = 0
    for c, rc in zip(cap_pts, cap_r):
        sk = g.skeleton()
        ends = sk.endpoints
        if len(ends) == 0:
            break
        de = np.linalg.norm(g.points[ends] - c, axis=1)
        j = int(np.argmin(de))
        if de[j] > 3.0 * rc:
            continue
        chain = next(ch for ch in sk.branches if ends[j] in (ch[0], ch[-1]))
        if chain[0] != ends[j]:
            chain = chain[::-1]
        near = np.linalg.norm(g.points[chain] - c, axis=1) < 0.75 * rc
        near[-1] = False  # never drop the far end (junction or other endpoint)
        ndrop = int(np.argmin(near)) if not near.all() else len(near) - 1
        keep = np.ones(len(g.points), bool)
        keep[chain[:ndrop]] = False
        anchor = int(chain[ndrop])
        new = g.compact(keep)
        g.points = np.vstack([g.points, c])
        g.edges = np.vstack([g.edges, [new[anchor], len(g.points) - 1]])
        attached += 1
    return attached, _points_at(g, cap_pts, diag)


def _points_at(g: _Graph, positions, diag) -> set:
    """Indices of g's points at positions (k, 3) (to 1e-9 of diag)."""
    if len(positions) == 0 or len(g.points) == 0:
        return set()
    dc, ic = cKDTree(g.points).query(positions)
    return set(ic[dc < 1e-9 * diag].tolist())


def _resample_graph(g: _Graph, cap_set, radius_fn, o: ExtractionOptions):
    """Smooth and resample every branch at o.spacing local radii, junctions and endpoints kept.
    Returns (points (n, 3), edges (m, 2), cap_nodes (k,) indices of the cap points)."""
    sk = g.skeleton()
    deg = sk.degree
    nodes = np.flatnonzero(deg != 2)
    node_new = -np.ones(len(g.points), np.int64)
    node_new[nodes] = np.arange(len(nodes))
    pts = [g.points[nodes]]
    edges = []
    count = len(nodes)
    r_nodes = radius_fn(g.points)
    for ch in sk.branches:
        # inside a junction's inscribed sphere the contracted curve is ill-defined: go straight
        # from the junction to the first point outside its sphere
        keep = np.ones(len(ch), bool)
        for end in (ch[0], ch[-1]):
            if deg[end] >= 3:
                dist = np.linalg.norm(g.points[ch[1:-1]] - g.points[end], axis=1)
                keep[1:-1] &= dist > o.junction_ball * r_nodes[end]
        ch_pts = g.points[ch[keep]]
        cpts = _smooth_chain(ch_pts)
        cpts[0], cpts[-1] = ch_pts[0], ch_pts[-1]
        rs = _resample_chain(cpts, radius_fn(cpts), o.spacing)
        inner = rs[1:-1]
        ids = np.concatenate([[node_new[ch[0]]], count + np.arange(len(inner)), [node_new[ch[-1]]]])
        if node_new[ch[0]] < 0:  # pure loop without nodes: keep its first point as a node
            ids[0] = ids[-1] = count + len(inner)
            inner = np.vstack([inner, rs[:1]])
        pts.append(inner)
        edges.append(np.c_[ids[:-1], ids[1:]])
        count += len(inner)
    p = np.vstack(pts)
    e = np.vstack(edges)
    e = np.unique(np.sort(e, axis=1), axis=0)
    e = e[e[:, 0] != e[:, 1]]
    cap_nodes = np.array(sorted(node_new[i] for i in cap_set), np.int64)
    return p, e, cap_nodes


#: closed ends are extended along the end direction up to this many radii, in steps of
#: CAP_STEP, while a disc of CAP_DISC radii around the new end stays inside
CAP_SEARCH, CAP_STEP, CAP_DISC = 3.0, 0.05, 0.9


def _reach_closed_ends(sk: Skeleton, inside, cap_nodes) -> Skeleton:
    """Skeleton whose closed ends reach the surface: extraction stops where the inscribed
    sphere touches the end (like VMTK), about a radius short of a flat cap, and the mesh, which
    ends at the endpoint's plane, would be a radius short of the vessel at each outlet. Each
    endpoint that is not an open end's cap centre gets a point as far along its end direction
    as the disc of CAP_DISC times its radius around it (the mesh's cap) stays inside the surface
    (within CAP_SEARCH radii, in CAP_STEP radius steps): at a flat cap square to the vessel that
    is the cap; at a tilted cap or a rounded end, where the cap's first point is met."""
    ends, directions = sk.end_directions()
    closed = ~np.isin(ends, np.asarray(cap_nodes, np.int64))
    ends, directions = ends[closed], directions[closed]
    if len(ends) == 0:
        return sk
    # two unit vectors across each end direction, and the disc's rim points (8 around)
    helper = np.where(np.abs(directions[:, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
    u = np.cross(directions, helper)
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    w = np.cross(directions, u)
    angle = np.linspace(0.0, 2 * np.pi, 8, endpoint=False)
    rim = np.cos(angle)[None, :, None] * u[:, None] + np.sin(angle)[None, :, None] * w[:, None]   # (e, 8, 3)
    disc = np.concatenate([np.zeros((len(ends), 1, 3)), CAP_DISC * rim], axis=1)                # (e, 9, 3)
    steps = np.arange(1, int(CAP_SEARCH / CAP_STEP) + 1) * CAP_STEP                               # (s,)
    r = sk.radii[ends]
    centre = sk.points[ends][:, None] + (steps[None, :, None] * r[:, None, None]) * directions[:, None]
    probe = centre[:, :, None] + r[:, None, None, None] * disc[:, None]                        # (e, s, 9, 3)
    out = ~inside(probe.reshape(-1, 3)).reshape(len(ends), len(steps), -1).all(axis=2)
    first = np.where(out.any(axis=1), np.argmax(out, axis=1), -1)
    reach = first > 0                        # the first step already leaves: the end is at the cap
    if not reach.any():
        return sk
    k = np.flatnonzero(reach)
    tips = centre[k, first[k] - 1]
    new = len(sk.points) + np.arange(len(k))
    return Skeleton(np.vstack([sk.points, tips]), np.r_[sk.radii, r[k]],
                    np.vstack([sk.edges, np.c_[ends[k], new]]), name=sk.name)
