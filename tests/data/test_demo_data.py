"""The shipped example skeletons: regenerable, valid, physically plausible (mm)."""
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from tubemesh.data import DEMOS, demo_path
from tubemesh.skeleton import read_csv

ROOT = Path(__file__).resolve().parents[2]


def test_shipped_files_match_generator():
    r = subprocess.run([sys.executable, str(ROOT / "tubemesh" / "data" / "make_demo_data.py"), "--check"],
                       capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 0, r.stdout + r.stderr


@pytest.mark.parametrize("name,n_points,junctions,endpoints,rmin,rmax", [
    ("aorta_demo", 32, 3, 5, 3.75, 14.0),
    ("bifurcation_demo", 14, 1, 3, 2.125, 3.5),
])
def test_demo_skeleton(name, n_points, junctions, endpoints, rmin, rmax):
    sk = read_csv(demo_path(name)).validate()
    s = sk.summary()
    assert (s["points"], s["junctions"], s["endpoints"], s["components"], s["cycles"]) == (
        n_points, junctions, endpoints, 1, 0)
    assert s["radius_range"] == [rmin, rmax]
    e = sk.edges
    seg = np.linalg.norm(sk.points[e[:, 0]] - sk.points[e[:, 1]], axis=1)
    at_junction = (sk.degree[e] >= 3).any(1)
    # a branch's first point sits outside its parent vessel (> 1.2 junction radii out) ...
    r_junction = sk.radii[e].max(1)
    smaller_side = sk.radii[e].min(1) < 0.9 * r_junction
    first = at_junction & smaller_side
    assert first.sum() == junctions * (1 if name == "aorta_demo" else 2)
    assert (seg[first] > 1.2 * r_junction[first]).all(), (seg[first] / r_junction[first]).round(2)
    # ... and all other segments are 0.5 to 3.5 local radii long (coarse blocks, enough shape)
    ratio = seg[~first] / sk.radii[e[~first]].min(1)
    assert (ratio > 0.5).all() and (ratio < 3.5).all(), ratio.round(2)


def test_demo_path_errors():
    assert demo_path("aorta_demo.csv") == demo_path("aorta_demo")
    assert set(DEMOS) == {"aorta_demo", "bifurcation_demo"}
    with pytest.raises(FileNotFoundError, match="have: aorta_demo"):
        demo_path("nope")
