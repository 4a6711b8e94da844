"""Skeleton extraction from VTK data: a surface, any dataset or a segmentation image -> Skeleton.

The VTK side of tubemesh.extraction (which works on numpy triangles): surface extraction,
decimation and conversion here, the mesh contraction in the core. Used by the
SkeletonFromSurface filter and `tubemesh skeleton` alike.
"""
from __future__ import annotations

from vtkmodules.vtkCommonDataModel import vtkImageData, vtkPolyData

from ..extraction import ExtractionOptions, skeleton_from_triangles, surface_topology
from ..options import SkeletonOptions
from ..skeleton import RADIUS_ARRAY_NAMES
from .skeleton_io import polydata_to_skeleton
from .surface_io import dataset_surface, decimate, image_to_surface, polydata_to_triangles


def is_centerline(poly) -> bool:
    """Polydata with lines, no polygons and a known radius point array."""
    if not isinstance(poly, vtkPolyData) or poly.GetNumberOfLines() == 0 or poly.GetNumberOfPolys() > 0:
        return False
    pd = poly.GetPointData()
    return any(pd.GetArray(n) is not None for n in RADIUS_ARRAY_NAMES)


def decimate_keeping_topology(surf, target_triangles: int, full: tuple, info=None) -> tuple:
    """(vertices, faces) of surf decimated to about target_triangles, doubled until the
    decimation keeps the surface's pieces, boundary loops and genus (a quadric decimation can
    tear a thin branch open or close a small loop); the full surface if none does."""
    topology = surface_topology(*full)
    target = int(target_triangles)
    while 0 < target < len(full[1]):
        v, f = polydata_to_triangles(decimate(surf, target))
        if surface_topology(v, f) == topology:
            break
        target *= 2
    else:
        v, f = full
    if info is not None:
        info["decimated_to"] = int(len(f))
    return v, f


def extract_skeleton(data, target_triangles=SkeletonOptions.target_triangles, spacing=SkeletonOptions.spacing,
                     prune_length=SkeletonOptions.prune_length, threshold=None, label=None, info=None,
                     name="skeleton", progress=None, method=SkeletonOptions.method):
    """vtkPolyData / vtkImageData / any vtkDataSet -> tubemesh Skeleton (validated)."""
    if is_centerline(data):
        return polydata_to_skeleton(data, name=name)
    if isinstance(data, vtkImageData):
        surf = image_to_surface(data, threshold=threshold, label=label)
    else:
        surf = dataset_surface(data)
    full = polydata_to_triangles(surf)
    v, f = decimate_keeping_topology(surf, int(target_triangles), full, info)
    opts = ExtractionOptions(spacing=float(spacing), prune_length=float(prune_length), method=method)
    return skeleton_from_triangles(v, f, opts, name=name, info=info, distance_surface=full, progress=progress)
