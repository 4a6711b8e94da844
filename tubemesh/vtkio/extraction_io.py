"""Skeleton extraction from VTK data: a surface, any dataset or a segmentation image -> Skeleton.

The VTK side of tubemesh.extraction (which works on numpy triangles): surface extraction,
decimation and conversion here, the mesh contraction in the core. Used by the
SkeletonFromSurface filter and `tubemesh skeleton` alike.
"""
from __future__ import annotations

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from vtkmodules.vtkCommonDataModel import vtkImageData, vtkPolyData

from ..extraction import ExtractionError, ExtractionOptions, clean_triangles, skeleton_from_triangles, surface_topology
from ..options import SkeletonOptions
from ..skeleton import RADIUS_ARRAY_NAMES, Skeleton
from .arrays import points_of
from .skeleton_io import polydata_to_skeleton
from .surface_io import dataset_surface, decimate, image_to_surface, polydata_to_triangles, surface_pieces


def is_centerline(poly) -> bool:
    """Polydata with lines, no polygons and a known radius point array."""
    if not isinstance(poly, vtkPolyData) or poly.GetNumberOfLines() == 0 or poly.GetNumberOfPolys() > 0:
        return False
    pd = poly.GetPointData()
    return any(pd.GetArray(n) is not None for n in RADIUS_ARRAY_NAMES)


#: image pieces with fewer triangles than this are specks of the segmentation, not vessels: no
#: skeleton is tried for them (one voxel contours to ~50 triangles, a vessel to thousands)
MIN_PIECE_TRIANGLES = 200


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
                     name="skeleton", progress=None, largest=SkeletonOptions.largest,
                     method=SkeletonOptions.method):
    """vtkPolyData / vtkImageData / any vtkDataSet -> tubemesh Skeleton (validated).

    Images: every connected piece of the segmentation gets its skeleton (one component each),
    or only the largest if largest; info["image_pieces"] gives the triangles of the pieces kept
    (each has a skeleton) and dropped, info["warnings"] why a piece was dropped (too small, or
    no skeleton found; not for largest, which the user asked for).
    """
    if is_centerline(data):
        return polydata_to_skeleton(data, name=name)
    info = {} if info is None else info
    opts = ExtractionOptions(spacing=float(spacing), prune_length=float(prune_length), method=method)
    if not isinstance(data, vtkImageData):
        surf = dataset_surface(data)
        report_surface_pieces(surf, info)
        return _skeleton_of_surface(surf, int(target_triangles), opts, name, info, progress)
    surf = image_to_surface(data, threshold=threshold, label=label, largest=largest, info=info)
    return _skeleton_of_pieces(surface_pieces(surf), int(target_triangles), opts, name, info, progress)


def report_surface_pieces(surf, info):
    """The contraction (tubemesh.extraction.clean_triangles) keeps only the largest connected
    piece of a surface: say so when there are more (info["surface_pieces"], a warning), counted
    the way it counts them (vertices merged at its tolerance, pieces by triangles)."""
    v, f = clean_triangles(*polydata_to_triangles(surf), largest_only=False)
    e = np.concatenate([f[:, [0, 1]], f[:, [1, 2]]])
    n_pieces, label = connected_components(coo_matrix((np.ones(len(e)), tuple(e.T)), shape=(len(v),) * 2),
                                           directed=False)
    if n_pieces < 2:
        return
    sizes = np.sort(np.bincount(label[f[:, 0]], minlength=n_pieces))[::-1]
    info["surface_pieces"] = {"kept": [int(sizes[0])], "dropped": sizes[1:].astype(int).tolist()}
    info.setdefault("warnings", []).append(
        f"the surface has {n_pieces} separate pieces; only the largest ({sizes[0]} triangles) gets a skeleton, "
        f"the others ({', '.join(map(str, sizes[1:6]))}{', ...' if n_pieces > 6 else ''} triangles) are dropped")


def _skeleton_of_surface(surf, target_triangles, opts, name, info, progress):
    """The contraction skeleton of one surface, decimated to target_triangles (0: as it is)."""
    full = polydata_to_triangles(surf)
    v, f = decimate_keeping_topology(surf, target_triangles, full, info)
    return skeleton_from_triangles(v, f, opts, name=name, info=info, distance_surface=full, progress=progress)


def _skeleton_of_pieces(pieces, target_triangles, opts, name, info, progress):
    """One skeleton of the pieces of a segmentation (largest first), one component per piece;
    each piece decimated to its share of target_triangles. The largest piece must give a
    skeleton (its error is raised); a smaller one that does not is dropped with a warning."""
    sizes = np.array([p.GetNumberOfPolys() for p in pieces])
    parts, warnings, piece_info = [], info.setdefault("warnings", []), []
    pieces_report = info.setdefault("image_pieces", {"kept": [], "dropped": []})
    kept, dropped = [], []
    for k, (piece, n) in enumerate(zip(pieces, sizes)):
        centre = np.round(points_of(piece).mean(0), 2).tolist()
        if k and n < MIN_PIECE_TRIANGLES:
            warnings.append(f"image piece {k} ({n} triangles at {centre}) dropped: too small for a skeleton")
            dropped.append(int(n))
            continue
        target = max(int(round(target_triangles * n / sizes.sum())), 1000) if target_triangles > 0 else 0
        one = {}
        try:
            parts.append(_skeleton_of_surface(piece, target, opts, name, one, progress if k == 0 else None))
            warnings.extend(f"image piece {k}: {w}" if k else w for w in one.pop("warnings", []))
            piece_info.append(one)
            kept.append(int(n))
        except ExtractionError as exc:
            if k == 0:
                raise
            warnings.append(f"image piece {k} ({n} triangles at {centre}) dropped: {exc}")
            dropped.append(int(n))
    info.update(piece_info[0])
    # the summary's pieces: those with a skeleton, and those dropped here or by largest
    pieces_report.update(kept=kept, dropped=dropped + list(pieces_report.get("dropped", [])))
    if not warnings:
        info.pop("warnings")
    return concatenate(parts, name)


def concatenate(skeletons, name) -> Skeleton:
    """One skeleton of several (their points renumbered one after the other)."""
    if len(skeletons) == 1:
        return skeletons[0]
    offsets = np.cumsum([0] + [s.n_points for s in skeletons[:-1]])
    return Skeleton(np.concatenate([s.points for s in skeletons]), np.concatenate([s.radii for s in skeletons]),
                    np.concatenate([s.edges + o for s, o in zip(skeletons, offsets)]), name=name).validate()
