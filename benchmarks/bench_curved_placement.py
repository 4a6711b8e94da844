"""Opt-in curved placement of interior block vertices (builder option curved_placement) side by side.

    python benchmarks/bench_curved_placement.py [--step 3]     # SynthAorta 1, 1+step, ... (~1-3 min)

Per case: block_structure seconds without / with the option (best of 2), and the invalid curved
blocks of the order-2 mesh at 2 elements per block edge without the mesher's validity fallback
(what the fallback would have to soften); then totals and the ratio of the mean times. Prints a
note and exits 0 when the case data (../shared/cases/synthaorta) are absent.
"""
import argparse
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
SYNTH = ROOT.parent / "shared" / "cases" / "synthaorta"


def invalid_curved_blocks(bs, surf):
    from tubemesh.mesher import mesh_blocks
    from tubemesh.quality import element_quality
    try:
        mesh = mesh_blocks(bs, surf, order=2, elements=2, optimise=False)
    except Exception:  # noqa: BLE001 - a node that cannot be placed: counted apart
        return None
    q = element_quality(mesh)
    return len(np.unique(mesh.cell_data["BlockId"][~q.valid]))


def main(argv=None):
    from tubemesh.pipeline import block_structure, convolution_surface
    from tubemesh.vtkio.skeleton_io import read_skeleton
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--step", type=int, default=3, help="every step-th SynthAorta case (default 3: 17 cases)")
    args = ap.parse_args(argv)
    if not SYNTH.is_dir():
        print(f"case data not found ({SYNTH}); nothing to measure")
        return 0
    rows = []
    for c in range(1, 51, args.step):
        sk = read_skeleton(SYNTH / f"aorta_{c:03d}_skeleton.vtp")
        surf = convolution_surface(sk)
        t = {}
        for key, opt in (("plain", None), ("curved", {})):
            best = np.inf
            for _ in range(2):
                t0 = time.perf_counter()
                bs = block_structure(sk, surf, curved_placement=opt)
                best = min(best, time.perf_counter() - t0)
            t[key] = (best, invalid_curved_blocks(bs, surf), bs.corner_scaled_jacobian().min())
        rows.append(t)
        print(f"aorta_{c:03d}: plain {t['plain'][0]:.2f} s, {t['plain'][1]} invalid curved blocks, min block SJ "
              f"{t['plain'][2]:.3f} | curved {t['curved'][0]:.2f} s, {t['curved'][1]}, {t['curved'][2]:.3f}", flush=True)
    for key in ("plain", "curved"):
        inv = [r[key][1] for r in rows if r[key][1] is not None]
        print(f"{key:7s}: mean {np.mean([r[key][0] for r in rows]):.2f} s (max {max(r[key][0] for r in rows):.2f}), "
              f"invalid curved blocks {sum(inv)} ({sum(r[key][1] is None for r in rows)} meshes failed), "
              f"min block SJ {min(r[key][2] for r in rows):.3f}")
    print(f"time ratio curved / plain: {np.mean([r['curved'][0] for r in rows]) / np.mean([r['plain'][0] for r in rows]):.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
