"""Regenerate the synthetic example skeletons shipped in tubemesh/data/ (units: mm).

    python tubemesh/data/make_demo_data.py            # rewrites tubemesh/data/*_demo.csv
    python tubemesh/data/make_demo_data.py --check    # exit 1 if the shipped files differ

Both shapes are made up here from simple curves (no patient or third-party data):

* ``aorta_demo.csv`` - an aortic arch with three supra-aortic branches: ascending aorta
  (radius 14 -> 12.5 mm), a 35 mm arch, descending aorta (11 -> 9.5 mm), brachiocephalic trunk
  (6 mm), left common carotid (4 mm) and left subclavian (4.5 mm) artery. 32 points.
* ``bifurcation_demo.csv`` - a carotid-like Y: common carotid (3.5 mm) splitting into an
  internal (2.8 mm) and an external (2.3 mm) carotid. 14 points.

Coordinates and radii are rounded to multiples of 1/64 mm so the CSV holds short exact numbers.
"""
from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))  # run from a checkout without installing
from tubemesh.skeleton import Skeleton, write_csv  # noqa: E402

DATA = ROOT / "tubemesh" / "data"


def _q(a):
    """Round to multiples of 1/64 (exact in binary, short in decimal)."""
    return np.round(np.asarray(a, float) * 64.0) / 64.0


def _chain(start, count):
    """Edges of a chain of `count` new points appended after point index `start`."""
    idx = np.arange(start, start + count)
    return np.c_[np.r_[start - 1, idx[:-1]], idx] if count else np.zeros((0, 2), int)


def aorta_demo() -> Skeleton:
    """Aortic arch with three branches (mm): 23 trunk points + 3 x 3 branch points."""
    pts, rad, edges = [], [], []
    # ascending aorta: 4 segments of 12 mm straight up +z
    t = np.linspace(0.0, 1.0, 5)
    asc = np.c_[np.zeros(5), np.zeros(5), 48.0 * t]
    pts += list(asc)
    rad += list(np.linspace(14.0, 12.5, 5))
    # arch: semicircle of radius 35 mm about (35, 0, 48) in the x-z plane, drifting 10 mm in y
    th = np.deg2rad(np.arange(1, 11) * 18.0)
    arch = np.c_[35.0 - 35.0 * np.cos(th), 10.0 * (1 - np.cos(th)) / 2.0, 48.0 + 35.0 * np.sin(th)]
    pts += list(arch)
    rad += list(np.interp(th, [0, np.pi], [12.5, 11.0]))
    # descending aorta: 8 segments of 12 mm down -z from the arch end
    d = np.arange(1, 9) * 12.0
    desc = np.c_[np.full(8, 70.0), np.full(8, 10.0), 48.0 - d]
    pts += list(desc)
    rad += list(np.linspace(11.0, 9.5, 8))
    n_trunk = len(pts)
    edges += [[i, i + 1] for i in range(n_trunk - 1)]
    # branches at arch points k = 3, 5, 7 (54, 90, 126 degrees): 3 segments each
    for k, r0, r1, length in ((3, 6.0, 5.5, 36.0), (5, 4.0, 3.75, 39.0), (7, 4.5, 4.25, 36.0)):
        j = 4 + k  # index of the arch point
        radial = np.array([-np.cos(th[k - 1]), 0.0, np.sin(th[k - 1])])
        direction = np.array([0.0, 0.0, 1.0]) + 0.35 * radial
        direction /= np.linalg.norm(direction)
        start = len(pts)
        # first point 16 mm out (~1.35 aortic radii, clear of the aortic wall), then 12 mm steps
        s = 16.0 + np.arange(3) * (length - 16.0) / 2.0
        pts += list(pts[j] + s[:, None] * direction)
        rad += list(np.linspace(r0, r1, 3))
        edges += [[j, start], [start, start + 1], [start + 1, start + 2]]
    return Skeleton(_q(pts), _q(rad), np.asarray(edges), name="aorta_demo").validate()


def bifurcation_demo() -> Skeleton:
    """Carotid-like Y bifurcation (mm): common trunk along +z, two daughters in the x-z plane."""
    z = np.arange(6) * 6.0
    pts = list(np.c_[np.zeros(6), np.zeros(6), z])
    rad = list(np.full(6, 3.5))
    edges = [[i, i + 1] for i in range(5)]
    j = 5
    for angle, r0, r1 in ((-35.0, 2.8, 2.625), (40.0, 2.3, 2.125)):
        a = np.deg2rad(angle)
        direction = np.array([np.sin(a), 0.0, np.cos(a)])
        s = np.arange(1, 5) * 6.5
        start = len(pts)
        pts += list(pts[j] + s[:, None] * direction)
        rad += list(np.linspace(r0, r1, 4))
        edges += [[j, start]] + [[start + i, start + i + 1] for i in range(3)]
    return Skeleton(_q(pts), _q(rad), np.asarray(edges), name="bifurcation_demo").validate()


DEMOS = {"aorta_demo.csv": aorta_demo, "bifurcation_demo.csv": bifurcation_demo}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--check", action="store_true", help="only compare with the shipped files")
    args = ap.parse_args(argv)
    bad = 0
    for name, make in DEMOS.items():
        sk = make()
        with tempfile.TemporaryDirectory() as tmp:
            path = Path(tmp) / name
            write_csv(sk, path)
            text = path.read_text()
        target = DATA / name
        if args.check:
            same = target.exists() and target.read_text() == text
            print(f"{name}: {'up to date' if same else 'DIFFERS'}")
            bad += not same
        else:
            DATA.mkdir(parents=True, exist_ok=True)
            target.write_text(text)
            print(f"{name}: {sk.summary()}")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
