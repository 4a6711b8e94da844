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
from ..skeleton import MAX_JUNCTION_DEGREE, Skeleton
from ..surface import ImplicitSurface
from .adapt import (
    ANGLE_STEPS,
    MAX_ATTEMPTS,
    Adaptations,
    SectionMissError,
    bad_blocks,
    next_adaptations,
    refusal_message,
)
from .construction import _Builder, _chain_length
from .smoothing import laplacian_smooth, optimise_vertices
from .structure import FACES, BlockStructure, BlockStructureError
from .topology import (
    merge_junction_clusters,
    overlapping_branches,
    split_crowded_junctions,
    split_small_angles,
    subdivide_junction_edges,
)
from .wall_placement import _project_wall, _slide_corners

_MIRROR_I = np.array([1, 0, 3, 2, 5, 4, 7, 6])

#: interior vertices within this many junction radii of a junction point may be moved by the
#: vertex optimisation: cross-sections farther away are as good as the construction makes them
OPTIMISE_NEAR_JUNCTION = 3.0
#: the vertices of blocks whose corner scaled Jacobian is below this are optimised too, wherever they are
POOR_BLOCK_SJ = 0.35
#: valid block structures with a corner scaled Jacobian below this are adapted further (blocks.adapt):
#: the curved mesh of such thin corners often folds (the SynthAorta cases are all above 0.3)
ADAPT_BELOW = 0.15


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


def build_block_structure(skeleton: Skeleton, surface: ImplicitSurface | None = None, **options) -> BlockStructure:
    """Coarse conforming hex blocks of a skeleton; see _build_block_structure for the options.

    Where the construction gives inverted blocks or a cross-section that misses the surface,
    it is adapted there and repeated (blocks.adapt: sections dropped, ports turned or made
    plain, cubes shrunk, other small-angle thresholds), up to MAX_ATTEMPTS times; so is a valid
    structure whose corner scaled Jacobian is below ADAPT_BELOW somewhere (the best one is
    kept, also when a later attempt cannot be built at all: another small-angle threshold may
    give a cube glued on neighbouring faces). info["adaptations"] lists what changed,
    info["adaptation_state"] is the Adaptations of the structure returned. options may hold
    adaptations: the Adaptations to start from (blocks.adapt.after_mesh_refusal).
    With validate=False the first construction is returned as it is.
    """
    start = options.pop("adaptations", None) or Adaptations()
    if not options.get("validate", True):
        return _build_block_structure(skeleton, surface, **options)
    options = {**options, "validate": False}
    fixed = options.get("cohort") is not None      # a cohort's topology: no section dropped
    ad, skips, best, bs = start, {}, None, None
    memo = {}    # attempts whose builder skeleton and adaptations repeat an earlier one's
    for _ in range(MAX_ATTEMPTS):
        try:
            bs = _build_block_structure(skeleton, surface, adapt=ad, memo=memo, **options)
        except SectionMissError as exc:
            if exc.point < 0 or exc.point in ad.skip or fixed:
                raise
            ad = replace(ad, skip=ad.skip | {exc.point}, log=ad.log + (f"section at {exc.point} missed the wall",))
            miss, bs = exc, None
            continue
        except BlockStructureError:
            if best is None:
                raise
            break      # this attempt's topology cannot be built (new small-angle threshold): keep the best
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
    bs.info["adaptation_state"] = ad          # where blocks.adapt.after_mesh_refusal goes on from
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
                          adapt: Adaptations | None = None, cohort=None, cohort_probe: bool = False,
                          memo: dict | None = None) -> BlockStructure:
    """Coarse conforming hex blocks of a skeleton.

    skeleton: validated Skeleton (cycles allowed; a junction of more than MAX_JUNCTION_DEGREE branches is
        split into a row of glued junctions, topology.split_crowded_junctions).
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
        first cross-section can sit where the branch clears the junction (0.05: just where the
        branch clears the cube; measured in benchmarks/README.md, "Curved placement").
    curved_placement: None (default) or a dict of blocks.curved_placement.optimise_curved
        options ({}: its defaults): after the linear optimisation, place the same movable
        vertices for the curved order-2 blocks (an exact affine model of their Jacobians; opt-in,
        costs seconds; measured in benchmarks/README.md, "Curved placement").
    cohort: a cohort.CohortPlan: the plan's sections per branch (evenly by arc length), cube faces
        and turns, everything in its canonical order, so every skeleton of the plan's class gets the
        same blocks array (cohort.CohortError if this one cannot). cohort_probe (or a plan):
        info["cohort"] records the build in canonical order (cohort.record) for cohort.plan_class.
    memo: a dict shared by the attempts of build_block_structure: an attempt whose builder
        skeleton and adaptations (other than the small-angle thresholds that made that skeleton)
        repeat an earlier one's returns its structure (or raises its SectionMissError) instead
        of building it again: two thresholds often split a junction alike.
    block_point / block_segment refer to the input skeleton.
    """
    user = skeleton
    skeleton, origin, frames = _builder_skeleton(user, min_angle, separation, adapt, merge_clusters,
                                                 junction_spacing)
    def construct():
        return _construct(user, skeleton, origin, frames, surface, core_ratio, min_spacing, separation, inlet, project,
                          validate, smooth_iterations, optimise, slide_corners, nested_ports, curved_placement,
                          adapt, cohort, cohort_probe)
    if memo is None or cohort is not None:
        return construct()
    key = _attempt_key(skeleton, origin, frames, adapt)
    if key not in memo:
        try:
            memo[key] = construct()
        except SectionMissError as exc:
            memo[key] = exc
    if isinstance(memo[key], SectionMissError):
        raise memo[key]
    return memo[key]


def _attempt_key(skeleton: Skeleton, origin: np.ndarray, frames: dict, adapt: Adaptations | None) -> tuple:
    """What an attempt's structure depends on besides the options: the builder skeleton (its
    bytes), the cube frames of split junctions and the adaptations keyed by its points."""
    ad = adapt or Adaptations()
    geometry = b"".join(np.ascontiguousarray(a).tobytes() for a in
                        (skeleton.points, skeleton.radii, skeleton.edges, origin,
                         *(np.r_[j, f.ravel()] for j, f in sorted(frames.items()))))
    return (geometry, ad.skip, tuple(sorted(ad.tilt.items())), ad.plain_ports, tuple(sorted(ad.size_step.items())))


def _construct(user, skeleton, origin, frames, surface, core_ratio, min_spacing, separation, inlet, project, validate,
               smooth_iterations, optimise, slide_corners, nested_ports, curved_placement, adapt, cohort,
               cohort_probe) -> BlockStructure:
    """The blocks of the builder skeleton (see _build_block_structure for the arguments)."""
    rows = {}                     # user point -> the junctions its crowded junction was split into
    for j in frames:
        rows.setdefault(int(origin[j]), []).append(j)
    # its branches: a row of m junctions has 2 (m - 1) link ends
    split = {p: int(skeleton.degree[js].sum()) - 2 * (len(js) - 1) for p, js in rows.items()}
    layout = None
    if cohort is not None:
        skeleton, origin, layout = _plan_layout(skeleton, origin, cohort, inlet, core_ratio, separation, adapt)
    B = _Builder(skeleton, core_ratio, min_spacing, separation, adapt)
    B.layout = layout
    B.surface = surface if project else None
    B.nested = nested_ports
    B.origin = origin
    B.frames = frames
    sk = skeleton
    oriented = _oriented_branches(B, sk, layout)
    if layout is None:
        keeps, glue, sizes = _keeps_and_glue(B, sk, oriented)
    else:
        keeps, glue = layout.keeps, layout.glue
        sizes = B.junction_sizes([(int(c[0]), int(c[-1])) for c in glue])
        sizes = {j: s * B.adapt.size_scale(j) for j, s in sizes.items()}
    for c in glue:
        B.glued |= {(int(c[0]), int(c[1])), (int(c[-1]), int(c[-2]))}
    _build_cubes_and_branches(B, sk, oriented, keeps, sizes, layout)
    V, blocks = B.glue_and_compact(glue)
    kinds = np.asarray(B.bkind, np.int8)
    blocks = _orient_blocks(V, blocks)
    # boundary faces and tags
    bs = BlockStructure(V, blocks, np.zeros((0, 4), int), np.zeros(0, int), ("wall",),
                        np.asarray(B.bpoint), np.asarray(B.bsegment), np.asarray(B.bbranch))
    faces, _, owners = bs.face_topology
    bfaces = faces[owners[:, 1] < 0]
    names, ids, inlet_pt, endpoint_of_boundary = _boundary_tags(B, sk, len(V), bfaces, inlet, origin, layout)
    user_edge = {tuple(sorted(e)): k for k, e in enumerate(user.edges.tolist())}
    seg = np.asarray(B.bsegment)
    seg_pairs = np.sort(origin[sk.edges], axis=1)
    seg_user = np.array([user_edge.get(tuple(p), -1) for p in seg_pairs.tolist()] + [-1])
    bs = BlockStructure(V, blocks, bfaces, ids, tuple(names), origin[np.asarray(B.bpoint)], seg_user[seg],
                        np.asarray(B.bbranch), endpoint_of_boundary,
                        info={"block_axis_kind": kinds, "junction_size": sizes,
                              "provenance": np.asarray(B.bwhere, np.int64).reshape(-1, 5), "builder_degree": sk.degree,
                              "builder_origin": origin,
                              "split_junctions": split,
                              "kept_points": [c[k].tolist() for c, k in zip(oriented, keeps)]})
    if layout is not None or cohort_probe:
        bs.info["cohort"] = _cohort_info(B, sk, oriented, glue, origin, inlet_pt)
    _place_vertices(bs, B, sk, surface if project else None, smooth_iterations, optimise, slide_corners,
                    curved_placement)
    if validate:
        bs.validate()
    return bs


def _builder_skeleton(user: Skeleton, min_angle, separation, adapt, merge_clusters, junction_spacing) -> tuple:
    """(skeleton, origin (n,) user point of each of its points, frames {junction: (3, 3) cube
    frame}): the user's skeleton with its small-angle branch pairs split where their tubes
    separate, glued junction clusters merged, junctions of more than MAX_JUNCTION_DEGREE branches
    split into rows of glued ones (frames: of their cubes, topology.split_crowded_junctions) and the
    edges at junctions subdivided; BlockStructureError for several parts or for vessels that
    overlap away from any junction."""
    user.validate()
    if user.n_components > 1:
        raise BlockStructureError(
            f"the skeleton has {user.n_components} disconnected parts; mesh each of "
            "skeleton.components() separately")
    skeleton, origin = user, np.arange(user.n_points)
    per_junction = {j: ANGLE_STEPS[k] for j, k in adapt.min_angle.items()} if adapt else {}
    if (min_angle > 0 or per_junction) and len(user.junctions):
        skeleton, origin = split_small_angles(user, min_angle, separation, per_junction=per_junction)
    # junctions of more than six branches are split before clusters are merged (whose cube test
    # takes at most six) and again after (a merged cluster may have more)
    frames = {}
    for merge in (merge_clusters, False):
        if (skeleton.degree > MAX_JUNCTION_DEGREE).any():
            skeleton, o3, more = split_crowded_junctions(skeleton)
            origin, frames = origin[o3], {**frames, **more}
        if merge and len(skeleton.junctions) >= 3:
            merged, o3 = merge_junction_clusters(skeleton, separation=separation, names=origin)
            frames = _unmoved_frames(frames, skeleton, merged, o3)
            skeleton, origin = merged, origin[o3]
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
    return skeleton, origin, frames


def _unmoved_frames(frames: dict, before: Skeleton, after: Skeleton, origin: np.ndarray) -> dict:
    """The cube frames of split junctions (keyed by ids of `before`) renumbered to `after`
    (origin: (n,) its points' ids in before), for the pairs whose two junctions it left in
    place; a pair with a junction merged into a cluster is oriented freely."""
    at = {int(o): i for i, o in enumerate(origin.tolist())
          if np.array_equal(after.points[i], before.points[o])}
    rows = {}                                   # the junctions of one row share one frame array
    for j, f in frames.items():
        rows.setdefault(id(f), []).append(j)
    return {at[j]: frames[j] for row in rows.values() if all(j in at for j in row) for j in row}


def _oriented_branches(B: _Builder, sk: Skeleton, layout) -> list:
    """The branches (point chains), each starting at a junction when it touches one (a cohort's
    layout: its canonical chains); sets B.branches_at (junction -> its branches)."""
    oriented = []
    for c in sk.branches:
        if sk.degree[c[0]] < 3 and sk.degree[c[-1]] >= 3:
            c = c[::-1]
        oriented.append(c)
    if layout is not None:
        oriented = list(layout.topology.chains)
    B.branches_at = {}
    for j in sk.junctions:
        lst = []
        for c in oriented:
            if c[0] == j:
                lst.append(c)
            if c[-1] == j and c[0] != j:
                lst.append(c)
        B.branches_at[int(j)] = lst
    return oriented


def _build_cubes_and_branches(B: _Builder, sk: Skeleton, oriented, keeps, sizes, layout):
    """Junction cubes, with target directions towards the first kept point of each branch, then
    the sections and blocks of every branch not glued."""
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


def _boundary_tags(B: _Builder, sk: Skeleton, n_vertices, bfaces, inlet, origin, layout) -> tuple:
    """(names, ids (nbf,) of the boundary faces bfaces, inlet point, endpoint_of_boundary): wall 0,
    inlet 1 (the user's inlet, else the endpoint of largest radius), outlet_k 1 + k, by cap."""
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
    vert_cap = -np.ones(n_vertices, np.int64)
    for sec, p, nrm, org in B.caps:
        vert_cap[sec] = cap_id[p]
    fc = vert_cap[bfaces]
    is_cap = (fc >= 0).all(1) & (fc == fc[:, :1]).all(1)
    ids[is_cap] = fc[is_cap, 0]
    endpoint_of_boundary = np.r_[-1, origin[np.asarray(([inlet_pt] if inlet_pt >= 0 else []) + outlets, np.int64)]]
    return names, ids, inlet_pt, endpoint_of_boundary


def _place_vertices(bs: BlockStructure, B: _Builder, sk: Skeleton, surface, smooth_iterations, optimise,
                    slide_corners, curved_placement):
    """Wall vertices onto the surface (None: left where built), junction interiors smoothed, and
    (optimise) the interior vertices near junctions and of poor blocks optimised (in place)."""
    if surface is not None:
        _project_wall(bs, B, surface)
    if smooth_iterations and B.junction_interior:
        movable = np.zeros(bs.n_vertices, bool)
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
        if slide_corners and surface is not None and B.junction_corners:
            _slide_corners(bs, B, surface, near & ~bs.wall_vertex)
        if curved_placement is not None and surface is not None and near.any():
            # opt-in: re-place the movable vertices for the curved order-2 blocks
            # (blocks/curved_placement.py; off by default: seconds per junction-rich case)
            from .curved_placement import optimise_curved
            try:
                bs.info["curved_placement"] = optimise_curved(bs, surface, near & ~bs.wall_vertex,
                                                              **curved_placement)
            except Exception as exc:              # the curved mesh cannot be built: keep the linear placement
                bs.info["curved_placement"] = {"error": str(exc)[:200]}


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
