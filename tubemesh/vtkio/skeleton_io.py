"""Skeleton <-> vtkPolyData (polylines with a radius point array), and skeleton files."""
from __future__ import annotations

from pathlib import Path

import numpy as np
from vtkmodules.vtkCommonDataModel import vtkPolyData

from ..skeleton import RADIUS_ARRAY_NAMES, Skeleton, SkeletonError, read_plain, write_csv, write_json, write_swc
from .arrays import cells_of, from_vtk_array, points_of, to_cell_array, to_vtk_array, to_vtk_points
from .errors import run_vtk


def polydata_to_skeleton(poly, radius_array: str | None = None, merge_tol: float = 1e-2, name="skeleton") -> Skeleton:
    """Polylines (lines or line strips) + radius point array -> Skeleton.

    Coincident points (VMTK centerlines repeat the shared trunk) are merged within merge_tol
    times the smallest radius.
    """
    pd = poly.GetPointData()
    names = [radius_array] if radius_array else list(RADIUS_ARRAY_NAMES)
    arr = next((pd.GetArray(n) for n in names if n and pd.GetArray(n) is not None), None)
    if arr is None:
        have = [pd.GetArrayName(i) for i in range(pd.GetNumberOfArrays())]
        raise SkeletonError(
            f"no radius point array (looked for {', '.join(n for n in names if n)}; "
            f"the data has {have or 'no point arrays'}); name yours with radius_array=/--radius-array")
    radii = from_vtk_array(arr).astype(float).reshape(len(points_of(poly)), -1)[:, 0]
    offsets, conn = cells_of(poly.GetLines())
    lines = np.split(conn, offsets[1:-1]) if len(offsets) > 1 else []
    if not lines:
        raise SkeletonError("the polydata has no lines; a skeleton needs polylines")
    return Skeleton.from_polylines(points_of(poly), radii, lines, merge_tol=merge_tol, name=name)


def skeleton_to_polydata(skeleton: Skeleton, radius_name: str = "Radius") -> vtkPolyData:
    """One 2-point line cell per skeleton edge; point arrays Radius and Degree."""
    poly = vtkPolyData()
    poly.SetPoints(to_vtk_points(skeleton.points))
    e = skeleton.edges
    poly.SetLines(to_cell_array(e.ravel(), np.arange(0, 2 * len(e) + 1, 2)))
    poly.GetPointData().AddArray(to_vtk_array(skeleton.radii, radius_name))
    poly.GetPointData().AddArray(to_vtk_array(skeleton.degree.astype(np.int32), "Degree"))
    poly.GetPointData().SetActiveScalars(radius_name)
    return poly


def read_polydata(path) -> vtkPolyData:
    """Read .vtp, legacy .vtk, .stl, .obj or .ply into vtkPolyData."""
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"{path}: no such file")
    suffix = path.suffix.lower()
    if suffix == ".vtp":
        from vtkmodules.vtkIOXML import vtkXMLPolyDataReader as R
    elif suffix == ".vtk":
        from vtkmodules.vtkIOLegacy import vtkPolyDataReader as R
    elif suffix == ".stl":
        from vtkmodules.vtkIOGeometry import vtkSTLReader as R
    elif suffix == ".obj":
        from vtkmodules.vtkIOGeometry import vtkOBJReader as R
    elif suffix == ".ply":
        from vtkmodules.vtkIOPLY import vtkPLYReader as R
    else:
        raise ValueError(f"{path}: unknown polydata format '{suffix}'")
    r = R()
    r.SetFileName(str(path))
    run_vtk(r, str(path))                 # the parse error, not VTK's log, names the cause
    out = r.GetOutput()
    if out is None or out.GetNumberOfPoints() == 0:
        raise ValueError(f"{path}: no points could be read")
    return out


def write_polydata(poly, path) -> None:
    path = Path(path)
    if path.suffix.lower() == ".vtk":
        from vtkmodules.vtkIOLegacy import vtkPolyDataWriter
        w = vtkPolyDataWriter()
    elif path.suffix.lower() == ".stl":
        from vtkmodules.vtkIOGeometry import vtkSTLWriter
        w = vtkSTLWriter()
    else:
        from vtkmodules.vtkIOXML import vtkXMLPolyDataWriter
        w = vtkXMLPolyDataWriter()
        w.SetDataModeToBinary()
    w.SetFileName(str(path))
    w.SetInputData(poly)
    run_vtk(w, f"{path}: could not be written", "Write")


def read_skeleton(path, radius_array: str | None = None, merge_tol: float = 1e-2) -> Skeleton:
    """Read a skeleton from .vtp/.vtk polylines (with a radius array), .swc, .csv or .json."""
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"{path}: no such file")
    if path.suffix.lower() in (".vtp", ".vtk"):
        return polydata_to_skeleton(read_polydata(path), radius_array, merge_tol, name=path.stem)
    return read_plain(path)


def write_skeleton(skeleton: Skeleton, path) -> None:
    """Write .vtp/.vtk (polylines + Radius), .swc, .csv or .json by extension."""
    suffix = Path(path).suffix.lower()
    if suffix in (".vtp", ".vtk"):
        write_polydata(skeleton_to_polydata(skeleton), path)
    elif suffix == ".swc":
        write_swc(skeleton, path)
    elif suffix == ".csv":
        write_csv(skeleton, path)
    elif suffix == ".json":
        write_json(skeleton, path)
    else:
        raise ValueError(f"{path}: unknown skeleton format '{suffix}'")
