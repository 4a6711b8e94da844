"""Boundary self-intersections (walls crossing between nodes) on every case, and their cost.

    python benchmarks/self_intersections_all_cases.py                  # 50 SynthAorta + iliac, n 1,2, s 4
    python benchmarks/self_intersections_all_cases.py --cases 1-5 --n 1,2,4 --samples 4,8

Each skeleton is meshed once per n at order 2 (tubemesh.pipeline.mesh_skeleton, default options)
and checked with tubemesh.intersections.self_intersections at each sample count s. Printed per case:
boundary quads, crossing quad pairs, check seconds and chord error (distance flat -> curved), and
the crossing block pairs with their skeleton points. Then the totals and the check time relative
to the meshing time, measured side by side. Never raises: a failure is printed.
"""
import argparse
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
CASES = ROOT.parent / "shared" / "cases"
sys.path.insert(0, str(ROOT / "benchmarks"))
from _common import parse_range  # noqa: E402


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--cases", default="1-50")
    ap.add_argument("--n", default="1,2", help="elements per block edge")
    ap.add_argument("--samples", default="4", help="sub-intervals per quad edge")
    ap.add_argument("--order", type=int, default=2)
    args = ap.parse_args(argv)
    from tubemesh.intersections import self_intersections
    from tubemesh.pipeline import mesh_skeleton
    from tubemesh.vtkio.skeleton_io import read_skeleton
    ns, ss = parse_range(args.n), parse_range(args.samples)
    items = [(f"aorta_{c:03d}", CASES / "synthaorta" / f"aorta_{c:03d}_skeleton.vtp") for c in parse_range(args.cases)]
    items.append(("iliac_vmtk", CASES / "iliac_bifurcation_vmtk" / "aorta-centerline.vtp"))
    tot = {}
    for name, path in items:
        if not path.exists():
            print(f"{name:12s} missing ({path})")
            continue
        sk = read_skeleton(path)
        for n in ns:
            t = time.perf_counter()
            try:
                mesh, bs, _, _ = mesh_skeleton(sk, order=args.order, elements=n)
            except Exception as exc:  # noqa: BLE001 - report, do not stop
                print(f"{name:12s} n={n} mesh FAILED: {str(exc)[:100]}")
                continue
            tm = time.perf_counter() - t
            for s in ss:
                t = time.perf_counter()
                r = self_intersections(mesh, samples=s, blocks=bs)
                tc = time.perf_counter() - t
                d = tot.setdefault((n, s), {"cases": 0, "crossing": 0, "pairs": 0, "t": 0.0, "tm": 0.0, "tmax": 0.0,
                                            "qmax": 0})
                d["cases"] += 1
                d["crossing"] += r.count > 0
                d["pairs"] += r.count
                d["t"] += tc
                d["tm"] += tm
                d["tmax"] = max(d["tmax"], tc)
                d["qmax"] = max(d["qmax"], len(mesh.boundary_faces))
                where = ""
                if r.count:
                    where = " | " + "; ".join(
                        f"blocks {a}/{b} (skeleton points {bs.block_point[a]}/{bs.block_point[b]}) x{k} "
                        f"at ({x[0]:.1f}, {x[1]:.1f}, {x[2]:.1f})" for a, b, k, x in r.block_pairs())
                print(f"{name:12s} n={n} s={s} quads {len(mesh.boundary_faces):6d} crossings {r.count:4d} "
                      f"check {tc * 1e3:7.1f} ms (mesh {tm:5.2f} s) chord {r.chord_error:.3g}{where}", flush=True)
    print("\ntotals: n s | cases with crossings / cases | quad pairs | check total, max s | check / mesh time")
    for (n, s), d in sorted(tot.items()):
        print(f"  n={n} s={s} | {d['crossing']:3d} / {d['cases']:3d} | {d['pairs']:5d} | {d['t']:.2f} s, "
              f"{d['tmax']:.3f} s (max {d['qmax']} quads) | {d['t'] / max(d['tm'], 1e-12):.3f}")


if __name__ == "__main__":
    main()
