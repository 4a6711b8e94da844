"""Skeleton repair: zero / NaN radii from the neighbours, duplicate points merged, and the
refusals without it name the point and --repair."""
import numpy as np
import pytest

from tubemesh.repair import RepairReport, checked_skeleton, repair_skeleton
from tubemesh.skeleton import Skeleton, SkeletonError, read_swc

#: a Y traced by hand: row 1 radius 0, row 3 at its parent's place (row 2), row 5 NaN, tip row 8 radius 0
SWC = """# id type x y z radius parent
1 1 0 0 0 2.0 -1
2 3 0 0 2 0 1
3 3 0 0 4 1.0 2
4 3 0 0 4 1.0 3
5 3 0 0 6 1.0 4
6 3 2 0 8 nan 5
7 3 4 0 10 0.5 6
8 3 -2 0 8 0.6 5
9 3 -4 0 10 0 8
"""


@pytest.fixture
def traced(tmp_path):
    path = tmp_path / "tree.swc"
    path.write_text(SWC)
    return read_swc(path)


def test_swc_is_refused_naming_the_point_and_repair(traced):
    with pytest.raises(SkeletonError, match=r"skeleton point 5 has a non-finite radius nan; --repair"):
        traced.validate()
    traced = Skeleton(traced.points, np.nan_to_num(traced.radii, nan=1.0), traced.edges)
    with pytest.raises(SkeletonError, match=r"skeleton point 1 has radius 0 <= 0; --repair"):
        traced.validate()
    fine = Skeleton(traced.points, np.where(traced.radii > 0, traced.radii, 1.0), traced.edges)
    with pytest.raises(SkeletonError, match=r"skeleton points 2 and 3 coincide .*--repair .*merges them"):
        fine.validate()


def test_swc_repair_gives_the_neighbours_radii(traced):
    fixed, report = checked_skeleton(traced, repair=True)
    # midway between 2.0 and 1.0; midway between 1.0 and 0.5; the tip takes its neighbour's 0.6
    assert report.radius_points.tolist() == [1, 5, 8]
    assert report.new_radii.tolist() == pytest.approx([1.5, 0.75, 0.6], abs=1e-12)
    assert report.merged.tolist() == [[3, 2]] and report.dropped_edges == 1
    assert fixed.radii.tolist() == pytest.approx([2.0, 1.5, 1.0, 1.0, 0.75, 0.5, 0.6, 0.6], abs=1e-12)
    assert (fixed.n_points, fixed.n_edges, len(fixed.junctions), len(fixed.endpoints)) == (8, 7, 1, 3)
    msg = report.message()
    assert "1 (0 -> 1.5)" in msg and "5 (nan -> 0.75)" in msg and "3 into 2" in msg
    assert report.summary()["radii_replaced"][5] == [None, 0.75]   # NaN is not JSON


def test_bad_radii_along_a_chain_are_linear_in_arc_length():
    z = np.array([0.0, 1.0, 3.0, 6.0, 10.0])
    sk = Skeleton(np.c_[0 * z, 0 * z, z], [1.0, 0.0, -1.0, np.inf, 3.0], np.c_[np.arange(4), np.arange(1, 5)])
    fixed, report = repair_skeleton(sk)
    assert fixed.radii.tolist() == pytest.approx([1.0, 1.2, 1.6, 2.2, 3.0], abs=1e-12)
    assert report.radius_points.tolist() == [1, 2, 3] and not len(report.merged)


def test_a_part_without_any_valid_radius_is_refused():
    sk = Skeleton([[0, 0, 0], [0, 0, 1], [5, 0, 0], [5, 0, 1]], [1.0, 1.0, 0.0, 0.0], [[0, 1], [2, 3]])
    with pytest.raises(SkeletonError, match="skeleton point 2 has radius 0 and no point connected to it"):
        repair_skeleton(sk)


def test_a_valid_skeleton_is_left_alone():
    sk = Skeleton([[0, 0, 0], [0, 0, 1], [0, 0, 2]], [1.0, 1.0, 1.0], [[0, 1], [1, 2]])
    fixed, report = checked_skeleton(sk, repair=True)
    assert not report.changed and report.message() == "nothing to repair"
    assert np.array_equal(fixed.points, sk.points) and np.array_equal(fixed.edges, sk.edges)


def test_report_validate_catches_mismatched_arrays():
    with pytest.raises(ValueError, match="radius points"):
        RepairReport(np.array([1]), np.zeros(0), np.zeros(0)).validate()
