"""BlockStructure filter: skeleton polydata -> coarse hex blocks + tagged boundary quads.

Input (port 0): skeleton vtkPolyData with a radius point array.
Output 0: vtkUnstructuredGrid of VTK_HEXAHEDRON, cell data BlockId, SkeletonPointId, SegmentId,
BranchId, ScaledJacobian. Output 1: the boundary quads with BoundaryId (0 wall, 1 inlet,
1 + k outlet k) and field data BoundaryNames.
"""
from __future__ import annotations

from vtkmodules.util.vtkAlgorithm import VTKPythonAlgorithmBase
from vtkmodules.vtkCommonDataModel import vtkDataObject, vtkPolyData, vtkUnstructuredGrid

from ..vtkio.blocks_io import block_boundary_to_vtk, blocks_to_vtk
from ..vtkio.skeleton_io import polydata_to_skeleton
from ._errors import fails_cleanly


class BlockStructure(VTKPythonAlgorithmBase):
    """Skeleton -> blocks. Properties: IsoValue (0.1, in (0, 2)), CoreRatio (0.55),
    MinSpacing (0.5 radii), MinAngle (60 degrees), Inlet (-1 = largest-radius endpoint),
    RadiusArrayName ("" = usual names). After Update(), ``blocks`` holds the BlockStructure."""

    _defaults = {"IsoValue": 0.1, "CoreRatio": 0.55, "MinSpacing": 0.5, "MinAngle": 60.0, "Inlet": -1,
                 "RadiusArrayName": ""}

    def __init__(self):
        VTKPythonAlgorithmBase.__init__(self, nInputPorts=1, inputType="vtkPolyData", nOutputPorts=2,
                                        outputType="vtkUnstructuredGrid")
        self._p = dict(self._defaults)
        self.blocks = None

    def SetInputData(self, data):
        self.SetInputDataObject(0, data)

    def _set(self, key, value):
        if self._p[key] != value:
            self._p[key] = value
            self.Modified()

    def SetIsoValue(self, v):
        if not 0.0 < float(v) < 2.0:
            raise ValueError(f"IsoValue must be in (0, 2), got {v}")
        self._set("IsoValue", float(v))

    def GetIsoValue(self):
        return self._p["IsoValue"]

    def SetCoreRatio(self, v):
        if not 0.1 <= float(v) <= 0.9:
            raise ValueError(f"CoreRatio must be in [0.1, 0.9], got {v}")
        self._set("CoreRatio", float(v))

    def GetCoreRatio(self):
        return self._p["CoreRatio"]

    def SetMinSpacing(self, v):
        if float(v) < 0:
            raise ValueError(f"MinSpacing must be >= 0, got {v}")
        self._set("MinSpacing", float(v))

    def GetMinSpacing(self):
        return self._p["MinSpacing"]

    def SetMinAngle(self, v):
        if not 0 <= float(v) < 180:
            raise ValueError(f"MinAngle must be in [0, 180), got {v}")
        self._set("MinAngle", float(v))

    def GetMinAngle(self):
        return self._p["MinAngle"]

    def SetInlet(self, v):
        if int(v) < -1:
            raise ValueError(f"Inlet must be -1 (automatic) or a skeleton endpoint id, got {v}")
        self._set("Inlet", int(v))

    def GetInlet(self):
        return self._p["Inlet"]

    def SetRadiusArrayName(self, name):
        self._set("RadiusArrayName", str(name or ""))

    def GetRadiusArrayName(self):
        return self._p["RadiusArrayName"]

    def FillOutputPortInformation(self, port, info):
        info.Set(vtkDataObject.DATA_TYPE_NAME(), "vtkUnstructuredGrid")
        return 1

    @fails_cleanly
    def RequestData(self, request, inInfo, outInfo):
        from .. import pipeline
        p = self._p
        skeleton = polydata_to_skeleton(vtkPolyData.GetData(inInfo[0], 0), p["RadiusArrayName"] or None)
        frame, _, blocks = pipeline.local_surface_and_blocks(      # local frame: see tubemesh.frame
            skeleton.validate(), iso=p["IsoValue"], core_ratio=p["CoreRatio"], min_spacing=p["MinSpacing"],
            min_angle=p["MinAngle"], inlet=None if p["Inlet"] < 0 else p["Inlet"])
        self.blocks = frame.mesh_to_world(blocks)
        vtkUnstructuredGrid.GetData(outInfo, 0).ShallowCopy(blocks_to_vtk(self.blocks))
        vtkUnstructuredGrid.GetData(outInfo, 1).ShallowCopy(block_boundary_to_vtk(self.blocks))
        return 1
