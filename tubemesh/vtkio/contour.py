"""The convolution surface of a skeleton as VTK data: the field sampled on a grid, contoured,
optionally cut flat at the caps.

The one implementation behind the ConvolutionSurfaceSource filter, `tubemesh surface` and
`tubemesh demo` (so the CLI never imports tubemesh.filters). Sampling and contouring run in the
skeleton's local frame (tubemesh.frame), so a skeleton offset by 1e9 or in micrometres gives the
same surface as at the origin in millimetres; results come back in world coordinates.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from vtkmodules.vtkCommonCore import vtkDoubleArray, vtkIntArray, vtkStringArray
from vtkmodules.vtkCommonDataModel import vtkImageData, vtkPolyData

from ..convolution import ConvolutionSurface
from ..frame import LocalFrame, WorldSurface
from ..options import SurfaceOptions
from .arrays import points_of, to_vtk_array, to_vtk_points
from .image import FIELD_NAME, contour_image, grid_for_bounds, grid_points, to_image_data

#: Largest sample grid (points) built.
MAX_SAMPLES = 50_000_000


@dataclass(frozen=True)
class Contour:
    """What contour_skeleton returns, in world coordinates.

    surface: vtkPolyData, the triangulated iso-surface with point array ``Normals``;
    field: vtkImageData, the sampled field (point array ``ConvolutionField``); both carry field
    data ``IsoValue``, ``QuadratureOrder`` and ``BranchRadius``.
    world_surface: frame.WorldSurface (its .local: the ConvolutionSurface in the local frame).
    """

    surface: vtkPolyData
    field: vtkImageData
    world_surface: WorldSurface


def local_surface(skeleton, options: SurfaceOptions = SurfaceOptions()):
    """(frame, local skeleton, ConvolutionSurface in the local frame). open_ends: the surface of
    the skeleton with its ends extended (pipeline.convolution_surface, the one the mesher fills)."""
    frame = LocalFrame.of(skeleton)
    local = frame.skeleton(skeleton)
    o = options
    if o.open_ends:
        from .. import pipeline
        cs = pipeline.convolution_surface(local, o.iso, o.quadrature_order, branch_radius=o.branch_radius)
    else:
        cs = ConvolutionSurface(local, iso=o.iso, quadrature_order=o.quadrature_order, branch_radius=o.branch_radius)
    return frame, local, cs


def sample_grid(skeleton, options: SurfaceOptions = SurfaceOptions(), surface=None, length_scale: float = 1.0):
    """(origin (3,), spacing (3,), dims (3,)) of the grid sampled for skeleton, in the skeleton's
    coordinates. surface: its ConvolutionSurface, in units of length_scale (a local frame's scale;
    1: the skeleton's own).

    Raises tubemesh.vtkio.image.GridTooLargeError above MAX_SAMPLES points.
    """
    o = options
    cs = surface or ConvolutionSurface(skeleton, iso=o.iso, quadrature_order=o.quadrature_order,
                                       branch_radius=o.branch_radius)
    h = o.sample_spacing if o.sample_spacing > 0 else 0.25 * float(skeleton.radii.min())
    b = np.array([skeleton.points.min(0), skeleton.points.max(0)])
    pad = float(cs.seg_lam_max.max()) * length_scale + 2.0 * h
    return grid_for_bounds(b, h, pad=pad, max_points=MAX_SAMPLES)


def world_grid(skeleton, options: SurfaceOptions = SurfaceOptions(), surface: WorldSurface | None = None):
    """(frame, local skeleton, local surface, world grid, local grid), each grid (origin, spacing,
    dims). The grid is chosen in world units (SampleSpacing is a world length, and
    GridTooLargeError's advice must be one), then sampled in local ones.

    surface: the skeleton's surface already built with these options (e.g. MeshResult.surface),
    used instead of building it again.
    """
    if surface is None:
        frame, local, cs = local_surface(skeleton, options)
    else:
        _check_built_with(surface.local, options)
        frame, cs = surface.frame, surface.local
        local = frame.skeleton(skeleton)
    origin, h, dims = sample_grid(skeleton, options, cs, frame.scale)
    return frame, local, cs, (origin, h, dims), (frame.to_local(origin[None])[0], h / frame.scale, dims)


def _check_built_with(cs, o: SurfaceOptions):
    built = (cs.iso, cs.quadrature_order, cs.branch_radius)
    if built != (float(o.iso), int(o.quadrature_order), o.branch_radius):
        raise ValueError(f"the given surface was built with (iso, quadrature_order, branch_radius) = {built}, "
                         f"not the options' {(o.iso, o.quadrature_order, o.branch_radius)}")


def contour_skeleton(skeleton, options: SurfaceOptions = SurfaceOptions(),
                     surface: WorldSurface | None = None) -> Contour:
    """Skeleton -> Contour (iso-surface polydata, sampled field image, the surface), world coordinates.

    The grid covers the skeleton bounds grown by the largest kernel support radius plus two
    samples, so the contour is closed; its points lie on the exact surface to within the
    contouring error (~ spacing^2 / radius) unless options.project_points. With options.open_ends
    the contour is cut at the cap planes and the cuts closed (clip_at_caps). surface: see
    world_grid. An empty surface raises ValueError.
    """
    o = options
    frame, local, cs, world, (origin, spacing, dims) = world_grid(skeleton, o, surface)
    f = cs.value(grid_points(origin, spacing, dims))
    surf = contour_image(to_image_data(f, origin, spacing, dims, name=FIELD_NAME), o.iso, FIELD_NAME)
    if surf.GetNumberOfPoints():
        p = points_of(surf)
        if o.project_points:
            pr = cs.project_to_surface(p, strict=False)
            p = np.where(pr.converged[:, None], pr.points, p)
            surf.SetPoints(to_vtk_points(p))
        g = cs.gradient(p)
        n = -g / np.maximum(np.linalg.norm(g, axis=1, keepdims=True), 1e-300)
        surf.GetPointData().SetNormals(to_vtk_array(n, "Normals"))
    if o.open_ends and surf.GetNumberOfPoints():
        surf = clip_at_caps(surf, local, o.iso)
    if surf.GetNumberOfCells() == 0:
        raise ValueError(f"the convolution surface of {skeleton.name} is empty (no grid point inside the "
                         f"vessel: spacing {world[1][0]:.3g} vs smallest radius {skeleton.radii.min():.3g}); "
                         "use a smaller SampleSpacing / --spacing")
    surf.SetPoints(to_vtk_points(frame.to_world(points_of(surf))))    # float64 world points
    image = to_image_data(f, *world, name=FIELD_NAME)
    for d in (surf, image):
        tag(d, o)
    return Contour(surf, image, surface if surface is not None else WorldSurface(cs, frame))


def tag(data, options: SurfaceOptions):
    """Field data IsoValue, QuadratureOrder, BranchRadius: enough to rebuild the same
    ConvolutionSurface from the skeleton downstream."""
    fd = data.GetFieldData()
    iso = vtkDoubleArray()
    iso.SetName("IsoValue")
    iso.InsertNextValue(options.iso)
    order = vtkIntArray()
    order.SetName("QuadratureOrder")
    order.InsertNextValue(options.quadrature_order)
    branch = vtkStringArray()
    branch.SetName("BranchRadius")
    branch.InsertNextValue(options.branch_radius)
    for a in (iso, order, branch):
        fd.AddArray(a)


def clip_at_caps(surf, skeleton, iso):
    """Cut the contour of the extended skeleton at the cap planes (the mesh's inlet/outlets) and
    close the cut ends with flat caps: a watertight surface of the domain the mesh fills."""
    from vtkmodules.vtkFiltersCore import vtkClipPolyData
    from vtkmodules.vtkFiltersModeling import vtkFillHolesFilter

    from .. import pipeline
    side = pipeline.beyond_caps(skeleton, points_of(surf), iso)
    arr = to_vtk_array(-side, "CapSide")
    surf.GetPointData().SetScalars(arr)
    clip = vtkClipPolyData()
    clip.SetInputData(surf)
    clip.SetValue(0.0)
    fill = vtkFillHolesFilter()
    fill.SetInputConnection(clip.GetOutputPort())
    fill.SetHoleSize(1e30)
    fill.Update()
    out = fill.GetOutput()
    out.GetPointData().RemoveArray("CapSide")
    return out

