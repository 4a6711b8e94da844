"""HexMesh <-> vtkUnstructuredGrid, and VTU / legacy .vtk files.

This module is the ONE place where VTK's node order of Lagrange cells is applied.

Permutation convention (used by every function here)::

    perm = vtk_lagrange_hex_permutation(p)          # (n,) int, n = (p+1)^3
    vtk_cell[:, a]  = tubemesh_cell[:, perm[a]]     # tubemesh -> VTK: tubemesh_cell[:, perm]
    tubemesh_cell[:, perm] = vtk_cell               # VTK -> tubemesh (inverse: argsort(perm))

i.e. ``perm[a]`` is the tubemesh index (i + (p+1)*(j + (p+1)*k)) of the node that VTK stores
at position ``a``. The table is built from VTK itself
(``vtkLagrangeHexahedron.PointIndexFromIJK``) once per order and cached. Quadrilaterals are
the same with ``vtkLagrangeQuadrilateral`` and tubemesh index i + (p+1)*j.

Cell types read and written: VTK_HEXAHEDRON (12, p = 1), VTK_TRIQUADRATIC_HEXAHEDRON
(29, read only, same node order as a p = 2 Lagrange hex), VTK_LAGRANGE_HEXAHEDRON (72);
boundary quads VTK_QUAD (9, p = 1) and VTK_LAGRANGE_QUADRILATERAL (70).
"""
from __future__ import annotations

from functools import lru_cache
from pathlib import Path

import numpy as np
from vtkmodules.vtkCommonCore import vtkStringArray
from vtkmodules.vtkCommonDataModel import (
    VTK_HEXAHEDRON,
    VTK_LAGRANGE_HEXAHEDRON,
    VTK_LAGRANGE_QUADRILATERAL,
    VTK_QUAD,
    VTK_TRIQUADRATIC_HEXAHEDRON,
    vtkLagrangeHexahedron,
    vtkLagrangeQuadrilateral,
    vtkUnstructuredGrid,
)
from vtkmodules.vtkIOCore import vtkZLibDataCompressor
from vtkmodules.vtkIOLegacy import vtkUnstructuredGridReader, vtkUnstructuredGridWriter
from vtkmodules.vtkIOXML import vtkXMLUnstructuredGridReader, vtkXMLUnstructuredGridWriter

from .. import formats
from ..hexmesh import HexMesh, MeshError
from ..lagrange import hex_ijk, quad_ij
from .arrays import from_vtk_array, points_of, set_cells, to_vtk_array, to_vtk_points
from .errors import run_vtk

HIGHER_ORDER_DEGREES = "HigherOrderDegrees"
BOUNDARY_ID = "BoundaryId"
BOUNDARY_NAMES = "BoundaryNames"
MESH_NODE_ID = "MeshNodeId"   # boundary grid point array: node id in the volume mesh

HEX_TYPES = {VTK_HEXAHEDRON: "VTK_HEXAHEDRON", VTK_TRIQUADRATIC_HEXAHEDRON: "VTK_TRIQUADRATIC_HEXAHEDRON",
             VTK_LAGRANGE_HEXAHEDRON: "VTK_LAGRANGE_HEXAHEDRON"}


@lru_cache(maxsize=32)
def _hex_perm(p: int) -> np.ndarray:
    ijk = hex_ijk(p)
    vtk_index = np.array([vtkLagrangeHexahedron.PointIndexFromIJK(int(i), int(j), int(k), (p, p, p))
                          for i, j, k in ijk], dtype=np.int64)  # once per order, (p+1)^3 calls
    perm = np.empty_like(vtk_index)
    perm[vtk_index] = np.arange(len(ijk))
    perm.setflags(write=False)
    return perm


@lru_cache(maxsize=32)
def _quad_perm(p: int) -> np.ndarray:
    ij = quad_ij(p)
    vtk_index = np.array([vtkLagrangeQuadrilateral.PointIndexFromIJK(int(i), int(j), (p, p)) for i, j in ij],
                         dtype=np.int64)
    perm = np.empty_like(vtk_index)
    perm[vtk_index] = np.arange(len(ij))
    perm.setflags(write=False)
    return perm


def vtk_lagrange_hex_permutation(p: int) -> np.ndarray:
    """((p+1)^3,) int perm with ``vtk_cell[:, a] = tubemesh_cell[:, perm[a]]``.

    perm[a] is the tubemesh index of the node at VTK position a. Read-only, cached per p.
    At p = 1 it is the VTK_HEXAHEDRON corner order, at p = 2 the VTK_TRIQUADRATIC_HEXAHEDRON order.
    """
    if int(p) < 1:
        raise ValueError(f"order must be >= 1, got {p}")
    return _hex_perm(int(p))


def vtk_lagrange_quad_permutation(p: int) -> np.ndarray:
    """((p+1)^2,) int perm with ``vtk_quad[:, a] = tubemesh_quad[:, perm[a]]`` (VTK_LAGRANGE_QUADRILATERAL)."""
    if int(p) < 1:
        raise ValueError(f"order must be >= 1, got {p}")
    return _quad_perm(int(p))


def _offsets(nc: int, npc: int) -> np.ndarray:
    return np.arange(nc + 1, dtype=np.int64) * npc


def _add_cell_arrays(grid, cell_data: dict):
    """Numeric cell arrays; integers that fit are stored as Int32 (ParaView- and meshio-friendly)."""
    cd = grid.GetCellData()
    for name, arr in cell_data.items():
        arr = np.asarray(arr)
        if arr.dtype == object:
            continue
        if arr.dtype.kind in "iu" and arr.dtype.itemsize > 4 and (
                arr.size == 0 or (arr.min() >= np.iinfo(np.int32).min and arr.max() <= np.iinfo(np.int32).max)):
            arr = arr.astype(np.int32)
        cd.AddArray(to_vtk_array(arr, name))


def hexmesh_to_vtk(mesh: HexMesh, linear_as_hexahedron: bool = True) -> vtkUnstructuredGrid:
    """HexMesh -> vtkUnstructuredGrid of VTK_LAGRANGE_HEXAHEDRON (72) cells in VTK node order.

    At p = 1 with ``linear_as_hexahedron`` the cells are VTK_HEXAHEDRON (12).
    Points are shared as they are (N, 3). Cell data: every array of mesh.cell_data (integer
    arrays as Int32 when they fit) plus, for
    Lagrange cells, HigherOrderDegrees (nc, 3) Int32 registered with SetHigherOrderDegrees.
    """
    p = int(mesh.order)
    cells = np.asarray(mesh.cells, dtype=np.int64)
    nc, npc = cells.shape
    if npc != (p + 1) ** 3:
        raise MeshError(f"cells have {npc} nodes, expected {(p + 1) ** 3} for order {p}")
    vtk_cells = cells[:, vtk_lagrange_hex_permutation(p)]
    grid = vtkUnstructuredGrid()
    grid.SetPoints(to_vtk_points(mesh.points))
    ctype = VTK_HEXAHEDRON if (p == 1 and linear_as_hexahedron) else VTK_LAGRANGE_HEXAHEDRON
    set_cells(grid, ctype, vtk_cells.ravel(), _offsets(nc, npc))
    _add_cell_arrays(grid, {k: v for k, v in mesh.cell_data.items() if k != HIGHER_ORDER_DEGREES})
    if ctype == VTK_LAGRANGE_HEXAHEDRON:
        deg = to_vtk_array(np.full((nc, 3), p, dtype=np.int32), HIGHER_ORDER_DEGREES)
        grid.GetCellData().SetHigherOrderDegrees(deg)
    return grid


def boundary_to_vtk(mesh: HexMesh, linear_as_quad: bool = True) -> vtkUnstructuredGrid:
    """Boundary faces of a HexMesh -> vtkUnstructuredGrid of VTK_LAGRANGE_QUADRILATERAL (70).

    At p = 1 with ``linear_as_quad`` the cells are VTK_QUAD (9). Only the nodes used by the
    boundary are kept; point array MeshNodeId (N_b,) int64 gives each one's volume-mesh node id.
    Cell array BoundaryId (nf,) int32; field data BoundaryNames (string array, index = id).
    """
    if mesh.boundary_faces is None:
        raise MeshError("the mesh has no boundary faces")
    p = int(mesh.order)
    faces = np.asarray(mesh.boundary_faces, dtype=np.int64)
    nf, npf = faces.shape
    if npf != (p + 1) ** 2:
        raise MeshError(f"boundary faces have {npf} nodes, expected {(p + 1) ** 2} for order {p}")
    used, local = np.unique(faces, return_inverse=True)
    local = local.reshape(faces.shape)[:, vtk_lagrange_quad_permutation(p)]
    grid = vtkUnstructuredGrid()
    grid.SetPoints(to_vtk_points(np.asarray(mesh.points)[used]))
    grid.GetPointData().AddArray(to_vtk_array(used.astype(np.int64), MESH_NODE_ID))  # int64: ids may be large
    ctype = VTK_QUAD if (p == 1 and linear_as_quad) else VTK_LAGRANGE_QUADRILATERAL
    set_cells(grid, ctype, local.ravel(), _offsets(nf, npf))
    ids = np.zeros(nf, np.int32) if mesh.boundary_ids is None else np.asarray(mesh.boundary_ids, np.int32)
    grid.GetCellData().AddArray(to_vtk_array(ids, BOUNDARY_ID))
    names = vtkStringArray()
    names.SetName(BOUNDARY_NAMES)
    for n in mesh.boundary_names:  # a handful of names
        names.InsertNextValue(str(n))
    grid.GetFieldData().AddArray(names)
    return grid


def cell_types_of(grid) -> np.ndarray:
    """(nc,) int64 VTK cell type of every cell of a vtkUnstructuredGrid (VTK 9.2 ... 9.7)."""
    try:
        arr = grid.GetCellTypes()          # VTK >= 9.6: a (possibly implicit) vtkDataArray
    except TypeError:
        arr = grid.GetCellTypesArray()     # older VTK
    if arr is None:
        return np.zeros(0, np.int64)
    try:
        return from_vtk_array(arr).astype(np.int64).reshape(-1)
    except Exception:  # an implicit array numpy_support cannot wrap
        return np.array([arr.GetTuple1(i) for i in range(arr.GetNumberOfTuples())], np.int64)


def _cell_name(t: int) -> str:
    if t in HEX_TYPES:
        return HEX_TYPES[t]
    try:  # VTK >= 9.6
        from vtkmodules.vtkCommonDataModel import vtkCellTypeUtilities as _ctu
    except ImportError:  # older VTK (e.g. ParaView 5.11's 9.2)
        from vtkmodules.vtkCommonDataModel import vtkCellTypes as _ctu
    return _ctu.GetClassNameFromTypeId(int(t)) or f"type {t}"


def grid_hex_cells(grid) -> tuple:
    """Hex cells of a vtkUnstructuredGrid in tubemesh order: (cells (nc,(p+1)^3) int64, p).

    Accepts VTK_HEXAHEDRON, VTK_TRIQUADRATIC_HEXAHEDRON and VTK_LAGRANGE_HEXAHEDRON of one
    (isotropic) order; raises MeshError naming the first offending cell otherwise.
    """
    nc = grid.GetNumberOfCells()
    if nc == 0:
        raise MeshError("the grid has no cells")
    types = cell_types_of(grid)
    bad = ~np.isin(types, list(HEX_TYPES))
    if bad.any():
        c = int(np.flatnonzero(bad)[0])
        raise MeshError(f"cell {c} is {_cell_name(types[c])} ({types[c]}); only hexahedra "
                        f"(VTK_HEXAHEDRON, VTK_TRIQUADRATIC_HEXAHEDRON, VTK_LAGRANGE_HEXAHEDRON) are supported")
    ca = grid.GetCells()
    offsets = from_vtk_array(ca.GetOffsetsArray()).astype(np.int64)
    conn = from_vtk_array(ca.GetConnectivityArray()).astype(np.int64)
    npts = np.diff(offsets)
    p_all = np.rint(np.cbrt(npts)).astype(np.int64) - 1
    deg = grid.GetCellData().GetHigherOrderDegrees()
    if deg is not None and deg.GetNumberOfComponents() == 3:
        d = from_vtk_array(deg).reshape(-1, 3).astype(np.int64)
        lag = types == VTK_LAGRANGE_HEXAHEDRON
        aniso = lag & ((d[:, 0] != d[:, 1]) | (d[:, 0] != d[:, 2]))
        if aniso.any():
            c = int(np.flatnonzero(aniso)[0])
            raise MeshError(f"cell {c} has orders {tuple(int(v) for v in d[c])} by direction; only equal orders are supported")
        p_all = np.where(lag, d[:, 0], p_all)
    badn = (p_all + 1) ** 3 != npts
    badn |= (types == VTK_HEXAHEDRON) & (npts != 8)
    badn |= (types == VTK_TRIQUADRATIC_HEXAHEDRON) & (npts != 27)
    if badn.any():
        c = int(np.flatnonzero(badn)[0])
        raise MeshError(f"cell {c} ({_cell_name(types[c])}) has {npts[c]} points, not (p+1)^3 for any order p")
    p = int(p_all[0])
    other = p_all != p
    if other.any():
        c = int(np.flatnonzero(other)[0])
        raise MeshError(f"cell {c} has order {p_all[c]} but cell 0 has order {p}; one order per mesh")
    if p < 1:
        raise MeshError(f"cell 0 has order {p}")
    cells = np.empty((nc, (p + 1) ** 3), np.int64)
    cells[:, vtk_lagrange_hex_permutation(p)] = conn.reshape(nc, -1)
    return cells, p


def vtk_to_hexmesh(grid, boundary=None) -> HexMesh:
    """vtkUnstructuredGrid of hex cells of one order -> HexMesh (tubemesh node order).

    Cell arrays (except HigherOrderDegrees) become mesh.cell_data. ``boundary`` (optional) is
    a grid written by :func:`boundary_to_vtk` for the same mesh; its faces, ids and names are
    mapped back through MeshNodeId. The mesh is not validated (call mesh.validate()).
    """
    cells, p = grid_hex_cells(grid)
    cell_data = {}
    cd = grid.GetCellData()
    for a in range(cd.GetNumberOfArrays()):
        arr = cd.GetArray(a)
        if arr is None or not arr.GetName() or arr.GetName() == HIGHER_ORDER_DEGREES:
            continue
        cell_data[arr.GetName()] = from_vtk_array(arr)
    mesh = HexMesh(points=points_of(grid), cells=cells, order=p, cell_data=cell_data)
    if boundary is not None:
        faces, ids, names = _boundary_from_vtk(boundary, p)
        mesh.boundary_faces, mesh.boundary_ids = faces, ids
        if names:
            mesh.boundary_names = names
    return mesh


def _boundary_from_vtk(grid, p):
    nf = grid.GetNumberOfCells()
    types = cell_types_of(grid)
    ok = np.isin(types, [VTK_QUAD, VTK_LAGRANGE_QUADRILATERAL])
    if not ok.all():
        c = int(np.flatnonzero(~ok)[0])
        raise MeshError(f"boundary cell {c} is {_cell_name(types[c])}; expected quadrilaterals")
    ca = grid.GetCells()
    offsets = from_vtk_array(ca.GetOffsetsArray()).astype(np.int64)
    conn = from_vtk_array(ca.GetConnectivityArray()).astype(np.int64)
    if not (np.diff(offsets) == (p + 1) ** 2).all():
        c = int(np.flatnonzero(np.diff(offsets) != (p + 1) ** 2)[0])
        raise MeshError(f"boundary cell {c} has {np.diff(offsets)[c]} points, expected {(p + 1) ** 2} for order {p}")
    faces = np.empty((nf, (p + 1) ** 2), np.int64)
    faces[:, vtk_lagrange_quad_permutation(p)] = conn.reshape(nf, -1)
    node_id = grid.GetPointData().GetArray(MESH_NODE_ID)
    if node_id is None:
        raise MeshError(f"the boundary grid has no {MESH_NODE_ID} point array")
    faces = from_vtk_array(node_id).astype(np.int64)[faces]
    arr = grid.GetCellData().GetArray(BOUNDARY_ID)
    ids = np.zeros(nf, np.int64) if arr is None else from_vtk_array(arr).astype(np.int64)
    sa = grid.GetFieldData().GetAbstractArray(BOUNDARY_NAMES)
    names = tuple(sa.GetValue(i) for i in range(sa.GetNumberOfValues())) if sa is not None else ()
    return faces, ids, names


def write_vtu(grid_or_mesh, path, legacy=None, binary=True):
    """Write a vtkUnstructuredGrid or HexMesh.

    ``.vtu`` (default): vtkXMLUnstructuredGridWriter, raw appended binary, zlib, UInt64 header.
    ``legacy=True`` or a ``.vtk`` suffix: legacy writer, file version 5.1 (binary unless
    ``binary=False``); meshio reads version 5.1 with the right Lagrange node order, but
    meshio 5.3.5 reads cell fields of legacy files only in ASCII (``binary=False``, ~11
    significant digits). The legacy writer does not store HigherOrderDegrees (isotropic
    orders are implied by the point count).
    Returns the path.
    """
    grid = hexmesh_to_vtk(grid_or_mesh) if isinstance(grid_or_mesh, HexMesh) else grid_or_mesh
    path = Path(path)
    if legacy is None:
        legacy = path.suffix.lower() == ".vtk"
    if legacy:
        w = vtkUnstructuredGridWriter()
        w.SetFileVersion(w.VTK_LEGACY_READER_VERSION_5_1)
        w.SetFileTypeToBinary() if binary else w.SetFileTypeToASCII()
    else:
        w = vtkXMLUnstructuredGridWriter()
        # zlib level 1: 2.4x faster than VTK's default level for 3 % more bytes (45k order-2
        # elements: 0.35 s / 10.5 MB vs 0.82 s / 10.1 MB)
        compressor = vtkZLibDataCompressor()
        compressor.SetCompressionLevel(1)
        w.SetCompressor(compressor)
        w.SetHeaderTypeToUInt64()
        # one zlib block per array (up to 256 MiB): MFEM 4.10's VTU reader fails on arrays
        # split into VTK's default 32 KiB blocks ("Error uncompressing")
        w.SetBlockSize(1 << 28)
        if binary:
            w.SetDataModeToAppended()
            w.EncodeAppendedDataOff()
        else:
            w.SetDataModeToAscii()
    w.SetFileName(str(path))
    w.SetInputData(grid)
    run_vtk(w, f"could not write {path}", "Write")
    return path


def read_vtu(path) -> vtkUnstructuredGrid:
    """Read a ``.vtu`` (XML) or ``.vtk`` (legacy) unstructured grid (tubemesh.formats, kind
    "grid"). FileNotFoundError if absent."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no such file: {path}")
    return formats.find(path, "grid", "read").read(path)


def read_legacy_grid(path) -> vtkUnstructuredGrid:
    """A legacy VTK unstructured grid with all its point and cell arrays."""
    r = vtkUnstructuredGridReader()
    r.SetFileName(str(path))
    if not r.IsFileUnstructuredGrid():
        raise ValueError(f"{path} is not a legacy VTK unstructured grid file")
    r.ReadAllScalarsOn()
    r.ReadAllVectorsOn()
    r.ReadAllFieldsOn()
    return _grid_of(r, path)


def read_xml_grid(path) -> vtkUnstructuredGrid:
    """A VTK XML unstructured grid."""
    r = vtkXMLUnstructuredGridReader()
    if not r.CanReadFile(str(path)):
        raise ValueError(f"{path} is not a VTK XML unstructured grid file")
    r.SetFileName(str(path))
    return _grid_of(r, path)


def _grid_of(reader, path) -> vtkUnstructuredGrid:
    run_vtk(reader, str(path))
    grid = vtkUnstructuredGrid()
    grid.ShallowCopy(reader.GetOutput())
    return grid
