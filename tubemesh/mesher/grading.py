"""Mesh grading along block edges (paper Sec. 3.2, eqs. 10-11).

A block edge carries a parameter u in [0, 1] (0 at its start vertex). For n elements of order p
the mesh places the element vertices at g(e / n), e = 0..n, and the high-order nodes of element e
equispaced in the graded parameter between g(e / n) and g((e + 1) / n).

Conventions (t = 2u - 1 in [-1, 1], m in (-1, 1)):

* quadratic (eq. 10): f_m(t) = m t^2 / 2 + t + m / 2, normalised to [0, 1]:
  g(u) = (f_m(t) - f_m(-1)) / 2 = u + m u (u - 1).  g'(0) = 1 - m, g'(1) = 1 + m, so **positive m
  crowds the nodes toward u = 0**. The mesher puts u = 0 at the wall vertex of every edge with
  exactly one wall vertex, so positive m refines toward the wall (boundary layer); negative m
  coarsens there. The first layer at the wall has relative thickness g(1/n) = (1 - m + m/n) / n.
* cubic (eq. 11): f_m(t) = t - m (t^3 - t) / 2, symmetric: g'(0) = g'(1) = 1 - m, g'(1/2) = 1 + m/2,
  so with the formula taken literally **positive m crowds toward both ends** and negative m
  toward the middle (the paper's text states the opposite sign for its Fig. 11b; we follow the
  formula). First layer: g(1/n) with t = 2/n - 1.

Both maps are strictly increasing for |m| < 1.
"""
from __future__ import annotations

import numpy as np

from ..options import GRADING_KINDS as KINDS  # "quadratic", "cubic": defined with the user options


def check_grading(m: float, kind: str) -> tuple:
    """Validate (m, kind); returns (float m, kind). Raises ValueError naming the bad value."""
    if kind not in KINDS:
        raise ValueError(f"grading kind {kind!r} is not one of {KINDS}")
    m = float(m)
    if not (-1.0 < m < 1.0):
        raise ValueError(f"grading {m} is outside the open interval (-1, 1)")
    return m, kind


def scaling(u: np.ndarray, m: float, kind: str = "quadratic") -> np.ndarray:
    """Graded parameter g(u) for u in [0, 1] (any shape), g(0) = 0, g(1) = 1."""
    u = np.asarray(u, float)
    if m == 0.0:
        return u.copy()
    if kind == "quadratic":
        return u + m * u * (u - 1.0)
    if kind == "cubic":
        t = 2.0 * u - 1.0
        return 0.5 * (t - m * (t ** 3 - t) * 0.5 + 1.0)
    raise ValueError(f"grading kind {kind!r} is not one of {KINDS}")


def edge_parameters(n: int, p: int, m: float = 0.0, kind: str = "quadratic") -> np.ndarray:
    """(n p + 1,) float, node parameters on an edge of n elements of order p, graded toward u = 0.

    Element vertices at g(e / n); inner nodes of each element equispaced between its vertices.
    """
    v = scaling(np.arange(n + 1) / n, m, kind)
    if p == 1:
        return v
    local = np.arange(p) / p                                   # (p,)
    s = v[:-1, None] + local[None, :] * np.diff(v)[:, None]    # (n, p)
    return np.append(s.ravel(), 1.0)


def first_layer(n: int, m: float, kind: str = "quadratic") -> float:
    """Relative thickness g(1/n) of the first element layer at the graded end (u = 0)."""
    return float(scaling(np.array(1.0 / n), m, kind))
