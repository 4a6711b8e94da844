"""The construction of a block structure (paper Sec. 3.1): junction cubes and ports, kept
skeleton points, 5-block cross-sections and the blocks between them (_Builder, used by
blocks.builder, which runs and adapts it).

Sections are 8 vertex ids [inner 0..3, outer 0..3], ordered counter-clockwise about the
direction of travel along the branch; corner k sits at angle 45 + 90 k degrees of the frame.
"""
from __future__ import annotations

import numpy as np

from ..skeleton import MAX_JUNCTION_DEGREE, Skeleton
from ..surface import ray_to_surface
from .adapt import Adaptations
from .junction import SQUARE, JunctionGeometry, assign_faces, face_frame, orient_cube
from .structure import BlockStructureError
from .topology import _unit, cube_sizes, discs_clear

_UNIT = SQUARE / np.sqrt(2.0)          # (4, 2) unit diagonals

# Tuning constants of the construction (changing one changes the block structures, hence the meshes)
#: rays that place a nested port's ring on the junction's wall reach this many cube sizes
PORT_RAY_REACH = 3.0
#: a nested port's inner square sits this many branch radii below the ring (towards the junction
#: centre), so the port's core block keeps some depth where the ring lands on the wall
NESTED_PORT_SETBACK = 0.15
#: a cross-section dropped by blocks.adapt takes the points within this many radii (arc length) with it
SKIP_REACH = 0.5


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
        self.frames = {}             # junction -> (3, 3) cube frame of a split crowded junction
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
        axes = [(sk.points[o], sk.radii[o]) for o in
                (other if other[0] == x else other[::-1] for other in self.branches_at[int(x)] if other is not chain)]
        return discs_clear(P, R, tang, axes, self.separation)

    def build_junction(self, x, size, targets):
        """Cube around junction x; targets: neighbour-side target points per branch (k, 3)."""
        sk, g = self.sk, self.geo
        if len(targets) > MAX_JUNCTION_DEGREE:   # the builder's skeleton splits such junctions first
            raise BlockStructureError(
                f"junction at skeleton point {self.origin[x]} has {len(targets)} branches in the builder's skeleton; "
                f"a junction cube takes at most {MAX_JUNCTION_DEGREE}")
        X = sk.points[x]
        dirs = _unit(targets - X)
        weights = np.array([sk.radii[t] for t in self.first_points[x]])
        if self.layout is not None:   # a cohort: the class's face for each branch, the best rotation for them
            from ..cohort import orient_cube_fixed
            faces = np.array([self.layout.faces[(x, f)] for f in self.first_points[x]])
            R = orient_cube_fixed(dirs, weights, faces)
        elif x in self.frames:
            # a cube of the row a crowded junction was split into (topology.split_crowded_junctions):
            # all take the row's frame, so that their glued faces match
            R = self.frames[x]
            faces, _ = assign_faces(R, dirs, weights)
        else:
            R, faces = orient_cube(dirs, weights)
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
                        f"junction of up to {MAX_JUNCTION_DEGREE} branches in the skeleton")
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
        us, u, n_prev = [], u0, n0
        for nv in nrm:  # parallel transport (minimal twist): each normal's turn applied to u
            u = _rotation_between(_unit(n_prev), nv) @ u
            u = u - (u @ nv) * nv
            u = _unit(u) if np.linalg.norm(u) > 1e-8 else (us[-1] if us else u0)
            us.append(u)
            n_prev = nv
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



def _rotation_between(a, b):
    """(3, 3) rotation taking unit vector a to unit vector b about a x b (identity if parallel)."""
    v = np.cross(a, b)
    c = float(a @ b)
    if np.linalg.norm(v) < 1e-12:
        return np.eye(3)
    K = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return np.eye(3) + K + K @ K / (1 + c)
