"""tubemesh.cohort: canonical branch order, cube faces up to rotation, class plans, and the
builder with a plan: same-topology skeletons get byte-identical blocks arrays."""
import numpy as np
import pytest

from tubemesh.blocks.builder import build_block_structure
from tubemesh.blocks.junction import FACE_NORMALS, orient_cube
from tubemesh.cohort import (
    CUBE_ROTATIONS,
    CohortError,
    CohortPlan,
    canonical_faces,
    canonical_topology,
    fewer_sections,
    fix_turns,
    group_cases,
    orient_cube_fixed,
    plan_class,
    topology_key,
)
from tubemesh.skeleton import Skeleton, star_junction, straight_tube

_A = np.radians(45)
#: a Y: stem down (radius 1.2, the inlet), two branches 90 degrees apart (radius 1)
Y_DIRS = [[0, 0, -1], [np.sin(_A), 0, np.cos(_A)], [-np.sin(_A), 0, np.cos(_A)]]


def perturbed_y(seed, points=8, lengths=(8.0, 8.0, 8.0), jitter=0.05) -> Skeleton:
    """The Y with `points` per branch, its points moved by up to jitter radii and its radii by up
    to 3 % (seeded); the stem stays the widest end, so it is the inlet."""
    rng = np.random.default_rng(seed)
    sk = star_junction(Y_DIRS, lengths, [1.2, 1.2, 1.0, 1.0], points)
    pts = sk.points + rng.uniform(-jitter, jitter, sk.points.shape) * (np.arange(sk.n_points) > 0)[:, None]
    return Skeleton(pts, sk.radii * rng.uniform(0.97, 1.03, sk.n_points), sk.edges, name=f"y{seed}")


def two_junction_tree(points=6) -> Skeleton:
    """inlet -> J1 (two leaves and a branch to J2) -> J2 (two leaves): rooted at the inlet
    e((ee)ee), rooted at a leaf of J2 e((eee)e)."""
    def line(a, b, n):
        return np.linspace(a, b, n + 1)[1:]
    J1, J2 = np.zeros(3), np.array([0.0, 0.0, 8.0])
    pts, rad, edges = [J1, J2], [1.2, 1.0], []
    for start, sid, end, r in ((J1, 0, [0, 0, -8.0], 1.3), (J1, 0, [8.0, 0, -2], 0.8), (J1, 0, [-8.0, 0, -2], 0.8),
                               (J2, 1, [6.0, 0, 14], 0.9), (J2, 1, [-6.0, 0, 14], 0.9)):
        base = len(pts)
        pts.extend(line(start, np.asarray(end), points))
        rad.extend([r] * points)
        edges += [[sid, base]] + [[base + i, base + i + 1] for i in range(points - 1)]
    base = len(pts)
    pts.extend(line(J1, J2, 4)[:-1])
    rad.extend([1.1] * 3)
    edges += [[0, base], [base, base + 1], [base + 1, base + 2], [base + 2, 1]]
    return Skeleton(np.asarray(pts), np.asarray(rad), np.asarray(edges), name="tree2")


# ------------------------------------------------------------------ topology
def test_canonical_topology_of_a_two_junction_tree():
    sk = two_junction_tree()
    topo = canonical_topology(sk)
    inlet = int(sk.endpoints[np.argmax(sk.radii[sk.endpoints])])
    assert topo.signature == "e((ee)ee)" and topo.endpoints[0] == inlet
    assert topo.junctions == (0, 1)
    # the inlet's branch starts at its junction; then J1's children: the J2 subtree first (its
    # shape "(ee)" sorts before "e"), then the two leaves in input order; then J2's leaves
    assert [int(c[0]) for c in topo.chains] == [0, 0, 0, 0, 1, 1]
    assert [int(c[-1]) for c in topo.chains] == [inlet, 1, 13, 19, 25, 31]
    assert topo.endpoints == (inlet, 13, 19, 25, 31)
    assert topo.at_junction(1) == [1, 4, 5]
    assert canonical_topology(sk, inlet=31).signature == "e((eee)e)"
    assert topology_key(sk) == "e((ee)ee)" == min(canonical_topology(sk, int(e)).signature for e in sk.endpoints)


def test_a_skeleton_with_a_cycle_has_no_branch_order():
    ring = Skeleton(np.c_[np.cos(np.arange(6)), np.sin(np.arange(6)), np.zeros(6)], np.ones(6),
                    np.c_[np.arange(6), (np.arange(6) + 1) % 6])
    with pytest.raises(CohortError, match="without cycles"):
        canonical_topology(ring)
    assert topology_key(ring) == ""
    assert topology_key(straight_tube(4, 4.0)) == "ee"


# ------------------------------------------------------------------ cube faces
def test_canonical_faces_are_the_same_for_every_rotation_of_an_assignment():
    perms = np.argmax(np.einsum("qij,fj,gi->qfg", CUBE_ROTATIONS, FACE_NORMALS, FACE_NORMALS) > 0.5, axis=2)
    assert len(CUBE_ROTATIONS) == 24 and len({tuple(p) for p in perms}) == 24
    for faces in ((0, 2, 1), (0, 1), (4, 0, 3, 1), (5, 4, 3, 2, 1, 0)):
        forms = {canonical_faces(p[list(faces)]) for p in perms}
        assert len(forms) == 1
    assert canonical_faces((0, 1, 2)) != canonical_faces((0, 2, 4))    # opposite vs adjacent faces


def test_orient_cube_fixed_relabels_the_free_cube():
    dirs = np.array(Y_DIRS, float)
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    w = np.array([1.2, 1.0, 1.0])
    R0, free = orient_cube(dirs, w)
    R = orient_cube_fixed(dirs, w, canonical_faces(free))
    cos = np.einsum("ij,ij->i", FACE_NORMALS[list(canonical_faces(free))] @ R.T, dirs)
    cos0 = np.einsum("ij,ij->i", FACE_NORMALS[free] @ R0.T, dirs)
    np.testing.assert_allclose(cos, cos0, atol=1e-6)
    assert np.linalg.det(R) == pytest.approx(1.0)


# ------------------------------------------------------------------ plans
def _record(sections, glued=(False, False, False), faces=((0, 2, 1),), signature="e(ee)", turns=None, inlet=8):
    return {"signature": signature, "inlet": inlet, "sections": list(sections), "glued": list(glued),
            "faces": [tuple(f) for f in faces], "turns": list(turns or [None] * len(sections))}


def test_plan_class_takes_medians_and_majorities():
    plan = plan_class([_record((4, 7, 7)), _record((6, 5, 7)), _record((5, 6, 8), faces=((0, 1, 2),)),
                       _record((9, 9), signature="e(e)")])
    assert plan.sections == (5, 6, 7) and plan.faces == ((0, 2, 1),) and plan.turns == (None,) * 3
    fixed = fix_turns(plan, [_record((5, 6, 7), turns=[None, 1, 3]), _record((5, 6, 7), turns=[None, 1, 2]),
                             _record((5, 6, 7), turns=[None, 2, 2])])
    assert fixed.turns == (None, 1, 2)
    assert fewer_sections(plan, [2, -1]).sections == (5, 6, 6)
    assert fewer_sections(CohortPlan("e(e)", (1,), (False,), ()), [0]) is None
    with pytest.raises(ValueError, match="distinct cube faces"):
        CohortPlan("e(ee)", (1, 1, 1), (False,) * 3, ((0, 0, 1),)).validate()


def test_group_cases_by_topology_and_inlet():
    y = {"key": "e(ee)", "inlet": 8, "endpoints": [8, 16, 24], "record": _record((7, 7, 7))}
    probes = {"a": y, "b": dict(y, record=_record((5, 5, 5))), "c": {**y, "inlet": 6, "endpoints": [6, 12, 18],
                                                                      "record": _record((6, 6, 6), inlet=6)},
              "tube": {"key": "ee", "inlet": 0, "endpoints": [0, 4], "record": _record((4,), (False,), (),
                                                                                       "ee", inlet=0)},
              "bad": {"error": "x.csv: no such file"}}
    argvs = {"a": ("--order", "2"), "b": ("--order", "2", "--inlet", "8"), "c": ("--order", "2"),
             "tube": ("--order", "2"), "bad": ()}
    classes, alone = group_cases(probes, argvs)
    assert alone == {"bad": "x.csv: no such file"}
    assert [(c.number, c.members) for c in classes] == [(1, ["a", "b", "c"]), (2, ["tube"])]
    # c numbers its points otherwise: its own inlet, and its record counts too
    assert classes[0].inlets == {"a": 8, "b": 8, "c": 6} and classes[0].plan.sections == (6, 6, 6)


# ------------------------------------------------------------------ the builder with a plan
@pytest.mark.slow
def test_perturbed_ys_get_one_blocks_array():
    """Copies of a Y with 5-9 points per branch: their own blocks differ (sections thinned per
    case), with the class's plan they are byte-identical, outlets in the same order."""
    cases = [perturbed_y(seed, points) for seed, points in ((1, 8), (2, 6), (3, 9), (4, 5))]
    own = [build_block_structure(sk, None, optimise=False, cohort_probe=True) for sk in cases]
    assert len({bs.n_blocks for bs in own}) >= 3
    plan = plan_class([bs.info["cohort"] for bs in own])
    # own sections (7, 7, 7), (5, 5, 5), (7, 8, 8), (4, 4, 4): the lower medians
    assert plan.signature == "e(ee)" and plan.sections == (5, 5, 5)
    planned = [build_block_structure(sk, None, optimise=False, cohort=plan) for sk in cases]
    assert {bs.n_blocks for bs in planned} == {5 * (5 + 5 + 5) + 1 + 3 + 3 * 6}
    first = planned[0]
    for bs in planned[1:]:
        assert bs.blocks.tobytes() == first.blocks.tobytes()
        assert bs.boundary_faces.tobytes() == first.boundary_faces.tobytes()
        assert bs.boundary_ids.tobytes() == first.boundary_ids.tobytes()
        assert bs.block_branch.tobytes() == first.block_branch.tobytes()
    assert all(bs.corner_scaled_jacobian().min() > 0.3 for bs in planned)


def test_a_branch_without_room_for_the_plan_cannot_join():
    plan = CohortPlan("e(ee)", (6, 6, 6), (False,) * 3, (canonical_faces((0, 2, 1)),))
    short = perturbed_y(5, 8, lengths=(8.0, 8.0, 1.4), jitter=0.0)
    with pytest.raises(CohortError, match="branch 2 has no room for the 6 cross-sections"):
        build_block_structure(short, None, optimise=False, cohort=plan)
    with pytest.raises(CohortError, match="not its class's"):
        build_block_structure(two_junction_tree(), None, optimise=False, cohort=plan)
