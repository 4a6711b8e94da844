"""A projected L-BFGS for smooth objectives in a box (the node optimiser's solver)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: iterations over which minimise_in_box measures the progress it stops on
STALL = 10


@dataclass
class MinimiseResult:
    """x: the minimiser found; fun: its value; nit: iterations."""

    x: np.ndarray
    fun: float
    nit: int


def minimise_in_box(fun, x0, lo, hi, max_iter, ftol, memory=10) -> MinimiseResult:
    """Projected L-BFGS with Armijo backtracking for smooth objectives in a box.

    fun: x (n,) -> (f, gradient (n,)); x0, lo, hi: (n,) start and bounds (lo == hi fixes a
    variable); stops after max_iter iterations or when the last STALL iterations together lowered
    f by less than STALL * ftol * |f| (single iterations can stall while the worst samples turn). Replaces scipy's L-BFGS-B here: its Fortran bound handling costs
    more per iteration than the whole objective on these problems (benchmarks/README.md)."""
    x = np.clip(x0, lo, hi)
    f, g = fun(x)
    S, Yv, R = [], [], []
    history = [f]
    it = 0
    for it in range(1, max_iter + 1):
        q = g.copy()
        alpha = []
        for s, y, r in zip(reversed(S), reversed(Yv), reversed(R)):
            a = r * (s @ q)
            q -= a * y
            alpha.append(a)
        if S:
            q *= (S[-1] @ Yv[-1]) / (Yv[-1] @ Yv[-1])
        else:
            q /= max(float(np.abs(g).max()), 1e-300)        # first step: at most one unit
        for (s, y, r), a in zip(zip(S, Yv, R), reversed(alpha)):
            q += s * (a - r * (y @ q))
        d = -q
        d[((x <= lo) & (d < 0)) | ((x >= hi) & (d > 0))] = 0.0    # stay on active bounds
        if g @ d >= 0:
            S, Yv, R = [], [], []
            d = -g / max(float(np.abs(g).max()), 1e-300)
            d[((x <= lo) & (d < 0)) | ((x >= hi) & (d > 0))] = 0.0
        t = 1.0
        for _ in range(30):
            xn = np.clip(x + t * d, lo, hi)
            fn, gn = fun(xn)
            if fn <= f + 1e-4 * (g @ (xn - x)):
                break
            t *= 0.5
        else:
            break                                            # no descent: converged or stuck
        s, y = xn - x, gn - g
        sy = s @ y
        if sy > 1e-12 * (y @ y):
            S.append(s), Yv.append(y), R.append(1.0 / sy)
            if len(S) > memory:
                S.pop(0), Yv.pop(0), R.pop(0)
        x, f, g = xn, fn, gn
        history.append(f)
        if len(history) > STALL and history[-STALL - 1] - f <= STALL * ftol * max(abs(f), 1e-300):
            break
    return MinimiseResult(x=x, fun=float(f), nit=it)
