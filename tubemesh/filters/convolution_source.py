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

from vtkmodules.vtkCommonDataModel import vtkDataObject, vtkImageData, vtkPolyData
from vtkmodules.vtkCommonExecutionModel import vtkStreamingDemandDrivenPipeline

from ..options import ReadOptions, SurfaceOptions
from ..vtkio import contour
from ..vtkio.contour import MAX_SAMPLES  # noqa: F401  (re-exported: the filter's documented limit)
from ._base import TubemeshAlgorithm
from ._errors import fails_cleanly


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
        return self.input_skeleton(poly)

    def sample_grid(self, skeleton, surface=None, length_scale: float = 1.0):
        """(origin (3,), spacing (3,), dims (3,)) of the grid the source samples for skeleton
        (tubemesh.vtkio.contour.sample_grid with the current properties)."""
        return contour.sample_grid(skeleton, self.options(SurfaceOptions), surface, length_scale)

    @fails_cleanly
    def RequestInformation(self, request, inInfo, outInfo):
        # The image port needs its WHOLE_EXTENT before any downstream request; the extent
        # depends on the skeleton, so the input is brought up to date here.
        if self.GetNumberOfInputConnections(0) == 0:
            return 1
        origin, spacing, dims = contour.world_grid(self._input_skeleton(), self.options(SurfaceOptions))[3]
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
        skeleton = self.input_skeleton(poly)
        c = contour.contour_skeleton(skeleton, self.options(SurfaceOptions))
        self._surface = c.world_surface
        vtkPolyData.GetData(outInfo, 0).ShallowCopy(c.surface)
        vtkImageData.GetData(outInfo, 1).ShallowCopy(c.field)
        return 1

    def GetSurface(self):
        """The surface of the last update in world coordinates (a frame.WorldSurface; its .local is the
        ConvolutionSurface of the skeleton in its local frame), None before the first."""
        return self._surface

    # ----------------------------------------------------------- properties
    # Set/Get of every SurfaceOptions / ReadOptions field: generated (filters._base)

