"""SkeletonReader (VTK source) on every supported format, and its failures."""
import numpy as np
import pytest

from tubemesh.data import demo_path
from tubemesh.filters.skeleton_reader import EXTENSIONS, SkeletonReader
from tubemesh.skeleton import SkeletonError, read_csv
from tubemesh.vtkio.arrays import from_vtk_array, points_of
from tubemesh.vtkio.skeleton_io import skeleton_to_polydata, write_polydata, write_skeleton


def _run(path, **props):
    r = SkeletonReader()
    r.SetFileName(str(path))
    for k, v in props.items():
        getattr(r, "Set" + k)(v)
    r.Update()
    return r, r.GetOutputDataObject(0)


@pytest.mark.parametrize("ext", EXTENSIONS)
def test_round_trip_every_format(tmp_path, ext):
    sk = read_csv(demo_path("aorta_demo"))
    path = tmp_path / f"a.{ext}"
    write_skeleton(sk, path)
    r, poly = _run(path)
    assert poly.GetNumberOfPoints() == 32 and poly.GetNumberOfLines() == 31
    radius = from_vtk_array(poly.GetPointData().GetArray("Radius"))
    degree = from_vtk_array(poly.GetPointData().GetArray("Degree"))
    assert np.bincount(degree).tolist() == [0, 5, 24, 3]
    # same point set with the same radii (order may differ for SWC / polylines)
    key = lambda p, rr: np.lexsort(np.c_[p, rr].T)
    p = points_of(poly)
    np.testing.assert_allclose(p[key(p, radius)], sk.points[key(sk.points, sk.radii)], atol=1e-6)
    np.testing.assert_allclose(np.sort(radius), np.sort(sk.radii), atol=1e-6)
    assert poly.GetFieldData().GetAbstractArray("SkeletonName").GetValue(0) == "a"
    assert r.skeleton.n_points == 32


def test_modified_only_on_change():
    r = SkeletonReader()
    r.SetFileName("x.swc")
    t = r.GetMTime()
    r.SetFileName("x.swc"); r.SetMergeTolerance(0.2); r.SetRadiusArray(""); r.SetValidate(True)
    assert r.GetMTime() == t
    r.SetMergeTolerance(0.02)
    assert r.GetMTime() > t and r.GetMergeTolerance() == 0.02
    with pytest.raises(ValueError, match="MergeTolerance"):
        r.SetMergeTolerance(-1)


def test_errors_name_the_problem(tmp_path):
    r = SkeletonReader()
    with pytest.raises(FileNotFoundError, match="FileName is not set"):
        r.read()
    r.SetFileName(str(tmp_path / "missing.swc"))
    with pytest.raises(FileNotFoundError, match="missing.swc"):
        r.read()
    bad = tmp_path / "nan.csv"
    bad.write_text("x,y,z,radius\n0,0,0,1\n0,0,nan,1\n0,0,2,1\nedges\n0,1\n1,2\n")
    r.SetFileName(str(bad))
    with pytest.raises(SkeletonError, match="skeleton point 1 has a non-finite coordinate"):
        r.read()
    r.SetValidate(False)
    assert r.read().n_points == 3
    # polylines without a radius array
    poly = skeleton_to_polydata(read_csv(demo_path("bifurcation_demo")))
    poly.GetPointData().RemoveArray("Radius")
    vtp = tmp_path / "norad.vtp"
    write_polydata(poly, vtp)
    r.SetFileName(str(vtp))
    with pytest.raises(SkeletonError, match="no radius point array"):
        r.read()
    r.SetRadiusArray("Degree")  # any named array is accepted as the radius
    assert r.read().n_points == 14
