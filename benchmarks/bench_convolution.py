"""Evaluations per second of f + grad f of the convolution surface, culled vs naive.

10^5 points near the SynthAorta case 1 surface (random points of the skeleton edges, moved
along a random direction perpendicular to the edge by 0.8-1.2 times the local radius), iso 0.1.
Prints points/s of ConvolutionSurface.value_and_gradient (grid culling) and of
naive_value_and_gradient (every segment's quadrature at every point), measured in the same run,
their ratio, and the largest difference between the two. The naive cost grows with the number of
segments, the culled one does not: the run is repeated on the same skeleton with every edge split
into 4 (--refine), and the ideal ratio (segments / segments whose support holds the point) is
printed next to the measured one.

    python benchmarks/bench_convolution.py [--n 100000] [--threads 2] [--repeat 3] [--iso 0.1]
"""
from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
CASE = ROOT.parent / "shared" / "cases" / "synthaorta" / "aorta_001_skeleton.vtp"
sys.path.insert(0, str(ROOT))

from tubemesh.convolution import ConvolutionSurface  # noqa: E402


def points_near_surface(skeleton, n, seed=0):
    """(n, 3) points at 0.8-1.2 r from random points of the skeleton edges."""
    rng = np.random.default_rng(seed)
    e = skeleton.edges
    a, b = skeleton.points[e[:, 0]], skeleton.points[e[:, 1]]
    L = np.linalg.norm(b - a, axis=1)
    k = rng.choice(len(e), size=n, p=L / L.sum())
    s = rng.uniform(0, 1, n)
    t = (b - a)[k] / L[k, None]
    c = a[k] + s[:, None] * (b - a)[k]
    r = skeleton.radii[e[k, 0]] * (1 - s) + skeleton.radii[e[k, 1]] * s
    v = rng.normal(size=(n, 3))
    v -= np.einsum("ij,ij->i", v, t)[:, None] * t
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    return c + v * (r * rng.uniform(0.8, 1.2, n))[:, None]


def refined(skeleton, k):
    """The same polyline with every edge split into k (radii linear): k times more segments."""
    from tubemesh.skeleton import Skeleton
    e = skeleton.edges
    t = np.arange(1, k) / k
    a, b = skeleton.points[e[:, 0]], skeleton.points[e[:, 1]]
    ra, rb = skeleton.radii[e[:, 0]], skeleton.radii[e[:, 1]]
    new_p = (a[:, None] + t[None, :, None] * (b - a)[:, None]).reshape(-1, 3)
    new_r = (ra[:, None] + t[None] * (rb - ra)[:, None]).ravel()
    n = skeleton.n_points
    ids = (n + np.arange(len(e) * (k - 1))).reshape(len(e), k - 1)
    chain = np.c_[e[:, :1], ids, e[:, 1:]]
    edges = np.stack([chain[:, :-1], chain[:, 1:]], -1).reshape(-1, 2)
    return Skeleton(np.r_[skeleton.points, new_p], np.r_[skeleton.radii, new_r], edges, name=f"{skeleton.name}x{k}")


def rate(fn, x, repeat):
    best = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn(x)
        best = min(best, time.perf_counter() - t0)
    return len(x) / best, best, out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=100_000)
    ap.add_argument("--threads", type=int, default=min(2, os.cpu_count() or 1))
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--iso", type=float, default=0.1)
    ap.add_argument("--order", type=int, default=10)
    ap.add_argument("--refine", type=int, nargs="+", default=[1, 4],
                    help="also run on the skeleton with every edge split into k (more segments)")
    args = ap.parse_args(argv)
    if not CASE.exists():
        print(f"SKIP: case data not found at {CASE}")
        return 0
    from tubemesh.vtkio.skeleton_io import read_skeleton
    sk = read_skeleton(CASE)
    x = points_near_surface(sk, args.n)
    print(f"SynthAorta case 1, {args.n} points near the wall, iso {args.iso}, CC order {args.order}; "
          f"best of {args.repeat} runs")
    print("| skeleton | segments | candidates/pt | supporting/pt | threads | culled points/s | naive points/s "
          "| speed-up | ceiling (segments / supporting) | max rel. diff |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for k in args.refine:
        skk = sk if k == 1 else refined(sk, k)
        cs = ConvolutionSurface(skk, iso=args.iso, quadrature_order=args.order)
        pi, si = cs.candidate_pairs(x)
        support = len(cs._pairs(x, pi, si)[0]) / args.n
        for threads in sorted({1, args.threads}):
            cs.n_threads = threads
            rc, tc, (fc, gc) = rate(cs.value_and_gradient, x, args.repeat)
            rn, tn, (fn, gn) = rate(cs.naive_value_and_gradient, x, max(1, args.repeat - 2))
            err = max(np.abs(fc - fn).max() / np.abs(fn).max(), np.abs(gc - gn).max() / np.abs(gn).max())
            m = len(cs.seg_a)
            print(f"| {skk.name} | {m} | {len(pi) / args.n:.2f} | {support:.2f} | {threads} | {rc:,.0f} | "
                  f"{rn:,.0f} | {rc / rn:.1f}x | {m / support:.1f}x | {err:.1e} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
