"""Skeleton <-> vtkPolyData (polylines with a radius point array), and skeleton files."""
from __future__ import annotations

import importlib
from pathlib import Path

import numpy as np
from vtkmodules.vtkCommonDataModel import vtkPolyData

from .. import formats
from ..skeleton import RADIUS_ARRAY_NAMES, Skeleton, SkeletonError, read_plain
from .arrays import cells_of, from_vtk_array, points_of, to_cell_array, to_vtk_array, to_vtk_points
from .errors import run_vtk


def polydata_to_skeleton(poly, radius_array: str | None = None, merge_tol: float | None = None, name="skeleton") -> Skeleton:
    """Polylines (lines or line strips) + radius point array -> Skeleton.

    Parts that several polylines repeat (VMTK centerlines: one line per inlet -> outlet path)
    are stored once: points closer than merge_tol times the radius to an earlier line's
    centerline are merged into it (None: tubemesh.centerlines.MERGE_TOL; Skeleton.from_polylines).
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
    """Read .vtp, legacy .vtk, .stl, .obj or .ply into vtkPolyData (tubemesh.formats, kind "polydata")."""
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"{path}: no such file")
    return formats.find(path, "polydata", "read").read(path)


def _polydata_reader(module: str, name: str):
    """A reader path -> vtkPolyData driving VTK's vtkmodules.<module>.<name>."""
    def read(path) -> vtkPolyData:
        r = getattr(importlib.import_module(f"vtkmodules.{module}"), name)()
        r.SetFileName(str(path))
        run_vtk(r, str(path))                 # the parse error, not VTK's log, names the cause
        out = r.GetOutput()
        if out is None or out.GetNumberOfPoints() == 0:
            raise ValueError(f"{path}: no points could be read")
        return out
    read.__doc__ = f"Read a polydata file with VTK's {name}."
    return read


read_vtp = _polydata_reader("vtkIOXML", "vtkXMLPolyDataReader")
read_legacy_polydata = _polydata_reader("vtkIOLegacy", "vtkPolyDataReader")
read_stl = _polydata_reader("vtkIOGeometry", "vtkSTLReader")
read_obj = _polydata_reader("vtkIOGeometry", "vtkOBJReader")
read_ply = _polydata_reader("vtkIOPLY", "vtkPLYReader")


def write_polydata(poly, path) -> None:
    """Write vtkPolyData as .vtp (binary XML), legacy .vtk or .stl by extension (tubemesh.formats)."""
    formats.find(path, "polydata", "write").write(poly, path)


def _write_with(w, poly, path) -> None:
    w.SetFileName(str(path))
    w.SetInputData(poly)
    run_vtk(w, f"{path}: could not be written", "Write")


def write_vtp(poly, path) -> None:
    from vtkmodules.vtkIOXML import vtkXMLPolyDataWriter
    w = vtkXMLPolyDataWriter()
    w.SetDataModeToBinary()
    _write_with(w, poly, path)


def write_legacy_polydata(poly, path) -> None:
    from vtkmodules.vtkIOLegacy import vtkPolyDataWriter
    _write_with(vtkPolyDataWriter(), poly, path)


def write_stl(poly, path) -> None:
    from vtkmodules.vtkIOGeometry import vtkSTLWriter
    _write_with(vtkSTLWriter(), poly, path)


def read_skeleton(path, radius_array: str | None = None, merge_tol: float | None = None) -> Skeleton:
    """Read a skeleton from .vtp/.vtk polylines (with a radius array), .swc, .csv or .json
    (tubemesh.formats, kind "skeleton")."""
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"{path}: no such file")
    return read_plain(path, radius_array=radius_array, merge_tol=merge_tol)


def read_vtk_skeleton(path, radius_array: str | None = None, merge_tol: float | None = None) -> Skeleton:
    """A skeleton from .vtp / legacy .vtk polylines with a radius point array."""
    path = Path(path)
    return polydata_to_skeleton(read_polydata(path), radius_array, merge_tol, name=path.stem)


def write_skeleton(skeleton: Skeleton, path) -> None:
    """Write .vtp/.vtk (polylines + Radius), .swc, .csv or .json by extension (tubemesh.formats)."""
    try:
        fmt = formats.find(path, "skeleton", "write")
    except ValueError as exc:
        raise SkeletonError(str(exc)) from None
    fmt.write(skeleton, path)


def write_vtk_skeleton(skeleton: Skeleton, path) -> None:
    """.vtp / legacy .vtk: one 2-point line per edge, point arrays Radius and Degree."""
    write_polydata(skeleton_to_polydata(skeleton), path)
