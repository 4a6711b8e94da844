"""Univariate Bernstein (Bezier) tables for tensor polynomials on [0, 1]^3 (numpy only).

A polynomial of degree d on [0, 1] is f(t) = sum_k b_k B_k(t), B_k = C(d, k) t^k (1 - t)^(d - k).
Its coefficients bound it: min b <= f <= max b on [0, 1], and b_0 = f(0), b_d = f(1). On a
tensor cube the same holds with the (d + 1)^3 coefficients b_abc, and the corner coefficients are
the values at the corners. The tables here act on one tensor axis at a time:

- ``from_samples(d)``: (d+1, d+1) M with b = M f(t), t = ``sample_nodes(d)``. The samples are
  taken at Chebyshev-Lobatto points (0 and 1 included): the coefficients do not depend on where
  f is sampled, but the inverse collocation matrix is 3x (d = 8) to 6x (d = 11) smaller in the
  inf-norm than at equispaced points, and rounding is amplified by that norm per axis.
- ``split(d)``: (2, d+1, d+1) L, R with b_left = L b, b_right = R b, the exact coefficients of f
  on [0, 1/2] and [1/2, 1] re-parametrised to [0, 1] (de Casteljau at t = 1/2).
"""
from __future__ import annotations

from functools import lru_cache
from math import comb

import numpy as np


@lru_cache(maxsize=32)
def sample_nodes(d: int) -> np.ndarray:
    """(d + 1,) float, Chebyshev-Lobatto points on [0, 1] (ascending, 0 and 1 included)."""
    if d == 0:
        return np.array([0.5])
    t = 0.5 - 0.5 * np.cos(np.pi * np.arange(d + 1) / d)
    t[0], t[-1] = 0.0, 1.0
    t.setflags(write=False)
    return t


def bernstein_basis(d: int, t: np.ndarray) -> np.ndarray:
    """(m, d + 1) float, B_k(t_s) for the degree-d Bernstein basis at t (m,)."""
    t = np.asarray(t, float).reshape(-1, 1)
    k = np.arange(d + 1)
    binom = np.array([comb(d, int(i)) for i in k], float)
    return binom * t ** k * (1.0 - t) ** (d - k)


@lru_cache(maxsize=32)
def from_samples(d: int) -> np.ndarray:
    """(d + 1, d + 1) float M: Bernstein coefficients b = M @ f(sample_nodes(d)) (read-only)."""
    M = np.linalg.inv(bernstein_basis(d, sample_nodes(d)))
    M.setflags(write=False)
    return M


@lru_cache(maxsize=32)
def split(d: int) -> np.ndarray:
    """(2, d + 1, d + 1) float [L, R]: coefficients on the halves [0, 1/2] and [1/2, 1].

    L_ik = C(i, k) / 2^i (k <= i), R_ik = C(d - i, k - i) / 2^(d - i) (k >= i); all entries are
    non-negative and each row sums to 1, so a split adds no more than one rounding per entry.
    """
    n = d + 1
    LR = np.zeros((2, n, n))
    for i in range(n):                       # (d + 1)^2 <= 324 scalars, built once per degree
        for k in range(i + 1):
            LR[0, i, k] = comb(i, k) / 2.0 ** i
        for k in range(i, n):
            LR[1, i, k] = comb(d - i, k - i) / 2.0 ** (d - i)
    LR.setflags(write=False)
    return LR


def along(A: np.ndarray, X: np.ndarray, axis: int) -> np.ndarray:
    """Apply A (m, q) to axis 0, 1 or 2 (length q) of X (a, b, c, ...) by one matmul; trailing
    axes (e.g. xyz, elements) are a contiguous batch."""
    sh = X.shape
    if axis == 0:
        return (A @ X.reshape(sh[0], -1)).reshape((len(A),) + sh[1:])
    if axis == 1:
        return (A @ X.reshape(sh[0], sh[1], -1)).reshape(sh[:1] + (len(A),) + sh[2:])
    return (A @ X.reshape(sh[0] * sh[1], sh[2], -1)).reshape(sh[:2] + (len(A),) + sh[3:])


def per_axis(A: np.ndarray, X: np.ndarray) -> np.ndarray:
    """The same (n, n) matrix A applied to each of the leading three axes of X (n, n, n, ...)."""
    return along(A, along(A, along(A, X, 0), 1), 2)


def to_bernstein(samples: np.ndarray) -> np.ndarray:
    """(n, n, n, ...) values on the sample_nodes(n - 1)^3 grid -> (n, n, n, ...) coefficients
    (the leading three axes transformed; trailing axes, e.g. elements, are a batch)."""
    return per_axis(from_samples(samples.shape[0] - 1), samples)


def split_octants(B: np.ndarray) -> np.ndarray:
    """(m, n, n, n) coefficients on boxes -> (m, 8, n, n, n) on their octants.

    Octant c = 4 h0 + 2 h1 + h2 takes half h_a (0 low, 1 high) along tensor axis a + 1 of B.
    """
    m, n = B.shape[0], B.shape[-1]
    LR = split(n - 1)
    C = np.einsum("hab,mbcd->mhacd", LR, B, optimize=True)                       # axis 1
    C = np.einsum("hab,mgcbd->mghcad", LR, C, optimize=True).reshape(m, 4, n, n, n)   # axis 2
    C = np.einsum("hab,mgcdb->mghcda", LR, C, optimize=True).reshape(m, 8, n, n, n)   # axis 3
    return C
