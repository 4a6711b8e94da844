"""Sample grids <-> vtkImageData, and iso-contouring of sampled fields.

A sample grid is (origin (3,) float, spacing (3,) float, dims (3,) int); its points are in VTK
order (x fastest, then y, then z), so a field sampled at :func:`grid_points` is stored in
vtkImageData without reordering. As a 3-D numpy array the same values are (nz, ny, nx).
"""
from __future__ import annotations

import numpy as np
from vtkmodules.vtkCommonDataModel import vtkImageData, vtkPolyData

from .arrays import from_vtk_array, to_vtk_array

FIELD_NAME = "ConvolutionField"


class GridTooLargeError(ValueError):
    """The requested sample grid has more points than allowed."""


def grid_for_bounds(bounds, spacing: float, pad: float = 0.0, max_points: int = 50_000_000):
    """Grid covering bounds (2, 3) [min corner, max corner] grown by pad on every side.

    spacing: > 0, same in x, y, z. Returns (origin (3,), spacing (3,), dims (3,) int).
    Raises GridTooLargeError (with the spacing that would fit) above max_points samples.
    """
    b = np.asarray(bounds, float).reshape(2, 3)
    h = float(spacing)
    if not np.isfinite(h) or h <= 0:
        raise ValueError(f"sample spacing must be > 0, got {spacing}")
    lo = b[0] - pad
    extent = (b[1] + pad) - lo
    dims = np.floor(extent / h + 1e-9).astype(np.int64) + 2  # last sample at or past the max corner
    total = int(np.prod(dims))
    if total > max_points:
        fit = float((np.prod(extent) / max_points) ** (1.0 / 3.0)) * 1.05
        raise GridTooLargeError(
            f"a sample spacing of {h:g} needs {dims[0]} x {dims[1]} x {dims[2]} = {total:,} samples "
            f"(limit {max_points:,}); use a larger SampleSpacing, e.g. {fit:.3g}")
    return lo, np.full(3, h), dims


def grid_points(origin, spacing, dims) -> np.ndarray:
    """(nx*ny*nz, 3) float sample positions, x fastest (VTK point order)."""
    o, s, d = np.asarray(origin, float), np.asarray(spacing, float), np.asarray(dims, np.int64)
    axes = [o[i] + s[i] * np.arange(d[i]) for i in range(3)]
    z, y, x = np.meshgrid(axes[2], axes[1], axes[0], indexing="ij")
    return np.c_[x.ravel(), y.ravel(), z.ravel()]


def to_image_data(values, origin, spacing, dims, name: str = FIELD_NAME, extra: dict | None = None) -> vtkImageData:
    """Point values (nx*ny*nz,) or (nx*ny*nz, k) in VTK order -> vtkImageData (active scalars).

    extra: more point arrays {name: (N,) or (N, k)} to attach.
    """
    d = np.asarray(dims, np.int64)
    v = np.asarray(values)
    n = int(np.prod(d))
    if v.shape[0] != n:
        raise ValueError(f"{v.shape[0]} values for a {d.tolist()} grid ({n} points)")
    img = vtkImageData()
    img.SetOrigin(*np.asarray(origin, float))
    img.SetSpacing(*np.asarray(spacing, float))
    img.SetDimensions(*(int(k) for k in d))
    arr = to_vtk_array(np.ascontiguousarray(v.reshape(n, -1) if v.ndim > 1 else v), name)
    img.GetPointData().AddArray(arr)
    img.GetPointData().SetActiveScalars(name)
    for key, a in (extra or {}).items():
        img.GetPointData().AddArray(to_vtk_array(np.asarray(a), key))
    return img


def image_to_numpy(image, name: str | None = None):
    """vtkImageData -> (values (nz, ny, nx[, k]), origin (3,), spacing (3,), dims (3,) = (nx, ny, nz)).

    name: point array to take (default: the active scalars).
    """
    pd = image.GetPointData()
    arr = pd.GetArray(name) if name else pd.GetScalars()
    if arr is None:
        raise ValueError(f"image has no point array {name!r}" if name else "image has no active scalars")
    dims = np.array(image.GetDimensions(), np.int64)
    v = from_vtk_array(arr)
    shape = (dims[2], dims[1], dims[0]) + ((v.shape[1],) if v.ndim > 1 else ())
    return v.reshape(shape), np.array(image.GetOrigin()), np.array(image.GetSpacing()), dims


def contour_image(image, iso: float, name: str | None = None, method: str = "flying_edges") -> vtkPolyData:
    """Iso-surface {value = iso} of an image's point array as triangles (vtkPolyData).

    method: 'flying_edges' (vtkFlyingEdges3D, default) or 'contour' (vtkContourFilter).
    The result keeps no scalar array (its value is iso everywhere).
    """
    if method == "flying_edges":
        from vtkmodules.vtkFiltersCore import vtkFlyingEdges3D as C
    elif method == "contour":
        from vtkmodules.vtkFiltersCore import vtkContourFilter as C
    else:
        raise ValueError(f"unknown contour method {method!r} (use 'flying_edges' or 'contour')")
    c = C()
    c.SetInputData(image)
    if name:
        c.SetInputArrayToProcess(0, 0, 0, 0, name)  # FIELD_ASSOCIATION_POINTS
    c.SetValue(0, float(iso))
    c.SetComputeScalars(False)
    c.SetComputeNormals(False)
    if hasattr(c, "SetComputeGradients"):
        c.SetComputeGradients(False)
    c.Update()
    out = vtkPolyData()
    out.ShallowCopy(c.GetOutput())
    return out


def write_image(image, path) -> None:
    """Write vtkImageData as VTK XML image data (.vti)."""
    from vtkmodules.vtkIOXML import vtkXMLImageDataWriter

    from .errors import run_vtk
    w = vtkXMLImageDataWriter()
    w.SetFileName(str(path))
    w.SetInputData(image)
    run_vtk(w, f"could not write {path}", "Write")
