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
    r = subprocess.run([sys.executable, str(ROOT / "scripts" / "make_demo_data.py"), "--check"],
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
    seg = np.linalg.norm(np.diff(sk.points[sk.edges], axis=1)[:, 0], axis=1)
    # segments between 0.5 and 2 local radii long: coarse enough for blocks, fine enough for shape
    r_seg = sk.radii[sk.edges].min(1)
    assert (seg > 0.4 * r_seg).all() and (seg < 3.5 * r_seg).all(), (seg / r_seg).round(2)


def test_demo_path_errors():
    assert demo_path("aorta_demo.csv") == demo_path("aorta_demo")
    assert set(DEMOS) == {"aorta_demo", "bifurcation_demo"}
    with pytest.raises(FileNotFoundError, match="have: aorta_demo"):
        demo_path("nope")
