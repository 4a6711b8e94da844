import glob

import numpy as np
import pytest

from tests.conftest import case_path
from tubemesh.skeleton import SkeletonError, star_junction
from tubemesh.vtkio.skeleton_io import polydata_to_skeleton, read_skeleton, skeleton_to_polydata, write_skeleton


def test_all_synthaorta_skeletons():
    files = sorted(glob.glob(str(case_path("synthaorta") / "aorta_*_skeleton.vtp")))
    assert len(files) == 50
    for f in files:
        s = read_skeleton(f).validate()
        assert (s.n_points, s.n_edges, len(s.junctions), len(s.endpoints), s.n_cycles) == (28, 27, 3, 5, 0), f


@pytest.mark.parametrize("name", ["aorta-centerline.vtp", "aorta-centerline-branches.vtp"])
def test_vmtk_centerline_is_one_tree(name):
    """2 inlet -> outlet paths (trunk stored twice) / 6 branch-split pieces (trunk and the
    bifurcation part stored twice): one Y either way."""
    s = read_skeleton(case_path("iliac_bifurcation_vmtk", name)).validate()
    assert (len(s.endpoints), len(s.junctions), s.n_cycles, s.n_components) == (3, 1, 0, 1)
    assert 2.5 < s.radii.min() < s.radii.max() < 8.0  # MaximumInscribedSphereRadius, mm


@pytest.mark.parametrize("name, ends, junctions", [("227A", 5, 3), ("721A", 3, 1)])
def test_dbihar_coronaries(name, ends, junctions):
    """Branch polylines sharing their junction point by index: nothing to merge geometrically."""
    s = read_skeleton(case_path("coronary_centerline_dbihar", f"{name}_Centreline.vtk")).validate()
    assert (len(s.endpoints), len(s.junctions), s.n_cycles, s.n_components) == (ends, junctions, 0, 1)


@pytest.mark.parametrize("ext", ["vtp", "vtk", "swc", "csv", "json"])
def test_write_read_round_trip(tmp_path, ext):
    s = star_junction(np.eye(3), radii=[2.0, 1.0, 1.5, 0.5], points_per_branch=3)
    write_skeleton(s, tmp_path / f"s.{ext}")
    t = read_skeleton(tmp_path / f"s.{ext}")
    assert np.allclose(t.points, s.points) and np.allclose(t.radii, s.radii)
    assert t.n_edges == s.n_edges and len(t.junctions) == 1


def test_missing_radius_array_is_explained():
    poly = skeleton_to_polydata(star_junction(np.eye(3)))
    poly.GetPointData().RemoveArray("Radius")
    with pytest.raises(SkeletonError, match="no radius point array"):
        polydata_to_skeleton(poly)
    poly.GetPointData().AddArray(skeleton_to_polydata(star_junction(np.eye(3)), "thickness").GetPointData().GetArray("thickness"))
    assert polydata_to_skeleton(poly, radius_array="thickness").n_points == 19


def test_vmtk_centerline_round_trips_through_vtp(tmp_path):
    s = read_skeleton(case_path("iliac_bifurcation_vmtk", "aorta-centerline.vtp"))
    write_skeleton(s, tmp_path / "c.vtp")
    t = read_skeleton(tmp_path / "c.vtp")
    assert (t.n_points, len(t.junctions), t.n_edges) == (s.n_points, 1, s.n_edges)
    assert np.allclose(t.points, s.points)
