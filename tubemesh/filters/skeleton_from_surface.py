"""SkeletonFromSurface: vessel surface (vtkPolyData) or segmentation (vtkImageData) -> skeleton.

Output: vtkPolyData with one line per skeleton edge and point arrays ``Radius`` and ``Degree``
(see :func:`tubemesh.vtkio.skeleton_io.skeleton_to_polydata`). Polydata that already is a
centerline (lines and a radius array, e.g. VMTK's ``MaximumInscribedSphereRadius``) is passed
through as a skeleton (repaired first if Repair is on). Images: every connected piece of the
segmentation gets its skeleton unless LargestPiece; pieces dropped are warnings (self.warnings).
"""
from __future__ import annotations

from vtkmodules.vtkCommonDataModel import vtkDataObject, vtkPolyData

from ..options import ReadOptions, SkeletonOptions
from ..vtkio.extraction_io import extract_skeleton, is_centerline
from ..vtkio.skeleton_io import skeleton_to_polydata
from ._base import TubemeshAlgorithm
from ._errors import fails_cleanly, report_warning


class SkeletonFromSurface(TubemeshAlgorithm):
    """Skeleton with radii from a vessel surface or segmentation image (mesh contraction).

    Properties (defaults, ranges and docs: tubemesh.options.SkeletonOptions): TargetTriangles
    (0 = never decimate), Spacing (local radii), PruneLength (local radii), Threshold (images;
    None = automatic) and Label (label images; -1 = use Threshold), LargestPiece (images); Repair
    (ReadOptions: centerline input).
    """

    OPTIONS = (SkeletonOptions, (ReadOptions, ("repair",)))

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
        if is_centerline(data):
            sk = self.input_skeleton(data)
        else:
            sk = extract_skeleton(data, o.target_triangles, o.spacing, o.prune_length, o.threshold, o.label,
                                  info=self.info, progress=lambda stage, f: self.UpdateProgress(0.1 + 0.9 * f),
                                  largest=o.largest, method=o.method)
        for text in self.info.pop("warnings", []):
            report_warning(self, text)
        out = vtkPolyData.GetData(outInfo, 0)
        out.ShallowCopy(skeleton_to_polydata(sk))
        return 1
