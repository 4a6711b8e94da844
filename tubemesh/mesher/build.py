"""The state of one mesh_blocks run and its named steps (counts, numbering, wall geometry, cells).

MeshBuild holds what the steps pass on: the block topology, the graded edge parameters, the
node numbering, the boundary tags of the block faces, the geometry-order wall curves and
patches, and the node positions (filled by tubemesh.mesher.fill). Each step is one method;
mesh_blocks (core.py) runs them in order.
"""
from __future__ import annotations

import time

import numpy as np

from .errors import MeshingError
from .grading import check_grading, edge_parameters
from .numbering import EdgeLookup, edge_counts, element_template, face_template, number_nodes
from .projection import REL_TOL, Projector, geometry_edges
from .transfinite import eval_curve, quad_tfi

#: degrees an interior edge's parabola may turn at its ends at most (MeshBuild.interior_sag)
MAX_INTERIOR_TURN = 45.0

#: cos of the largest turn of the surface normal along a wall edge for which the edge is a
#: planar section (chord x mean normal); beyond it the projection is normal to the local tangent.
GENTLE_TURN = 0.35
#: the timed steps of mesh_blocks, in order (progress fractions)
STAGES = ("counts", "numbering", "geometry", "edges", "faces", "volume", "cells")


def first_index(ids, n):
    """(n,) position of the first occurrence of each value 0..n-1 in ids (flat), -1 if absent."""
    out = np.full(n, -1, dtype=np.int64)
    pos = np.arange(ids.size)[::-1]
    out[ids.ravel()[::-1]] = pos
    return out


def match_rows(a, b):
    """For rows of b (m, k) int, index of the equal row in a (n, k) (rows unique), -1 if none."""
    allr = np.concatenate([a, b])
    _, inv = np.unique(allr, axis=0, return_inverse=True)
    inv = inv.reshape(-1)
    where = np.full(inv.max() + 1 if inv.size else 0, -1, dtype=np.int64)
    where[inv[:len(a)]] = np.arange(len(a))
    return where[inv[len(a):]]


def face_sides(c):
    """The 4 sides (a, b) of quads c (n, 4), each a pair of (n,) vertex ids."""
    return [(c[:, 0], c[:, 1]), (c[:, 1], c[:, 2]), (c[:, 2], c[:, 3]), (c[:, 3], c[:, 0])]


class MeshBuild:
    """One mesh_blocks run: bs (BlockStructure), surface (ImplicitSurface), p (order), G
    (geometry order), lobatto (wall at Gauss-Lobatto points), soft_ok (a wall edge that cannot be
    placed may stay straight: only when the softening fallback may follow), guide (None, or the
    surface the block structure was built on when the wall goes on another: see wall_geometry)."""

    def __init__(self, bs, surface, p, elements, grading, grading_kind, G, lobatto, soft_ok, progress, timings,
                 guide=None):
        self.bs, self.surface, self.p, self.G, self.lobatto, self.soft_ok = bs, surface, p, G, lobatto, soft_ok
        self.guide = guide
        self.elements = elements
        self.m, self.kind = check_grading(grading, grading_kind)
        self.progress = progress
        self.T = {} if timings is None else timings
        self.clock = time.perf_counter()
        self.cache = {}           # projected wall edge / face nodes of the full curvature (first fill)

    def done(self, name):
        """Close the timed step `name` (timings, progress)."""
        t = time.perf_counter()
        self.T[name] = self.T.get(name, 0.0) + t - self.clock
        self.clock = t
        if self.progress is not None:
            self.progress(name, (STAGES.index(name) + 1) / len(STAGES))

    # ------------------------------------------------------------ 1. counts + parameters
    def counts(self):
        """Element counts per block edge and the graded node parameters S (nE, Nmax) in each
        edge's canonical direction (NaN beyond its N nodes)."""
        bs, p = self.bs, self.p
        self.edges, self.block_edge = bs.edge_topology
        self.faces, self.block_face, owners = bs.face_topology
        self.face_owner = owners[:, 0]
        self.nv, self.nb, self.nE, self.nF = bs.n_vertices, bs.n_blocks, len(self.edges), len(self.faces)
        self.V = np.asarray(bs.vertices, float)
        self.wall_v = bs.wall_vertex
        self.edge_n = edge_counts(self.edges, self.block_edge, self.wall_v, self.elements,
                                  bs.info.get("block_axis_kind"))
        self.edge_N = self.edge_n * p + 1
        S = np.full((self.nE, int(self.edge_N.max())), np.nan)
        nw = self.wall_v[self.edges]
        graded = (nw.sum(1) == 1) & (self.m != 0.0)
        to_end = graded & nw[:, 1]                             # wall vertex is the canonical end
        for n_e in np.unique(self.edge_n):
            base = edge_parameters(int(n_e), p, 0.0, self.kind)
            sel = self.edge_n == n_e
            S[sel, :len(base)] = base
            gb = edge_parameters(int(n_e), p, self.m, self.kind)
            S[sel & graded & ~to_end, :len(gb)] = gb
            S[sel & to_end, :len(gb)] = 1.0 - gb[::-1]
        self.S = S
        self.done("counts")

    # ------------------------------------------------------------ 2. numbering
    def numbering(self):
        self.num = number_nodes(self.bs, self.edge_n, self.p)
        self.lookup = EdgeLookup(self.edges, self.nv)
        self.edge_owner = first_index(self.block_edge, self.nE) // 12
        self.done("numbering")

    def oriented_param(self, a, b, N):
        """(k, N) node parameters of edges a -> b (k,) in that direction."""
        s = self.S[self.lookup(a, b), :N].copy()
        rev = a > b
        s[rev] = 1.0 - s[rev, ::-1]
        return s

    # ------------------------------------------------------------ 3. high-order geometry
    def boundary_tags(self):
        """Boundary tag of each block face (-1 inside), wall and cap faces and edges, the cap
        plane normal and cap centre of cap edges and vertices."""
        bs, faces, V, nE, nv = self.bs, self.faces, self.V, self.nE, self.nv
        bf = np.asarray(bs.boundary_faces)
        bid = np.asarray(bs.boundary_ids)
        bface = match_rows(np.sort(faces, axis=1), np.sort(bf, axis=1))    # unique face of each boundary face
        if (bface < 0).any():
            raise MeshingError(f"boundary face {bf[bface < 0][0].tolist()} is not a block face")
        self.face_tag = np.full(self.nF, -1, dtype=np.int64)
        self.face_tag[bface] = bid
        self.wall_faces = np.flatnonzero(self.face_tag == 0)
        cap_faces = np.flatnonzero(self.face_tag > 0)
        self.is_wall_edge = np.zeros(nE, bool)
        for a, b in face_sides(faces[self.wall_faces]):
            self.is_wall_edge[self.lookup(a, b)] = True
        # plane normal of a cap face (from its diagonals), for its edges and vertices
        self.edge_plane = np.zeros((nE, 3))
        self.is_cap_edge = np.zeros(nE, bool)
        self.vert_plane = np.zeros((nv, 3))
        self.edge_centre = np.full((nE, 3), np.nan)
        self.vert_centre = np.full((nv, 3), np.nan)
        if cap_faces.size:
            c = faces[cap_faces]
            nrm = np.cross(V[c[:, 2]] - V[c[:, 0]], V[c[:, 3]] - V[c[:, 1]])
            nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
            for a, b in face_sides(c):
                self.edge_plane[self.lookup(a, b)] = nrm
                self.is_cap_edge[self.lookup(a, b)] = True
            self.vert_plane[c.ravel()] = np.repeat(nrm, 4, axis=0)
            # centre of each cap (mean of its vertices), for the ray fallback of cap points
            tags = self.face_tag[cap_faces]
            cen = np.zeros((tags.max() + 1, 3))
            cnt = np.zeros(tags.max() + 1)
            np.add.at(cen, np.repeat(tags, 4), V[c.ravel()])
            np.add.at(cnt, np.repeat(tags, 4), 1.0)
            cen /= np.maximum(cnt, 1.0)[:, None]
            for a, b in face_sides(c):
                self.edge_centre[self.lookup(a, b)] = cen[tags]
            self.vert_centre[c.ravel()] = np.repeat(cen[tags], 4, axis=0)
        self.edge_plane[~self.is_wall_edge] = 0.0
        self.vert_plane[~self.wall_v] = 0.0
        self.wall_edges = np.flatnonzero(self.is_wall_edge)

    def projector(self, surface):
        """(tolerance, Projector) onto surface: |f - iso| <= REL_TOL * L * the median |grad f| at
        the wall vertices (L: the blocks' bounding-box diagonal)."""
        V = self.V
        self.L = float(np.linalg.norm(np.ptp(V, axis=0))) or 1.0
        if self.wall_v.any():
            _, gw = surface.value_and_gradient(V[self.wall_v])
            gscale = float(np.median(np.linalg.norm(gw, axis=1)))
        else:
            gscale = 1.0
        tol = REL_TOL * self.L * (gscale if gscale > 0 else 1.0)
        return tol, Projector(surface, self.bs, tol)

    def projection_setup(self):
        """The projection tolerance and projector, and the planes wall-edge nodes are projected in
        (from the normals of the surface the block vertices lie on)."""
        V, edges, we = self.V, self.edges, self.wall_edges
        surface = self.surface if self.guide is None else self.guide
        self.tol, self.project = self.projector(self.surface)
        elen = np.linalg.norm(V[edges[:, 1]] - V[edges[:, 0]], axis=1)
        if we.size:
            # wall edges that are not on a cap and turn gently (end normals within ~70 degrees):
            # project within the fixed plane through the chord and the mean end normal, so all
            # nodes lie on one smooth planar section of the surface (on a cylinder or torus the
            # cross-section / the plane of the arc). Strongly turning edges (junction saddles) keep a
            # zero plane here and are projected normal to their local tangent instead.
            _, gv = surface.value_and_gradient(V[edges[we].ravel()])
            gv = gv / np.maximum(np.linalg.norm(gv, axis=1, keepdims=True), 1e-300)
            nm = gv[0::2] + gv[1::2]
            chord = V[edges[we, 1]] - V[edges[we, 0]]
            pn = np.cross(chord, nm)
            ln = np.linalg.norm(pn, axis=1)
            ok = (ln > 1e-6 * np.linalg.norm(chord, axis=1) * np.maximum(np.linalg.norm(nm, axis=1), 1e-300)) \
                & (np.einsum("ij,ij->i", gv[0::2], gv[1::2]) > GENTLE_TURN)
            pn[ok] /= ln[ok, None]
            pn[~ok] = 0.0
            free = ~self.is_cap_edge[we]
            self.edge_plane[we[free]] = pn[free]
        self.edge_free_ok = np.zeros(self.nE, bool)             # not a cap edge: may drop its plane
        self.edge_free_ok[we] = ~self.is_cap_edge[we]
        self.edge_step = 0.25 * elen

    def wall_geometry(self):
        """Node positions array with the (projected) block vertices; the geometry-order wall
        edges Ge (nW, G+1, 3) and wall faces Gf (nWF, G+1, G+1, 3) on the surface, their
        straight versions (chord, Gf0), and a_edge0 (nE,): 1, or 0 for a wall edge left straight
        because a node could not be placed (only with soft_ok).

        With a guide (the surface the blocks were built on, when the wall goes on another, e.g.
        the patient's lumen) the vertices and edges are placed on the guide first and then moved
        onto the wall surface point by point (onto_wall); the faces follow from them. Bisecting a
        wall edge on the other surface directly follows that surface's own crease at a junction: on SimVascular's five-outlet tree 40
        geometry-edge nodes landed 0.6-2.5 radii from where the lumen is nearest to the guide's
        node (0.13 radii for the worst), and their blocks folded beyond repair (det J -1)."""
        self.boundary_tags()
        self.projection_setup()
        place = self.project if self.guide is None else self.projector(self.guide)[1]
        V, edges, we, G = self.V, self.edges, self.wall_edges, self.G
        self.points = np.empty((self.num.n_nodes, 3))
        self.points[:self.nv] = V
        wv = np.flatnonzero(self.wall_v)
        vert_owner = first_index(self.bs.blocks, self.nv) // 8
        self.points[wv] = place(V[wv], self.vert_plane[wv], vert_owner[wv], "wall vertex", centre=self.vert_centre[wv])
        # geometry-order wall edges (canonical direction), inner nodes projected
        self.tG = tG = np.linspace(0.0, 1.0, G + 1)
        levels = int(np.ceil(np.log2(4 * G)))
        soft_edge = np.zeros(len(we), bool) if self.soft_ok else None
        P0, P1 = self.points[edges[we, 0]], self.points[edges[we, 1]]
        self.Ge = geometry_edges(P0, P1, G, place, self.edge_plane[we], self.edge_owner[we],
                                 self.edge_step[we], levels, self.edge_free_ok[we], self.edge_centre[we], soft_edge)
        if self.guide is not None:
            self.onto_wall(wv, vert_owner[wv], soft_edge)
        self.a_edge0 = np.ones(self.nE)                         # largest share of curvature per edge
        if self.soft_ok and soft_edge.any():
            self.a_edge0[we[soft_edge]] = 0.0
            Q0, Q1 = self.points[edges[we[soft_edge], 0]], self.points[edges[we[soft_edge], 1]]
            self.Ge[soft_edge] = Q0[:, None] + tG[None, :, None] * (Q1 - Q0)[:, None]
        self.wall_slot = np.full(self.nE, -1, dtype=np.int64)
        self.wall_slot[we] = np.arange(len(we))
        self.Gf = self.Gf0 = None
        if self.wall_faces.size:
            self.Gf = self.wall_patches()                       # (nWF, G+1, G+1, 3)
            if G > 1:
                rep = (G - 1) ** 2
                inner = self.Gf[:, 1:-1, 1:-1].reshape(-1, 3)
                self.Gf[:, 1:-1, 1:-1] = self.project(
                    inner, np.zeros_like(inner), np.repeat(self.face_owner[self.wall_faces], rep),
                    "geometry face").reshape(len(self.wall_faces), G - 1, G - 1, 3)
        self.done("geometry")
        self.wall_pos = np.full(self.nF, -1, dtype=np.int64)
        self.wall_pos[self.wall_faces] = np.arange(len(self.wall_faces))
        if we.size:
            self.chord = P0[:, None] + tG[None, :, None] * (P1 - P0)[:, None]      # straight wall edges
        if self.wall_faces.size:
            self.Gf0 = self.wall_patches()

    def onto_wall(self, wv, owner, soft_edge):
        """Move the wall vertices wv (owner: their blocks) and the geometry-order wall edges from
        the guide onto the wall surface: the vertices from their place on the guide (cap vertices
        within their cap plane, the others by the surface's own closest-point projection), each
        edge from its polyline on the guide (geometry_edges' start: its nodes moved within the
        planes the direct placement uses, so they cannot slide along the edge with the lumen's
        facets, then refined on the wall surface and its G + 1 nodes put at equal arc length
        there). soft_edge: None or (nW,) bool, edges with a node that cannot be moved are marked
        there."""
        we, G = self.wall_edges, self.G
        self.points[wv] = self.project(self.points[wv], self.vert_plane[wv], owner, "wall vertex",
                                       centre=self.vert_centre[wv])
        levels = max(0, int(np.ceil(np.log2(4 * G))) - int(np.floor(np.log2(G))))
        self.Ge = geometry_edges(self.points[self.edges[we, 0]], self.points[self.edges[we, 1]], G, self.project,
                                 self.edge_plane[we], self.edge_owner[we], self.edge_step[we] / G, levels,
                                 self.edge_free_ok[we], self.edge_centre[we], soft_edge, start=self.Ge)

    def interior_curves(self, core_turn: float):
        """The bends of interior block edges towards the wall: interior_facing (k, 2) int, pairs
        (E, W) of an interior edge and a wall edge it faces, and interior_bend (k, 3) float, E's
        sagitta from W when W keeps all its curvature (see interior_sag), and interior_cap (nE,)
        float, the largest sagitta of an edge (a turn of MAX_INTERIOR_TURN at its ends).

        E faces W across a block face when they are its opposite sides and the other two are
        radial (one wall vertex each). E takes a share of W's relative sagitta, scaled to E's
        length, so it bends towards the wall as W does; the share is such that E facing a
        quarter-circle arc turns by core_turn degrees at its ends (4 h / L = tan turn for a
        parabola of sagitta h over length L). In a round cross-section this opens the centre
        square's corners from 90 degrees to 90 + 2 turn and closes the ring blocks' from 135 to
        135 - turn; along a bend the axial core edges follow the wall's bend. Contributions of
        several faces add up (a junction cube's edges facing two walls bend diagonally).
        """
        self.interior_facing = np.zeros((0, 2), np.int64)
        self.interior_bend = np.zeros((0, 3))
        self.interior_cap = np.zeros(0)
        if core_turn <= 0 or not self.wall_edges.size:
            return
        quarter = (1.0 - np.cos(np.pi / 4)) / (2.0 * np.sin(np.pi / 4))      # sagitta / chord of a 90 deg arc
        share = np.tan(np.radians(core_turn)) / 4.0 / quarter
        sides = np.stack([self.lookup(a, b) for a, b in face_sides(self.faces)], axis=1)    # (nF, 4)
        facing = sides[:, [2, 3, 0, 1]]
        ok = self.is_wall_edge[sides] & ~self.wall_v[self.edges[facing]].any(-1)
        pairs = np.unique(np.c_[facing[ok], sides[ok]], axis=0)                  # (E, W), each once
        e, w = pairs[:, 0], pairs[:, 1]
        Gw = self.Ge[self.wall_slot[w]]
        w_sag = eval_curve(Gw, np.array([0.5]))[:, 0] - 0.5 * (Gw[:, 0] + Gw[:, -1])
        w_len = np.linalg.norm(Gw[:, -1] - Gw[:, 0], axis=1)
        e_len = np.linalg.norm(self.V[self.edges[:, 1]] - self.V[self.edges[:, 0]], axis=1)   # interior: not projected
        self.interior_facing = pairs
        self.interior_bend = share * w_sag * (e_len[e] / np.maximum(w_len, 1e-300))[:, None]
        # a wall edge turning far more than a quarter circle (a junction's crease) must not fold
        # the edge facing it: its ends turn by at most MAX_INTERIOR_TURN (SynthAorta: <= 30 deg)
        self.interior_cap = e_len * np.tan(np.radians(MAX_INTERIOR_TURN)) / 4.0

    def with_facing(self, changed: np.ndarray) -> np.ndarray:
        """(nE,) bool: the edges of `changed` (nE,) bool and the interior edges facing one of
        them (their bend follows the wall edge's share: their blocks need refilling too)."""
        out = np.asarray(changed, bool).copy()
        e, w = self.interior_facing.T
        out[e[out[w]]] = True
        return out

    def interior_sag(self, a_edge: np.ndarray) -> np.ndarray:
        """(nE, 3) sagitta of each block edge's parabola (zero for wall edges and edges facing no
        wall edge) when wall edge W keeps the share a_edge[W] of its curvature: a softened wall
        edge takes the bend of the edges facing it down with it (a bend kept towards a wall
        that the fallback straightened could cross it)."""
        sag = np.zeros((self.nE, 3))
        e, w = self.interior_facing.T
        if not len(e):
            return sag
        np.add.at(sag, e, self.interior_bend * a_edge[w][:, None])
        norm = np.linalg.norm(sag, axis=1)
        over = norm > self.interior_cap
        sag[over] *= (self.interior_cap[over] / norm[over])[:, None]
        return sag

    def g_edge(self, a, b, src=None):
        """(k, G+1, 3) geometry-order wall curves of edges a -> b (default Ge, or src)."""
        e = self.wall_slot[self.lookup(a, b)]
        if (e < 0).any():
            raise MeshingError("a wall face has an edge that is not a wall edge")
        x = (self.Ge if src is None else src)[e].copy()
        rev = a > b
        x[rev] = x[rev, ::-1]
        return x

    def wall_patches(self, src=None):
        """(nWF, G+1, G+1, 3) quad transfinite map (eq. 12) of the wall faces' 4 curves (Ge or src)."""
        c = self.faces[self.wall_faces]
        return quad_tfi(self.g_edge(c[:, 0], c[:, 1], src), self.g_edge(c[:, 3], c[:, 2], src),
                        self.g_edge(c[:, 0], c[:, 3], src), self.g_edge(c[:, 1], c[:, 2], src), self.tG, self.tG)

    # ------------------------------------------------------------ 7. cells + boundary
    def cells_and_boundary(self):
        """cells (nc, (p+1)^3), block_id (nc,), and the tagged boundary quads qf (nq, (p+1)^2),
        qi (nq,) (block-group order; sort by qi for output)."""
        p, num = self.p, self.num
        n_el = np.prod((num.block_N - 1) // p, axis=1)
        el_off = np.concatenate([[0], np.cumsum(n_el)[:-1]])
        cells = np.empty((int(n_el.sum()), (p + 1) ** 3), dtype=np.int64)
        block_id = np.repeat(np.arange(self.nb), n_el)
        q_faces, q_ids = [], []
        face_bid = self.face_tag[self.block_face]                # (nb, 6) tag or -1
        for grp in num.groups:
            bg = grp.blocks
            flat = grp.ids.reshape(len(bg), -1)
            tpl = element_template(grp.shape, p)
            rows = el_off[bg][:, None] + np.arange(len(tpl))[None]
            cells[rows.ravel()] = flat[:, tpl].reshape(-1, tpl.shape[1])
            for lf in range(6):
                on = face_bid[bg, lf] >= 0
                if not on.any():
                    continue
                ft = face_template(grp.shape, lf, p)
                q_faces.append(flat[on][:, ft].reshape(-1, ft.shape[1]))
                q_ids.append(np.repeat(face_bid[bg[on], lf], len(ft)))
        qf = np.concatenate(q_faces) if q_faces else np.empty((0, (p + 1) ** 2), np.int64)
        qi = np.concatenate(q_ids) if q_ids else np.empty(0, np.int64)
        return cells, block_id, qf, qi
