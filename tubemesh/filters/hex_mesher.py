"""HighOrderHexMesher: skeleton polydata -> graded conforming Lagrange hex mesh + boundary.

Pipeline (core in :mod:`tubemesh.pipeline` / :mod:`tubemesh.mesher`): convolution surface of the
skeleton (iso value IsoValue) -> block structure (tubemesh.blocks) -> mesh_blocks.

Input (port 0): skeleton vtkPolyData (polylines or 2-point lines) with a radius point array
(``Radius``, ``radius``, ``radii``, ``MaximumInscribedSphereRadius`` or ``RadiusArrayName``).
Input (port 1, optional): the patient's lumen, a triangle-surface vtkPolyData in the skeleton's
frame; when connected and WallSurface is auto (the default), the wall nodes go onto it
(tubemesh.lumen) instead of onto the convolution surface, which still shapes the blocks
(``tubemesh mesh --lumen``); WallSurface convolution ignores it.

Output port 0: vtkUnstructuredGrid of VTK_LAGRANGE_HEXAHEDRON (72) cells in VTK node order
(VTK_HEXAHEDRON at order 1), cell data BlockId, BranchId, WallCurvatureShare (1 where the wall
follows the surface, always on the default path; below 1 only where the optional validity
fallback softened the block), HigherOrderDegrees.
Output port 1: vtkUnstructuredGrid of the boundary quads (VTK_LAGRANGE_QUADRILATERAL, VTK_QUAD
at order 1), cell data BoundaryId (0 wall, 1 inlet, 1 + k outlet k), point data MeshNodeId,
field data BoundaryNames. Both outputs carry field data StageSeconds (seconds per stage,
component names = stage names).

Usage with plain VTK::

    f = HighOrderHexMesher(); f.SetInputConnection(reader.GetOutputPort())
    f.SetOrder(3); f.SetElementsPerBlock(2); f.SetGrading(0.5)
    f.SetInputConnection(1, surface_reader.GetOutputPort())    # optional: the wall on the lumen
    f.Update()
    mesh, boundary = f.GetOutputDataObject(0), f.GetOutputDataObject(1)
"""
from __future__ import annotations

import dataclasses
import time
from contextlib import contextmanager

from vtkmodules.vtkCommonCore import vtkDoubleArray
from vtkmodules.vtkCommonDataModel import vtkDataObject, vtkPolyData, vtkUnstructuredGrid

from ..options import BlockOptions, MeshOptions, ReadOptions, SurfaceOptions, WallOptions
from ..vtkio.hexmesh import boundary_to_vtk, hexmesh_to_vtk
from ._base import TubemeshAlgorithm
from ._errors import fails_cleanly, report_message


class HighOrderHexMesher(TubemeshAlgorithm):
    """Skeleton polydata -> (Lagrange hex mesh, boundary quads).

    Properties (defaults, ranges and docs in tubemesh.options):
      Order, ElementsPerBlock (an int or 3 ints radial, circumferential, axial), Grading,
      GradingKind, GeometryOrder (0 = max(Order, 4)), WallNodes: MeshOptions;
      IsoValue: SurfaceOptions.iso; CoreRatio, MinSpacing, MinAngle, Inlet (-1 = automatic):
      BlockOptions, as on the BlockStructureFilter, so that both filters build the same blocks;
      RadiusArrayName ("" = the usual names): ReadOptions; WallSurface (auto | convolution):
      WallOptions.wall.
    After Update(), ``mesh`` (HexMesh), ``blocks`` (BlockStructure), ``surface`` and
    ``seconds`` (dict) hold the last result.
    """

    OPTIONS = (MeshOptions, ReadOptions, (SurfaceOptions, ("iso",)), BlockOptions, (WallOptions, ("wall",)))

    def __init__(self):
        TubemeshAlgorithm.__init__(self, nInputPorts=2, inputType="vtkPolyData", nOutputPorts=2,
                                   outputType="vtkUnstructuredGrid")
        self.mesh = self.blocks = self.surface = None
        self.seconds = {}

    # ------------------------------------------------------------ pipeline
    def FillInputPortInformation(self, port, info):
        from vtkmodules.vtkCommonExecutionModel import vtkAlgorithm
        info.Set(vtkAlgorithm.INPUT_REQUIRED_DATA_TYPE(), "vtkPolyData")
        if port == 1:
            info.Set(vtkAlgorithm.INPUT_IS_OPTIONAL(), 1)
        return 1

    def FillOutputPortInformation(self, port, info):
        info.Set(vtkDataObject.DATA_TYPE_NAME(), "vtkUnstructuredGrid")
        return 1

    @fails_cleanly
    def RequestData(self, request, inInfo, outInfo):
        from .. import pipeline
        poly = vtkPolyData.GetData(inInfo[0], 0)
        skeleton = self.input_skeleton(poly)
        lumen = None
        if inInfo[1].GetNumberOfInformationObjects() > 0 and self.options(WallOptions).wall != "convolution":
            from ..vtkio.surface_io import polydata_to_triangles
            lumen = polydata_to_triangles(vtkPolyData.GetData(inInfo[1], 0))
        stages = {}
        result = pipeline.mesh_skeleton(                             # in the local frame: see tubemesh.frame
            skeleton, iso=self.options(SurfaceOptions).iso,
            block_options=dataclasses.asdict(self.options(BlockOptions)), stage=self._stage_progress, timings=stages,
            lumen=lumen, **dataclasses.asdict(self.options(MeshOptions)),
            progress=lambda stage, f: self.UpdateProgress(0.15 + 0.75 * min(f, 1.0)),
            notify=lambda text: report_message(self, text))
        mesh, blocks, surface = result.mesh, result.blocks, result.surface
        if mesh.n_cells == 0:
            raise ValueError(f"{skeleton.name}: the mesh has no elements")
        self.fallback = result.report
        seconds = {k: v for k, v in result.seconds.items() if k != "mesh"}    # the mesh stage by its parts
        seconds.update({f"mesh_{k}": v for k, v in stages.items()})
        t = time.perf_counter()
        grid, bnd = hexmesh_to_vtk(mesh), boundary_to_vtk(mesh)
        seconds["vtk"] = time.perf_counter() - t
        self.mesh, self.blocks, self.surface, self.seconds = mesh, blocks, surface, seconds
        for port, data in ((0, grid), (1, bnd)):
            out = vtkUnstructuredGrid.GetData(outInfo, port)
            out.ShallowCopy(data)
            arr = vtkDoubleArray()
            arr.SetName("StageSeconds")
            arr.SetNumberOfComponents(len(seconds))
            for c, name in enumerate(seconds):
                arr.SetComponentName(c, name)
            arr.InsertNextTuple(list(seconds.values()))
            out.GetFieldData().AddArray(arr)
            _add_report(out.GetFieldData(), self.fallback)
        return 1

    @contextmanager
    def _stage_progress(self, name):
        """ParaView's progress bar: 15 % once the surface and blocks are built."""
        yield
        if name == "blocks":
            self.UpdateProgress(0.15)


def _add_report(field_data, fallback: dict):
    """One-value field arrays of the mesher report (0 where absent): the node optimisation
    (elements in its patches, rounds, nodes moved) and the validity fallback (only if asked for:
    blocks that lost part of their wall curvature, how far)."""
    for name, key in (("OptimisedElements", "optimised_elements"), ("OptimiseRounds", "optimise_rounds"),
                      ("OptimiseMovedNodes", "optimise_moved_nodes"), ("FallbackBlocks", "fallback_blocks"),
                      ("MovedWallNodes", "moved_wall_nodes"), ("MaxWallOffset", "max_wall_offset")):
        a = vtkDoubleArray()
        a.SetName(name)
        a.InsertNextValue(float(fallback.get(key, 0)))
        field_data.AddArray(a)
