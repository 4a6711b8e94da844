"""The local frame of a skeleton: geometry is computed relative to its centre and in units of
its radius, so results do not depend on where the vessel sits or which length unit it uses.

Why: with coordinates offset by 1e6 (scanner coordinates, metres in a world frame) a radius-1
tube loses ~6 of its 16 digits to the offset; the field |f - C| <= 1e-10 tests and squared
distances of the surface and the mesher then fail or drift (a radius-1 tube at offset 1e6 gave
volume 27.4 instead of 31.1). Working in local coordinates x_local = (x - centre) / scale
keeps every stage at the magnitudes it was tuned on (radius ~ 1, coordinates ~ its length).

The scale is the largest radius itself, so the same vessel in another length unit has the same
local geometry up to the rounding of the division, and LocalFrame.skeleton snaps local values
to a binary grid far below any tolerance, which removes that rounding too: results are
invariant to translation and uniform scaling (a power-of-two scale, tried first, kept ratios
like 4 / 1 against 2^-8 / 1e-3 apart and so gave a 2 % different local skeleton per unit).
"""
from __future__ import annotations

import dataclasses

import numpy as np

from .skeleton import Skeleton

#: mesher report entries that are lengths (mesher.mesh_blocks docstring), scaled back to world units.
REPORT_LENGTHS = ("optimise_max_move", "max_wall_offset", "mean_wall_offset")


@dataclasses.dataclass(frozen=True)
class LocalFrame:
    """x_world = centre + scale * x_local.

    centre: (3,) float, world coordinates of the local origin (centre of the skeleton's bounds).
    scale: float > 0, world length of one local unit (the largest radius).
    """

    centre: np.ndarray
    scale: float

    @classmethod
    def of(cls, skeleton: Skeleton) -> "LocalFrame":
        p = np.asarray(skeleton.points, float)
        centre = 0.5 * (p.min(0) + p.max(0))
        r = float(np.max(skeleton.radii))
        scale = r if r > 0 and np.isfinite(r) else 1.0
        return cls(centre, scale)

    def to_local(self, x) -> np.ndarray:
        """(n, 3) world points -> (n, 3) local points."""
        return (np.asarray(x, float) - self.centre) / self.scale

    def to_world(self, x) -> np.ndarray:
        """(n, 3) local points -> (n, 3) world points."""
        return np.asarray(x, float) * self.scale + self.centre

    def length_to_local(self, h):
        """A world length (e.g. a grid spacing) in local units; None and 0 ("automatic") pass."""
        return h / self.scale if h else h

    def skeleton(self, sk: Skeleton) -> Skeleton:
        """The skeleton in local coordinates (points and radii), same topology and name.

        Local values are snapped to multiples of SNAP (exact in binary): the same vessel given
        in other units or places then differs here only where a value straddles a multiple
        (rare), not by the last bits of every value, which the iterative block and node
        optimisers would otherwise amplify (1e-16 -> 5e-4 radii -> 0.1 element sizes)."""
        return Skeleton(_snap(self.to_local(sk.points)), _snap(sk.radii / self.scale), sk.edges, name=sk.name)

    def mesh_to_world(self, mesh):
        """A HexMesh (or BlockStructure: vertices) built in local coordinates, in world ones."""
        if hasattr(mesh, "vertices"):
            return dataclasses.replace(mesh, vertices=self.to_world(mesh.vertices), info=dict(mesh.info))
        return dataclasses.replace(mesh, points=self.to_world(mesh.points))

    def report_to_world(self, report: dict) -> dict:
        """Scale the length entries of a mesher report (REPORT_LENGTHS) back to world units, in place."""
        for key in REPORT_LENGTHS:
            if isinstance(report.get(key), (int, float)):
                report[key] = float(report[key]) * self.scale
        return report


#: grid of the local skeleton values (LocalFrame.skeleton): 2^-36 ~ 1.5e-11 local units (radii)
SNAP = 2.0 ** -36


def _snap(x: np.ndarray) -> np.ndarray:
    return np.round(np.asarray(x, float) / SNAP) * SNAP


class WorldSurface:
    """An implicit surface built in a local frame, evaluated at world points (ImplicitSurface API).

    local: the surface in local coordinates (e.g. a ConvolutionSurface of frame.skeleton(sk)).
    f is dimensionless, so values are the local ones; gradients scale by 1 / frame.scale.
    """

    def __init__(self, local, frame: LocalFrame):
        self.local, self.frame = local, frame
        self.iso = local.iso

    def value_and_gradient(self, points):
        f, g = self.local.value_and_gradient(self.frame.to_local(points))
        return f, g / self.frame.scale

    def value(self, points):
        return self.value_and_gradient(points)[0]

    def gradient(self, points):
        return self.value_and_gradient(points)[1]

    def evaluator(self, n: int):
        """As ImplicitSurface.evaluator, at world points."""
        local = self.local.evaluator(n)

        def evaluate(points, rows):
            f, g = local(self.frame.to_local(points), rows)
            return f, g / self.frame.scale
        return evaluate

    def project_to_surface(self, points, tol: float = 1e-10, max_iter: int = 30, max_step=None, strict=True):
        """As ImplicitSurface.project_to_surface (tol on |f - C|, max_step a world length)."""
        pr = self.local.project_to_surface(self.frame.to_local(points), tol=tol, max_iter=max_iter,
                                           max_step=self.frame.length_to_local(max_step), strict=strict)
        return dataclasses.replace(pr, points=self.frame.to_world(pr.points))
