"""How much the extracted skeleton changes under input changes that should not matter.

For SynthAorta cases 1-3 (boundary of aorta_00k_reference_ref4.vtu vs the authors'
aorta_00k_skeleton.vtp) and the VMTK iliac surface (aorta-surface.vtp vs aorta-centerline.vtp),
runs :func:`tubemesh.extraction.skeleton_from_triangles` on

- ``base``      the surface as read,
- ``flip5``     5 % of the quad pairs split along the other diagonal (pairs of triangles that
                share their longest edge and are nearly coplanar: the surfaces come from quads),
- ``flip20``    20 % of them,
- ``permute``   vertices, faces and the vertex order inside each face randomly permuted,
- ``jitter``    vertices moved randomly by 1e-3 of the mean edge length,
- ``vtk92``     the triangulation Debian's VTK 9.2 gives for the same file (if saved, see below),
                itself permuted per seed,

over several seeds and prints min / median / max of the mean distance (local radii of the
reference) and of the mean relative radius error, the topology counts (junctions/endpoints
seen, with their frequency) and the seconds per extraction.

    python benchmarks/skeleton_sensitivity.py [--seeds 10] [--cases 001,002,003,iliac]

The vtk92 rows need the VTK 9.2 triangulation saved once with Debian's python
(``/usr/bin/python3 benchmarks/skeleton_sensitivity.py --dump-vtk92 DIR``) and
``--vtk92 DIR`` here; without it they are skipped.
"""
from __future__ import annotations

import argparse
import sys
import time
from collections import Counter
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
CASES_DIR = ROOT.parent / "shared" / "cases"


def case_files(name):
    """(surface path, reference skeleton path) of a case name ('001'.. or 'iliac')."""
    if name == "iliac":
        d = CASES_DIR / "iliac_bifurcation_vmtk"
        return d / "aorta-surface.vtp", d / "aorta-centerline.vtp"
    d = CASES_DIR / "synthaorta"
    return d / f"aorta_{name}_reference_ref4.vtu", d / f"aorta_{name}_skeleton.vtp"


def compare(sk, ref, n=20):
    """(mean distance / local radius, mean relative radius error) of sk's points to ref
    (same as tests/filters/test_skeleton_from_surface.compare)."""
    t = np.linspace(0, 1, n)[:, None, None]
    a, b = ref.edges[:, 0], ref.edges[:, 1]
    pts = (ref.points[a][None] * (1 - t) + ref.points[b][None] * t).reshape(-1, 3)
    rad = (ref.radii[a][None] * (1 - t[..., 0]) + ref.radii[b][None] * t[..., 0]).reshape(-1)
    d, i = cKDTree(pts).query(sk.points)
    return float(np.mean(d / rad[i])), float(np.mean(np.abs(sk.radii - rad[i]) / rad[i]))


# ------------------------------------------------------------------------- perturbations
def quad_pairs(v, f, max_angle=20.0):
    """Pairs of triangles forming a planar-ish convex quad: both share their longest edge
    (a quad's diagonal) and their normals differ by < max_angle degrees.
    Returns (p, 2) int triangle indices and (p, 2) int the shared edge's vertices."""
    f = np.asarray(f, np.int64)
    m = len(f)
    he = np.stack([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]], 1)  # (m, 3, 2)
    ln = np.linalg.norm(v[he[..., 1]] - v[he[..., 0]], axis=2)
    longest = np.sort(he[np.arange(m), np.argmax(ln, 1)], axis=1)  # (m, 2)
    key = longest[:, 0] * (len(v) + 1) + longest[:, 1]
    _, inv, counts = np.unique(key, return_inverse=True, return_counts=True)
    inv = inv.reshape(-1)
    two = np.flatnonzero(counts[inv] == 2)  # triangles whose longest edge is shared by exactly two
    two = two[np.argsort(inv[two], kind="stable")]
    t = two.reshape(-1, 2)
    nrm = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    nrm /= np.maximum(np.linalg.norm(nrm, axis=1, keepdims=True), 1e-300)
    cosang = np.einsum("ij,ij->i", nrm[t[:, 0]], nrm[t[:, 1]])
    ok = cosang > np.cos(np.radians(max_angle))
    return t[ok], longest[t[ok, 0]]


def flip_diagonals(v, f, fraction, rng):
    """Split a random `fraction` of the quad pairs along their other diagonal (orientation kept)."""
    f = np.array(f, np.int64)
    pairs, edge = quad_pairs(v, f)
    pick = rng.choice(len(pairs), int(round(fraction * len(pairs))), replace=False)
    for (t1, t2), (a, b) in zip(pairs[pick], edge[pick]):
        # orient t1 as (a, b, c) with a -> b, t2 then is (b, a, d)
        tri = f[t1]
        k = int(np.flatnonzero(tri == a)[0])
        if tri[(k + 1) % 3] != b:
            a, b = b, a
            k = int(np.flatnonzero(tri == a)[0])
        c = tri[(k + 2) % 3]
        d = int(np.setdiff1d(f[t2], [a, b])[0])
        f[t1] = (a, d, c)
        f[t2] = (d, b, c)
    return f, len(pairs), len(pick)


def permute(v, f, rng):
    """Random vertex order, face order and cyclic rotation of each face (orientation kept)."""
    pv = rng.permutation(len(v))
    inv = np.empty_like(pv)
    inv[pv] = np.arange(len(pv))
    f2 = inv[np.asarray(f)][rng.permutation(len(f))]
    rot = rng.integers(0, 3, len(f2))
    idx = (np.arange(3)[None, :] + rot[:, None]) % 3
    return v[pv], np.take_along_axis(f2, idx, 1)


def jitter(v, f, rng, amount=1e-3):
    e = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    h = float(np.linalg.norm(v[e[:, 0]] - v[e[:, 1]], axis=1).mean())
    return v + rng.normal(size=v.shape) * amount * h / np.sqrt(3), f


# ----------------------------------------------------------------------------- running
def run(v, f, ref, options=None):
    from tubemesh.extraction import skeleton_from_triangles
    t0 = time.perf_counter()
    try:
        sk = skeleton_from_triangles(v, f, options)
    except Exception as exc:  # noqa: BLE001 - a failure is a result here
        return dict(dist=np.nan, rad=np.nan, topo=f"error {type(exc).__name__}", sec=time.perf_counter() - t0)
    sec = time.perf_counter() - t0
    d, r = compare(sk, ref)
    return dict(dist=d, rad=r, topo=f"{len(sk.junctions)}/{len(sk.endpoints)}", sec=sec)


def summarise(label, rows):
    d = np.array([r["dist"] for r in rows])
    e = np.array([r["rad"] for r in rows])
    topo = Counter(r["topo"] for r in rows)
    sec = np.median([r["sec"] for r in rows])
    fmt = lambda a: "%.3f %.3f %.3f" % (np.nanmin(a), np.nanmedian(a), np.nanmax(a)) if np.isfinite(a).any() else "  -  "
    print(f"{label:16s} n={len(rows):2d}  dist {fmt(d)}  rad {fmt(e)}  "
          f"topo {' '.join(f'{k}x{v}' for k, v in sorted(topo.items()))}  {sec:.2f} s", flush=True)
    return d


def dump_vtk92(out):
    from tubemesh.vtkio.surface_io import load_triangles
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    for c in ("001", "002", "003", "iliac"):
        v, f = load_triangles(case_files(c)[0], 0)
        np.save(out / f"v_{c}.npy", v)
        np.save(out / f"f_{c}.npy", f)
        print(c, v.shape, f.shape)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--cases", default="001,002,003,iliac")
    ap.add_argument("--kinds", default="base,flip5,flip20,permute,jitter,vtk92")
    ap.add_argument("--vtk92", default=None, help="folder with v_<case>.npy, f_<case>.npy from VTK 9.2")
    ap.add_argument("--dump-vtk92", default=None, help="save this VTK's triangulation into the folder")
    a = ap.parse_args(argv)
    if a.dump_vtk92:
        return dump_vtk92(a.dump_vtk92)
    from tubemesh.vtkio.skeleton_io import read_skeleton
    from tubemesh.vtkio.surface_io import load_triangles
    kinds = a.kinds.split(",")
    worst = []
    for c in a.cases.split(","):
        surf, refp = case_files(c)
        if not surf.exists():
            print(f"{c}: no case data at {surf}, skipped")
            continue
        v, f = load_triangles(surf, 0)
        ref = read_skeleton(refp)
        npairs = len(quad_pairs(v, f)[0])
        print(f"--- {c}: {len(v)} vertices, {len(f)} triangles, {npairs} quad pairs")
        for kind in kinds:
            rows = []
            if kind == "base":
                rows.append(run(v, f, ref))
            elif kind == "vtk92":
                if a.vtk92 is None or not (Path(a.vtk92) / f"v_{c}.npy").exists():
                    continue
                v92, f92 = np.load(Path(a.vtk92) / f"v_{c}.npy"), np.load(Path(a.vtk92) / f"f_{c}.npy")
                rows.append(run(v92, f92, ref))
                for s in range(1, a.seeds):
                    rows.append(run(*permute(v92, f92, np.random.default_rng(s)), ref))
            else:
                for s in range(a.seeds):
                    rng = np.random.default_rng(1000 * s + 7)
                    if kind == "flip5":
                        vv, ff = v, flip_diagonals(v, f, 0.05, rng)[0]
                    elif kind == "flip20":
                        vv, ff = v, flip_diagonals(v, f, 0.20, rng)[0]
                    elif kind == "permute":
                        vv, ff = permute(v, f, rng)
                    elif kind == "jitter":
                        vv, ff = jitter(v, f, rng)
                    else:
                        raise SystemExit(f"unknown kind {kind}")
                    rows.append(run(vv, ff, ref))
            d = summarise(f"{c} {kind}", rows)
            worst.append(np.nanmax(d) if np.isfinite(d).any() else np.inf)
    if worst:
        print(f"worst mean distance over all rows: {max(worst):.3f} local radii")


if __name__ == "__main__":
    main()
