"""numpy <-> VTK basics shared by all adapters."""
from __future__ import annotations

import numpy as np
from vtkmodules.util import numpy_support
from vtkmodules.vtkCommonCore import vtkPoints
from vtkmodules.vtkCommonDataModel import vtkCellArray


def to_vtk_array(a, name=None, deep=True):
    """numpy (n,) or (n, k) -> vtkDataArray (copy by default, so the numpy array may die)."""
    a = np.ascontiguousarray(a)
    if a.dtype == bool:
        a = a.astype(np.uint8)
    arr = numpy_support.numpy_to_vtk(a, deep=deep)
    if name:
        arr.SetName(name)
    return arr


def from_vtk_array(arr) -> np.ndarray:
    return None if arr is None else numpy_support.vtk_to_numpy(arr).copy()


def to_vtk_points(points) -> vtkPoints:
    pts = vtkPoints()
    pts.SetDataTypeToDouble()
    pts.SetData(to_vtk_array(np.asarray(points, dtype=float).reshape(-1, 3)))
    return pts


def points_of(dataset) -> np.ndarray:
    """(n, 3) float coordinates of any vtkPointSet."""
    if dataset.GetPoints() is None:
        return np.zeros((0, 3))
    return from_vtk_array(dataset.GetPoints().GetData()).astype(float).reshape(-1, 3)


def to_cell_array(connectivity, offsets) -> vtkCellArray:
    """Flat connectivity (int) and offsets (ncells + 1,) -> vtkCellArray (no Python loop)."""
    ca = vtkCellArray()
    off = numpy_support.numpy_to_vtk(np.asarray(offsets, dtype=np.int64), deep=True, array_type=numpy_support.get_vtk_array_type(np.int64))
    con = numpy_support.numpy_to_vtk(np.asarray(connectivity, dtype=np.int64), deep=True, array_type=numpy_support.get_vtk_array_type(np.int64))
    ca.SetData(off, con)
    return ca


def set_cells(grid, cell_type: int, connectivity, offsets):
    """grid.SetCells with one VTK cell type for all cells, as an explicit uint8 types array.

    VTK 9.7's SetCells(type, cells) keeps the types implicit (one value for every cell), and its
    XML writer then asks for each cell's type one call at a time (~5x slower writes, the same
    bytes; benchmarks/README.md)."""
    cells = to_cell_array(connectivity, offsets)
    types = numpy_support.numpy_to_vtk(np.full(cells.GetNumberOfCells(), cell_type, np.uint8), deep=True,
                                       array_type=numpy_support.get_vtk_array_type(np.uint8))
    grid.SetCells(types, cells)
    return grid


def cells_of(cell_array) -> tuple:
    """vtkCellArray -> (offsets (n+1,) int, connectivity (k,) int)."""
    return (from_vtk_array(cell_array.GetOffsetsArray()).astype(np.int64),
            from_vtk_array(cell_array.GetConnectivityArray()).astype(np.int64))
