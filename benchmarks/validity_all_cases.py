"""Certified validity of the curved high-order meshes on every case, and the min scaled Jacobian.

    python benchmarks/validity_all_cases.py                 # 50 SynthAorta x n {1,2,4} x p {2,3,4}
    python benchmarks/validity_all_cases.py --cases 1-12 --n 1,2 --p 2 --floor 0.2
    python benchmarks/validity_all_cases.py --plain         # the curved mesh without the fallback
    python benchmarks/validity_all_cases.py --plain --cases 1-6 --n 2 --p 2,3 --no-extra

For each case the block structure is built once (default options, iso 0.1) and meshed at every
(n, p). Validity is the Bernstein certificate of det J (tubemesh.validity). Printed per case and
(n, p): "I/U" = certified invalid / uncertain elements (all others are certified valid) and the
min scaled Jacobian (tubemesh.quality: Gauss points, nodes, the certificate's refined samples),
marked "s" where blocks were softened (the fallback took over from the node optimisation);
then per (n, p) how many meshes the optimisation certified with the wall on the surface;
how far the wall strays from the surface between its interpolation points (tubemesh.wall_fidelity,
relative to the radius of each face's skeleton point);
then totals per (n, p) with the share of blocks the validity fallback touched and its largest
wall offset (distance of a wall node from the surface) relative to the case's largest radius;
then the demos (bundled csv) and the synthetic cases of tests/core/blockcases.py. With --plain
the totals also count "missed": certified invalid elements with det J > 0 at every Gauss point
and node, which the sampled test used before the certificate called valid. Never raises: a
failure is printed.
"""
import argparse
import glob
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
CASES = ROOT.parent / "shared" / "cases"
sys.path.insert(0, str(ROOT / "benchmarks"))
from _common import parse_range  # noqa: E402


def run_case(name, sk, ns, ps, stats, opts, plain=False):
    """Mesh one skeleton at every (n, p) with the mesh_blocks options opts (dict); print a row."""
    from tubemesh.mesher import mesh_blocks
    from tubemesh.pipeline import local_surface_and_blocks
    from tubemesh.quality import INVALID, element_quality, sampled_extremes
    from tubemesh.wall_fidelity import mesh_wall_deviation
    t0 = time.perf_counter()
    try:
        # in the skeleton's local frame, as tubemesh mesh and the filters work
        frame, surf, bs = local_surface_and_blocks(sk)
        r_max = float(sk.radii.max()) / frame.scale
    except Exception as exc:  # noqa: BLE001 - report, do not stop
        print(f"{name:24s} blocks FAILED: {str(exc)[:100]}")
        return
    tb = time.perf_counter() - t0
    cols = []
    for n in ns:
        for p in ps:
            t = time.perf_counter()
            try:
                rep = {}
                mesh = mesh_blocks(bs, surf, order=p, elements=n, report=rep, **opts)
                q = element_quality(mesh)
                strays = mesh_wall_deviation(mesh, surf, bs.block_point, sk.radii / frame.scale,
                                             opts.get("wall_nodes", "gauss-lobatto")).relative
                bad, sj = q.n_invalid, float(q.scaled_jacobian.min())
                inv, unc, nel = q.n_certified_invalid, q.n_uncertain, q.n_elements
                missed = int(((sampled_extremes(mesh.points, mesh.cells, p)[0] > 0) & (q.validity == INVALID)).sum()) \
                    if plain else 0
            except Exception as exc:  # noqa: BLE001
                bad, inv, unc, sj, nel, rep, missed, strays = -1, -1, -1, float("nan"), 0, {}, 0, np.zeros(0)
                print(f"  {name} n={n} p={p} FAILED: {str(exc)[:120]}")
            dt = time.perf_counter() - t
            s = stats.setdefault((n, p), {"bad": 0, "cases_bad": 0, "sj": [], "el": 0, "t": 0.0, "fail": 0,
                                          "off": [], "fb": 0, "nb": 0, "mv": 0, "wn": 0, "inv": 0, "unc": 0,
                                          "missed": 0, "opt_ok": 0, "opt_fail": 0, "p5": [], "med": [], "tt": [],
                                          "starts": {}, "stray": [], "stray_case": [], "stray_faces": 0})
            s["missed"] += missed
            s["stray"].append(float(np.nanmax(strays)) if len(strays) else 0.0)
            s["stray_case"].append(name)
            s["stray_faces"] += int((strays > 0.1).sum())
            # the node optimisation: certified everything with the wall on the surface, or the
            # softening fallback took over (if-needed)
            s["opt_ok"] += int(bad >= 0 and "optimise_rounds" in rep and "optimisation_failed" not in rep)
            s["opt_fail"] += int("optimisation_failed" in rep)
            if "optimise_start" in rep:
                s["starts"][rep["optimise_start"]] = s["starts"].get(rep["optimise_start"], 0) + 1
            if bad >= 0:
                s["p5"].append(float(np.percentile(q.scaled_jacobian, 5)))
                s["med"].append(float(np.median(q.scaled_jacobian)))
                s["tt"].append(dt)
            s["inv"] += max(inv, 0)
            s["unc"] += max(unc, 0)
            s["mv"] += rep.get("moved_wall_nodes", 0)
            s["wn"] += rep.get("wall_nodes", 0) or 1
            s["off"].append(rep.get("max_wall_offset", 0.0) / r_max)
            s["fb"] += rep.get("fallback_blocks", 0)
            s["nb"] += bs.n_blocks
            s["bad"] += max(bad, 0)
            s["cases_bad"] += bad != 0
            s["fail"] += bad < 0
            s["sj"].append(sj)
            s["el"] += nel
            s["t"] += dt
            # s: softened; r: certified from a later start than the first (core.py's starts)
            tag = "s" if "optimisation_failed" in rep or rep.get("fallback_blocks") else \
                "r" if rep.get("optimise_restarts") else " "
            cols.append(f"{inv:4d}/{unc:<3d} {sj:6.3f}{tag}")
    print(f"{name:24s} {bs.n_blocks:4d} blk {tb:5.2f}s | " + " | ".join(cols), flush=True)


def header(ns, ps):
    print(f"{'case':24s} {'':4s}     {'':6s} | " + " | ".join(f"n{n}p{p} I/U  minSJ" for n in ns for p in ps))


def totals(title, stats, ns, ps):
    print(f"--- {title}")
    for n in ns:
        for p in ps:
            s = stats.get((n, p))
            if not s:
                continue
            sj = np.array(s["sj"])
            print(f"n={n} p={p}: not certified valid {s['bad']:6d} / {s['el']:8d} (invalid {s['inv']}, uncertain "
                  f"{s['unc']}, missed by samples {s['missed']})  cases with any {s['cases_bad']:3d}"
                  f" (failed {s['fail']})  min SJ {np.nanmin(sj):6.3f}  median of case minima {np.nanmedian(sj):6.3f}"
                  f"  cases SJ<0.2 {(sj < 0.2).sum():3d}  mesh+quality {s['t']:6.1f} s"
                  f"  fallback blocks {100.0 * s['fb'] / max(s['nb'], 1):4.1f} %  wall offset / max r:"
                  f" max {np.max(s['off']):.3f} median {np.median(s['off']):.3f}"
                  f"  wall nodes moved {100.0 * s['mv'] / max(s['wn'], 1):4.1f} %")
            st = np.array(s["stray"])
            print(f"    wall between its interpolation points (tubemesh.wall_fidelity, / local radius): max "
                  f"{st.max():.3f} ({s['stray_case'][int(np.argmax(st))]}), median of case maxima {np.median(st):.4f}, "
                  f"faces > 0.1: {s['stray_faces']} in {(st > 0.1).sum()} cases")
            if s["p5"]:
                print(f"    optimisation: wall on the surface in {s['opt_ok']} meshes, softening fallback (if-needed) in "
                      f"{s['opt_fail']}; p5 of SJ: min {min(s['p5']):.3f} median {np.median(s['p5']):.3f}; median SJ: "
                      f"min {min(s['med']):.3f} median {np.median(s['med']):.3f}; seconds per mesh+quality: median "
                      f"{np.median(s['tt']):.1f} max {max(s['tt']):.1f}; certified from the start "
                      + ", ".join(f"{k} {v}" for k, v in sorted(s["starts"].items())))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--cases", default="", help="SynthAorta case numbers, e.g. 1-12 (default all)")
    ap.add_argument("--n", default="1,2,4")
    ap.add_argument("--p", default="2,3,4")
    ap.add_argument("--plain", action="store_true", help="the plain curved mesh (no optimisation, no fallback)")
    ap.add_argument("--fallback", default=None, help="mesh_blocks fallback: if-needed (default), always, never")
    ap.add_argument("--no-extra", action="store_true", help="skip the demo and synthetic cases")
    ap.add_argument("--no-aorta", action="store_true")
    ap.add_argument("--core-turn", type=float, default=None, help="mesh_blocks core_turn (default: its default)")
    ap.add_argument("--floor", type=float, default=None, help="mesh_blocks quality_floor (default: its default)")
    ap.add_argument("--optimise-below", type=float, default=None,
                    help="mesh_blocks optimise_below (default: its default)")
    a = ap.parse_args()
    ns, ps = parse_range(a.n, [1, 2, 4]), parse_range(a.p, [2, 3, 4])
    opts = {k: v for k, v in (("quality_floor", a.floor), ("fallback", a.fallback), ("core_turn", a.core_turn),
                              ("optimise_below", a.optimise_below))
            if v is not None}
    if a.plain:
        opts["optimise"] = False
    from tubemesh.vtkio.skeleton_io import read_skeleton
    header(ns, ps)
    if not a.no_aorta:
        files = sorted(glob.glob(str(CASES / "synthaorta" / "aorta_*_skeleton.vtp")))
        want = set(parse_range(a.cases, []))
        stats = {}
        for f in files:
            k = int(Path(f).name.split("_")[1])
            if want and k not in want:
                continue
            run_case(Path(f).name[:9], read_skeleton(f), ns, ps, stats, opts, a.plain)
        totals("SynthAorta", stats, ns, ps)
    if not a.no_extra:
        stats = {}
        sys.path.insert(0, str(ROOT / "tests" / "core"))
        from blockcases import CASES as SYN
        for name in ("aorta_demo", "bifurcation_demo"):
            run_case(name, read_skeleton(ROOT / "tubemesh" / "data" / f"{name}.csv"), ns, ps, stats, opts,
                     a.plain)
        for name, make in SYN.items():
            run_case(name, make(), ns, ps, stats, opts, a.plain)
        totals("demo + synthetic", stats, ns, ps)


if __name__ == "__main__":
    main()
