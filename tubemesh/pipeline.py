"""The whole pipeline in plain Python: skeleton -> surface -> blocks -> mesh -> quality.

Filters and the CLI call these; they hold no logic of their own.
"""
from __future__ import annotations

import time

from .skeleton import Skeleton

DEFAULT_ISO = 0.1


def convolution_surface(skeleton: Skeleton, iso: float = DEFAULT_ISO, quadrature_order: int = 10, **kw):
    """Convolution surface of a skeleton whose ends are extended, so caps cut an open tube.

    The extension is 3 kernel supports (lambda = r / rho*), beyond which the field of the end
    segment no longer reaches the cap plane.
    """
    from .convolution import ConvolutionSurface, rho_star
    return ConvolutionSurface(skeleton.extended_ends(3.0 / rho_star(iso)), iso=iso,
                              quadrature_order=quadrature_order, **kw)


def block_structure(skeleton: Skeleton, surface=None, iso: float = DEFAULT_ISO, **kw):
    """Block structure of a skeleton, projected onto its convolution surface (built if None)."""
    from .blocks.builder import build_block_structure
    if surface is None:
        surface = convolution_surface(skeleton, iso)
    return build_block_structure(skeleton, surface, **kw)


def mesh_skeleton(skeleton: Skeleton, order: int = 2, elements=1, grading: float = 0.0,
                  grading_kind: str = "quadratic", geometry_order=None, iso: float = DEFAULT_ISO,
                  block_options: dict | None = None, progress=None):
    """Skeleton -> (HexMesh, BlockStructure, surface, seconds per stage)."""
    from .mesher import mesh_blocks
    seconds = {}
    t = time.perf_counter()
    skeleton.validate()
    surface = convolution_surface(skeleton, iso)
    seconds["surface"] = time.perf_counter() - t
    t = time.perf_counter()
    blocks = block_structure(skeleton, surface, **(block_options or {}))
    seconds["blocks"] = time.perf_counter() - t
    t = time.perf_counter()
    mesh = mesh_blocks(blocks, surface, order=order, elements=elements, grading=grading,
                       grading_kind=grading_kind, geometry_order=geometry_order, progress=progress)
    seconds["mesh"] = time.perf_counter() - t
    return mesh, blocks, surface, seconds
