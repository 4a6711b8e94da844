"""HighOrderHexMesher: skeleton polydata -> graded conforming Lagrange hex mesh + boundary.

Pipeline (core in :mod:`tubemesh.pipeline` / :mod:`tubemesh.mesher`): convolution surface of the
skeleton (iso value IsoValue) -> block structure (tubemesh.blocks) -> mesh_blocks.

Input (port 0): skeleton vtkPolyData (polylines or 2-point lines) with a radius point array
(``Radius``, ``radius``, ``radii``, ``MaximumInscribedSphereRadius`` or ``RadiusArrayName``).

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
    f.SetOrder(3); f.SetElementsPerBlock(2); f.SetGrading(0.5); f.Update()
    mesh, boundary = f.GetOutputDataObject(0), f.GetOutputDataObject(1)
"""
from __future__ import annotations

import time

from vtkmodules.util.vtkAlgorithm import VTKPythonAlgorithmBase
from vtkmodules.vtkCommonCore import vtkDoubleArray
from vtkmodules.vtkCommonDataModel import vtkDataObject, vtkPolyData, vtkUnstructuredGrid

from ..frame import WorldSurface
from ..mesher.core import WALL_NODES
from ..mesher.grading import KINDS as GRADING_KINDS
from ..vtkio.hexmesh import boundary_to_vtk, hexmesh_to_vtk
from ..vtkio.skeleton_io import polydata_to_skeleton
from ._errors import fails_cleanly


class HighOrderHexMesher(VTKPythonAlgorithmBase):
    """Skeleton polydata -> (Lagrange hex mesh, boundary quads).

    Properties:
      Order (int, default 2, 1..10): element order p (Gmsh export supports 1..9).
      ElementsPerBlock (int or 3 ints (radial, circumferential, axial), default 1, >= 1).
      Grading (float, default 0, in (-1, 1)): grading m on block edges running to the wall;
        positive m gives thinner layers at the wall (see tubemesh.mesher.grading).
      GradingKind (str, default "quadratic"): "quadratic" (eq. 10) or "cubic" (eq. 11).
      GeometryOrder (int, default 0 = max(Order, 4)): order of the surface representation.
      WallNodes (str, default "gauss-lobatto"): each element's wall interpolates the surface at
        its Gauss-Lobatto points (volume error h^(2p)); "equispaced": the nodes are on it.
      IsoValue (float, default 0.1, in (0, 2)): iso value of the convolution surface.
      RadiusArrayName (str, default ""): radius point array; "" tries the usual names.
      CoreRatio (0.55), MinSpacing (0.5), MinAngle (60), Inlet (-1): block-structure options, as
        on the BlockStructure filter, so that both filters build the same blocks.
    After Update(), ``mesh`` (HexMesh), ``blocks`` (BlockStructure), ``surface`` and
    ``seconds`` (dict) hold the last result.
    """

    def __init__(self):
        VTKPythonAlgorithmBase.__init__(self, nInputPorts=1, inputType="vtkPolyData", nOutputPorts=2,
                                        outputType="vtkUnstructuredGrid")
        self._order, self._elements, self._grading, self._kind = 2, 1, 0.0, "quadratic"
        self._geometry_order, self._iso, self._radius_name = 0, 0.1, ""
        self._wall_nodes = "gauss-lobatto"
        self._core, self._spacing, self._angle, self._inlet = 0.55, 0.5, 60.0, -1
        self.mesh = self.blocks = self.surface = None
        self.seconds = {}

    def SetInputData(self, data):
        """Convenience for plain VTK: same as SetInputDataObject(0, data)."""
        self.SetInputDataObject(0, data)

    # ------------------------------------------------------------ properties
    def _set(self, attr, value):
        if getattr(self, attr) != value:
            setattr(self, attr, value)
            self.Modified()

    def SetOrder(self, p):
        p = int(p)
        if not 1 <= p <= 10:
            raise ValueError(f"Order must be in 1..10, got {p}")
        self._set("_order", p)

    def GetOrder(self):
        return self._order

    def SetElementsPerBlock(self, *n):
        n = n[0] if len(n) == 1 else tuple(n)
        if isinstance(n, (tuple, list)):
            n = tuple(int(x) for x in n)
            if len(n) != 3 or min(n) < 1:
                raise ValueError(f"ElementsPerBlock must be >= 1 or 3 values >= 1, got {n}")
            if len(set(n)) == 1:
                n = n[0]
        else:
            n = int(n)
            if n < 1:
                raise ValueError(f"ElementsPerBlock must be >= 1, got {n}")
        self._set("_elements", n)

    def GetElementsPerBlock(self):
        return self._elements

    def SetGrading(self, m):
        m = float(m)
        if not -1.0 < m < 1.0:
            raise ValueError(f"Grading must be in (-1, 1), got {m}")
        self._set("_grading", m)

    def GetGrading(self):
        return self._grading

    def SetGradingKind(self, kind):
        if isinstance(kind, int):
            kind = GRADING_KINDS[kind]
        kind = str(kind).lower()
        if kind not in GRADING_KINDS:
            raise ValueError(f"GradingKind must be one of {GRADING_KINDS}, got {kind!r}")
        self._set("_kind", kind)

    def GetGradingKind(self):
        return self._kind

    def SetGeometryOrder(self, g):
        g = int(g)
        if g < 0:
            raise ValueError(f"GeometryOrder must be >= 0 (0 = automatic), got {g}")
        self._set("_geometry_order", g)

    def GetGeometryOrder(self):
        return self._geometry_order

    def SetWallNodes(self, kind):
        if isinstance(kind, int):
            kind = WALL_NODES[kind]
        kind = str(kind).lower()
        if kind not in WALL_NODES:
            raise ValueError(f"WallNodes must be one of {WALL_NODES}, got {kind!r}")
        self._set("_wall_nodes", kind)

    def GetWallNodes(self):
        return self._wall_nodes

    def SetIsoValue(self, c):
        c = float(c)
        if not 0.0 < c < 2.0:
            raise ValueError(f"IsoValue must be in (0, 2), got {c}")
        self._set("_iso", c)

    def GetIsoValue(self):
        return self._iso

    def SetRadiusArrayName(self, name):
        self._set("_radius_name", str(name or ""))

    def GetRadiusArrayName(self):
        return self._radius_name

    def SetCoreRatio(self, v):
        if not 0.1 <= float(v) <= 0.9:
            raise ValueError(f"CoreRatio must be in [0.1, 0.9], got {v}")
        self._set("_core", float(v))

    def GetCoreRatio(self):
        return self._core

    def SetMinSpacing(self, v):
        if float(v) < 0:
            raise ValueError(f"MinSpacing must be >= 0, got {v}")
        self._set("_spacing", float(v))

    def GetMinSpacing(self):
        return self._spacing

    def SetMinAngle(self, v):
        if not 0 <= float(v) < 180:
            raise ValueError(f"MinAngle must be in [0, 180), got {v}")
        self._set("_angle", float(v))

    def GetMinAngle(self):
        return self._angle

    def SetInlet(self, v):
        if int(v) < -1:
            raise ValueError(f"Inlet must be -1 (automatic) or a skeleton endpoint id, got {v}")
        self._set("_inlet", int(v))

    def GetInlet(self):
        return self._inlet

    # ------------------------------------------------------------ pipeline
    def FillOutputPortInformation(self, port, info):
        info.Set(vtkDataObject.DATA_TYPE_NAME(), "vtkUnstructuredGrid")
        return 1

    @fails_cleanly
    def RequestData(self, request, inInfo, outInfo):
        from .. import pipeline
        from ..mesher import mesh_blocks
        poly = vtkPolyData.GetData(inInfo[0], 0)
        skeleton = polydata_to_skeleton(poly, self._radius_name or None).validate()
        seconds = {}
        frame, surface, blocks = pipeline.local_surface_and_blocks(     # local frame: see tubemesh.frame
            skeleton, self._iso, seconds, core_ratio=self._core, min_spacing=self._spacing,
            min_angle=self._angle, inlet=None if self._inlet < 0 else self._inlet)
        self.UpdateProgress(0.15)
        stages, fallback = {}, {}
        mesh = mesh_blocks(blocks, surface, order=self._order, elements=self._elements,
                           grading=self._grading, grading_kind=self._kind,
                           geometry_order=self._geometry_order or None, timings=stages, report=fallback,
                           wall_nodes=self._wall_nodes,
                           progress=lambda stage, f: self.UpdateProgress(0.15 + 0.75 * min(f, 1.0)))
        if mesh.n_cells == 0:
            raise ValueError(f"{skeleton.name}: the mesh has no elements")
        mesh, blocks, surface = frame.mesh_to_world(mesh), frame.mesh_to_world(blocks), WorldSurface(surface, frame)
        frame.report_to_world(fallback)
        self.fallback = fallback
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
            # the node optimisation (elements in its patches, rounds, nodes moved) and the validity
            # fallback (only if asked for: blocks that lost part of their wall curvature, how far)
            for name, key in (("OptimisedElements", "optimised_elements"), ("OptimiseRounds", "optimise_rounds"),
                              ("OptimiseMovedNodes", "optimise_moved_nodes"),
                              ("FallbackBlocks", "fallback_blocks"), ("MovedWallNodes", "moved_wall_nodes"),
                              ("MaxWallOffset", "max_wall_offset")):
                a = vtkDoubleArray()
                a.SetName(name)
                a.InsertNextValue(float(fallback.get(key, 0)))
                out.GetFieldData().AddArray(a)
        return 1
