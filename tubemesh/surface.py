"""Implicit surfaces {x : f(x) = C} and projection onto them (paper Algorithm 1).

`ImplicitSurface` is the protocol every stage uses for geometry: the convolution
surface implements it, and so do the analytic test surfaces below. f is taken to be
larger inside the domain than outside (f > C inside).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


class ProjectionError(RuntimeError):
    """Some points did not reach the surface; `.indices` names them."""

    def __init__(self, message, indices):
        super().__init__(message)
        self.indices = np.asarray(indices)


@dataclass
class Projection:
    """Result of :meth:`ImplicitSurface.project_to_surface`.

    points: (n, 3) float, projected positions.
    converged: (n,) bool, |f - C| <= tol reached.
    iterations: (n,) int, Newton steps taken per point.
    residual: (n,) float, final |f - C|.
    """

    points: np.ndarray
    converged: np.ndarray
    iterations: np.ndarray
    residual: np.ndarray


class ImplicitSurface:
    """Base class: subclasses implement `value_and_gradient` and set `iso`."""

    iso: float = 0.0

    def value_and_gradient(self, points: np.ndarray):
        """points: (n, 3) float -> f (n,) float, grad f (n, 3) float."""
        raise NotImplementedError

    def value(self, points: np.ndarray) -> np.ndarray:
        return self.value_and_gradient(points)[0]

    def gradient(self, points: np.ndarray) -> np.ndarray:
        return self.value_and_gradient(points)[1]

    def evaluator(self, n: int):
        """callable(points (m, 3), rows (m,) int) -> (f (m,), grad f (m, 3)), for the repeated
        evaluations of one batch of n points (the Newton steps of a projection): rows index the
        points in the batch, so a surface may reuse work per row between calls (LumenSurface keeps
        each row's triangle neighbourhood). The values are value_and_gradient's exactly."""
        return lambda points, rows: self.value_and_gradient(points)

    def project_to_surface(self, points: np.ndarray, tol: float = 1e-10, max_iter: int = 30,
                           max_step: float | None = None, strict: bool = True) -> Projection:
        """Move points onto f = iso by Newton steps along the gradient (Algorithm 1).

        x <- x - (f(x) - C) grad f / |grad f|^2, vectorised over points; only points not yet
        converged are re-evaluated. max_step (length) clamps each step, so a point with a
        tiny gradient cannot jump across the domain. strict: raise ProjectionError naming the
        points that did not converge instead of returning them.
        """
        x = np.array(points, dtype=float).reshape(-1, 3)
        n = len(x)
        iters = np.zeros(n, dtype=np.int64)
        residual = np.full(n, np.inf)
        active = np.arange(n)
        evaluate = self.evaluator(n)
        for it in range(max_iter + 1):
            if active.size == 0:
                break
            f, g = evaluate(x[active], active)
            F = f - self.iso
            residual[active] = np.abs(F)
            done = np.abs(F) <= tol
            active = active[~done]
            if it == max_iter or active.size == 0:
                break
            F, g = F[~done], g[~done]
            g2 = np.einsum("ij,ij->i", g, g)
            ok = g2 > 0
            step = np.zeros_like(g)
            step[ok] = (F[ok] / g2[ok])[:, None] * g[ok]
            if max_step is not None:
                length = np.linalg.norm(step, axis=1)
                scale = np.minimum(1.0, max_step / np.maximum(length, 1e-300))
                step *= scale[:, None]
            x[active] -= step
            iters[active] += 1
            active = active[ok]  # zero gradient: cannot move, stays unconverged
        converged = residual <= tol
        if strict and not converged.all():
            bad = np.flatnonzero(~converged)
            raise ProjectionError(
                f"{bad.size} of {n} points did not reach the surface within {max_iter} Newton steps "
                f"(first: point {bad[0]} at {x[bad[0]].tolist()}, |f - C| = {residual[bad[0]]:.3g}); "
                "is the point far outside the kernel support?", bad)
        return Projection(x, converged, iters, residual)


def project_in_plane(surface, points, normals, tol, max_iter=40, max_step=None):
    """Damped Newton projection onto f = iso with each step restricted to a plane.

    points: (n, 3); normals: (n, 3) unit plane normals (the step has no normal component, so a
    point stays in the plane through its start position). max_step: None, scalar or (n,) length
    clamp per step. A step that does not reduce |f - iso| is halved (backtracking, from the last
    accepted point), so a point cannot oscillate across a ridge of the field.
    Returns (x (n, 3), converged (n,) bool, residual (n,) float).
    """
    x = np.array(points, float).reshape(-1, 3)            # last accepted positions
    nrm = np.asarray(normals, float).reshape(-1, 3)
    n = len(x)
    residual = np.full(n, np.inf)                          # |F| at the accepted positions
    step = np.zeros((n, 3))                                # full step from the accepted position
    lam = np.ones(n)
    if max_step is not None:
        max_step = np.broadcast_to(np.asarray(max_step, float), (n,))
    trial = x.copy()
    active = np.arange(n)
    evaluate = surface.evaluator(n)
    for it in range(2 * max_iter + 1):
        if active.size == 0:
            break
        f, g = evaluate(trial[active], active)
        F = f - surface.iso
        aF = np.abs(F)
        accept = (aF < residual[active]) | (lam[active] < 1e-3)
        acc = active[accept]
        x[acc] = trial[acc]
        residual[acc] = aF[accept]
        done = accept & (aF <= tol)
        # rejected trials: halve the step from the accepted point
        rej = active[~accept]
        lam[rej] *= 0.5
        trial[rej] = x[rej] - lam[rej, None] * step[rej]
        # accepted trials: new Newton step
        new = accept & ~done
        idx = active[new]
        if it >= 2 * max_iter:
            break
        na = nrm[idx]
        gi = g[new]
        gt = gi - np.einsum("ij,ij->i", gi, na)[:, None] * na
        g2 = np.einsum("ij,ij->i", gt, gt)
        ok = g2 > 0
        st = np.zeros_like(gt)
        st[ok] = (F[new][ok] / g2[ok])[:, None] * gt[ok]
        if max_step is not None:
            length = np.linalg.norm(st, axis=1)
            st *= np.minimum(1.0, max_step[idx] / np.maximum(length, 1e-300))[:, None]
        step[idx], lam[idx] = st, 1.0
        trial[idx] = x[idx] - st
        keep = np.ones(active.size, bool)
        keep[np.flatnonzero(done)] = False
        keep[np.flatnonzero(new)[~ok]] = False              # zero in-plane gradient: give up
        active = active[keep]
    return x, residual <= tol, residual


def ray_to_surface(surface: ImplicitSurface, origins, directions, t_max, n_scan: int = 64, n_bisect: int = 50):
    """First exit of rays origin + t direction (t in [0, t_max]) through f = iso.

    origins: (n, 3) float inside (f > iso); directions: (n, 3) float (any length); t_max: scalar or
    (n,). Scans n_scan steps, then bisects the first crossing. Returns (points (n, 3), hit (n,) bool);
    rays without a crossing return their end point and hit False.
    """
    o = np.asarray(origins, float).reshape(-1, 3)
    d = np.asarray(directions, float).reshape(-1, 3)
    n = len(o)
    tm = np.broadcast_to(np.asarray(t_max, float), (n,))
    t = np.linspace(0.0, 1.0, n_scan + 1)[None, :] * tm[:, None]          # (n, n_scan+1)
    F = surface.value((o[:, None] + t[..., None] * d[:, None]).reshape(-1, 3)).reshape(n, -1) - surface.iso
    cross = (F[:, :-1] > 0) & (F[:, 1:] <= 0)
    hit = cross.any(1)
    k = np.argmax(cross, axis=1)
    lo, hi = t[np.arange(n), k], t[np.arange(n), np.minimum(k + 1, n_scan)]
    for _ in range(n_bisect):
        mid = 0.5 * (lo + hi)
        inside = surface.value(o + mid[:, None] * d) - surface.iso > 0
        lo, hi = np.where(inside, mid, lo), np.where(inside, hi, mid)
    tt = np.where(hit, 0.5 * (lo + hi), tm)
    return o + tt[:, None] * d, hit


class SphereSurface(ImplicitSurface):
    """f(x) = R^2 - |x - c|^2 with iso 0: a sphere, for tests."""

    def __init__(self, radius=1.0, center=(0.0, 0.0, 0.0)):
        self.radius, self.center, self.iso = float(radius), np.asarray(center, float), 0.0

    def value_and_gradient(self, points):
        d = np.asarray(points, float).reshape(-1, 3) - self.center
        return self.radius ** 2 - np.einsum("ij,ij->i", d, d), -2.0 * d


class CylinderSurface(ImplicitSurface):
    """Infinite cylinder of radius R around the line through `origin` along `axis`; iso 0."""

    def __init__(self, radius=1.0, axis=(0.0, 0.0, 1.0), origin=(0.0, 0.0, 0.0)):
        a = np.asarray(axis, float)
        self.radius, self.axis, self.origin, self.iso = float(radius), a / np.linalg.norm(a), np.asarray(origin, float), 0.0

    def value_and_gradient(self, points):
        d = np.asarray(points, float).reshape(-1, 3) - self.origin
        d = d - (d @ self.axis)[:, None] * self.axis
        return self.radius ** 2 - np.einsum("ij,ij->i", d, d), -2.0 * d


class TorusSurface(ImplicitSurface):
    """Torus around the z axis: major radius R, tube radius r; f = r^2 - dist^2, iso 0."""

    def __init__(self, major=4.0, minor=1.0):
        self.major, self.minor, self.iso = float(major), float(minor), 0.0

    def value_and_gradient(self, points):
        x = np.asarray(points, float).reshape(-1, 3)
        rho = np.hypot(x[:, 0], x[:, 1])
        q = rho - self.major
        f = self.minor ** 2 - q ** 2 - x[:, 2] ** 2
        safe = np.maximum(rho, 1e-300)
        g = np.c_[-2 * q * x[:, 0] / safe, -2 * q * x[:, 1] / safe, -2 * x[:, 2]]
        return f, g
