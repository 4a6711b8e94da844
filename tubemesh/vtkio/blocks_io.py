"""BlockStructure -> VTK: linear hexahedra with block arrays, and the tagged boundary quads."""
from __future__ import annotations

import numpy as np
from vtkmodules.vtkCommonCore import vtkStringArray
from vtkmodules.vtkCommonDataModel import VTK_HEXAHEDRON, VTK_QUAD, vtkUnstructuredGrid

from ..blocks.structure import BlockStructure
from .arrays import set_cells, to_vtk_array, to_vtk_points


def _names_array(names) -> vtkStringArray:
    arr = vtkStringArray()
    arr.SetName("BoundaryNames")
    for n in names:
        arr.InsertNextValue(str(n))
    return arr


def blocks_to_vtk(bs: BlockStructure) -> vtkUnstructuredGrid:
    """VTK_HEXAHEDRON per block; cell data BlockId, SkeletonPointId, SegmentId, BranchId,
    ScaledJacobian (corner-based, as vtkMeshQuality); point data Wall (1 on the surface)."""
    g = vtkUnstructuredGrid()
    g.SetPoints(to_vtk_points(bs.vertices))
    nb = bs.n_blocks
    set_cells(g, VTK_HEXAHEDRON, bs.blocks.ravel(), np.arange(0, 8 * nb + 1, 8))
    cd = g.GetCellData()
    cd.AddArray(to_vtk_array(np.arange(nb, dtype=np.int32), "BlockId"))
    cd.AddArray(to_vtk_array(bs.block_point.astype(np.int32), "SkeletonPointId"))
    cd.AddArray(to_vtk_array(bs.block_segment.astype(np.int32), "SegmentId"))
    cd.AddArray(to_vtk_array(bs.block_branch.astype(np.int32), "BranchId"))
    cd.AddArray(to_vtk_array(bs.corner_scaled_jacobian(), "ScaledJacobian"))
    g.GetPointData().AddArray(to_vtk_array(bs.wall_vertex.astype(np.uint8), "Wall"))
    g.GetFieldData().AddArray(_names_array(bs.boundary_names))
    return g


def block_boundary_to_vtk(bs: BlockStructure) -> vtkUnstructuredGrid:
    """VTK_QUAD per boundary face (outward), cell data BoundaryId, field data BoundaryNames."""
    g = vtkUnstructuredGrid()
    g.SetPoints(to_vtk_points(bs.vertices))
    nf = len(bs.boundary_faces)
    set_cells(g, VTK_QUAD, bs.boundary_faces.ravel(), np.arange(0, 4 * nf + 1, 4))
    g.GetCellData().AddArray(to_vtk_array(bs.boundary_ids.astype(np.int32), "BoundaryId"))
    g.GetCellData().SetActiveScalars("BoundaryId")
    g.GetFieldData().AddArray(_names_array(bs.boundary_names))
    return g
