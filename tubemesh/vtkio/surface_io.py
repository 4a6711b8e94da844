"""Vessel surfaces and segmentation images -> triangles as numpy arrays.

Surfaces: STL, VTP, legacy VTK, OBJ, PLY (via :func:`tubemesh.vtkio.skeleton_io.read_polydata`)
and VTU / any dataset (its boundary surface). Images: MetaImage (.mha/.mhd), NIfTI (.nii,
.nii.gz), NRRD (.nrrd/.nhdr), VTI, legacy structured points (.vtk). An image becomes a
surface by iso-contouring (``vtkFlyingEdges3D`` at a threshold, e.g. 0 of a level set) or by
extracting one label (``vtkDiscreteFlyingEdges3D``), followed by windowed-sinc smoothing.

Everything returned to the core is numpy: vertices (n, 3) float, faces (m, 3) int64.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
from vtkmodules.vtkCommonDataModel import vtkImageData, vtkPolyData
from vtkmodules.vtkFiltersCore import (
    vtkCleanPolyData,
    vtkPolyDataConnectivityFilter,
    vtkQuadricDecimation,
    vtkTriangleFilter,
    vtkWindowedSincPolyDataFilter,
)

from .. import formats
from .arrays import cells_of, points_of, to_cell_array, to_vtk_points
from .errors import run_vtk
from .skeleton_io import read_polydata

#: what read_image / read_surface accept (tubemesh.formats, kinds "image" and "surface")
IMAGE_SUFFIXES = formats.suffixes("image", "read")
SURFACE_SUFFIXES = formats.suffixes("surface", "read")


def is_image_file(path) -> bool:
    """True for image formats; a suffix that other kinds share (legacy .vtk) is checked for
    structured points."""
    s = formats.suffix_of(path)
    if s not in formats.FORMATS["image"]:
        return False
    if s not in formats.FORMATS["polydata"]:
        return True
    if Path(path).exists():
        with open(path, "rb") as fh:
            head = fh.read(400).upper()
        return b"STRUCTURED_POINTS" in head
    return False


# ------------------------------------------------------------------------------ surfaces
def dataset_surface(data) -> vtkPolyData:
    """Boundary surface of any vtkDataSet (polydata passes through), as triangles."""
    if not isinstance(data, vtkPolyData):
        from vtkmodules.vtkFiltersGeometry import vtkDataSetSurfaceFilter
        f = vtkDataSetSurfaceFilter()
        f.SetInputData(data)
        f.Update()
        data = f.GetOutput()
    return triangulate(data)


def triangulate(poly) -> vtkPolyData:
    """Polygons -> clean triangles (merged points, no lines/vertices)."""
    tri = vtkTriangleFilter()
    tri.SetInputData(poly)
    tri.PassLinesOff()
    tri.PassVertsOff()
    clean = vtkCleanPolyData()
    clean.SetInputConnection(tri.GetOutputPort())
    clean.PointMergingOn()
    clean.Update()
    return clean.GetOutput()


def read_surface(path) -> vtkPolyData:
    """Read a surface file (STL, VTP, VTK, OBJ, PLY) or the boundary of a VTU, as triangles
    (tubemesh.formats, kind "surface")."""
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"{path}: no such file")
    return formats.find(path, "surface", "read").read(path)


def read_polydata_surface(path) -> vtkPolyData:
    """A polydata surface file, triangulated."""
    return triangulate(read_polydata(path))


def read_grid_boundary(path) -> vtkPolyData:
    """The boundary surface of a VTK XML unstructured grid, triangulated."""
    from vtkmodules.vtkIOXML import vtkXMLUnstructuredGridReader
    r = vtkXMLUnstructuredGridReader()
    r.SetFileName(str(path))
    run_vtk(r, str(path))
    return dataset_surface(r.GetOutput())


def decimate(poly, target_triangles: int) -> vtkPolyData:
    """Quadric decimation down to about target_triangles; surfaces with fewer than half that
    many triangles are subdivided instead (linear, x4 per level, as many levels as stay within
    the target) so that the contraction has enough vertices. target_triangles <= 0 keeps the
    surface as it is."""
    n = poly.GetNumberOfPolys()
    if target_triangles <= 0:
        return poly
    if n < target_triangles // 2:
        from vtkmodules.vtkFiltersModeling import vtkLinearSubdivisionFilter
        sub = vtkLinearSubdivisionFilter()
        sub.SetInputData(poly)
        # round down: subdividing past the target and decimating back costs seconds and
        # leaves obtuse slivers that upset the contraction's cotangent weights
        sub.SetNumberOfSubdivisions(max(1, int(np.floor(np.log(target_triangles / n) / np.log(4)))))
        sub.Update()
        return triangulate(sub.GetOutput())
    if n <= target_triangles:
        return poly
    d = vtkQuadricDecimation()
    d.SetInputData(poly)
    d.SetTargetReduction(1.0 - target_triangles / n)
    d.VolumePreservationOn()
    d.Update()
    return triangulate(d.GetOutput())


def polydata_to_triangles(poly) -> tuple:
    """vtkPolyData (any polygons) -> (vertices (n, 3) float, faces (m, 3) int64)."""
    if poly.GetNumberOfPolys() == 0 and poly.GetNumberOfStrips() == 0:
        raise ValueError("the surface has no polygons (is it a centerline? it has "
                         f"{poly.GetNumberOfLines()} line cells)")
    tri = triangulate(poly)
    _, conn = cells_of(tri.GetPolys())
    return points_of(tri), conn.reshape(-1, 3).astype(np.int64)


def triangles_to_polydata(vertices, faces) -> vtkPolyData:
    """(n, 3) vertices + (m, 3) faces -> vtkPolyData with triangle cells."""
    poly = vtkPolyData()
    poly.SetPoints(to_vtk_points(np.asarray(vertices, float)))
    f = np.asarray(faces, np.int64)
    poly.SetPolys(to_cell_array(f.ravel(), np.arange(0, 3 * len(f) + 1, 3)))
    return poly


# -------------------------------------------------------------------------------- images
def read_image(path) -> vtkImageData:
    """Read MHA/MHD, NIfTI, NRRD, VTI or legacy structured points into vtkImageData
    (tubemesh.formats, kind "image")."""
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"{path}: no such file")
    return formats.find(path, "image", "read").read(path)


def _read_image_with(reader_class, path):
    """(reader, image) after VTK's reader_class read path; ValueError if it holds no scalars."""
    r = reader_class()
    r.SetFileName(str(path))
    run_vtk(r, str(path))
    img = r.GetOutput()
    if img is None or img.GetNumberOfPoints() == 0 or img.GetPointData().GetScalars() is None:
        raise ValueError(f"{path}: no image scalars could be read")
    return r, img


def read_metaimage(path) -> vtkImageData:
    """MetaImage (.mha/.mhd) with the header's TransformMatrix as the direction matrix."""
    from vtkmodules.vtkIOImage import vtkMetaImageReader
    _, img = _read_image_with(vtkMetaImageReader, path)
    D = _metaimage_direction(path)
    if D is not None and _direction(img).tolist() != D.tolist():
        # VTK <= 9.2 (ParaView 5.11) ignores the header's TransformMatrix
        img.SetDirectionMatrix(*D.ravel().tolist())
    return img


def read_nifti(path) -> vtkImageData:
    """NIfTI (.nii/.nii.gz) placed by its sform (if set, else qform)."""
    from vtkmodules.vtkIOImage import vtkNIFTIImageReader
    r, img = _read_image_with(vtkNIFTIImageReader, path)
    # VTK's reader leaves the image at the origin and hands out the NIfTI orientation
    # (sform if set, else qform) as a matrix from its data coordinates to NIfTI world (RAS)
    m = r.GetSFormMatrix() or r.GetQFormMatrix()
    if m is not None:
        M = np.array([[m.GetElement(i, j) for j in range(4)] for i in range(4)])
        u, _, vt = np.linalg.svd(M[:3, :3])
        R = u @ vt                                      # rotation part (sform may scale)
        img.SetOrigin(*(M[:3, 3] + M[:3, :3] @ np.asarray(img.GetOrigin())).tolist())
        img.SetDirectionMatrix(*R.ravel().tolist())
    return img


def read_vti(path) -> vtkImageData:
    """VTK XML image data."""
    from vtkmodules.vtkIOXML import vtkXMLImageDataReader
    return _read_image_with(vtkXMLImageDataReader, path)[1]


def read_structured_points(path) -> vtkImageData:
    """Legacy VTK structured points."""
    from vtkmodules.vtkIOLegacy import vtkStructuredPointsReader
    return _read_image_with(vtkStructuredPointsReader, path)[1]


_NRRD_TYPES = {
    "int8": "i1", "signed char": "i1", "uint8": "u1", "unsigned char": "u1", "uchar": "u1",
    "int16": "i2", "short": "i2", "short int": "i2", "signed short": "i2", "signed short int": "i2",
    "uint16": "u2", "ushort": "u2", "unsigned short": "u2", "unsigned short int": "u2",
    "int32": "i4", "int": "i4", "signed int": "i4", "uint32": "u4", "uint": "u4", "unsigned int": "u4",
    "int64": "i8", "longlong": "i8", "long long": "i8", "long long int": "i8",
    "uint64": "u8", "ulonglong": "u8", "unsigned long long": "u8", "unsigned long long int": "u8",
    "float": "f4", "double": "f8"}


def read_nrrd(path) -> vtkImageData:
    """NRRD / NHDR image (3D Slicer's format, .seg.nrrd included) -> vtkImageData with the
    header's space origin, spacing and space directions (VTK's own reader drops the directions).

    Supports raw and gzip encodings, attached or detached ("data file") data, 3 spatial axes
    plus at most one non-spatial axis (segment layers or vector components: combined by
    their maximum, i.e. the union of binary layers). Coordinates stay in the header's space
    (LPS for Slicer, like DICOM/ITK).
    """
    import gzip
    import re
    path = Path(path)
    raw = path.read_bytes()
    end = raw.find(b"\n\n")
    if not raw.startswith(b"NRRD") or end < 0:
        raise ValueError(f"{path}: not a NRRD file (no 'NRRD' magic or no blank line after the header)")
    fields = {}
    for line in raw[:end].decode("latin-1").splitlines()[1:]:
        if line.startswith("#") or ":" not in line:
            continue
        key, _, value = line.partition(":")
        fields[key.strip().lower()] = value.lstrip("=").strip()
    try:
        dtype = np.dtype(_NRRD_TYPES[fields["type"].lower()])
        sizes = [int(v) for v in fields["sizes"].split()]
    except KeyError as exc:
        raise ValueError(f"{path}: NRRD field {exc} missing or unsupported") from None
    if fields.get("endian", "little").lower() == "big":
        dtype = dtype.newbyteorder(">")
    data = raw[end + 2:]
    if "data file" in fields or "datafile" in fields:
        data = (path.parent / (fields.get("data file") or fields["datafile"])).read_bytes()
    enc = fields.get("encoding", "raw").lower()
    if enc in ("gzip", "gz"):
        data = gzip.decompress(data)
    elif enc != "raw":
        raise ValueError(f"{path}: NRRD encoding {enc!r} is not supported (use raw or gzip)")
    vals = np.frombuffer(data, dtype=dtype, count=int(np.prod(sizes)))
    dirs = re.findall(r"\([^)]*\)|none", fields.get("space directions", ""), flags=re.IGNORECASE)
    spatial = [k for k, d in enumerate(dirs) if d.lower() != "none"] if dirs else list(range(len(sizes)))[-3:]
    if len(spatial) != 3 or len(sizes) - len(spatial) > 1:
        raise ValueError(f"{path}: NRRD with {len(sizes)} axes of which {len(spatial)} spatial is not supported")
    arr = vals.reshape(sizes[::-1])                        # C order: the first NRRD axis is fastest
    other = [k for k in range(len(sizes)) if k not in spatial]
    if other:
        arr = arr.max(axis=len(sizes) - 1 - other[0])      # union of the layers / components
    if dirs:
        D = np.array([[float(x) for x in dirs[k].strip("()").split(",")] for k in spatial]).T   # columns = axes
    else:
        sp = [float(x) for x in fields.get("spacings", "1 1 1").split() if x.lower() != "nan"]
        D = np.diag((sp + [1.0, 1.0, 1.0])[:3])
    spacing = np.linalg.norm(D, axis=0)
    origin = [float(x) for x in fields.get("space origin", "(0,0,0)").strip("()").split(",")]
    img = vtkImageData()
    img.SetDimensions(*[sizes[k] for k in spatial])
    img.SetSpacing(*spacing.tolist())
    img.SetOrigin(*origin)
    img.SetDirectionMatrix(*(D / np.where(spacing > 0, spacing, 1.0)).ravel().tolist())
    from .arrays import to_vtk_array
    img.GetPointData().SetScalars(to_vtk_array(np.ascontiguousarray(arr).ravel().astype(arr.dtype.newbyteorder("="), copy=False),
                                               "ImageScalars"))
    return img


def _metaimage_direction(path):
    """(3, 3) direction matrix from a MetaImage header (TransformMatrix / Rotation /
    Orientation), or None when the header has none."""
    with open(path, "rb") as fh:
        head = fh.read(4096).split(b"ElementDataFile", 1)[0].decode("latin-1", "replace")
    for line in head.splitlines():
        key, _, value = line.partition("=")
        if key.strip() in ("TransformMatrix", "Rotation", "Orientation"):
            try:
                v = np.array(value.split(), float)
            except ValueError:
                return None
            if v.size == 9:
                return v.reshape(3, 3)              # row by row, as VTK >= 9.3 reads it
    return None


def _direction(img) -> np.ndarray:
    m = img.GetDirectionMatrix()
    return np.array([[m.GetElement(i, j) for j in range(3)] for i in range(3)])


#: an integer image whose values are >= 0 and span at most this many is a label image (labels
#: 0..N, 0 the background); wider (a CT in stored integers) needs a threshold
MAX_LABELS = 256


def automatic_threshold(scalars) -> tuple:
    """(threshold, what the image was taken for) of a segmentation's point scalars (vtkDataArray).

    Label images (integer values >= 0 spanning <= MAX_LABELS: labels 0..N, 0/1 masks) -> 0.5,
    every label > 0 inside; float images in [0, 1] (probability maps) -> 0.5; other float images
    with values of both signs are level sets -> 0. Anything else (a CT or MR intensity image)
    has no automatic boundary: ValueError asking for a threshold or label.
    """
    from .arrays import from_vtk_array
    lo, hi = scalars.GetRange()
    values = from_vtk_array(scalars)
    integral = np.issubdtype(values.dtype, np.integer) or bool(np.all(values == np.round(values)))
    if integral and lo >= 0 and hi - lo <= MAX_LABELS:
        return 0.5, f"label image (values {lo:g}..{hi:g}): every label > 0 is the vessel"
    if not integral and lo >= 0 and hi <= 1:
        return 0.5, "probability map in [0, 1]: 0.5"
    if not integral and lo < 0 < hi:
        return 0.0, "level set (inside < 0): 0"
    raise ValueError(f"the image holds {'integers' if integral else 'values'} from {lo:g} to {hi:g}: not a label "
                     "image (integers >= 0), probability map ([0, 1]) or level set (both signs), so it has no "
                     "automatic vessel boundary; give Threshold (--threshold) or Label (--label)")


def image_to_surface(image, threshold: float | None = None, label: int | None = None,
                     smoothing_iterations: int = 20, pass_band: float = 0.05, largest: bool = False,
                     info: dict | None = None) -> vtkPolyData:
    """Segmentation image -> smoothed triangle surface.

    label: extract the boundary of voxels equal to label (vtkDiscreteFlyingEdges3D).
    threshold: iso-surface at that value (vtkFlyingEdges3D), e.g. 0 for a level set
    (inside < 0) or 0.5 for a 0/1 mask; None: automatic_threshold (label images 0.5, level
    sets 0). Every connected piece is kept; largest: only the largest (by triangles).
    info: gets "image_threshold" / "image_label", "image_kind" and "image_pieces" (kept,
    dropped: triangles of each piece).
    """
    scalars = image.GetPointData().GetScalars()
    if scalars is None:
        raise ValueError("the image has no point scalars")
    lo, hi = scalars.GetRange()
    info = {} if info is None else info
    if label is not None and label >= 0:
        from vtkmodules.vtkFiltersGeneral import vtkDiscreteFlyingEdges3D
        fe = vtkDiscreteFlyingEdges3D()
        fe.SetValue(0, float(label))
        info.update(image_label=int(label), image_kind=f"voxels equal to label {label}")
    else:
        from vtkmodules.vtkFiltersCore import vtkFlyingEdges3D
        kind = "threshold given"
        if threshold is None:
            threshold, kind = automatic_threshold(scalars)
        if not lo < threshold < hi:
            raise ValueError(f"threshold {threshold:g} is outside the image range [{lo:g}, {hi:g}]; "
                             "set Threshold (or --threshold) to the inside/outside boundary value")
        fe = vtkFlyingEdges3D()
        fe.SetValue(0, float(threshold))
        fe.ComputeNormalsOff()
        fe.ComputeGradientsOff()
        fe.ComputeScalarsOff()
        info.update(image_threshold=float(threshold), image_kind=kind)
    # contour in index space and map the points ourselves: not every VTK version's contour
    # filters honour the image's direction matrix (VTK 9.2 / ParaView 5.11 do not)
    index_image = vtkImageData()
    index_image.ShallowCopy(image)
    index_image.SetOrigin(0.0, 0.0, 0.0)
    index_image.SetSpacing(1.0, 1.0, 1.0)
    index_image.SetDirectionMatrix(1, 0, 0, 0, 1, 0, 0, 0, 1)
    fe.SetInputData(index_image)
    fe.Update()
    surf = fe.GetOutput()
    if surf.GetNumberOfPolys() == 0:
        raise ValueError("the contour of the image is empty (wrong threshold or label?)")
    ijk = points_of(surf)
    xyz = np.asarray(image.GetOrigin()) + (ijk * np.asarray(image.GetSpacing())) @ _direction(image).T
    surf.SetPoints(to_vtk_points(xyz))
    pieces = surface_pieces(surf)
    sizes = [p.GetNumberOfPolys() for p in pieces]
    kept = pieces[:1] if largest else pieces
    info["image_pieces"] = {"kept": sizes[:len(kept)], "dropped": sizes[len(kept):]}
    surf = append_polydata(kept)
    if smoothing_iterations > 0:
        sm = vtkWindowedSincPolyDataFilter()
        sm.SetInputData(surf)
        sm.SetNumberOfIterations(int(smoothing_iterations))
        sm.SetPassBand(pass_band)
        sm.BoundarySmoothingOff()
        sm.FeatureEdgeSmoothingOff()
        sm.NonManifoldSmoothingOn()
        sm.NormalizeCoordinatesOn()
        sm.Update()
        surf = sm.GetOutput()
    return triangulate(surf)


def surface_pieces(poly) -> list:
    """The connected pieces of a surface, each triangulated, largest (most triangles) first."""
    c = vtkPolyDataConnectivityFilter()
    c.SetInputData(poly)
    c.SetExtractionModeToAllRegions()
    c.ColorRegionsOn()
    c.Update()
    n = c.GetNumberOfExtractedRegions()
    sizes = np.array([c.GetRegionSizes().GetValue(i) for i in range(n)])
    pieces = []
    for region in np.argsort(-sizes, kind="stable"):            # one VTK pass per piece: pieces are few
        one = vtkPolyDataConnectivityFilter()
        one.SetInputData(poly)
        one.SetExtractionModeToSpecifiedRegions()
        one.AddSpecifiedRegion(int(region))
        one.Update()
        pieces.append(triangulate(one.GetOutput()))
    return pieces


def append_polydata(pieces) -> vtkPolyData:
    """One polydata of several (points merged only within each piece)."""
    if len(pieces) == 1:
        return pieces[0]
    from vtkmodules.vtkFiltersCore import vtkAppendPolyData
    app = vtkAppendPolyData()
    for p in pieces:
        app.AddInputData(p)
    app.Update()
    return app.GetOutput()


def load_triangles(path, target_triangles: int = 10000, threshold=None, label=None) -> tuple:
    """Any surface or image file -> (vertices (n, 3), faces (m, 3)), decimated to about
    target_triangles triangles (0: keep all)."""
    poly = image_to_surface(read_image(path), threshold, label) if is_image_file(path) else read_surface(path)
    return polydata_to_triangles(decimate(poly, target_triangles))
