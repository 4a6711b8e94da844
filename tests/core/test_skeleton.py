import numpy as np
import pytest

from tubemesh.skeleton import (
    Skeleton,
    SkeletonError,
    read_csv,
    read_json,
    read_swc,
    star_junction,
    straight_tube,
    write_csv,
    write_json,
    write_swc,
)


def test_straight_tube_graph():
    s = straight_tube(25)
    assert (s.n_points, s.n_edges) == (26, 25)
    assert s.endpoints.tolist() == [0, 25]
    assert len(s.junctions) == 0
    assert [b.tolist() for b in s.branches] == [list(range(26))]
    s.validate()


def test_star_junction_branches():
    s = star_junction(np.eye(3), points_per_branch=4)
    assert s.junctions.tolist() == [0]
    assert len(s.endpoints) == 3 and len(s.branches) == 3
    assert all(b[0] == 0 and len(b) == 5 for b in s.branches)


def test_ring_with_two_branches_is_one_cycle():
    t = np.linspace(0, 2 * np.pi, 12, endpoint=False)
    ring = np.c_[5 * np.cos(t), 5 * np.sin(t), 0 * t]
    pts = np.r_[ring, [[9, 0, 0], [-9, 0, 0]]]
    e = [[i, (i + 1) % 12] for i in range(12)] + [[0, 12], [6, 13]]
    s = Skeleton(pts, np.ones(14), e).validate()
    assert s.n_cycles == 1 and s.junctions.tolist() == [0, 6]
    assert len(s.branches) == 4
    assert sum(len(b) - 1 for b in s.branches) == s.n_edges


def test_pure_loop_branch():
    t = np.linspace(0, 2 * np.pi, 8, endpoint=False)
    s = Skeleton(np.c_[np.cos(t), np.sin(t), 0 * t] * 5, np.ones(8), [[i, (i + 1) % 8] for i in range(8)])
    (b,) = s.branches
    assert b[0] == b[-1] and len(b) == 9


@pytest.mark.parametrize("mutate,expected", [
    (lambda p, r, e: p.__setitem__((3, 1), np.nan), "point 3 has a non-finite coordinate"),
    (lambda p, r, e: r.__setitem__(4, 0.0), "point 4 has radius 0"),
    (lambda p, r, e: r.__setitem__(2, -1.0), "point 2 has radius -1"),
    (lambda p, r, e: r.__setitem__(5, np.inf), "point 5 has a non-finite radius"),
    (lambda p, r, e: p.__setitem__(6, p[5]), "points 5 and 6 coincide"),
])
def test_bad_points_are_named(mutate, expected):
    s = straight_tube(8)
    p, r, e = s.points.copy(), s.radii.copy(), s.edges.copy()
    mutate(p, r, e)
    with pytest.raises(SkeletonError, match=expected):
        Skeleton(p, r, e).validate()


def test_bad_edges_are_named():
    s = straight_tube(8)
    with pytest.raises(SkeletonError, match="edge 8 joins skeleton point 3 to itself"):
        Skeleton(s.points, s.radii, np.r_[s.edges, [[3, 3]]]).validate()
    with pytest.raises(SkeletonError, match=r"edges \[2, 8\] both join skeleton points \[2, 3\]"):
        Skeleton(s.points, s.radii, np.r_[s.edges, [[3, 2]]]).validate()
    with pytest.raises(SkeletonError, match="point 9 is isolated"):
        Skeleton(np.r_[s.points, [[5, 5, 5]]], np.r_[s.radii, 1], s.edges).validate()


def test_seven_way_junction_is_valid_and_split_for_the_blocks():
    """A skeleton may have junctions of any degree; the block builder's skeleton has at most
    MAX_JUNCTION_DEGREE per junction (the crowded one split into glued ones), and the one step
    that cannot take more (a cube's faces) refuses it."""
    from tubemesh.blocks.builder import _builder_skeleton
    from tubemesh.blocks.junction import assign_faces
    from tubemesh.skeleton import MAX_JUNCTION_DEGREE
    d = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1], [1, 1, 1]])
    sk = star_junction(d).validate()
    assert sk.degree[0] == 7
    for min_angle in (60.0, 0.0):       # (1, 1, 1) is 55 deg from three axes: split off, or not
        built, origin, _ = _builder_skeleton(sk, min_angle, 1.05, None, True, 0.0)
        assert built.degree.max() <= MAX_JUNCTION_DEGREE
        assert sorted(origin[built.endpoints].tolist()) == sorted(sk.endpoints.tolist())
    with pytest.raises(ValueError, match="a cube has 6 faces, not enough for 7 branches"):
        assign_faces(np.eye(3), d / np.linalg.norm(d, axis=1, keepdims=True), np.ones(7))


def test_components():
    a, b = straight_tube(4), straight_tube(3)
    s = Skeleton(np.r_[a.points, b.points + 10], np.r_[a.radii, b.radii], np.r_[a.edges, b.edges + 5])
    assert s.n_components == 2
    parts = s.components()
    assert [c.n_points for c in parts] == [5, 4]
    assert np.allclose(parts[1].points, b.points + 10)


@pytest.mark.parametrize("writer,reader,ext", [(write_swc, read_swc, "swc"), (write_csv, read_csv, "csv"),
                                               (write_json, read_json, "json")])
def test_plain_round_trip(tmp_path, writer, reader, ext):
    s = star_junction(np.eye(3), radii=[2.0, 1.0, 1.5, 0.5], points_per_branch=3)
    writer(s, tmp_path / f"s.{ext}")
    t = reader(tmp_path / f"s.{ext}")
    assert np.allclose(t.points, s.points) and np.allclose(t.radii, s.radii)
    assert {tuple(sorted(e)) for e in t.edges.tolist()} == {tuple(sorted(e)) for e in s.edges.tolist()}


def test_from_polylines_merges_shared_trunk_only():
    trunk = np.c_[np.zeros(6), np.zeros(6), np.arange(6.0)]
    left = trunk[-1] + np.c_[np.arange(1, 5), np.zeros(4), np.arange(1, 5)]
    right = trunk[-1] + np.c_[-np.arange(1, 5), np.zeros(4), np.arange(1, 5)]
    a, b = np.r_[trunk, left], np.r_[trunk, right]
    pts = np.r_[a, b]
    s = Skeleton.from_polylines(pts, np.ones(len(pts)), [np.arange(10), np.arange(10, 20)])
    s.validate()
    assert (s.n_points, len(s.junctions), len(s.endpoints), s.n_cycles) == (14, 1, 3, 0)
