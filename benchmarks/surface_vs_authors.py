"""Distance from the authors' SynthAorta wall nodes to our convolution iso-surface.

For cases 1-3: the boundary nodes of aorta_00N_reference_ref4.vtu (linear hexes; nodes of the
faces that belong to one cell only), without cap nodes (within 1.05 r of a skeleton endpoint),
are projected onto {f = C} of ConvolutionSurface(aorta_00N_skeleton.vtp). The distance is the
length of the projection (Newton path, nearly along the normal) divided by the local radius
(radius of the closest point of the closest skeleton edge, linear between the edge's point
radii). Prints mean / median / p95 / max per (iso, branch_radius) and case, and the signed mean
(+ = the authors' wall is outside our surface).

    python benchmarks/surface_vs_authors.py [--iso 0.01 0.1 1] [--cases 1 2 3]

Measured (2026-12-14, ref4 meshes, 2603-2604 wall nodes per case), |distance| / r:

    iso  branch radius  mean         median       p95            max
    0.01 own            3.1-3.2 %    1.5-1.6 %    11.0-11.9 %    16-20 %
    0.05 own            2.9 %        1.3-1.5 %    10.4-11.0 %    16-20 %
    0.1  own            2.8 %        1.1-1.4 %    10.2-10.5 %    16-20 %   <- default
    0.3  own            3.1-3.6 %    1.1-2.1 %    10.6-11.7 %    20-31 %
    1    own            11.8-12.9 %  4.5-4.9 %    43-52 %        114-126 %
    0.1  linear         8.2-8.7 %    1.3-1.8 %    42-45 %        67-93 %
    1    linear         24-26 %      5.7-6.3 %    102-114 %      189-217 %

The signed mean is negative everywhere (our surface bulges outside the authors' wall at the
junctions). Cases 1-3, iso 0.1, own: nodes more than 3 junction radii from a junction: mean 0.9-1.0 %,
p95 3.7-4.5 %; within 1-2 junction radii: mean 4.3-4.5 %, p95 12-14 %, max 16-20 %. At an endpoint plane our
surface has radius 0.90-0.92 r (the field of a half-line is half that of a line); the authors'
wall nodes there sit at a median 0.93 r, so they do not extend the skeleton either.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
CASES = ROOT.parent / "shared" / "cases" / "synthaorta"
sys.path.insert(0, str(ROOT))

from tubemesh.convolution import ConvolutionSurface  # noqa: E402

HEX_FACES = np.array([[0, 3, 2, 1], [4, 5, 6, 7], [0, 1, 5, 4], [1, 2, 6, 5], [2, 3, 7, 6], [3, 0, 4, 7]])


def wall_nodes(vtu_path, skeleton):
    """(k, 3) boundary nodes of a linear hex VTU, cap nodes removed."""
    from tubemesh.vtkio.arrays import cells_of, points_of
    from tubemesh.vtkio.hexmesh import read_vtu
    grid = read_vtu(vtu_path)
    pts = points_of(grid)
    off, conn = cells_of(grid.GetCells())
    cells = conn.reshape(-1, 8)
    faces = cells[:, HEX_FACES].reshape(-1, 4)
    _, inv, cnt = np.unique(np.sort(faces, axis=1), axis=0, return_inverse=True, return_counts=True)
    bnodes = np.unique(faces[cnt[inv.ravel()] == 1])
    x = pts[bnodes]
    ends = skeleton.endpoints
    d = np.linalg.norm(x[:, None, :] - skeleton.points[ends][None], axis=2)
    cap = (d < 1.05 * skeleton.radii[ends][None]).any(axis=1)
    return x[~cap]


def local_radius(skeleton, x):
    """Radius (linear between point radii) at the closest point of the closest edge, (n,)."""
    e = skeleton.edges
    a, b = skeleton.points[e[:, 0]], skeleton.points[e[:, 1]]
    ab = b - a
    w = x[:, None, :] - a[None]
    s = np.clip(np.einsum("nmk,mk->nm", w, ab) / np.einsum("mk,mk->m", ab, ab), 0, 1)
    d = np.linalg.norm(w - s[..., None] * ab[None], axis=2)
    k = d.argmin(axis=1)
    sk = s[np.arange(len(x)), k]
    r = skeleton.radii[e[k, 0]] * (1 - sk) + skeleton.radii[e[k, 1]] * sk
    return r, d[np.arange(len(x)), k]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--iso", type=float, nargs="+", default=[0.01, 0.05, 0.1, 0.3, 1.0])
    ap.add_argument("--cases", type=int, nargs="+", default=[1, 2, 3])
    ap.add_argument("--conventions", nargs="+", default=["own", "linear"])
    args = ap.parse_args(argv)
    if not CASES.exists():
        print(f"SKIP: case data not found at {CASES}")
        return 0
    from tubemesh.vtkio.skeleton_io import read_skeleton
    data = []
    for c in args.cases:
        sk = read_skeleton(CASES / f"aorta_{c:03d}_skeleton.vtp")
        x = wall_nodes(CASES / f"aorta_{c:03d}_reference_ref4.vtu", sk)
        r, dax = local_radius(sk, x)
        data.append((c, sk, x, r))
        q = np.percentile(dax / r, [5, 50, 95])
        print(f"case {c}: {len(x)} wall nodes; authors' distance to axis / r: p5 {q[0]:.3f} "
              f"median {q[1]:.3f} p95 {q[2]:.3f}")
    print()
    print("| iso C | branch radius | case | mean | median | p95 | max | signed mean | not converged |")
    print("|---|---|---|---|---|---|---|---|---|")
    for iso in args.iso:
        for conv in args.conventions:
            for c, sk, x, r in data:
                cs = ConvolutionSurface(sk, iso=iso, branch_radius=conv)
                pr = cs.project_to_surface(x, max_iter=60, strict=False)
                dist = np.linalg.norm(pr.points - x, axis=1) / r
                sign = np.where(cs.value(x) > iso, -1.0, 1.0)  # inside ours -> authors' wall inside
                ok = pr.converged
                rel = dist[ok]
                print(f"| {iso:g} | {conv} | {c} | {100 * rel.mean():.2f} % | {100 * np.median(rel):.2f} % | "
                      f"{100 * np.percentile(rel, 95):.2f} % | {100 * rel.max():.1f} % | "
                      f"{100 * (sign * dist)[ok].mean():+.2f} % | {int((~ok).sum())} |")
    print()
    iso = 0.1 if 0.1 in args.iso else args.iso[0]
    print(f"Distance by how far the node is from the nearest junction (in junction radii), iso {iso:g}, own:")
    print("| case | band | nodes | mean | p95 | max |")
    print("|---|---|---|---|---|---|")
    for c, sk, x, r in data:
        cs = ConvolutionSurface(sk, iso=iso, branch_radius="own")
        pr = cs.project_to_surface(x, max_iter=60, strict=False)
        dist = np.linalg.norm(pr.points - x, axis=1) / r
        J = sk.junctions
        dj = np.linalg.norm(x[:, None] - sk.points[J][None], axis=2) / sk.radii[J][None]
        dj = dj.min(axis=1)
        for lo, hi in [(0, 1), (1, 2), (2, 3), (3, np.inf)]:
            m = (dj >= lo) & (dj < hi) & pr.converged
            if m.any():
                print(f"| {c} | [{lo}, {hi}) | {m.sum()} | {100 * dist[m].mean():.2f} % | "
                      f"{100 * np.percentile(dist[m], 95):.2f} % | {100 * dist[m].max():.1f} % |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
