"""Cohorts: one block structure and one node numbering for every skeleton of the same topology.

Shape analysis and reduced-order or learned models need node i to mean the same place in every
patient. The builder's free choices make same-topology skeletons differ: which skeleton points
get a cross-section (thinned by min_spacing: SynthAorta branches get 1-5 sections), which cube
face takes which branch (junction.orient_cube), the quarter turns where a branch meets a port or
a glued cube, and the order in which the branches and junctions are visited. A CohortPlan fixes
all of them for a topology class:

* canonical_topology: the branches in a canonical order: a depth-first walk from the inlet,
  the children of a junction ordered by their subtrees' shapes, then by their order in the
  input skeleton (its point ids);
* plan_class: per branch the median section count of the class's own builds, the most common
  cube face assignment per junction (up to a rotation of the cube), the majority of the
  quarter turns (fix_turns, from a first build with the plan);
* the builder with a plan (blocks.builder, cohort=plan) places that many sections per branch,
  evenly by arc length between where the branch clears its junction cube and its end
  (plan_layout), and visits everything in the canonical order, so every case of the
  class gets the same blocks array, hence the same mesh `cells`. A case that cannot take the
  plan raises CohortError (the batch then meshes it on its own and flags it).

Pure numpy / scipy, no VTK; the builder imports this module lazily (only with a plan or a probe).
"""
from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field
from itertools import permutations, product

import numpy as np

from .blocks.structure import BlockStructureError


class CohortError(BlockStructureError):
    """A skeleton that cannot take its class's plan (other topology, no room for the planned
    sections, ...): mesh it on its own. branch: the canonical branch at fault, or -1."""

    def __init__(self, message, branch: int = -1):
        super().__init__(message)
        self.branch = int(branch)


# ------------------------------------------------------------------ topology
@dataclass(frozen=True)
class Topology:
    """Canonical order of a tree skeleton's branches, from its inlet.

    signature: the rooted tree's shape ("e" an end, "(...)" a junction and its children's
    signatures in order); equal signatures = same graph of junctions and ends.
    chains: (n_branches,) point-id arrays in canonical order (a depth-first walk from the inlet),
        each oriented away from the inlet, except that a branch to an end starts at its junction
        (the builder's orientation); junctions: junction point ids in the order they are reached;
        endpoints: inlet first, then the outlets in the order they are reached.
    """

    signature: str
    chains: tuple
    junctions: tuple
    endpoints: tuple

    def validate(self) -> "Topology":
        if len(self.endpoints) < 1 or not self.signature:
            raise CohortError("a topology needs an inlet")
        if len(self.chains) != max(len(self.endpoints) + len(self.junctions) - 1, 1):
            raise CohortError(f"{len(self.chains)} branches for {len(self.junctions)} junctions and "
                              f"{len(self.endpoints)} ends: not a tree")
        return self

    def at_junction(self, j: int) -> list:
        """Canonical indices of the branches at junction point j (its parent's branch first)."""
        return [b for b, c in enumerate(self.chains) if int(c[0]) == j or int(c[-1]) == j]


def topology_key(sk) -> str:
    """The graph of junctions and ends of a skeleton, whatever its inlet: the smallest rooted
    signature over its endpoints ("" for a skeleton without a branch order: cycles, parts)."""
    try:
        return min((canonical_topology(sk, int(e)).signature for e in sk.endpoints), default="")
    except CohortError:
        return ""


def default_inlet(sk) -> int:
    """The builder's default inlet: the endpoint of largest radius (first among equals)."""
    ends = sk.endpoints
    return int(ends[np.argmax(sk.radii[ends])])


def canonical_topology(sk, inlet: int | None = None, names=None) -> Topology:
    """Topology of a connected, cycle-free skeleton with an endpoint. inlet: an endpoint id of sk
    (default_inlet if None); names: (n_points,) ids whose order breaks ties between children of
    equal shape (the user's point ids when sk is the builder's skeleton; default arange)."""
    if sk.n_components != 1 or sk.n_cycles or not len(sk.endpoints):
        raise CohortError("only a connected skeleton without cycles has a branch order from its inlet "
                          f"({sk.n_components} parts, {sk.n_cycles} cycles)")
    names = np.arange(sk.n_points) if names is None else np.asarray(names)
    root = default_inlet(sk) if inlet is None else int(inlet)
    if sk.degree[root] != 1:
        raise CohortError(f"the inlet {root} is not an endpoint")
    out = {}                                         # node -> [(chain from node, far node)]
    for c in sk.branches:
        out.setdefault(int(c[0]), []).append((c, int(c[-1])))
        out.setdefault(int(c[-1]), []).append((c[::-1], int(c[0])))
    kids, order, stack = {}, [], [(root, -1)]
    while stack:                                     # parents before children (iterative: deep trees)
        node, parent = stack.pop()
        order.append(node)
        kids[node] = [(c, far) for c, far in out[node] if far != parent]
        stack.extend((far, node) for _, far in kids[node])
    sig = {}
    for node in reversed(order):
        kids[node].sort(key=lambda cf: (sig[cf[1]], int(names[cf[0][1:-1]].min()) if len(cf[0]) > 2
                                        else int(names[cf[1]])))
        sig[node] = "e" if not kids[node] else "(" + "".join(sig[f] for _, f in kids[node]) + ")"
    chains, junctions, endpoints, stack = [], [], [root], [root]
    while stack:                                     # preorder, children in canonical order
        node = stack.pop()
        if kids[node] and node != root:
            junctions.append(node)
        for c, far in kids[node]:
            # away from the inlet, but the inlet's branch starts at its junction (as the builder's)
            chains.append(c[::-1].copy() if node == root and kids[far] else c.copy())
        for c, far in kids[node]:
            if not kids[far]:
                endpoints.append(far)
        stack.extend(far for _, far in reversed(kids[node]) if kids[far])
    root_sig = sig[kids[root][0][1]] if kids[root] else "e"
    return Topology("e" + root_sig, tuple(chains), tuple(junctions), tuple(endpoints)).validate()


# ------------------------------------------------------------------ cube faces
def _cube_rotations() -> np.ndarray:
    """(24, 3, 3) the rotations of the cube (signed permutation matrices of determinant 1)."""
    out = []
    for perm in permutations(range(3)):
        for signs in product((1, -1), repeat=3):
            Q = np.zeros((3, 3))
            Q[np.arange(3), perm] = signs
            if np.linalg.det(Q) > 0:
                out.append(Q)
    return np.asarray(out)


CUBE_ROTATIONS = _cube_rotations()


def _face_permutations() -> np.ndarray:
    """(24, 6) face f -> face of Q @ normal_f for each cube rotation Q."""
    from .blocks.junction import FACE_NORMALS
    moved = np.einsum("qij,fj->qfi", CUBE_ROTATIONS, FACE_NORMALS)
    return np.argmax(np.einsum("qfi,gi->qfg", moved, FACE_NORMALS) > 0.5, axis=2)


def canonical_faces(faces) -> tuple:
    """The cube-face assignment (face per branch, canonical order at the junction) that is
    smallest among its rotations: equal for two assignments iff one is a rotation of the other."""
    perms = _face_permutations()[:, np.asarray(faces, np.int64)]
    return tuple(int(f) for f in min(map(tuple, perms)))


def orient_cube_fixed(dirs, weights, faces):
    """(3, 3) rotation of a junction cube whose branch i takes face faces[i]: the best of the 24
    cube rotations of the free orientation (junction.orient_cube), refined with the faces fixed.
    When faces is a rotation of the free assignment this is the free cube, relabelled."""
    from scipy.optimize import minimize
    from scipy.spatial.transform import Rotation

    from .blocks.junction import FACE_NORMALS, orient_cube
    dirs, weights, faces = np.asarray(dirs, float), np.asarray(weights, float), np.asarray(faces, np.int64)
    R0, _ = orient_cube(dirs, weights)
    cands = R0[None] @ CUBE_ROTATIONS                 # (24, 3, 3)
    normals = np.einsum("qij,kj->qki", cands, FACE_NORMALS[faces])
    score = (weights * np.einsum("qki,ki->qk", normals, dirs)).sum(axis=1)
    R1 = cands[int(np.argmax(score))]

    def objective(rv):
        n = FACE_NORMALS[faces] @ (Rotation.from_rotvec(rv).as_matrix() @ R1).T
        return -(weights * np.einsum("ij,ij->i", n, dirs)).sum()

    res = minimize(objective, np.zeros(3), method="Nelder-Mead",
                   options={"xatol": 1e-9, "fatol": 1e-12, "maxiter": 2000})
    return Rotation.from_rotvec(res.x).as_matrix() @ R1


# ------------------------------------------------------------------ plans
@dataclass(frozen=True)
class CohortPlan:
    """What every case of one topology class shares (all in canonical order, see Topology).

    signature: the builder skeleton's Topology.signature; sections: (n_branches,) cross-sections
    per branch; glued: (n_branches,) bool, a junction-to-junction branch whose cubes share a face;
    faces: per junction, the cube face of each of its branches (canonical_faces); turns:
    (n_branches,) quarter turns where a junction-to-junction branch meets its far port (or, glued,
    of the shared face), None where the case's own is taken (fix_turns sets them).
    """

    signature: str
    sections: tuple
    glued: tuple
    faces: tuple
    turns: tuple = field(default=None)

    def __post_init__(self):
        if self.turns is None:
            object.__setattr__(self, "turns", (None,) * len(self.sections))

    def validate(self) -> "CohortPlan":
        nb = len(self.sections)
        if len(self.glued) != nb or len(self.turns) != nb:
            raise ValueError(f"a plan of {nb} branches has {len(self.glued)} glued flags, {len(self.turns)} turns")
        if any(int(s) < 0 for s in self.sections):
            raise ValueError(f"section counts must be >= 0, got {self.sections}")
        if any(s and g for s, g in zip(self.sections, self.glued)):
            raise ValueError("a glued branch has no cross-sections")
        if any(len(set(f)) != len(f) or not all(0 <= x < 6 for x in f) for f in self.faces):
            raise ValueError(f"each junction's branches take distinct cube faces 0..5, got {self.faces}")
        return self

    def to_dict(self) -> dict:
        return {"signature": self.signature, "sections": list(self.sections), "glued": list(self.glued),
                "faces": [list(f) for f in self.faces], "turns": list(self.turns)}


def _median(values) -> int:
    """Median of ints, the lower of the two middle values for an even count (fewer sections keep
    more room per section)."""
    v = sorted(int(x) for x in values)
    return v[(len(v) - 1) // 2]


def _most_common(values):
    """The most common value, the first seen among equals."""
    return Counter(values).most_common(1)[0][0]


def plan_class(records) -> CohortPlan:
    """The plan of a topology class from its cases' own builds (bs.info["cohort"] of
    build_block_structure(..., cohort_probe=True): dicts with signature, sections, glued, faces).
    Only the records of the most common signature count; turns are left free (fix_turns)."""
    if not records:
        raise ValueError("a class needs at least one case")
    sig = _most_common([r["signature"] for r in records])
    rs = [r for r in records if r["signature"] == sig]
    glued = tuple(bool(_most_common([r["glued"][b] for r in rs])) for b in range(len(rs[0]["glued"])))
    sections = tuple(0 if g else _median([r["sections"][b] for r in rs]) for b, g in enumerate(glued))
    faces = tuple(_most_common([tuple(r["faces"][j]) for r in rs]) for j in range(len(rs[0]["faces"])))
    return CohortPlan(sig, sections, glued, faces).validate()


def fix_turns(plan: CohortPlan, records) -> CohortPlan:
    """plan with its free turns set to the majority of the cases' own (records: bs.info["cohort"]
    of builds with the plan); a case whose own differs may still build (its twist is spread along
    the branch) or raise CohortError."""
    turns = list(plan.turns)
    for b, t in enumerate(turns):
        own = [r["turns"][b] for r in records if r.get("signature") == plan.signature and r["turns"][b] is not None]
        if t is None and own:
            turns[b] = int(_most_common(own))
    return CohortPlan(plan.signature, plan.sections, plan.glued, plan.faces, tuple(turns)).validate()


# ------------------------------------------------------------------ the builder's side
@dataclass
class Layout:
    """A plan applied to one builder skeleton (plan_layout): the topology of the resampled
    skeleton, kept indices into each canonical chain, the glued chains, {(junction, first branch
    point): cube face}, {(chain start, second point): canonical branch}; own_turns collects the
    quarter turns the case would take itself (bs.info["cohort"]["turns"])."""

    plan: CohortPlan
    topology: Topology
    keeps: list
    glue: list
    faces: dict
    index: dict
    own_turns: dict = field(default_factory=dict)

    def validate(self) -> "Layout":
        nb = len(self.topology.chains)
        if len(self.keeps) != nb or any(len(k) != m for k, m in zip(self.keeps, self.plan.sections)):
            raise CohortError("a layout keeps the plan's sections on every branch")
        return self

    def branch(self, chain) -> int:
        """Canonical index of a chain of the resampled skeleton (either direction)."""
        c = [int(x) for x in chain]
        return self.index.get((c[0], c[1]), self.index.get((c[-1], c[-2]), -1))

    def turn(self, branch: int, own: int) -> int:
        """The plan's quarter turns for a branch (the case's own `own` where the plan leaves it free)."""
        self.own_turns[branch] = int(own) % 4
        planned = self.plan.turns[branch] if 0 <= branch < len(self.plan.turns) else None
        return int(own) % 4 if planned is None else int(planned)


def plan_layout(sk, origin, plan: CohortPlan, inlet, admissible, sizes_of):
    """(skeleton, origin, Layout): the builder skeleton sk resampled to the plan.

    inlet: the user's inlet point id or None (default_inlet); admissible(skeleton, topology, sizes) -> per
    canonical branch the chain indices that may take a section (the builder's unthinned
    kept_points with cube sizes `sizes`); sizes_of(glued pairs) -> {junction: cube size}.
    Raises CohortError if the topology is not the plan's."""
    origin = np.asarray(origin)
    if inlet is not None:
        hit = [int(e) for e in sk.endpoints if origin[e] == inlet]
        if not hit:
            raise CohortError(f"the inlet {inlet} is not an endpoint")
        inlet = hit[0]
    topo = canonical_topology(sk, inlet, names=origin)
    check_signature(plan, topo)
    if len(plan.sections) != len(topo.chains) or len(plan.faces) != len(topo.junctions):
        raise CohortError("the plan is not of this topology")
    glued_pairs = [(int(c[0]), int(c[-1])) for c, g in zip(topo.chains, plan.glued) if g]
    spans = room(sk, origin, topo, admissible, sizes_of(glued_pairs))
    positions = []
    for b, (c, span, m) in enumerate(zip(topo.chains, spans, plan.sections)):
        kind = branch_kind(sk, c)
        if m and span is None:
            raise CohortError(f"branch {b} has no room for the {m} cross-sections of its class", b)
        lo, hi = span if m else (0.0, 0.0)
        if kind == "ee":
            lo, hi = 0.0, float(_arclength(sk.points[c])[-1])
        if m > 1 and hi - lo < 1e-3 * float(sk.radii[c].min()):
            raise CohortError(f"branch {b} has room for 1 of the {m} cross-sections of its class", b)
        positions.append(section_positions(kind, lo, hi, int(m)))
    new, new_origin, chains, kept = resample(sk, origin, topo.chains, positions)
    # the same canonical order (the old point ids stay; ties are not broken anew)
    topo2 = Topology(topo.signature, tuple(chains), topo.junctions, topo.endpoints).validate()
    keeps = [np.flatnonzero(np.isin(c, k)) for c, k in zip(chains, kept)]
    for b, (k, m) in enumerate(zip(keeps, plan.sections)):
        if len(k) != m:
            raise CohortError(f"branch {b} has room for {len(k)} of the {m} cross-sections of its class", b)
    glue = [c for c, g in zip(topo2.chains, plan.glued) if g]
    faces = {}
    for j, fs in zip(topo2.junctions, plan.faces):
        for b, f in zip(topo2.at_junction(j), fs):
            c = topo2.chains[b]
            faces[(int(j), int(c[1]) if int(c[0]) == j else int(c[-2]))] = int(f)
    index = {(int(c[0]), int(c[1])): b for b, c in enumerate(topo2.chains)}
    return new, new_origin, Layout(plan, topo2, keeps, glue, faces, index).validate()


def check_signature(plan: CohortPlan, topology: Topology):
    if topology.signature != plan.signature:
        raise CohortError(f"its block topology {topology.signature} is not its class's {plan.signature} (a "
                          "junction split or merged by the builder, or other branches)")


def section_positions(kind: str, lo: float, hi: float, m: int) -> np.ndarray:
    """(m,) arc lengths of m sections on [lo, hi]: kind "je" (junction to end: the last at the
    end, the cap), "jj" (between junctions: evenly, one in the middle) or "ee" (a tube: both
    ends)."""
    if m == 0:
        return np.zeros(0)
    if kind == "je" and m == 1:
        return np.array([hi])
    if kind == "jj" and m == 1:
        return np.array([0.5 * (lo + hi)])
    return lo + (hi - lo) * np.arange(m) / (m - 1)


#: the room for sections is measured on chains sampled this finely (radii of arc length): the
#: skeleton's own points can be sparse (SynthAorta: 28 points for 7 branches), and a branch then
#: seems to have room only at its end
ROOM_STEP = 0.1


def _arclength(P) -> np.ndarray:
    return np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(P, axis=0), axis=1))]


def _insert(sk, chain, at, pts, rad, org, origin):
    """Chain point ids at arc lengths `at` (sorted) along chain: an existing point within 1e-6 of
    the chain's length is reused, else a point is appended to pts / rad / org (position and
    radius interpolated on its segment, origin of the nearer chain point). Returns (the chain
    with the new points spliced in, the ids at `at`)."""
    P = sk.points[chain]
    s = _arclength(P)
    near = np.abs(s[None, :] - np.asarray(at)[:, None]) <= 1e-6 * max(s[-1], 1e-300)
    kept = np.where(near.any(axis=1), chain[np.argmax(near, axis=1)], -1)
    add = np.flatnonzero(kept < 0)
    if not len(add):
        return np.asarray(chain), kept
    t = np.asarray(at)[add]
    k = np.clip(np.searchsorted(s, t) - 1, 0, len(s) - 2)
    w = (t - s[k]) / np.maximum(s[k + 1] - s[k], 1e-300)
    base = sum(len(p) for p in pts)
    pts.append(P[k] + w[:, None] * (P[k + 1] - P[k]))
    rad.append(sk.radii[chain[k]] + w * (sk.radii[chain[k + 1]] - sk.radii[chain[k]]))
    org.append(origin[np.where(w < 0.5, chain[k], chain[k + 1])])
    kept[add] = base + np.arange(len(add))
    # splice: every chain point, then the new ones, ordered by arc length (a new point after
    # the start of its segment)
    key = np.r_[np.arange(len(chain)), k + 0.5 + 1e-3 * w]
    return np.r_[chain, kept[add]][np.argsort(key, kind="stable")], kept


def resample(sk, origin, chains, positions) -> tuple:
    """(skeleton, origin, chains, ids): sk with points inserted at arc lengths positions[b] along
    chains[b] (a tree's branches, each edge in one chain); existing point ids are unchanged,
    ids[b] are the points at positions[b]."""
    from .skeleton import Skeleton
    origin = np.asarray(origin)
    pts, rad, org = [sk.points], [sk.radii], [origin]
    edges, new_chains, ids = [], [], []
    for c, at in zip(chains, positions):
        chain, kept = _insert(sk, np.asarray(c), np.asarray(at, float), pts, rad, org, origin)
        edges.append(np.c_[chain[:-1], chain[1:]])
        new_chains.append(chain)
        ids.append(kept)
    new = Skeleton(np.concatenate(pts), np.concatenate(rad), np.concatenate(edges), name=sk.name)
    return new, np.concatenate(org), new_chains, ids


def branch_kind(sk, chain) -> str:
    """"jj" between junctions, "je" junction to end, "ee" a tube without junctions."""
    return {(True, True): "jj", (True, False): "je", (False, False): "ee"}[(bool(sk.degree[chain[0]] >= 3),
                                                                           bool(sk.degree[chain[-1]] >= 3))]


def room(sk, origin, topology: Topology, admissible, sizes) -> list:
    """Per canonical branch the arc lengths (lo, hi) between which its sections may go (None: no
    room), measured on the chains sampled every ROOM_STEP radii (admissible(skeleton, topology, sizes) ->
    per chain the indices that may take a section, the builder's unthinned kept_points)."""
    grid = []
    for c in topology.chains:
        L = _arclength(sk.points[c])[-1]
        n = int(np.ceil(L / (ROOM_STEP * float(sk.radii[c].min()))))
        grid.append(np.linspace(0.0, L, n + 1)[1:-1] if n > 1 else np.zeros(0))
    dense, _, chains, _ = resample(sk, origin, topology.chains, grid)
    ok = admissible(dense, Topology(topology.signature, tuple(chains), topology.junctions, topology.endpoints), sizes)
    out = []
    for c, k in zip(chains, ok):
        s = _arclength(dense.points[c])
        out.append((float(s[k[0]]), float(s[k[-1]])) if len(k) else None)
    return out


def record(topology: Topology, sections, glued, faces_at, turns, inlet: int) -> dict:
    """bs.info["cohort"] of a build, in canonical order: signature, inlet (the user's point id),
    sections (built per branch),
    glued flags, faces (canonical_faces per junction, from faces_at {(junction, first point):
    face}), turns (own quarter turns per branch, None where there are none)."""
    faces = []
    for j in topology.junctions:
        firsts = [int(c[1]) if int(c[0]) == j else int(c[-2]) for c in
                  (topology.chains[b] for b in topology.at_junction(j))]
        faces.append(canonical_faces([faces_at[(j, f)] for f in firsts]))
    return {"signature": topology.signature, "inlet": int(inlet), "sections": [int(s) for s in sections],
            "glued": [bool(g) for g in glued], "faces": faces, "turns": list(turns)}


# ------------------------------------------------------------------ classes of a batch
@dataclass
class TopologyClass:
    """The cases of one topology class in a batch: number (1-based, in input order), key
    (topology_key and the mesh arguments but --inlet, which change the cells too), plan (None:
    no member's own blocks could be built), members (case names, input order) and the inlet
    each takes (the user's point id most members' default inlets share, where that point is one
    of the member's endpoints: cohorts of one generator number their points alike; else its own
    default inlet)."""

    number: int
    key: tuple
    plan: CohortPlan | None
    inlets: dict

    @property
    def members(self) -> list:
        return list(self.inlets)

    def validate(self) -> "TopologyClass":
        if self.number < 1 or not self.inlets:
            raise ValueError("a class has a number >= 1 and members")
        if self.plan is not None:
            self.plan.validate()
        return self


def _without_inlet(argv) -> tuple:
    argv = list(argv)
    while "--inlet" in argv:
        k = argv.index("--inlet")
        del argv[k:k + 2]
    return tuple(argv)


def group_cases(probes: dict, argvs: dict) -> tuple:
    """([TopologyClass], {case: why it has no class}) of the probes {case: {"key", "inlet",
    "endpoints", "record"} or {"error"}} (in input order) and their mesh arguments {case: argv}.

    A class's plan comes from the records of the members that took the class's inlet by
    default (another inlet orders the branches otherwise)."""
    groups, alone = {}, {}
    for case, p in probes.items():
        if p.get("error") or not p.get("key"):
            alone[case] = p.get("error") or "no branch order from an inlet (cycles or disconnected parts)"
            continue
        groups.setdefault((p["key"], _without_inlet(argvs[case])), []).append(case)
    out = []
    for number, (key, members) in enumerate(groups.items(), 1):
        common = _most_common([probes[c]["inlet"] for c in members])
        inlets = {c: common if common in probes[c]["endpoints"] else probes[c]["inlet"] for c in members}
        records = [probes[c]["record"] for c in members if probes[c]["inlet"] == inlets[c]
                   and probes[c].get("record") and "error" not in probes[c]["record"]]
        plan = plan_class(records) if records else None
        out.append(TopologyClass(number, key, plan, inlets).validate())
    return out, alone


def fewer_sections(plan: CohortPlan, branches) -> CohortPlan | None:
    """plan with one section less on each of `branches` (those at fault in its members' builds:
    no room, tangled), or None if none can lose one (a branch to an end keeps its cap)."""
    sections = list(plan.sections)
    for b in set(int(b) for b in branches if b >= 0):
        if sections[b] > 1:
            sections[b] -= 1
    if tuple(sections) == plan.sections:
        return None
    return CohortPlan(plan.signature, tuple(sections), plan.glued, plan.faces).validate()
