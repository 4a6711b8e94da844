"""SkeletonFromSurface: vessel surface (vtkPolyData) or segmentation (vtkImageData) -> skeleton.

Output: vtkPolyData with one line per skeleton edge and point arrays ``Radius`` and ``Degree``
(see :func:`tubemesh.vtkio.skeleton_io.skeleton_to_polydata`). Polydata that already is a
centerline (lines and a radius array, e.g. VMTK's ``MaximumInscribedSphereRadius``) is passed
through as a skeleton.
"""
from __future__ import annotations

from vtkmodules.util.vtkAlgorithm import VTKPythonAlgorithmBase
from vtkmodules.vtkCommonDataModel import vtkDataObject, vtkImageData, vtkPolyData

from ..extraction import ExtractionOptions, skeleton_from_triangles
from ..skeleton import RADIUS_ARRAY_NAMES
from ..vtkio.skeleton_io import polydata_to_skeleton, skeleton_to_polydata
from ..vtkio.surface_io import dataset_surface, decimate, image_to_surface, polydata_to_triangles
from ._errors import fails_cleanly


def is_centerline(poly) -> bool:
    """Polydata with lines, no polygons and a known radius point array."""
    if not isinstance(poly, vtkPolyData) or poly.GetNumberOfLines() == 0 or poly.GetNumberOfPolys() > 0:
        return False
    pd = poly.GetPointData()
    return any(pd.GetArray(n) is not None for n in RADIUS_ARRAY_NAMES)


def extract_skeleton(data, target_triangles=10000, spacing=1.0, prune_length=1.0, threshold=None,
                     label=None, info=None, name="skeleton", progress=None):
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


class SkeletonFromSurface(VTKPythonAlgorithmBase):
    """Skeleton with radii from a vessel surface or segmentation image (mesh contraction).

    Properties: TargetTriangles (decimate larger surfaces to about this many triangles before
    contraction, 0 = never), Spacing (distance between skeleton points in local radii),
    PruneLength (terminal branches sticking out less than this many radii are removed),
    Threshold (iso-value for images, e.g. 0 for a level set; None = automatic) and Label
    (extract this label of a label image; -1 = use Threshold).
    """

    def __init__(self):
        super().__init__(nInputPorts=1, nOutputPorts=1, outputType="vtkPolyData")
        self._target = 10000
        self._spacing = 1.0
        self._prune = 1.0
        self._threshold = None
        self._label = -1
        self.info = {}

    def FillInputPortInformation(self, port, info):
        info.Set(self.INPUT_REQUIRED_DATA_TYPE(), "vtkDataObject")
        return 1

    def _set(self, attr, value):
        if getattr(self, attr) != value:
            setattr(self, attr, value)
            self.Modified()

    def SetTargetTriangles(self, n):
        self._set("_target", int(n))

    def GetTargetTriangles(self):
        return self._target

    def SetSpacing(self, s):
        if s <= 0:
            raise ValueError(f"Spacing must be > 0 (got {s})")
        self._set("_spacing", float(s))

    def GetSpacing(self):
        return self._spacing

    def SetPruneLength(self, s):
        self._set("_prune", float(s))

    def GetPruneLength(self):
        return self._prune

    def SetThreshold(self, t):
        self._set("_threshold", None if t is None else float(t))

    def GetThreshold(self):
        return self._threshold

    def SetLabel(self, label):
        self._set("_label", int(label))

    def GetLabel(self):
        return self._label

    @fails_cleanly
    def RequestData(self, request, inInfo, outInfo):
        data = vtkDataObject.GetData(inInfo[0], 0)
        if data is None or data.GetNumberOfPoints() == 0:
            raise ValueError("SkeletonFromSurface: the input is empty")
        self.info = {}
        sk = extract_skeleton(data, self._target, self._spacing, self._prune, self._threshold,
                              self._label if self._label >= 0 else None, info=self.info,
                              progress=lambda stage, f: self.UpdateProgress(0.1 + 0.9 * f))
        out = vtkPolyData.GetData(outInfo, 0)
        out.ShallowCopy(skeleton_to_polydata(sk))
        return 1
