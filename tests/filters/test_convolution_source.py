"""ConvolutionSurfaceSource: contour at the radius, image output geometry, properties."""
import numpy as np
import pytest
from vtkmodules.vtkFiltersCore import vtkFlyingEdges3D

from tubemesh import star_junction, straight_tube
from tubemesh.convolution import ConvolutionSurface
from tubemesh.filters.convolution_source import ConvolutionSurfaceSource
from tubemesh.vtkio.arrays import from_vtk_array, points_of
from tubemesh.vtkio.image import (
    GridTooLargeError,
    contour_image,
    grid_for_bounds,
    grid_points,
    image_to_numpy,
    to_image_data,
)
from tubemesh.vtkio.skeleton_io import skeleton_to_polydata


def _source(skeleton, **props):
    src = ConvolutionSurfaceSource()
    src.SetInputDataObject(0, skeleton_to_polydata(skeleton))
    for k, v in props.items():
        getattr(src, "Set" + k)(v)
    src.Update()
    return src, src.GetOutputDataObject(0), src.GetOutputDataObject(1)


@pytest.mark.parametrize("spacing", [0.1, 0.25])
def test_tube_contour_at_radius_and_image_dimensions(spacing):
    r, L = 1.0, 10.0
    sk = straight_tube(10, L, r)
    src, surf, img = _source(sk, SampleSpacing=spacing, OpenEnds=False)  # the plain field: rounded ends
    p = points_of(surf)
    assert surf.GetNumberOfCells() > 1000
    mid = (p[:, 2] > 2.0) & (p[:, 2] < L - 2.0)
    d = np.hypot(p[mid, 0], p[mid, 1])
    # linear contouring error, measured 0.66 h^2 / r and 0.72 h^2 / r (the field is convex there)
    assert np.abs(d / r - 1).max() < spacing ** 2 / r ** 2
    # outward analytic normals
    n = from_vtk_array(surf.GetPointData().GetNormals())[mid]
    radial = np.c_[p[mid, :2], np.zeros(mid.sum())] / d[:, None]
    assert np.einsum("ij,ij->i", n, radial).min() > 0.999
    # image: spacing, origin and dimensions from the bounds grown by lambda + 2 h
    lam = r / ConvolutionSurface(sk, iso=0.1).rho
    pad = lam + 2 * spacing
    expect = np.floor(np.array([2 * pad, 2 * pad, L + 2 * pad]) / spacing + 1e-9).astype(int) + 2
    assert img.GetDimensions() == tuple(expect)
    np.testing.assert_allclose(img.GetSpacing(), spacing)
    np.testing.assert_allclose(img.GetOrigin(), [-pad, -pad, -pad])
    f, origin, h, dims = image_to_numpy(img, "ConvolutionField")
    assert f.shape == tuple(expect[::-1])
    k = (dims // 2)
    x = origin + h * k
    assert f[k[2], k[1], k[0]] == pytest.approx(src.GetSurface().value(x[None])[0], rel=1e-14)
    assert f[0].max() == 0.0 and f[:, :, 0].max() == 0.0  # grid boundary outside the support
    assert img.GetFieldData().GetArray("IsoValue").GetValue(0) == 0.1
    assert surf.GetFieldData().GetAbstractArray("BranchRadius").GetValue(0) == "own"
    # exact points on request
    src.SetProjectPoints(True)
    src.Update()
    p = points_of(src.GetOutputDataObject(0))
    mid = (p[:, 2] > 2.0) & (p[:, 2] < L - 2.0)
    assert np.abs(np.hypot(p[mid, 0], p[mid, 1]) / r - 1).max() < 1e-8


def test_auto_spacing_and_image_port_feeds_vtk_filters():
    sk = star_junction([[0, 0, 1], [1, 0, -0.3], [-0.5, 0.8, -0.4]], lengths=5.0, radii=[1.2, 1.0, 0.6, 0.8],
                       points_per_branch=3)
    src = ConvolutionSurfaceSource()
    src.SetInputDataObject(0, skeleton_to_polydata(sk))
    src.SetOpenEnds(False)  # output 0 is then the plain contour of output 1
    fe = vtkFlyingEdges3D()
    fe.SetInputConnection(src.GetOutputPort(1))
    fe.SetValue(0, 0.1)
    fe.Update()
    img = src.GetOutputDataObject(1)
    np.testing.assert_allclose(img.GetSpacing(), 0.25 * 0.6)
    assert fe.GetOutput().GetNumberOfPoints() == src.GetOutputDataObject(0).GetNumberOfPoints() > 1000
    # contour points lie close to the exact surface
    cs = src.GetSurface()
    p = points_of(src.GetOutputDataObject(0))
    moved = np.linalg.norm(cs.project_to_surface(p).points - p, axis=1)
    assert moved.max() < 0.05 * 0.6


def test_properties_modified_only_on_change_and_validated():
    src = ConvolutionSurfaceSource()
    for name, value, bad in [("IsoValue", 0.3, 2.5), ("QuadratureOrder", 12, 1), ("SampleSpacing", 0.2, -1.0),
                             ("RadiusArrayName", "MaximumInscribedSphereRadius", None), ("BranchRadius", "linear", "avg"),
                             ("ProjectPoints", True, None)]:
        getattr(src, "Set" + name)(value)
        assert getattr(src, "Get" + name)() == value
        t = src.GetMTime()
        getattr(src, "Set" + name)(value)
        assert src.GetMTime() == t
        if bad is not None:
            with pytest.raises(ValueError, match=name):
                getattr(src, "Set" + name)(bad)
    assert src.GetNumberOfOutputPorts() == 2


def test_too_fine_spacing_is_refused_with_advice():
    src = ConvolutionSurfaceSource()
    src.SetSampleSpacing(1e-3)
    with pytest.raises(GridTooLargeError, match="use a larger SampleSpacing, e.g."):
        src.sample_grid(straight_tube(10, 10.0, 1.0))


def test_image_helpers_round_trip_and_contour_sphere():
    origin, spacing, dims = grid_for_bounds([[-1, -1, -1], [1, 1, 1]], 0.05, pad=0.2)
    x = grid_points(origin, spacing, dims)
    assert len(x) == np.prod(dims) and np.allclose(x[1] - x[0], [0.05, 0, 0])
    f = 1.0 - np.einsum("ij,ij->i", x, x)
    img = to_image_data(f, origin, spacing, dims, name="f")
    v, o, h, d = image_to_numpy(img)
    np.testing.assert_array_equal(v.ravel(), f)
    np.testing.assert_allclose(v[3, 2, 1], f[1 + dims[0] * (2 + dims[1] * 3)])
    for method in ("flying_edges", "contour"):
        s = contour_image(img, 0.19, "f", method=method)  # sphere of radius 0.9
        r = np.linalg.norm(points_of(s), axis=1)
        assert s.GetNumberOfPoints() > 500 and np.abs(r - 0.9).max() < 2e-3
    with pytest.raises(ValueError, match="values for a"):
        to_image_data(f[:-1], origin, spacing, dims)


def test_open_ends_cut_flat_at_the_caps_like_the_mesh():
    r, L = 1.0, 10.0
    sk = straight_tube(10, L, r)
    _, surf, _ = _source(sk, SampleSpacing=0.1)
    p = points_of(surf)
    assert p[:, 2].min() == pytest.approx(0.0, abs=1e-9) and p[:, 2].max() == pytest.approx(L, abs=1e-9)
    end = np.abs(p[:, 2]) < 1e-9
    assert end.sum() > 20
    # at the cap plane the open tube still has the full radius (a closed field would be ~0.9 r)
    assert np.abs(np.hypot(p[end, 0], p[end, 1]) / r - 1).max() < 0.02
