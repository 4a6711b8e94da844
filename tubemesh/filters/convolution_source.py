"""ConvolutionSurfaceSource: skeleton polydata -> convolution iso-surface and sampled field.

Input (port 0): skeleton vtkPolyData (polylines or 2-point lines) with a radius point array
(``Radius``, ``radius``, ``radii``, ``MaximumInscribedSphereRadius`` or ``RadiusArrayName``).

Output port 0: vtkPolyData, the triangulated iso-surface {f = IsoValue} contoured by
vtkFlyingEdges3D from the sampled field, with point array ``Normals`` (outward unit normals,
-grad f / |grad f| evaluated analytically at the contour points).
Output port 1: vtkImageData, the sampled field, point array ``ConvolutionField``.
Both carry field data ``IsoValue``, ``QuadratureOrder`` and ``BranchRadius`` so that downstream
code can rebuild the same :class:`tubemesh.convolution.ConvolutionSurface` from the skeleton;
from Python, ``GetSurface()`` returns the last one built.

The grid covers the skeleton bounds grown by the largest kernel support radius plus two
samples, so the contour is closed. Its points lie on the exact surface to within the
contouring error (~ spacing^2 / radius); use ``ConvolutionSurface.project_to_surface`` for
exact points.

Usage with plain VTK::

    src = ConvolutionSurfaceSource(); src.SetInputConnection(reader.GetOutputPort())
    src.SetSampleSpacing(0.25); src.Update()
    surface, field = src.GetOutputDataObject(0), src.GetOutputDataObject(1)
"""
from __future__ import annotations

import numpy as np
from vtkmodules.vtkCommonCore import vtkDoubleArray, vtkIntArray, vtkStringArray
from vtkmodules.vtkCommonDataModel import vtkDataObject, vtkImageData, vtkPolyData
from vtkmodules.vtkCommonExecutionModel import vtkStreamingDemandDrivenPipeline

from ..convolution import ConvolutionSurface
from ..frame import WorldSurface
from ..options import ReadOptions, SurfaceOptions
from ..vtkio.arrays import points_of, to_vtk_array, to_vtk_points
from ..vtkio.image import FIELD_NAME, contour_image, grid_for_bounds, grid_points, to_image_data
from ..vtkio.skeleton_io import polydata_to_skeleton
from ._base import TubemeshAlgorithm
from ._errors import fails_cleanly

#: Largest sample grid (points) the source builds.
MAX_SAMPLES = 50_000_000


class ConvolutionSurfaceSource(TubemeshAlgorithm):
    """Skeleton polydata -> (iso-surface vtkPolyData, sampled field vtkImageData).

    Properties (defaults, ranges and docs: tubemesh.options.SurfaceOptions): IsoValue (it also
    sets the kernel support r / rho*(C), so the blending at junctions), QuadratureOrder,
    SampleSpacing (0 = auto), BranchRadius, OpenEnds, ProjectPoints; RadiusArrayName ("" = the
    usual names, ReadOptions).
    """

    OPTIONS = (ReadOptions, SurfaceOptions)

    def __init__(self):
        TubemeshAlgorithm.__init__(self, nInputPorts=1, inputType="vtkPolyData", nOutputPorts=2)
        self._surface = None

    # ------------------------------------------------------------ pipeline
    def FillOutputPortInformation(self, port, info):
        info.Set(vtkDataObject.DATA_TYPE_NAME(), "vtkPolyData" if port == 0 else "vtkImageData")
        return 1

    def _input_skeleton(self):
        """Skeleton of the current input (upstream updated if needed)."""
        alg = self.GetInputAlgorithm(0, 0)
        port = self.GetInputConnection(0, 0).GetIndex()
        alg.Update(port)
        poly = alg.GetOutputDataObject(port)
        if poly is None or poly.GetNumberOfPoints() == 0:
            raise ValueError("ConvolutionSurfaceSource: the input has no skeleton points")
        skeleton = polydata_to_skeleton(poly, self._options["radius_array"])
        skeleton.validate()
        return skeleton

    def _grid(self, skeleton, cs):
        return self.sample_grid(skeleton, cs)

    def _local_surface(self, skeleton):
        """(frame, local skeleton, ConvolutionSurface in the local frame): sampling and contouring
        run relative to the skeleton's centre and radius (tubemesh.frame), so a skeleton offset
        by 1e9 or in micrometres gives the same surface as at the origin in millimetres."""
        from ..frame import LocalFrame
        frame = LocalFrame.of(skeleton)
        local = frame.skeleton(skeleton)
        o = self.options(SurfaceOptions)
        if o.open_ends:
            from .. import pipeline
            cs = pipeline.convolution_surface(local, o.iso, o.quadrature_order, branch_radius=o.branch_radius)
        else:
            cs = ConvolutionSurface(local, iso=o.iso, quadrature_order=o.quadrature_order,
                                    branch_radius=o.branch_radius)
        return frame, local, cs

    def sample_grid(self, skeleton, surface=None, length_scale: float = 1.0):
        """(origin (3,), spacing (3,), dims (3,)) of the grid the source samples for skeleton,
        in the skeleton's coordinates. surface: its ConvolutionSurface, in units of
        length_scale (a local frame's scale; 1: the skeleton's own).

        Raises tubemesh.vtkio.image.GridTooLargeError above MAX_SAMPLES points.
        """
        o = self.options(SurfaceOptions)
        cs = surface or ConvolutionSurface(skeleton, iso=o.iso, quadrature_order=o.quadrature_order,
                                           branch_radius=o.branch_radius)
        h = o.sample_spacing if o.sample_spacing > 0 else 0.25 * float(skeleton.radii.min())
        b = np.array([skeleton.points.min(0), skeleton.points.max(0)])
        pad = float(cs.seg_lam_max.max()) * length_scale + 2.0 * h
        return grid_for_bounds(b, h, pad=pad, max_points=MAX_SAMPLES)

    def _world_grid(self, skeleton):
        """(frame, local skeleton, local surface, world grid, local grid), each grid (origin,
        spacing, dims). The grid is chosen in world units (SampleSpacing is a world length, and
        GridTooLargeError's advice must be one), then sampled in local ones."""
        frame, local, cs = self._local_surface(skeleton)
        origin, h, dims = self.sample_grid(skeleton, cs, frame.scale)
        return frame, local, cs, (origin, h, dims), (frame.to_local(origin[None])[0], h / frame.scale, dims)

    @fails_cleanly
    def RequestInformation(self, request, inInfo, outInfo):
        # The image port needs its WHOLE_EXTENT before any downstream request; the extent
        # depends on the skeleton, so the input is brought up to date here.
        if self.GetNumberOfInputConnections(0) == 0:
            return 1
        origin, spacing, dims = self._world_grid(self._input_skeleton())[3]
        info = outInfo.GetInformationObject(1)
        info.Set(vtkStreamingDemandDrivenPipeline.WHOLE_EXTENT(),
                 (0, int(dims[0]) - 1, 0, int(dims[1]) - 1, 0, int(dims[2]) - 1), 6)
        info.Set(vtkDataObject.ORIGIN(), tuple(float(v) for v in origin), 3)
        info.Set(vtkDataObject.SPACING(), tuple(float(v) for v in spacing), 3)
        return 1

    @fails_cleanly
    def RequestData(self, request, inInfo, outInfo):
        poly = vtkPolyData.GetData(inInfo[0], 0)
        if poly is None or poly.GetNumberOfPoints() == 0:
            raise ValueError("ConvolutionSurfaceSource: the input has no skeleton points")
        skeleton = polydata_to_skeleton(poly, self._options["radius_array"])
        skeleton.validate()
        frame, local, cs, world, (origin, spacing, dims) = self._world_grid(skeleton)
        self._surface = WorldSurface(cs, frame)
        f = cs.value(grid_points(origin, spacing, dims))
        surf = contour_image(to_image_data(f, origin, spacing, dims, name=FIELD_NAME), self._options["iso"], FIELD_NAME)
        if surf.GetNumberOfPoints():
            p = points_of(surf)
            if self._options["project_points"]:
                pr = cs.project_to_surface(p, strict=False)
                p = np.where(pr.converged[:, None], pr.points, p)
                surf.SetPoints(to_vtk_points(p))
            g = cs.gradient(p)
            n = -g / np.maximum(np.linalg.norm(g, axis=1, keepdims=True), 1e-300)
            surf.GetPointData().SetNormals(to_vtk_array(n, "Normals"))
        if self._options["open_ends"] and surf.GetNumberOfPoints():
            surf = _clip_at_caps(surf, local, self._options["iso"])
        if surf.GetNumberOfCells() == 0:
            raise ValueError(f"the convolution surface of {skeleton.name} is empty (no grid point inside the "
                             f"vessel: spacing {world[1][0]:.3g} vs smallest radius {skeleton.radii.min():.3g}); "
                             "use a smaller SampleSpacing / --spacing")
        surf.SetPoints(to_vtk_points(frame.to_world(points_of(surf))))    # float64 world points
        image = to_image_data(f, *world, name=FIELD_NAME)
        for d in (surf, image):
            self._tag(d)
        vtkPolyData.GetData(outInfo, 0).ShallowCopy(surf)
        vtkImageData.GetData(outInfo, 1).ShallowCopy(image)
        return 1

    def _tag(self, data):
        fd = data.GetFieldData()
        iso = vtkDoubleArray()
        iso.SetName("IsoValue")
        iso.InsertNextValue(self._options["iso"])
        order = vtkIntArray()
        order.SetName("QuadratureOrder")
        order.InsertNextValue(self._options["quadrature_order"])
        branch = vtkStringArray()
        branch.SetName("BranchRadius")
        branch.InsertNextValue(self._options["branch_radius"])
        for a in (iso, order, branch):
            fd.AddArray(a)

    def GetSurface(self):
        """The surface of the last update in world coordinates (a frame.WorldSurface; its .local is the
        ConvolutionSurface of the skeleton in its local frame), None before the first."""
        return self._surface

    # ----------------------------------------------------------- properties
    # Set/Get of every SurfaceOptions / ReadOptions field: generated (filters._base)


def _clip_at_caps(surf, skeleton, iso):
    """Cut the contour of the extended skeleton at the cap planes (the mesh's inlet/outlets)."""
    from vtkmodules.vtkFiltersCore import vtkClipPolyData

    from .. import pipeline
    side = pipeline.beyond_caps(skeleton, points_of(surf), iso)
    arr = to_vtk_array(-side, "CapSide")
    surf.GetPointData().SetScalars(arr)
    clip = vtkClipPolyData()
    clip.SetInputData(surf)
    clip.SetValue(0.0)
    # close the cut ends with flat caps: a watertight surface of the domain the mesh fills
    from vtkmodules.vtkFiltersModeling import vtkFillHolesFilter
    fill = vtkFillHolesFilter()
    fill.SetInputConnection(clip.GetOutputPort())
    fill.SetHoleSize(1e30)
    fill.Update()
    out = fill.GetOutput()
    out.GetPointData().RemoveArray("CapSide")
    return out
