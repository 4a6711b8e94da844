"""Wall vertices of a block structure onto the surface: cross-section rings within their
section plane, junction port corners within their plane, and (optional) corners slid along the
wall to improve the blocks."""
from __future__ import annotations

import numpy as np

from ..surface import ImplicitSurface, ProjectionError
from .adapt import SectionMissError
from .construction import _Builder
from .smoothing import optimise_vertices
from .structure import BlockStructure, BlockStructureError
from .topology import _unit


def _project_plane(surface, x, normal, origin, tol=1e-10, max_iter=50, max_step=None):
    """Newton projection onto f = iso restricted to the plane through origin with normal."""
    x = x.copy()
    done = np.zeros(len(x), bool)
    for _ in range(max_iter):
        f, g = surface.value_and_gradient(x)
        F = f - surface.iso
        done = np.abs(F) <= tol
        if done.all():
            break
        g = g - np.einsum("ij,ij->i", g, normal)[:, None] * normal
        g2 = np.einsum("ij,ij->i", g, g)
        step = np.where((g2 > 0)[:, None], (F / np.where(g2 > 0, g2, 1))[:, None] * g, 0.0)
        if max_step is not None:
            L = np.linalg.norm(step, axis=1)
            step *= np.minimum(1, max_step / np.maximum(L, 1e-300))[:, None]
        x[~done] -= step[~done]
    x -= np.einsum("ij,ij->i", x - np.broadcast_to(origin, x.shape), normal)[:, None] * normal
    return x, done


def _project_wall(bs: BlockStructure, B: _Builder, surface: ImplicitSurface):
    """Wall vertices onto the surface. Cross-section rings (caps included) move within their
    section plane; an outer corner of a junction port moves within the plane normal to the sum
    of the directions of the ports that share it, so that it lands on the wall around the branch
    root and not up the branch; the other cube corners follow the gradient."""
    V = bs.vertices
    wall = bs.wall_vertex
    nrm = np.zeros((len(V), 3))
    org = np.zeros((len(V), 3))
    owner = -np.ones(len(V), np.int64)
    for sec, n, c, p in B.sections:
        nrm[sec[4:]] = n
        org[sec[4:]] = c
        owner[sec[4:]] = p
    plain = wall & (np.linalg.norm(nrm, axis=1) < 1e-9)
    con = np.flatnonzero(wall & ~plain)
    n_con = _unit(nrm[con])
    o_con = np.where(np.linalg.norm(org[con], axis=1, keepdims=True) > 0, org[con], V[con])
    # a port corner's plane passes through its start position
    corner = np.linalg.norm(org[con], axis=1) == 0
    o_con[corner] = V[con[corner]]
    scale = float(np.median(B.sk.radii))
    x, ok = _project_plane(surface, V[con], n_con, o_con, max_step=0.5 * scale, max_iter=80)
    if not ok.all():
        v = con[np.flatnonzero(~ok)[0]]
        b = np.flatnonzero((bs.blocks == v).any(1))[0]
        raise SectionMissError(
            f"a cross-section near skeleton point {bs.block_point[b]} does not meet the vessel wall in its plane "
            "(the radius there is far from the surface's, or the skeleton kinks there)", owner[v])
    V[con] = x
    idx = np.flatnonzero(plain)
    if idx.size:
        try:
            pr = surface.project_to_surface(V[idx], max_step=0.5 * scale, max_iter=60)
        except ProjectionError as exc:
            v = idx[exc.indices[0]]
            b = np.flatnonzero((bs.blocks == v).any(1))[0]
            raise BlockStructureError(
                f"block vertex near skeleton point {bs.block_point[b]} could not be projected onto the surface: {exc}") from None
        V[idx] = pr.points


def _slide_corners(bs: BlockStructure, B: _Builder, surface: ImplicitSurface, interior: np.ndarray, rounds: int = 2):
    """Let the junction cube corners slide on the wall to raise the block quality.

    The corners and the interior vertices are optimised together (the corners leave the
    surface), the corners are projected back, the interior re-optimised; a round is kept only
    if it raised the minimum corner scaled Jacobian.
    """
    corners = np.unique(np.concatenate(B.junction_corners))
    corners = corners[bs.wall_vertex[corners]]
    movable = interior.copy()
    movable[corners] = True
    scale = float(np.median(B.sk.radii))
    for _ in range(rounds):
        before = bs.corner_scaled_jacobian().min()
        saved = bs.vertices.copy()
        optimise_vertices(bs, movable)
        try:
            bs.vertices[corners] = surface.project_to_surface(bs.vertices[corners], max_step=0.5 * scale, max_iter=60).points
        except ProjectionError:
            bs.vertices[:] = saved
            return
        optimise_vertices(bs, interior)
        if bs.corner_scaled_jacobian().min() <= before + 1e-4:
            bs.vertices[:] = saved
            return
    bs.info["corner_sliding_min_sj"] = float(bs.corner_scaled_jacobian().min())
