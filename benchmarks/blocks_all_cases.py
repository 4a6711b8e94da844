"""Block structures of every case: blocks, minimum corner scaled Jacobian, seconds.

    python benchmarks/blocks_all_cases.py            # all 50 SynthAorta + VMTK + DBihar
"""
import glob
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
CASES = ROOT.parent / "shared" / "cases"


def main():
    from tubemesh.pipeline import block_structure
    from tubemesh.vtkio.skeleton_io import read_skeleton
    files = sorted(glob.glob(str(CASES / "synthaorta" / "aorta_*_skeleton.vtp")))
    files += [str(CASES / "iliac_bifurcation_vmtk" / "aorta-centerline.vtp"),
              str(CASES / "coronary_centerline_dbihar" / "227A_Centreline.vtk"),
              str(CASES / "coronary_centerline_dbihar" / "721A_Centreline.vtk")]
    rows = []
    for f in files:
        if not Path(f).exists():
            continue
        sk = read_skeleton(f)
        t = time.perf_counter()
        try:
            bs = block_structure(sk)
            rows.append((Path(f).name, bs.n_blocks, float(bs.corner_scaled_jacobian().min()), time.perf_counter() - t, ""))
        except Exception as exc:  # report, do not stop
            rows.append((Path(f).name, 0, float("nan"), time.perf_counter() - t, str(exc)[:80]))
    for r in rows:
        print(f"{r[0]:32s} blocks {r[1]:5d}  min SJ {r[2]:6.3f}  {r[3]:5.2f} s  {r[4]}")
    sj = np.array([r[2] for r in rows])
    print(f"cases {len(rows)}  failed {np.isnan(sj).sum()}  min SJ {np.nanmin(sj):.3f}  "
          f"median {np.nanmedian(sj):.3f}  below 0.2: {(sj < 0.2).sum()}")


if __name__ == "__main__":
    main()
