"""ImageReader: a VTK source that reads a segmentation image with its orientation.

Formats (by extension): ``.mha`` / ``.mhd`` (MetaImage: TransformMatrix applied, which VTK 9.2 /
ParaView 5.11 drop), ``.nrrd`` / ``.nhdr`` (space origin and directions, gzip, segment layers as
their union; VTK's reader drops the directions), ``.nii`` / ``.nii.gz`` (sform, else qform:
NIfTI world coordinates), ``.vti``. The reading is :func:`tubemesh.vtkio.surface_io.read_image`;
this class is the pipeline glue, so that an image opened in ParaView lands where the CLI puts
it (and where surfaces made from it by other tools are).

Output (port 0): vtkImageData with origin, spacing and direction matrix set, point scalars as
stored (the first layer/component combination for multi-layer NRRD).

Usage with plain VTK::

    r = ImageReader(); r.SetFileName("segmentation.nrrd"); r.Update(); image = r.GetOutputDataObject(0)
"""
from __future__ import annotations

from vtkmodules.util.vtkAlgorithm import VTKPythonAlgorithmBase
from vtkmodules.vtkCommonDataModel import vtkDataObject, vtkImageData
from vtkmodules.vtkCommonExecutionModel import vtkStreamingDemandDrivenPipeline

from .. import formats
from ..vtkio.surface_io import read_image
from ._errors import fails_cleanly

#: File extensions the reader accepts (lower case, without the dot): the image formats of
#: tubemesh.formats except legacy .vtk (which is mostly polydata).
EXTENSIONS = tuple(s[1:] for s in formats.suffixes("image", "read") if s not in formats.FORMATS["polydata"])


class ImageReader(VTKPythonAlgorithmBase):
    """Image file -> vtkImageData with its orientation.

    Properties:
      FileName (str): the file to read; required.
    """

    def __init__(self):
        VTKPythonAlgorithmBase.__init__(self, nInputPorts=0, nOutputPorts=1, outputType="vtkImageData")
        self._file_name = ""
        self.image = None  #: the last image read (RequestInformation reads, RequestData hands it on)

    def SetFileName(self, name):
        name = "" if name is None else str(name)
        if name != self._file_name:
            self._file_name = name
            self.Modified()

    def GetFileName(self):
        return self._file_name

    def read(self):
        """Read FileName into self.image (raises ValueError / FileNotFoundError)."""
        if not self._file_name:
            raise ValueError("ImageReader: FileName is not set")
        self.image = read_image(self._file_name)
        return self.image

    def FillOutputPortInformation(self, port, info):
        info.Set(vtkDataObject.DATA_TYPE_NAME(), "vtkImageData")
        return 1

    def RequestInformation(self, request, inInfo, outInfo):
        img = self.read()
        info = outInfo.GetInformationObject(0)
        info.Set(vtkStreamingDemandDrivenPipeline.WHOLE_EXTENT(), img.GetExtent(), 6)
        info.Set(vtkDataObject.SPACING(), img.GetSpacing(), 3)
        info.Set(vtkDataObject.ORIGIN(), img.GetOrigin(), 3)
        m = img.GetDirectionMatrix()
        info.Set(vtkDataObject.DIRECTION(), [m.GetElement(i, j) for i in range(3) for j in range(3)], 9)
        return 1

    @fails_cleanly
    def RequestData(self, request, inInfo, outInfo):
        out = vtkImageData.GetData(outInfo, 0)
        out.ShallowCopy(self.image if self.image is not None else self.read())
        return 1
