"""SkeletonReader: a VTK source that reads a skeleton file into skeleton polydata.

Formats (by extension): ``.swc``, ``.csv``, ``.json`` (tubemesh's plain formats, see
:mod:`tubemesh.skeleton`) and ``.vtp`` / ``.vtk`` polylines with a radius point array
(``Radius``, ``radius``, ``radii``, ``MaximumInscribedSphereRadius``, or the name in
``RadiusArray``). VMTK centerlines that repeat the shared trunk are merged.

Output (port 0): vtkPolyData, one 2-point line cell per skeleton edge, point arrays ``Radius``
(float64, same length unit as the points) and ``Degree`` (int32, number of edges at the point);
field data ``SkeletonName`` (the file stem).

Usage with plain VTK::

    r = SkeletonReader(); r.SetFileName("aorta.swc"); r.Update(); poly = r.GetOutputDataObject(0)
"""
from __future__ import annotations

from vtkmodules.vtkCommonCore import vtkStringArray
from vtkmodules.vtkCommonDataModel import vtkPolyData

from .. import formats
from ..centerlines import MERGE_TOL
from ..options import ReadOptions
from ..repair import RepairReport, repair_skeleton
from ..vtkio.skeleton_io import read_skeleton, skeleton_to_polydata
from ._base import TubemeshAlgorithm
from ._errors import fails_cleanly, report_warning

#: File extensions the reader accepts (lower case, without the dot): the skeleton formats of
#: tubemesh.formats that tubemesh also writes (.txt is read as .csv).
EXTENSIONS = tuple(s[1:] for s in formats.suffixes("skeleton", "write"))


class SkeletonReader(TubemeshAlgorithm):
    """Skeleton file -> skeleton vtkPolyData (lines + ``Radius`` + ``Degree``).

    Properties:
      FileName (str): the file to read; required.
      RadiusArray (str, default ""): radius point-array name for .vtp/.vtk; "" tries the usual
        names (Radius, radius, radii, Radii, MaximumInscribedSphereRadius).
      MergeTolerance (float, default 0.2, range [0, 1]): VTK polylines only; points of a later
        polyline closer than this times the radius to an earlier polyline's centerline are merged
        into it (VMTK centerlines repeat the shared parts; tubemesh.centerlines).
      Validate (bool, default True): run ``Skeleton.validate()`` and fail naming the bad point.
      Repair (bool, default False; tubemesh.options.ReadOptions): fix zero / NaN radii and
        duplicate points first (tubemesh.repair); the changes are a warning and self.repair_report.
    """

    OPTIONS = ((ReadOptions, ("repair",)),)

    def __init__(self):
        TubemeshAlgorithm.__init__(self, nInputPorts=0, nOutputPorts=1, outputType="vtkPolyData")
        self._file_name = ""
        self._radius_array = ""
        self._merge_tol = MERGE_TOL
        self._validate = True
        self.skeleton = None  #: the last Skeleton read (tubemesh.skeleton.Skeleton) or None
        self.repair_report = RepairReport()  #: what Repair changed in the last read

    # ---------------------------------------------------------------- properties
    def SetFileName(self, name):
        name = "" if name is None else str(name)
        if name != self._file_name:
            self._file_name = name
            self.Modified()

    def GetFileName(self):
        return self._file_name

    def SetRadiusArray(self, name):
        name = "" if name is None else str(name)
        if name != self._radius_array:
            self._radius_array = name
            self.Modified()

    def GetRadiusArray(self):
        return self._radius_array

    def SetMergeTolerance(self, tol):
        tol = float(tol)
        if not tol >= 0.0:
            raise ValueError(f"MergeTolerance must be >= 0, got {tol}")
        if tol != self._merge_tol:
            self._merge_tol = tol
            self.Modified()

    def GetMergeTolerance(self):
        return self._merge_tol

    def SetValidate(self, flag):
        flag = bool(flag)
        if flag != self._validate:
            self._validate = flag
            self.Modified()

    def GetValidate(self):
        return self._validate

    # -------------------------------------------------------------------- pipeline
    def read(self):
        """Read FileName and return the Skeleton (raises FileNotFoundError / SkeletonError)."""
        if not self._file_name:
            raise FileNotFoundError("SkeletonReader: FileName is not set")
        skeleton = read_skeleton(self._file_name, radius_array=self._radius_array or None,
                                 merge_tol=self._merge_tol)
        self.repair_report = RepairReport()
        if self._options["repair"]:
            skeleton, self.repair_report = repair_skeleton(skeleton)
            if self.repair_report.changed:
                report_warning(self, f"{self._file_name}: {self.repair_report.message()}")
        if self._validate:
            skeleton.validate()
        return skeleton

    @fails_cleanly
    def RequestData(self, request, inInfo, outInfo):
        self.skeleton = self.read()
        poly = skeleton_to_polydata(self.skeleton)
        name = vtkStringArray()
        name.SetName("SkeletonName")
        name.InsertNextValue(self.skeleton.name)
        poly.GetFieldData().AddArray(name)
        vtkPolyData.GetData(outInfo, 0).ShallowCopy(poly)
        return 1
