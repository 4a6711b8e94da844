"""File formats by suffix, from one registry (meshio's ``register_format`` pattern).

``FORMATS[kind][suffix]`` is the Format that reads and/or writes that kind of data in files
ending in suffix; kinds are what a file holds:

- ``skeleton``: a tubemesh Skeleton (points, radii, edges);
- ``polydata``: vtkPolyData (surfaces, polylines);
- ``surface``: a vessel surface read as triangles (vtkPolyData; a .vtu gives its boundary);
- ``image``: vtkImageData (segmentations, sampled fields);
- ``grid``: vtkUnstructuredGrid (block structures, boundary grids, meshes written by VTK);
- ``mesh``: a HexMesh, written with its boundary (.vtu, .vtk) or as Gmsh MSH 4.1 (.msh).

Readers and writers are named "module:function" and imported on first use, so this module (and
the CLI's extension checks that read it, tubemesh.safety.check_output_path) imports no VTK.
A reader is ``read(path, **options) -> data`` and a writer ``write(data, path)``; the vtkio
functions (read_polydata, read_image, read_vtu, write_skeleton, ...) dispatch through here.
"""
from __future__ import annotations

import importlib
from dataclasses import dataclass
from pathlib import Path


@dataclass(frozen=True)
class Format:
    """One suffix of one kind. reader / writer: "module:function" or None (not readable /
    writable); options: the keyword options the reader takes (others are not passed)."""

    kind: str
    suffix: str
    holds: str
    reader: str | None = None
    writer: str | None = None
    options: tuple = ()

    def read(self, path, **options):
        return _load(self.reader)(path, **{k: v for k, v in options.items() if k in self.options})

    def write(self, data, path):
        return _load(self.writer)(data, path)


#: kind -> {suffix (lower case, with the dot) -> Format}, in registration order
FORMATS: dict = {}


def register_format(kind: str, suffixes, holds: str, reader: str | None = None, writer: str | None = None,
                    options: tuple = ()):
    """Register reader and/or writer of `kind` data for each suffix (a str or a tuple of them)."""
    for suffix in (suffixes,) if isinstance(suffixes, str) else suffixes:
        FORMATS.setdefault(kind, {})[suffix] = Format(kind, suffix, holds, reader, writer, tuple(options))


def suffix_of(path) -> str:
    """The lower-case suffix of path that the registry knows it by (``.nii.gz`` is one)."""
    name = Path(path).name.lower()
    return ".nii.gz" if name.endswith(".nii.gz") else Path(name).suffix


def suffixes(kind: str, mode: str | None = None) -> tuple:
    """The suffixes of `kind`: all, or those with a reader (mode "read") / writer ("write")."""
    return tuple(s for s, f in FORMATS[kind].items() if mode is None or _handler(f, mode) is not None)


def _handler(f: Format, mode: str):
    if mode not in ("read", "write"):
        raise ValueError(f"mode must be 'read' or 'write', got {mode!r}")
    return f.reader if mode == "read" else f.writer


def find(path, kind: str, mode: str) -> Format:
    """The Format that reads (mode "read") or writes ("write") `kind` data at path; ValueError
    "{path}: unknown {kind} format '{suffix}' (use ...)" otherwise."""
    s = suffix_of(path)
    f = FORMATS[kind].get(s)
    if f is None or _handler(f, mode) is None:
        raise ValueError(f"{path}: unknown {kind} format '{s}' (use {', '.join(suffixes(kind, mode))})")
    return f


def _load(ref: str):
    module, _, name = ref.partition(":")
    return getattr(importlib.import_module(module), name)


_SK = "tubemesh.skeleton"
_SKIO = "tubemesh.vtkio.skeleton_io"
_SURF = "tubemesh.vtkio.surface_io"
_HEX = "tubemesh.vtkio.hexmesh"

register_format("skeleton", (".vtp", ".vtk"), "polylines with a radius point array",
                f"{_SKIO}:read_vtk_skeleton", f"{_SKIO}:write_vtk_skeleton", options=("radius_array", "merge_tol"))
register_format("skeleton", ".swc", "SWC rows (id type x y z radius parent)", f"{_SK}:read_swc", f"{_SK}:write_swc")
register_format("skeleton", ".csv", "x,y,z,radius rows, then edges", f"{_SK}:read_csv", f"{_SK}:write_csv")
register_format("skeleton", ".json", "points, radii, edges", f"{_SK}:read_json", f"{_SK}:write_json")
register_format("skeleton", ".txt", "as .csv (read only)", f"{_SK}:read_csv")

register_format("polydata", ".vtp", "VTK XML polydata", f"{_SKIO}:read_vtp", f"{_SKIO}:write_vtp")
register_format("polydata", ".stl", "STL triangles", f"{_SKIO}:read_stl", f"{_SKIO}:write_stl")
register_format("polydata", ".vtk", "legacy VTK polydata", f"{_SKIO}:read_legacy_polydata",
                f"{_SKIO}:write_legacy_polydata")
register_format("polydata", ".obj", "Wavefront OBJ", f"{_SKIO}:read_obj")
register_format("polydata", ".ply", "Stanford PLY", f"{_SKIO}:read_ply")

register_format("surface", suffixes("polydata", "read"), "a surface file, triangulated", f"{_SURF}:read_polydata_surface")
register_format("surface", ".vtu", "the boundary surface of an unstructured grid", f"{_SURF}:read_grid_boundary")

register_format("image", (".mha", ".mhd"), "MetaImage (TransformMatrix applied)", f"{_SURF}:read_metaimage")
register_format("image", (".nii", ".nii.gz"), "NIfTI (sform / qform applied)", f"{_SURF}:read_nifti")
register_format("image", (".nrrd", ".nhdr"), "NRRD (space origin and directions)", f"{_SURF}:read_nrrd")
register_format("image", ".vti", "VTK XML image data", f"{_SURF}:read_vti", "tubemesh.vtkio.image:write_image")
register_format("image", ".vtk", "legacy VTK structured points", f"{_SURF}:read_structured_points")

register_format("grid", ".vtu", "VTK XML unstructured grid", f"{_HEX}:read_xml_grid", f"{_HEX}:write_vtu")
register_format("grid", ".vtk", "legacy VTK 5.1 unstructured grid", f"{_HEX}:read_legacy_grid", f"{_HEX}:write_vtu")

register_format("mesh", (".vtu", ".vtk"), "Lagrange hexahedra and <stem>_boundary.vtu", writer=f"{_HEX}:write_vtu")
register_format("mesh", ".msh", "Gmsh MSH 4.1 with physical groups (orders 1..9)", writer="tubemesh.gmsh_io:write_msh")
