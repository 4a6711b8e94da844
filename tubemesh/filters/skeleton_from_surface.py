"""SkeletonFromSurface: vessel surface (vtkPolyData) or segmentation (vtkImageData) -> skeleton.

Output: vtkPolyData with one line per skeleton edge and point arrays ``Radius`` and ``Degree``
(see :func:`tubemesh.vtkio.skeleton_io.skeleton_to_polydata`). Polydata that already is a
centerline (lines and a radius array, e.g. VMTK's ``MaximumInscribedSphereRadius``) is passed
through as a skeleton.
"""
from __future__ import annotations

from vtkmodules.vtkCommonDataModel import vtkDataObject, vtkImageData, vtkPolyData

from ..extraction import ExtractionOptions, skeleton_from_triangles
from ..options import SkeletonOptions
from ..skeleton import RADIUS_ARRAY_NAMES
from ..vtkio.skeleton_io import polydata_to_skeleton, skeleton_to_polydata
from ..vtkio.surface_io import dataset_surface, decimate, image_to_surface, polydata_to_triangles
from ._base import TubemeshAlgorithm
from ._errors import fails_cleanly


def is_centerline(poly) -> bool:
    """Polydata with lines, no polygons and a known radius point array."""
    if not isinstance(poly, vtkPolyData) or poly.GetNumberOfLines() == 0 or poly.GetNumberOfPolys() > 0:
        return False
    pd = poly.GetPointData()
    return any(pd.GetArray(n) is not None for n in RADIUS_ARRAY_NAMES)


def extract_skeleton(data, target_triangles=SkeletonOptions.target_triangles, spacing=SkeletonOptions.spacing,
                     prune_length=SkeletonOptions.prune_length, threshold=None, label=None, info=None,
                     name="skeleton", progress=None):
    """vtkPolyData / vtkImageData / any vtkDataSet -> tubemesh Skeleton (validated)."""
    if is_centerline(data):
        return polydata_to_skeleton(data, name=name)
    if isinstance(data, vtkImageData):
        surf = image_to_surface(data, threshold=threshold, label=label)
    else:
        surf = dataset_surface(data)
    full = polydata_to_triangles(surf)
    v, f = polydata_to_triangles(decimate(surf, int(target_triangles)))
    opts = ExtractionOptions(spacing=float(spacing), prune_length=float(prune_length))
    return skeleton_from_triangles(v, f, opts, name=name, info=info, distance_surface=full, progress=progress)


class SkeletonFromSurface(TubemeshAlgorithm):
    """Skeleton with radii from a vessel surface or segmentation image (mesh contraction).

    Properties (defaults, ranges and docs: tubemesh.options.SkeletonOptions): TargetTriangles
    (0 = never decimate), Spacing (local radii), PruneLength (local radii), Threshold (images;
    None = automatic) and Label (label images; -1 = use Threshold).
    """

    OPTIONS = (SkeletonOptions,)

    def __init__(self):
        TubemeshAlgorithm.__init__(self, nInputPorts=1, nOutputPorts=1, outputType="vtkPolyData")
        self.info = {}

    def FillInputPortInformation(self, port, info):
        info.Set(self.INPUT_REQUIRED_DATA_TYPE(), "vtkDataObject")
        return 1

    @fails_cleanly
    def RequestData(self, request, inInfo, outInfo):
        data = vtkDataObject.GetData(inInfo[0], 0)
        if data is None or data.GetNumberOfPoints() == 0:
            raise ValueError("SkeletonFromSurface: the input is empty")
        self.info = {}
        o = self.options(SkeletonOptions)
        sk = extract_skeleton(data, o.target_triangles, o.spacing, o.prune_length, o.threshold, o.label,
                              info=self.info, progress=lambda stage, f: self.UpdateProgress(0.1 + 0.9 * f))
        out = vtkPolyData.GetData(outInfo, 0)
        out.ShallowCopy(skeleton_to_polydata(sk))
        return 1
