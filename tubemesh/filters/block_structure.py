"""BlockStructureFilter: skeleton polydata -> coarse hex blocks + tagged boundary quads.

Input (port 0): skeleton vtkPolyData with a radius point array.
Output 0: vtkUnstructuredGrid of VTK_HEXAHEDRON, cell data BlockId, SkeletonPointId, SegmentId,
BranchId, ScaledJacobian. Output 1: the boundary quads with BoundaryId (0 wall, 1 inlet,
1 + k outlet k) and field data BoundaryNames.
"""
from __future__ import annotations

import dataclasses

from vtkmodules.vtkCommonDataModel import vtkDataObject, vtkPolyData, vtkUnstructuredGrid

from ..options import BlockOptions, ReadOptions, SurfaceOptions
from ..vtkio.blocks_io import block_boundary_to_vtk, blocks_to_vtk
from ._base import TubemeshAlgorithm
from ._errors import fails_cleanly


class BlockStructureFilter(TubemeshAlgorithm):
    """Skeleton -> blocks (the core's tubemesh.blocks.BlockStructure, as VTK grids).

    Properties (tubemesh.options): IsoValue (SurfaceOptions.iso), CoreRatio, MinSpacing, MinAngle,
    Inlet (BlockOptions; Inlet -1 = the largest-radius endpoint), RadiusArrayName ("" = the usual
    names). After Update(), ``blocks`` holds the BlockStructure."""

    OPTIONS = (ReadOptions, (SurfaceOptions, ("iso",)), BlockOptions)

    def __init__(self):
        TubemeshAlgorithm.__init__(self, nInputPorts=1, inputType="vtkPolyData", nOutputPorts=2,
                                   outputType="vtkUnstructuredGrid")
        self.blocks = None

    def FillOutputPortInformation(self, port, info):
        info.Set(vtkDataObject.DATA_TYPE_NAME(), "vtkUnstructuredGrid")
        return 1

    @fails_cleanly
    def RequestData(self, request, inInfo, outInfo):
        from .. import pipeline
        poly = vtkPolyData.GetData(inInfo[0], 0)
        skeleton = self.input_skeleton(poly)
        frame, _, blocks = pipeline.local_surface_and_blocks(      # local frame: see tubemesh.frame
            skeleton, iso=self.options(SurfaceOptions).iso,
            **dataclasses.asdict(self.options(BlockOptions)))
        self.blocks = frame.mesh_to_world(blocks)
        vtkUnstructuredGrid.GetData(outInfo, 0).ShallowCopy(blocks_to_vtk(self.blocks))
        vtkUnstructuredGrid.GetData(outInfo, 1).ShallowCopy(block_boundary_to_vtk(self.blocks))
        return 1


#: the former name (it shadowed the core's tubemesh.blocks.BlockStructure); kept for scripts
BlockStructure = BlockStructureFilter
