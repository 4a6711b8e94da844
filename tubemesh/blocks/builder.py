"""Build the conforming hex block structure of a skeleton (paper Sec. 3.1).

Outline:
1. every junction gets a cube (inner cube + one block per face, ports on faces with a branch),
   oriented so branch directions meet face normals (weighted by radius);
2. every branch keeps the skeleton points that lie beyond the junction cubes and beyond the
   point where neighbouring branches separate (small angles, Fig. 9), thinned to a minimum
   spacing; each kept point gets a 5-block cross-section (Fig. 6) in the plane bisecting its
   two neighbours (perpendicular at an endpoint, Fig. 7);
3. cross-section frames are parallel-transported from the junction port along the branch; the
   twist left where the branch meets the next port (or closes a loop) is taken mod 90 deg and
   spread evenly along the branch;
4. consecutive sections are joined by 5 blocks; wall vertices are projected onto the surface
   (Algorithm 1), cap rings within their cap plane.

Sections are 8 vertex ids [inner 0..3, outer 0..3], ordered counter-clockwise about the
direction of travel along the branch; corner k sits at angle 45 + 90 k degrees of the frame.
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np

from ..options import BlockOptions
from ..skeleton import Skeleton
from ..surface import ImplicitSurface, ProjectionError, ray_to_surface
from .adapt import (
    ANGLE_STEPS,
    MAX_ATTEMPTS,
    Adaptations,
    SectionMissError,
    bad_blocks,
    next_adaptations,
    refusal_message,
)
from .junction import SQUARE, JunctionGeometry, face_frame, orient_cube
from .smoothing import laplacian_smooth, optimise_vertices
from .structure import FACES, BlockStructure, BlockStructureError
from .topology import (
    cube_sizes,
    merge_junction_clusters,
    overlapping_branches,
    split_small_angles,
    subdivide_junction_edges,
)

_UNIT = SQUARE / np.sqrt(2.0)          # (4, 2) unit diagonals
_MIRROR_I = np.array([1, 0, 3, 2, 5, 4, 7, 6])

# Tuning constants of the construction (changing one changes the block structures, hence the meshes)
#: rays that place a nested port's ring on the junction's wall reach this many cube sizes
PORT_RAY_REACH = 3.0
#: a nested port's inner square sits this many branch radii below the ring (towards the junction
#: centre), so the port's core block keeps some depth where the ring lands on the wall
NESTED_PORT_SETBACK = 0.15
#: interior vertices within this many junction radii of a junction point may be moved by the
#: vertex optimisation: cross-sections farther away are as good as the construction makes them
OPTIMISE_NEAR_JUNCTION = 3.0
#: the vertices of blocks whose corner scaled Jacobian is below this are optimised too, wherever they are
POOR_BLOCK_SJ = 0.35
#: valid block structures with a corner scaled Jacobian below this are adapted further (blocks.adapt):
#: the curved mesh of such thin corners often folds (the SynthAorta cases are all above 0.3)
ADAPT_BELOW = 0.15
#: a cross-section dropped by blocks.adapt takes the points within this many radii (arc length) with it
SKIP_REACH = 0.5


def _unit(v):
    v = np.asarray(v, float)
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.where(n > 0, n, 1.0)


class _Builder:
    def __init__(self, skeleton: Skeleton, core_ratio, min_spacing, separation, adapt: Adaptations | None = None):
        self.sk = skeleton
        self.adapt = adapt or Adaptations()
        self.where = (-1,) * 5    # provenance of the blocks being added (see add_block)
        self.bwhere = []
        self.core = core_ratio
        self.min_spacing = min_spacing
        self.separation = separation
        self.verts = []
        self.blocks = []          # list of (8,) int
        self.bpoint, self.bsegment, self.bbranch, self.bkind = [], [], [], []
        self.caps = []            # (section ids (8,), endpoint point id, plane normal, plane point)
        self.sections = []        # (section ids (8,), plane normal, centre, point) of every cross-section
        self.port = {}            # (junction point, neighbour point) -> (section (8,), u, v, n)
        self.edge_id = {}
        for k, (a, b) in enumerate(skeleton.edges):
            self.edge_id[(a, b)] = self.edge_id[(b, a)] = k
        self.geo = JunctionGeometry()
        self.tangent_window = 0.75
        self.glued = set()        # (junction, neighbour) whose branch is a shared cube face
        self.glue_faces = {}      # (junction, neighbour) -> (8,) inner + outer face corners, ccw about n
        self.junction_interior = []  # vertex ids inside junction cubes (may be smoothed)
        self.junction_corners = []   # outer cube corners (on the wall)
        self.layout = None           # cohort.Layout: the cohort plan's sections, faces, turns, order
        self.faces_at = {}           # (junction, first branch point) -> cube face (bs.info["cohort"])
        self.n_sections = {}         # branch id -> cross-sections built

    # -------------------------------------------------------------- helpers
    def add_vertices(self, pts) -> np.ndarray:
        pts = np.atleast_2d(pts)
        base = sum(len(v) for v in self.verts)
        self.verts.append(pts)
        return np.arange(base, base + len(pts))

    def add_block(self, corners, point, segment=-1, branch=-1, kind=(1, 1, 2)):
        """Append a block; its provenance is self.where (adapt.next_adaptations: kind, junction,
        port, section points)."""
        self.bwhere.append(self.where)
        self.blocks.append(np.asarray(corners, np.int64))
        self.bpoint.append(point)
        self.bsegment.append(segment)
        self.bbranch.append(branch)
        self.bkind.append(kind)

    def section(self, centre, u, v, radius):
        """Vertices of a 5-block cross-section: inner square (half-diagonal core*r) + outer ring."""
        d = _UNIT[:, :1] * u + _UNIT[:, 1:] * v          # (4, 3) unit diagonals
        return self.add_vertices(np.r_[centre + self.core * radius * d, centre + radius * d])

    def connect(self, a, b, point, segment, branch):
        """5 blocks between sections a (upstream) and b."""
        ai, ao, bi, bo = a[:4], a[4:], b[:4], b[4:]
        self.add_block(np.r_[ai, bi], point, segment, branch, (1, 1, 2))
        for k in range(4):
            k1 = (k + 1) % 4
            self.add_block([ai[k1], ai[k], ao[k], ao[k1], bi[k1], bi[k], bo[k], bo[k1]],
                           point, segment, branch, (1, 0, 2))

    # ------------------------------------------------------------ junctions
    def junction_sizes(self, glued_pairs=()):
        """Cube size per junction: its radius, limited so that cubes of neighbouring junctions
        do not overlap (CUBE_FRACTION d) or, for glued pairs, meet halfway (GLUED_FRACTION d);
        the same rule merge_junction_clusters predicts the gluing with."""
        size = cube_sizes(self.sk, glued_pairs)
        return {int(j): float(size[j]) for j in self.sk.junctions}

    def kept_points(self, chain, size):
        """Indices into chain of the points that get a cross-section (ends excluded if junctions)."""
        sk, P, R = self.sk, self.sk.points[chain], self.sk.radii[chain]
        deg = sk.degree[chain]
        n = len(chain)
        s = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(P, axis=0), axis=1))]
        ok = np.ones(n, bool)
        for end, sign in ((0, 1), (n - 1, -1)):
            x = chain[end]
            if deg[end] < 3:
                continue
            sz = size[int(x)]
            dist = np.linalg.norm(P - sk.points[x], axis=1)
            clear = dist >= self.geo.port_depth * sz + 0.5 * R
            clear &= self.separated(chain, x, end)
            # only the run of points beyond the first clear one
            idx = np.arange(n) if sign > 0 else np.arange(n)[::-1]
            first = np.argmax(clear[idx]) if clear[idx].any() else n
            mask = np.zeros(n, bool)
            mask[idx[first:]] = True
            ok &= mask
        if not ok.any() and deg[0] >= 3 and deg[-1] == 1:
            # a short branch to an endpoint: its end gets the cap if it clears the cube at all
            x = chain[0]
            ok[-1] = np.linalg.norm(P[-1] - sk.points[x]) >= self.geo.port_depth * size[int(x)] + 0.3 * R[-1]
        inner = np.arange(n)
        if deg[0] >= 3 or chain[0] == chain[-1]:
            ok[0] = False if deg[0] >= 3 else ok[0]
        if deg[-1] >= 3:
            ok[-1] = False
        if chain[0] == chain[-1]:
            ok[-1] = False  # a closed loop: the last point is the first
        if self.adapt.skip:
            # sections dropped by an earlier attempt (blocks.adapt): none within SKIP_REACH radii
            # of arc length either, else the next point of a finely subdivided edge takes its place
            at = np.flatnonzero(np.isin(chain, list(self.adapt.skip)))
            near = (np.abs(s[:, None] - s[at][None]) < SKIP_REACH * R[:, None]).any(axis=1)
            ok &= ~(near & (deg != 1))
        keep = inner[ok]
        # thin to a minimum spacing relative to the radius; keep endpoints
        if self.min_spacing > 0 and len(keep) > 1:
            out = [keep[0]]
            for k in keep[1:]:
                if s[k] - s[out[-1]] >= self.min_spacing * min(R[k], R[out[-1]]) or (k == n - 1 and deg[k] == 1):
                    out.append(k)
            if deg[-1] == 1 and out[-1] != n - 1 and (n - 1) in keep:
                out[-1] = n - 1
            # an endpoint is always kept: drop the kept point just before it if it crowds it
            if len(out) > 2 and deg[out[-1]] == 1 and s[out[-1]] - s[out[-2]] < self.min_spacing * R[out[-1]]:
                del out[-2]
            keep = np.asarray(out)
        return keep

    def separated(self, chain, x, end):
        """(len(chain),) bool: the cross-section disc at each point is clear of the other branches
        leaving junction x (its ring stays separation * r_j away from branch j's axis)."""
        sk = self.sk
        P, R = sk.points[chain], sk.radii[chain]
        tang = _unit(np.gradient(P, axis=0)) if len(P) > 1 else np.zeros_like(P)
        a = np.eye(3)[np.argmin(np.abs(tang), axis=1)]
        e1 = _unit(np.cross(tang, a))
        e2 = np.cross(tang, e1)
        th = np.linspace(0, 2 * np.pi, 12, endpoint=False)
        ring = P[:, None] + R[:, None, None] * (np.cos(th)[None, :, None] * e1[:, None] + np.sin(th)[None, :, None] * e2[:, None])
        ring = ring.reshape(-1, 3)
        ok = np.ones(len(chain), bool)
        for other in self.branches_at[int(x)]:
            if other is chain:
                continue
            o = other if other[0] == x else other[::-1]
            Q, Rq = sk.points[o], sk.radii[o]
            qa, ab = Q[:-1], np.diff(Q, axis=0)
            t = np.clip(np.einsum("pij,ij->pi", ring[:, None] - qa[None], ab) / np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-300), 0, 1)
            d = np.linalg.norm(ring[:, None] - (qa[None] + t[..., None] * ab[None]), axis=2)
            rq = Rq[:-1][None] * (1 - t) + Rq[1:][None] * t
            clear = (d >= self.separation * rq).all(axis=1).reshape(len(chain), -1).all(axis=1)
            ok &= clear
        return ok

    def build_junction(self, x, size, targets):
        """Cube around junction x; targets: neighbour-side target points per branch (k, 3)."""
        sk, g = self.sk, self.geo
        X = sk.points[x]
        dirs = _unit(targets - X)
        weights = np.array([sk.radii[t] for t in self.first_points[x]])
        if self.layout is None:
            R, faces = orient_cube(dirs, weights)
        else:                     # a cohort: the class's face for each branch, the best rotation for them
            from ..cohort import orient_cube_fixed
            faces = np.array([self.layout.faces[(x, f)] for f in self.first_points[x]])
            R = orient_cube_fixed(dirs, weights, faces)
        self.faces_at.update({(x, f): int(k) for f, k in zip(self.first_points[x], faces)})
        corners = np.array([[sx, sy, sz] for sz in (-1, 1) for sy in (-1, 1) for sx in (-1, 1)], float)
        inner = self.add_vertices(X + g.inner * size * corners @ R.T)
        self.junction_interior.append(inner)
        outer = self.add_vertices(X + g.corner * size * _unit(corners) @ R.T)
        self.junction_corners.append(outer)
        cidx = {tuple(c.astype(int)): k for k, c in enumerate(corners)}
        self.where = (0, x, -1, -1, -1)
        # inner cube (canonical corner order)
        self.add_block(inner[[cidx[c] for c in [(-1, -1, -1), (1, -1, -1), (1, 1, -1), (-1, 1, -1),
                                                 (-1, -1, 1), (1, -1, 1), (1, 1, 1), (-1, 1, 1)]]], x, kind=(1, 1, 1))
        port_of_face = {int(f): b for b, f in enumerate(faces)}
        glued_faces = []
        for f in range(6):
            u, v, n = face_frame(f)
            ids = [cidx[tuple((n + SQUARE[k, 0] * u + SQUARE[k, 1] * v).astype(int))] for k in range(4)]
            c, o = inner[ids], outer[ids]
            if f in port_of_face and (x, self.first_points[x][port_of_face[f]]) in self.glued:
                if any(ff // 2 != f // 2 for ff in glued_faces):
                    raise BlockStructureError(
                        f"junction at skeleton point {self.origin[x]} is within a cube's size of two other "
                        "junctions on neighbouring sides (a cluster of close junctions); merge them into one "
                        "junction of up to 6 branches in the skeleton")
                glued_faces.append(f)
                self.glue_faces[(x, self.first_points[x][port_of_face[f]])] = np.r_[c, o]
                continue
            if f not in port_of_face:
                self.where = (0, x, -1, -1, -1)
                self.add_block(np.r_[c, o], x, kind=(1, 1, 0))
                continue
            b = port_of_face[f]
            nb = self.first_points[x][b]
            self.where = (0, x, nb, -1, -1)
            tilt_frac = self.adapt.tilt.get((x, nb), g.tilt)
            uw, vw, nw = R @ u, R @ v, R @ n
            # tilt the port (and halfway the middle square) towards the branch direction
            tilt = _unit((1 - tilt_frac) * nw + tilt_frac * dirs[b])
            rot_mid = _rotation_between(nw, _unit(nw + tilt))
            rot_port = _rotation_between(nw, tilt)
            um, vm, nm = rot_mid @ uw, rot_mid @ vw, rot_mid @ nw
            uw, vw, nw = rot_port @ uw, rot_port @ vw, tilt
            dm = _UNIT[:, :1] * um + _UNIT[:, 1:] * vm
            d = _UNIT[:, :1] * uw + _UNIT[:, 1:] * vw
            m = self.add_vertices(X + size * (g.mid_depth * nm + np.sqrt(2) * g.mid_half * dm))
            self.add_block(np.r_[c, m], x, kind=(1, 1, 2))
            rb = sk.radii[nb]
            if self.nested and x not in self.adapt.plain_ports and rb < g.nest_ratio * size:
                # thin branch: a nested port. The face's outer ring (cube corners) stays on the
                # junction's wall; a ring p of about the branch's size sits inside it and takes the
                # branch, so the first branch blocks need not taper from the whole cube face.
                depth = g.port_depth * size
                ring_start = X + g.nest_ring * rb * d
                if self.surface is not None:
                    # the ring sits where rays along the branch leave the junction's wall,
                    # around the branch's foot (not up the branch, where the gradient would go)
                    pr, hit = ray_to_surface(self.surface, ring_start, np.broadcast_to(nw, (4, 3)),
                                             PORT_RAY_REACH * size)
                    if hit.all():
                        depth = float(np.mean((pr - ring_start) @ nw))
                p = self.add_vertices(ring_start + depth * nw)
                q = self.add_vertices(X + (depth - NESTED_PORT_SETBACK * rb) * nw + self.core * rb * d)
                m2 = self.add_vertices(X + 0.5 * (g.mid_depth * size + depth - NESTED_PORT_SETBACK * rb) * nw
                                       + 0.5 * (np.sqrt(2) * g.mid_half * size + self.core * rb) * d)
                self.junction_interior.extend([m, m2, q])
                ring = p
            else:
                q = self.add_vertices(X + size * (g.port_depth * nw + np.sqrt(2) * g.port_half * d))
                self.junction_interior.extend([m, q])
                ring = None
            outer_ring = o if ring is None else ring
            inner_sq = q if ring is None else m2
            for k in range(4):
                k1 = (k + 1) % 4
                top = q if ring is None else p
                self.add_block([c[k], c[k1], o[k1], o[k], m[k], m[k1], top[k1], top[k]], x, kind=(1, 0, 2))
            if ring is not None:
                self.add_block(np.r_[m, m2], x, kind=(1, 1, 2))
                for k in range(4):
                    k1 = (k + 1) % 4
                    self.add_block([m[k], m[k1], p[k1], p[k], m2[k], m2[k1], q[k1], q[k]], x, kind=(1, 0, 2))
            self.add_block(np.r_[inner_sq, q] if ring is not None else np.r_[m, q], x, kind=(1, 1, 2))
            self.port[(x, nb)] = (np.r_[q, outer_ring], uw, vw, nw)

    def glue_and_compact(self, glue):
        """Identify the shared faces of glued junction cubes and drop unused vertices.

        Returns (vertices (nv, 3), blocks (nb, 8)); section/cap/junction ids are remapped.
        """
        V = np.concatenate(self.verts)
        alias = np.arange(len(V))
        for c in glue:
            fa = self.glue_faces[(int(c[0]), int(c[1]))]
            fb = self.glue_faces[(int(c[-1]), int(c[-2]))]
            rev = np.r_[fb[:4][[0, 3, 2, 1]], fb[4:][[0, 3, 2, 1]]]   # ccw about a's normal
            cost = [np.linalg.norm(V[fa] - V[np.r_[np.roll(rev[:4], -m), np.roll(rev[4:], -m)]], axis=1).sum() for m in range(4)]
            m = int(np.argmin(cost))
            if self.layout is not None:   # a cohort: the class's quarter turn of the shared face
                m = self.layout.turn(self.layout.branch(c), m)
            fb2 = np.r_[np.roll(rev[:4], -m), np.roll(rev[4:], -m)]
            V[fa] = 0.5 * (V[fa] + V[fb2])
            alias[fb2] = fa
        blocks = alias[np.asarray(self.blocks)]
        used = np.zeros(len(V), bool)
        used[blocks.ravel()] = True
        renum = -np.ones(len(V), np.int64)
        renum[used] = np.arange(used.sum())
        remap = lambda ids: renum[alias[np.asarray(ids)]]
        self.caps = [(remap(sec), p, nrm, org) for sec, p, nrm, org in self.caps]
        self.sections = [(remap(sec), nrm, org, p) for sec, nrm, org, p in self.sections]
        self.port = {k: (remap(sec), u, v, n) for k, (sec, u, v, n) in self.port.items()}
        self.junction_interior = [remap(ids) for ids in self.junction_interior]
        self.junction_corners = [remap(ids) for ids in self.junction_corners]
        return V[used], renum[blocks]

    # -------------------------------------------------------------- branches
    def smoothed_tangents(self, chain, keep, loop):
        """(len(keep), 3) section normals: the chord direction over +-h of arc length around each
        kept point, h = tangent_window * radius, so that kinks of a noisy skeleton average out
        (a plain bisector at sparse points: h reaches the neighbours). Junction ends are the
        cube centres; a loop wraps around."""
        sk = self.sk
        P = sk.points[chain]
        if loop:
            P = np.r_[P[:-1], P[:-1], P[:-1]]
            offset = len(chain) - 1
        else:
            offset = 0
        s = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(P, axis=0), axis=1))]
        sk_s = s[np.asarray(keep) + offset]
        h = self.tangent_window * sk.radii[chain[keep]]
        lo, hi = sk_s - h, sk_s + h
        if not loop:
            lo, hi = np.maximum(lo, 0.0), np.minimum(hi, s[-1])
        a = np.c_[[np.interp(lo, s, P[:, i]) for i in range(3)]].T
        b = np.c_[[np.interp(hi, s, P[:, i]) for i in range(3)]].T
        t = b - a
        bad = np.linalg.norm(t, axis=1) < 1e-12
        if bad.any():
            raise BlockStructureError(f"branch through skeleton points {chain[[0, -1]].tolist()} has no direction")
        return _unit(t)

    def untangle_with_ports(self, chain, pos, rad, nrm, jstart, jend, start_cap, end_cap):
        """untangle_sections of a branch's sections between its ports (which stay): (kept
        indices into pos, {kept position of a cap: True at the end})."""
        V = np.concatenate(self.verts) if (jstart or jend) else None
        ports = []
        for on, j, nb, sign in ((jstart, chain[0], chain[1], 1.0), (jend, chain[-1], chain[-2], -1.0)):
            if on:
                sec, _, _, n = self.port[(int(j), int(nb))]
                c = V[sec].mean(axis=0)
                ports.append((c, float(np.linalg.norm(V[sec[4:]] - c, axis=1).mean()), sign * n))
            else:
                ports.append(None)
        first, last = ports
        P = np.r_[[first[0]] if first else np.zeros((0, 3)), pos, [last[0]] if last else np.zeros((0, 3))]
        Rr = np.r_[[first[1]] if first else [], rad, [last[1]] if last else []]
        N = np.r_[[first[2]] if first else np.zeros((0, 3)), nrm, [last[2]] if last else np.zeros((0, 3))]
        fixed = np.zeros(len(P), bool)
        fixed[0], fixed[-1] = bool(first), bool(last)
        k, caps = untangle_sections(P, Rr, N, fixed, start_cap and not first, end_cap and not last)
        off = 1 if first else 0
        inner = (k >= off) & (k < off + len(pos))
        pos_of = {int(v): i for i, v in enumerate(k[inner] - off)}
        caps = {pos_of[int(k[i]) - off]: e for i, e in caps.items()}
        return k[inner] - off, caps

    def build_branch(self, bid, chain, keep):
        sk = self.sk
        start, end = int(chain[0]), int(chain[-1])
        loop = start == end and sk.degree[start] == 2
        jstart, jend = sk.degree[start] >= 3, sk.degree[end] >= 3
        seq = chain[keep]
        pos, rad, pid = sk.points[seq], sk.radii[seq], seq.copy()
        where = np.asarray(keep, float)                   # position along the chain (for segment ids)
        nrm = self.smoothed_tangents(chain, keep, loop)
        if len(seq) == 0 and not jend:
            raise BlockStructureError(
                f"the branch from junction skeleton point {self.origin[start]} to endpoint {self.origin[end]} "
                "is shorter than the "
                "junction: extend it or remove it from the skeleton")
        # the wall sits where the field of the neighbouring points puts it: check crossings with
        # the largest radius within two radii of arc length (a radius that dips locally in an
        # extracted centerline does not make the tube thinner there)
        s_chain = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(sk.points[chain], axis=0), axis=1))]
        s_sec = np.interp(where, np.arange(len(chain)), s_chain)
        near = np.abs(s_chain[None, :] - s_sec[:, None]) <= 2.0 * rad[:, None]
        rad_eff = np.maximum(rad, np.where(near, sk.radii[chain][None, :], 0.0).max(axis=1)) if len(rad) else rad
        kept, caps = self.untangle_with_ports(chain, pos, rad_eff, nrm, jstart, jend,
                                              sk.degree[start] == 1, sk.degree[end] == 1 and not loop)
        caps = {i: int(pid[-1] if v else pid[0]) for i, v in caps.items()}   # cap -> its endpoint
        if self.layout is not None and len(kept) < len(pos):
            from ..cohort import CohortError
            raise CohortError(f"the planned cross-sections of branch {bid} tangle (a plane cuts a neighbour's disc)", bid)
        self.n_sections[bid] = len(kept)
        pos, rad, nrm, pid, where = pos[kept], rad[kept], nrm[kept], pid[kept], where[kept]
        # start frame: the port's, else any direction normal to the first section
        if jstart:
            sec0, u0, v0, n0 = self.port[(start, int(chain[1]))]
        else:
            sec0, n0 = None, nrm[0]
            a = np.eye(3)[np.argmin(np.abs(n0))]
            u0 = _unit(a - (a @ n0) * n0)
        us, u = [], u0
        for nv in nrm:  # parallel transport (minimal twist)
            u = u - (u @ nv) * nv
            u = _unit(u) if np.linalg.norm(u) > 1e-8 else (us[-1] if us else u0)
            us.append(u)
        us = np.asarray(us).reshape(-1, 3)
        # twist left where the branch meets the next port or closes its loop: mod 90 deg, spread
        walk = np.r_[sk.points[[start]] if jstart else np.zeros((0, 3)), pos,
                     sk.points[[end]] if jend else np.zeros((0, 3)), pos[:1] if loop else np.zeros((0, 3))]
        arc = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(walk, axis=0), axis=1))]
        frac = (arc / max(arc[-1], 1e-300))[1 if jstart else 0:][:len(pos)]
        shift, resid, end_sec = 0, 0.0, None
        if jend or loop:
            if jend:
                sec_e, ue, ve, ne = self.port[(end, int(chain[-2]))]
                t_end, target_u = -ne, ve          # frame (v_e, u_e) is ccw about -n_e
                end_sec = np.r_[sec_e[:4][[0, 3, 2, 1]], sec_e[4:][[0, 3, 2, 1]]]
            else:
                t_end, target_u = nrm[0], us[0]
            last_u = us[-1] if len(us) else u0
            tu = _unit(last_u - (last_u @ t_end) * t_end)
            theta = np.arctan2(np.cross(tu, target_u) @ t_end, tu @ target_u)
            shift = int(np.round(theta / (np.pi / 2)))
            resid = theta - shift * np.pi / 2
            if self.layout is not None:   # a cohort: the class's quarter turns, the rest spread
                shift = self.layout.turn(bid, shift)
                resid = (theta - shift * np.pi / 2 + np.pi) % (2 * np.pi) - np.pi
        sections = []
        for i in range(len(pos)):
            ang = resid * frac[i]
            uu = np.cos(ang) * us[i] + np.sin(ang) * np.cross(nrm[i], us[i])
            sec = self.section(pos[i], uu, np.cross(nrm[i], uu), rad[i])
            sections.append(sec)
            self.sections.append((sec, nrm[i], pos[i], int(pid[i])))
            if i in caps:
                self.caps.append((sec, int(caps[i]), nrm[i], pos[i]))
        if loop:
            end_sec = sections[0]
        if end_sec is not None:
            end_sec = np.r_[np.roll(end_sec[:4], shift), np.roll(end_sec[4:], shift)]
        secs = ([sec0] if sec0 is not None else []) + sections + ([end_sec] if end_sec is not None else [])
        at = np.r_[[0.0] if sec0 is not None else [], where, [len(chain) - 1.0] if end_sec is not None else []]
        owner = np.r_[[start] if sec0 is not None else [], pid, [end] if end_sec is not None else []].astype(int)
        if len(secs) < 2:
            raise BlockStructureError(
                f"branch {bid} from skeleton point {self.origin[start]} to {self.origin[end]} has no room for a "
                "cross-section: "
                "its points lie inside the junction cube (shorten the junction radius or add points)")
        for i in range(len(secs) - 1):
            k = int(np.clip(np.floor(0.5 * (at[i] + at[i + 1])), 0, len(chain) - 2))
            seg = self.edge_id.get((int(chain[k]), int(chain[k + 1])), -1)
            b_owner = owner[i + 1] if sk.degree[owner[i + 1]] < 3 else owner[i]
            port = ((start, int(chain[1])) if i == 0 and sec0 is not None else
                    (end, int(chain[-2])) if i == len(secs) - 2 and jend else (-1, -1))
            self.where = (1, *port, int(owner[i]), int(owner[i + 1]))
            self.connect(secs[i], secs[i + 1], int(b_owner), seg, bid)


def untangle_sections(pos, rad, nrm, fixed, start_cap, end_cap, margin=1.05):
    """Drop cross-sections whose plane cuts the neighbouring section's disc.

    pos, nrm: (n, 3) centres and unit normals; rad: (n,) disc radii; fixed: (n,) bool, entries
    that stay (the ports at junction ends); start_cap / end_cap: the first / last entry is an
    endpoint's cap. Two consecutive sections A, B are apart if A's disc lies behind B's plane
    and B's in front of A's. Of a tangled pair the downstream one goes, unless the upstream one
    has already cost two (a section tilted against its branch would otherwise eat the rest of
    it); a cap that would go (a hook at a kinked skeleton end) moves to its neighbour instead.
    Pairs of which neither can go are left to the block check.
    Returns (kept indices (k,) into the entries, {kept position of a cap: True at the end /
    False at the start}).
    """
    keep = list(range(len(pos)))
    cap = {"start": 0 if start_cap else None, "end": len(pos) - 1 if end_cap else None}
    stuck, hits = set(), {}
    while len(keep) > 1:
        k = np.asarray(keep)
        a, b = k[:-1], k[1:]
        sin = np.sqrt(np.clip(1 - np.einsum("ij,ij->i", nrm[a], nrm[b]) ** 2, 0, 1))
        gap_b = np.einsum("ij,ij->i", pos[b] - pos[a], nrm[b])     # A's centre behind B's plane
        gap_a = np.einsum("ij,ij->i", pos[b] - pos[a], nrm[a])
        bad = (gap_b <= margin * rad[a] * sin) | (gap_a <= margin * rad[b] * sin)
        bad &= ~np.isin(a, list(stuck))
        if not bad.any():
            break
        i = int(np.flatnonzero(bad)[0])
        x, y = int(a[i]), int(b[i])
        # the downstream one goes, unless x already cost two of them: then x is the culprit
        order = ((x, y), (y, x)) if hits.get(x, 0) >= 2 else ((y, x), (x, y))
        for go, stay in order:
            role = next((r for r, c in cap.items() if c == go), None)
            if fixed[go] or (role is not None and (fixed[stay] or stay in cap.values())):
                continue
            if role is not None:
                cap[role] = stay                         # a hook: the neighbour becomes the cap
            keep.remove(go)
            hits[stay] = hits.get(stay, 0) + 1
            break
        else:
            stuck.add(int(a[i]))
    k = np.asarray(keep, dtype=np.int64)
    caps = {int(np.flatnonzero(k == c)[0]): r == "end" for r, c in cap.items() if c is not None}
    return k, caps


def _chain_length(sk, chain):
    return float(np.linalg.norm(np.diff(sk.points[chain], axis=0), axis=1).sum())


def _orient_blocks(V, blocks):
    """Mirror blocks so that neighbours agree (each shared face is listed in opposite cyclic
    orders by its two blocks) and the total volume is positive.

    Orientation is propagated over the face adjacency (breadth first), so it is topological: a
    block that the construction geometry turned inside out stays inverted and is reported by
    validate(), instead of being mirrored into a non-conforming neighbour.
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    nb = len(blocks)
    bf = blocks[:, FACES]                                    # (nb, 6, 4)
    key = np.sort(bf.reshape(-1, 4), axis=1)
    _, inv, cnt = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    inv = inv.reshape(-1)
    order = np.argsort(inv, kind="stable")
    pairs = order[np.repeat(cnt, cnt) == 2].reshape(-1, 2)  # (nshared, 2) face slots of shared faces
    fa, fb = bf.reshape(-1, 4)[pairs[:, 0]], bf.reshape(-1, 4)[pairs[:, 1]]
    # same orientation (bad) if fb is a rotation of fa rather than of its reverse
    pos = np.argmax(fb == fa[:, :1], axis=1)
    nxt = fb[np.arange(len(fb)), (pos + 1) % 4]
    flip = (nxt == fa[:, 1]).astype(np.int8)                # 1: the two blocks disagree
    ba, bb = pairs[:, 0] // 6, pairs[:, 1] // 6
    g = coo_matrix((np.ones(len(ba)), (ba, bb)), shape=(nb, nb)).tocsr()
    parity = np.zeros(nb, np.int8)
    lab = connected_components(g, directed=False)[1]
    rel = {}
    for a, b, f in zip(ba.tolist(), bb.tolist(), flip.tolist()):
        rel.setdefault(a, []).append((b, f))
        rel.setdefault(b, []).append((a, f))
    seen = np.zeros(nb, bool)
    for root in np.unique(lab, return_index=True)[1]:
        seen[root] = True
        queue = [int(root)]
        while queue:
            a = queue.pop()
            for b, f in rel.get(a, ()):
                if not seen[b]:
                    seen[b] = True
                    parity[b] = parity[a] ^ f
                    queue.append(b)
    out = blocks.copy()
    out[parity == 1] = out[parity == 1][:, _MIRROR_I]
    tmp = BlockStructure(V, out, np.zeros((0, 4), int), np.zeros(0, int), ("wall",), np.zeros(nb, int),
                         np.zeros(nb, int), np.zeros(nb, int))
    vol = tmp.block_volumes()
    for c in np.unique(lab):
        sel = lab == c
        if vol[sel].sum() < 0:
            out[sel] = out[sel][:, _MIRROR_I]
    return out


def _rotation_between(a, b):
    """(3, 3) rotation taking unit vector a to unit vector b about a x b (identity if parallel)."""
    v = np.cross(a, b)
    c = float(a @ b)
    if np.linalg.norm(v) < 1e-12:
        return np.eye(3)
    K = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return np.eye(3) + K + K @ K / (1 + c)


def _project_plane(surface, x, normal, origin, tol=1e-10, max_iter=50, max_step=None):
    """Newton projection onto f = iso restricted to the plane through origin with normal."""
    x = x.copy()
    done = np.zeros(len(x), bool)
    for _ in range(max_iter):
        f, g = surface.value_and_gradient(x)
        F = f - surface.iso
        done = np.abs(F) <= tol
        if done.all():
            break
        g = g - np.einsum("ij,ij->i", g, normal)[:, None] * normal
        g2 = np.einsum("ij,ij->i", g, g)
        step = np.where((g2 > 0)[:, None], (F / np.where(g2 > 0, g2, 1))[:, None] * g, 0.0)
        if max_step is not None:
            L = np.linalg.norm(step, axis=1)
            step *= np.minimum(1, max_step / np.maximum(L, 1e-300))[:, None]
        x[~done] -= step[~done]
    x -= np.einsum("ij,ij->i", x - np.broadcast_to(origin, x.shape), normal)[:, None] * normal
    return x, done


def build_block_structure(skeleton: Skeleton, surface: ImplicitSurface | None = None, **options) -> BlockStructure:
    """Coarse conforming hex blocks of a skeleton; see _build_block_structure for the options.

    Where the construction gives inverted blocks or a cross-section that misses the surface,
    it is adapted there and repeated (blocks.adapt: sections dropped, ports turned or made
    plain, cubes shrunk, other small-angle thresholds), up to MAX_ATTEMPTS times; so is a valid
    structure whose corner scaled Jacobian is below ADAPT_BELOW somewhere (the best one is
    kept). info["adaptations"] lists what changed.
    With validate=False the first construction is returned as it is.
    """
    if not options.get("validate", True):
        return _build_block_structure(skeleton, surface, **options)
    options = {**options, "validate": False}
    fixed = options.get("cohort") is not None      # a cohort's topology: no section dropped
    ad, skips, best, bs = Adaptations(), {}, None, None
    for _ in range(MAX_ATTEMPTS):
        try:
            bs = _build_block_structure(skeleton, surface, adapt=ad, **options)
        except SectionMissError as exc:
            if exc.point < 0 or exc.point in ad.skip or fixed:
                raise
            ad = replace(ad, skip=ad.skip | {exc.point}, log=ad.log + (f"section at {exc.point} missed the wall",))
            miss, bs = exc, None
            continue
        bad = bad_blocks(bs)
        if not len(bad):
            sj = bs.corner_scaled_jacobian()
            if best is None or sj.min() > best[0]:
                best = (sj.min(), bs, ad)
            if sj.min() >= ADAPT_BELOW:
                break
            bad = np.flatnonzero(sj < ADAPT_BELOW)    # valid but poor: the curved mesh may fold there
        new = next_adaptations(ad, bs.info["provenance"], bad, bs.info["builder_degree"], skips,
                               options.get("nested_ports", False), bs.info["builder_origin"], fixed)
        if new is None:
            break
        ad = new
    if best is not None:
        _, bs, ad = best
        bad = bad[:0]
    elif bs is None:
        raise miss
    bs.info["adaptations"] = list(ad.log)
    if len(bad):
        raise BlockStructureError(refusal_message(bs, bad, ad))
    return bs.validate()




def _build_block_structure(skeleton: Skeleton, surface: ImplicitSurface | None = None, *,
                          core_ratio: float = BlockOptions.core_ratio, min_spacing: float = BlockOptions.min_spacing,
                          separation: float = 1.05, inlet: int | None = None, project: bool = True,
                          validate: bool = True, smooth_iterations: int = 20,
                          min_angle: float = BlockOptions.min_angle,
                          optimise: bool = True, junction_spacing: float = 0.05,
                          slide_corners: bool = False, nested_ports: bool = False,
                          merge_clusters: bool = True, curved_placement: dict | None = None,
                          adapt: Adaptations | None = None, cohort=None, cohort_probe: bool = False) -> BlockStructure:
    """Coarse conforming hex blocks of a skeleton.

    skeleton: validated Skeleton (junctions of 3..6 branches, cycles allowed).
    surface: implicit surface to project the wall vertices onto (e.g. ConvolutionSurface);
        None leaves the vertices where the construction puts them (rings at the skeleton radius).
    core_ratio: half-diagonal of the centre square of a cross-section / radius.
    min_spacing: drop skeleton points closer than min_spacing * radius (arc length) to the
        previous kept point (0 keeps every point; endpoints are always kept).
    separation: near a junction, a branch point gets a cross-section only once its disc is
        clear of the other branches: distance >= separation * (r_i + r_j).
    inlet: skeleton endpoint that is the inlet (default: the endpoint with the largest radius).
    min_angle: degrees; branch pairs leaving a junction at a smaller angle get their junction
        moved to where their tubes separate (see topology.split_small_angles).
    merge_clusters: junctions glued to close junctions on two neighbouring cube faces (which
        cannot be built) are merged with them into one junction (paper Fig. 10; see
        topology.merge_junction_clusters); False raises instead.
    optimise: move interior vertices near junctions and of poor blocks to raise the minimum
        corner scaled Jacobian (soft-min L-BFGS); slide_corners also lets the junction cube
        corners slide on the wall (slower, small gains).
    junction_spacing: edges at junctions are split into pieces of this many branch radii so the
        first cross-section can sit where the branch clears the junction. 0.05 (was 0.5): on
        SynthAorta the first section then sits just where the branch clears the cube, and the
        curved mesh folds less (cases 1-12, n = p = 2: 117 instead of 271 invalid curved
        elements before the mesher's fallback, 4.2 % instead of 9.9 % of the wall nodes moved
        by it; min linear block SJ over all 50 cases 0.200 instead of 0.178).
    curved_placement: None (default) or a dict of blocks.curved_placement.optimise_curved
        options ({}: its defaults): after the linear optimisation, place the same
        movable vertices for the curved order-2 blocks (an exact affine model of their
        Jacobians). SynthAorta 1,4,..,49 at p = n = 2 without the fallback: 36 -> 27 invalid
        curved blocks (all 50: 142 -> 108), side branches 5:1 / 3:1 valid without the fallback
        (3:1: min SJ -0.10 -> 0.34). Costs seconds: SynthAorta 1,8,..,50 block_structure mean
        0.65 -> 5.7 s (max 11.9 s) on a loaded 2-core machine (benchmarks/bench_curved_placement.py),
        ~0.4 s more per case with one BLAS thread on an idle one.
    cohort: a cohort.CohortPlan: the plan's sections per branch (evenly by arc length), cube faces
        and turns, everything in its canonical order, so every skeleton of the plan's class gets the
        same blocks array (cohort.CohortError if this one cannot). cohort_probe (or a plan):
        info["cohort"] records the build in canonical order (cohort.record) for cohort.plan_class.
    block_point / block_segment refer to the input skeleton.
    """
    skeleton.validate()
    if skeleton.n_components > 1:
        raise BlockStructureError(
            f"the skeleton has {skeleton.n_components} disconnected parts; mesh each of "
            "skeleton.components() separately")
    user = skeleton
    origin = np.arange(user.n_points)
    per_junction = {j: ANGLE_STEPS[k] for j, k in adapt.min_angle.items()} if adapt else {}
    if (min_angle > 0 or per_junction) and len(user.junctions):
        skeleton, origin = split_small_angles(user, min_angle, separation, per_junction=per_junction)
    if merge_clusters and len(skeleton.junctions) >= 3:
        skeleton, o3 = merge_junction_clusters(skeleton, separation=separation, names=origin)
        origin = origin[o3]
    clash = overlapping_branches(skeleton)
    if clash is not None:
        a, b = origin[list(clash)]
        raise BlockStructureError(
            f"the vessels at skeleton points {a} and {b} overlap away from any junction (their tubes "
            "intersect), so the surface joins what the skeleton keeps apart: is the input a vessel tree? "
            "Move the branches apart, or join them with a junction")
    if junction_spacing > 0 and len(skeleton.junctions):
        skeleton, o2 = subdivide_junction_edges(skeleton, junction_spacing)
        origin = origin[o2]
    layout = None
    if cohort is not None:
        skeleton, origin, layout = _plan_layout(skeleton, origin, cohort, inlet, core_ratio, separation, adapt)
    B = _Builder(skeleton, core_ratio, min_spacing, separation, adapt)
    B.layout = layout
    B.surface = surface if project else None
    B.nested = nested_ports
    B.origin = origin
    sk = skeleton
    branches = sk.branches
    # orient branches so that they start at a junction when they touch one
    oriented = []
    for c in branches:
        if sk.degree[c[0]] < 3 and sk.degree[c[-1]] >= 3:
            c = c[::-1]
        oriented.append(c)
    if layout is not None:
        oriented = list(layout.topology.chains)
    B.branches_at = {int(j): [c for c in oriented if c[0] == j or c[-1] == j] for j in sk.junctions}
    for j in sk.junctions:
        lst = []
        for c in oriented:
            if c[0] == j:
                lst.append(c)
            if c[-1] == j and c[0] != j:
                lst.append(c)
        B.branches_at[int(j)] = lst
    if layout is None:
        keeps, glue, sizes = _keeps_and_glue(B, sk, oriented)
    else:
        keeps, glue = layout.keeps, layout.glue
        sizes = B.junction_sizes([(int(c[0]), int(c[-1])) for c in glue])
        sizes = {j: s * B.adapt.size_scale(j) for j, s in sizes.items()}
    for c in glue:
        B.glued |= {(int(c[0]), int(c[1])), (int(c[-1]), int(c[-2]))}
    # junction cubes, with target directions towards the first kept point of each branch
    B.first_points = {}
    for j in (sk.junctions if layout is None else layout.topology.junctions):
        j = int(j)
        targets, firsts = [], []
        for c, k in zip(oriented, keeps):
            for cc, kk in ((c, k), (c[::-1], (len(c) - 1 - k)[::-1])):
                if cc[0] != j:
                    continue
                tgt = sk.points[cc[kk[0]]] if len(kk) else sk.points[cc[-1]]
                targets.append(tgt)
                firsts.append(int(cc[1]))
                if c[0] == c[-1]:
                    break
        if len(firsts) != len(set(firsts)):
            raise BlockStructureError(f"junction at skeleton point {j} has two branches through the same neighbour")
        B.first_points[j] = firsts
        B.build_junction(j, sizes[j], np.asarray(targets))
    for bid, (c, k) in enumerate(zip(oriented, keeps)):
        if (int(c[0]), int(c[1])) not in B.glued:
            B.build_branch(bid, c, k)
    V, blocks = B.glue_and_compact(glue)
    kinds = np.asarray(B.bkind, np.int8)
    blocks = _orient_blocks(V, blocks)
    # boundary faces and tags
    bs = BlockStructure(V, blocks, np.zeros((0, 4), int), np.zeros(0, int), ("wall",),
                        np.asarray(B.bpoint), np.asarray(B.bsegment), np.asarray(B.bbranch))
    faces, _, owners = bs.face_topology
    bfaces = faces[owners[:, 1] < 0]
    ends = sk.endpoints
    if inlet is not None:
        hit = np.flatnonzero(origin[ends] == inlet)
        inlet = int(ends[hit[0]]) if len(hit) else -2
    if inlet is None:
        inlet_pt = int(ends[np.argmax(sk.radii[ends])]) if len(ends) else -1
    else:
        if inlet not in set(ends.tolist()):
            raise BlockStructureError(f"the inlet must be a skeleton endpoint (endpoints: {origin[ends].tolist()})")
        inlet_pt = int(inlet)
    outlets = [int(e) for e in ends if e != inlet_pt]
    if layout is not None:        # a cohort: outlet k is the same vessel in every case
        outlets = [int(e) for e in layout.topology.endpoints[1:]]
    names = ["wall"] + (["inlet"] if inlet_pt >= 0 else []) + [f"outlet_{k + 1}" for k in range(len(outlets))]
    cap_id = {inlet_pt: 1, **{e: 2 + k for k, e in enumerate(outlets)}}
    ids = np.zeros(len(bfaces), np.int64)
    vert_cap = -np.ones(len(V), np.int64)
    for sec, p, nrm, org in B.caps:
        vert_cap[sec] = cap_id[p]
    fc = vert_cap[bfaces]
    is_cap = (fc >= 0).all(1) & (fc == fc[:, :1]).all(1)
    ids[is_cap] = fc[is_cap, 0]
    endpoint_of_boundary = np.r_[-1, origin[np.asarray(([inlet_pt] if inlet_pt >= 0 else []) + outlets, np.int64)]]
    user_edge = {tuple(sorted(e)): k for k, e in enumerate(user.edges.tolist())}
    seg = np.asarray(B.bsegment)
    seg_pairs = np.sort(origin[sk.edges], axis=1)
    seg_user = np.array([user_edge.get(tuple(p), -1) for p in seg_pairs.tolist()] + [-1])
    bs = BlockStructure(V, blocks, bfaces, ids, tuple(names), origin[np.asarray(B.bpoint)], seg_user[seg],
                        np.asarray(B.bbranch), endpoint_of_boundary,
                        info={"block_axis_kind": kinds, "junction_size": sizes,
                              "provenance": np.asarray(B.bwhere, np.int64).reshape(-1, 5), "builder_degree": sk.degree,
                              "builder_origin": origin,
                              "kept_points": [c[k].tolist() for c, k in zip(oriented, keeps)]})
    if layout is not None or cohort_probe:
        bs.info["cohort"] = _cohort_info(B, sk, oriented, glue, origin, inlet_pt)
    if project and surface is not None:
        _project_wall(bs, B, surface)
    if smooth_iterations and B.junction_interior:
        movable = np.zeros(len(V), bool)
        movable[np.concatenate(B.junction_interior)] = True
        laplacian_smooth(bs, movable & ~bs.wall_vertex, smooth_iterations)
    if optimise:
        # around junctions and poor blocks only: plain cross-sections are as good as they get
        near = np.zeros(bs.n_vertices, bool)
        if len(sk.junctions):
            from scipy.spatial import cKDTree
            d, j = cKDTree(sk.points[sk.junctions]).query(bs.vertices)
            near = d <= OPTIMISE_NEAR_JUNCTION * sk.radii[sk.junctions][j]
        poor = bs.corner_scaled_jacobian() < POOR_BLOCK_SJ
        near[bs.blocks[poor].ravel()] = True
        bs.info["movable"] = near & ~bs.wall_vertex
        if near.any():
            bs.info["optimisation"] = optimise_vertices(bs, near & ~bs.wall_vertex)
        if slide_corners and surface is not None and project and B.junction_corners:
            _slide_corners(bs, B, surface, near & ~bs.wall_vertex)
        if curved_placement is not None and surface is not None and project and near.any():
            # opt-in: re-place the movable vertices for the curved order-2 blocks
            # (blocks/curved_placement.py; off by default: seconds per junction-rich case)
            from .curved_placement import optimise_curved
            try:
                bs.info["curved_placement"] = optimise_curved(bs, surface, near & ~bs.wall_vertex,
                                                              **curved_placement)
            except Exception as exc:              # the curved mesh cannot be built: keep the linear placement
                bs.info["curved_placement"] = {"error": str(exc)[:200]}
    if validate:
        bs.validate()
    return bs


def _keeps_and_glue(B: _Builder, sk: Skeleton, oriented) -> tuple:
    """(kept indices per branch, glued junction-to-junction chains, {junction: cube size}): the
    builder's own choice, kept_points with cube size = radius to find the glued links, then
    again with the sizes those allow."""
    sizes = {int(j): float(sk.radii[j]) for j in sk.junctions}
    keeps = [B.kept_points(c, sizes) for c in oriented]
    glue = [c for c, k in zip(oriented, keeps)
            if len(k) == 0 and sk.degree[c[0]] >= 3 and sk.degree[c[-1]] >= 3 and c[0] != c[-1]]
    sizes = B.junction_sizes([(int(c[0]), int(c[-1])) for c in glue])
    sizes = {j: s * B.adapt.size_scale(j) for j, s in sizes.items()}
    keeps = [B.kept_points(c, sizes) for c in oriented]
    glue = [c for c, k in zip(oriented, keeps)
            if len(k) == 0 and sk.degree[c[0]] >= 3 and sk.degree[c[-1]] >= 3 and c[0] != c[-1]
            and _chain_length(sk, c) <= 1.5 * (sizes[int(c[0])] + sizes[int(c[-1])])]
    return keeps, glue, sizes


def _plan_layout(sk: Skeleton, origin, plan, inlet, core_ratio, separation, adapt):
    """(skeleton, origin, cohort.Layout): the builder skeleton resampled to a cohort plan
    (cohort.plan_layout), the room for sections measured as the builder does (kept_points with
    no thinning, cube sizes of the plan's glued links)."""
    from ..cohort import plan_layout
    scale = (adapt or Adaptations()).size_scale

    def sizes_of(pairs):
        sizes = _Builder(sk, core_ratio, 0.0, separation).junction_sizes(pairs)
        return {j: s * scale(j) for j, s in sizes.items()}

    def admissible(dense, topo, sizes):
        T = _Builder(dense, core_ratio, 0.0, separation)
        T.branches_at = {int(j): [topo.chains[b] for b in topo.at_junction(int(j))] for j in dense.junctions}
        return [T.kept_points(c, sizes) for c in topo.chains]

    return plan_layout(sk, origin, plan, inlet, admissible, sizes_of)


def _cohort_info(B: _Builder, sk: Skeleton, oriented, glue, origin, inlet_pt) -> dict:
    """bs.info["cohort"]: this build in canonical order (cohort.record), or {"error": why} for a
    skeleton without a branch order (cycles)."""
    from ..cohort import CohortError, canonical_topology, record
    if B.layout is not None:
        topo = B.layout.topology
    else:
        try:
            topo = canonical_topology(sk, inlet_pt, names=origin)
        except CohortError as exc:
            return {"error": str(exc)}
    key = lambda c: frozenset((int(c[0]), int(c[-1])))   # noqa: E731  (a tree: its two ends name a branch)
    built = {key(c): B.n_sections.get(b, 0) for b, c in enumerate(oriented)}
    glued = {key(c) for c in glue}
    own = B.layout.own_turns if B.layout is not None else {}
    return record(topo, [built[key(c)] for c in topo.chains], [key(c) in glued for c in topo.chains], B.faces_at,
                  [own.get(b) for b in range(len(topo.chains))], int(origin[topo.endpoints[0]]))


def _project_wall(bs: BlockStructure, B: _Builder, surface: ImplicitSurface):
    """Wall vertices onto the surface. Cross-section rings (caps included) move within their
    section plane; an outer corner of a junction port moves within the plane normal to the sum
    of the directions of the ports that share it, so that it lands on the wall around the branch
    root and not up the branch; the other cube corners follow the gradient."""
    V = bs.vertices
    wall = bs.wall_vertex
    nrm = np.zeros((len(V), 3))
    org = np.zeros((len(V), 3))
    owner = -np.ones(len(V), np.int64)
    for sec, n, c, p in B.sections:
        nrm[sec[4:]] = n
        org[sec[4:]] = c
        owner[sec[4:]] = p
    plain = wall & (np.linalg.norm(nrm, axis=1) < 1e-9)
    con = np.flatnonzero(wall & ~plain)
    n_con = _unit(nrm[con])
    o_con = np.where(np.linalg.norm(org[con], axis=1, keepdims=True) > 0, org[con], V[con])
    # a port corner's plane passes through its start position
    corner = np.linalg.norm(org[con], axis=1) == 0
    o_con[corner] = V[con[corner]]
    scale = float(np.median(B.sk.radii))
    x, ok = _project_plane(surface, V[con], n_con, o_con, max_step=0.5 * scale, max_iter=80)
    if not ok.all():
        v = con[np.flatnonzero(~ok)[0]]
        b = np.flatnonzero((bs.blocks == v).any(1))[0]
        raise SectionMissError(
            f"a cross-section near skeleton point {bs.block_point[b]} does not meet the vessel wall in its plane "
            "(the radius there is far from the surface's, or the skeleton kinks there)", owner[v])
    V[con] = x
    idx = np.flatnonzero(plain)
    if idx.size:
        try:
            pr = surface.project_to_surface(V[idx], max_step=0.5 * scale, max_iter=60)
        except ProjectionError as exc:
            v = idx[exc.indices[0]]
            b = np.flatnonzero((bs.blocks == v).any(1))[0]
            raise BlockStructureError(
                f"block vertex near skeleton point {bs.block_point[b]} could not be projected onto the surface: {exc}") from None
        V[idx] = pr.points


def _slide_corners(bs: BlockStructure, B: _Builder, surface: ImplicitSurface, interior: np.ndarray, rounds: int = 2):
    """Let the junction cube corners slide on the wall to raise the block quality.

    The corners and the interior vertices are optimised together (the corners leave the
    surface), the corners are projected back, the interior re-optimised; a round is kept only
    if it raised the minimum corner scaled Jacobian.
    """
    corners = np.unique(np.concatenate(B.junction_corners))
    corners = corners[bs.wall_vertex[corners]]
    movable = interior.copy()
    movable[corners] = True
    scale = float(np.median(B.sk.radii))
    for _ in range(rounds):
        before = bs.corner_scaled_jacobian().min()
        saved = bs.vertices.copy()
        optimise_vertices(bs, movable)
        try:
            bs.vertices[corners] = surface.project_to_surface(bs.vertices[corners], max_step=0.5 * scale, max_iter=60).points
        except ProjectionError:
            bs.vertices[:] = saved
            return
        optimise_vertices(bs, interior)
        if bs.corner_scaled_jacobian().min() <= before + 1e-4:
            bs.vertices[:] = saved
            return
    bs.info["corner_sliding_min_sj"] = float(bs.corner_scaled_jacobian().min())
