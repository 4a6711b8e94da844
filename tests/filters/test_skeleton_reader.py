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


def test_repair_property_fixes_a_traced_swc_and_warns(tmp_path):
    """Repair (from tubemesh.options.ReadOptions): off, the file is refused naming the point and
    Repair; on, the radii come from the neighbours and the changes are a WarningEvent."""
    from vtkmodules.vtkCommonCore import vtkCommand

    from tests.core.test_repair import SWC
    (tmp_path / "tree.swc").write_text(SWC)
    errors, warnings = [], []
    r = SkeletonReader()
    r.AddObserver(vtkCommand.ErrorEvent, lambda obj, ev, data=None: errors.append(r.last_error))
    r.GetExecutive().AddObserver(vtkCommand.ErrorEvent, lambda *a: None)   # VTK's "returned failure" echo
    r.AddObserver(vtkCommand.WarningEvent, lambda obj, ev: warnings.append(r.warnings[-1]))
    r.SetFileName(str(tmp_path / "tree.swc"))
    assert r.GetRepair() == 0 and r.Update() == 0
    assert "skeleton point 5 has a non-finite radius nan; --repair (filters: Repair)" in errors[-1]
    r.SetRepair(True)
    assert r.Update() == 1 and r.GetOutputDataObject(0).GetNumberOfPoints() == 8
    assert r.repair_report.new_radii.tolist() == pytest.approx([1.5, 0.75, 0.6])
    assert len(warnings) == 1 and "5 (nan -> 0.75)" in warnings[0]


def test_skeleton_from_surface_repairs_a_centerline():
    """A centerline input passes through SkeletonFromSurface; a zero radius is refused unless Repair."""
    from vtkmodules.vtkCommonCore import vtkCommand

    from tubemesh.filters.skeleton_from_surface import SkeletonFromSurface
    from tubemesh.skeleton import straight_tube
    from tubemesh.vtkio.skeleton_io import polydata_to_skeleton
    tube = straight_tube(6)
    poly = skeleton_to_polydata(type(tube)(tube.points, [1, 1, 0, 1, 1, 1, 1.0], tube.edges))
    f = SkeletonFromSurface()
    f.AddObserver(vtkCommand.ErrorEvent, lambda *a: None)
    f.GetExecutive().AddObserver(vtkCommand.ErrorEvent, lambda *a: None)   # VTK's "returned failure" echo
    f.SetInputDataObject(poly)
    assert f.Update() == 0 and "radius 0 <= 0" in f.last_error
    f.AddObserver(vtkCommand.WarningEvent, lambda *a: None)
    f.SetRepair(True)
    assert f.Update() == 1
    sk = polydata_to_skeleton(f.GetOutputDataObject(0), merge_tol=0.0)
    assert sk.radii.tolist() == pytest.approx([1.0] * 7) and len(f.warnings) == 1
