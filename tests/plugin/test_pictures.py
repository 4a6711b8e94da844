"""state_files/make_pictures.py (README pictures through the plugin in pvbatch) draws every stage."""
import json

import pytest

from tests.plugin.pvrun import LIMIT, ROOT, pv_env, require, run_xvfb

pytestmark = pytest.mark.paraview


def test_make_pictures_draws_every_stage(tmp_path):
    require("pvbatch", xvfb=True)
    proc = run_xvfb(["pvbatch",
                           str(ROOT / "state_files" / "make_pictures.py"), "--out", str(tmp_path),
                           "--size", "320x360", "--case", "bifurcation_demo", "--no-states"],
                          capture_output=True, text=True, timeout=120, cwd=tmp_path, env=pv_env())
    lines = [json.loads(l[7:]) for l in proc.stdout.splitlines() if l.startswith("RESULT ")]
    assert proc.returncode == 0 and lines, f"rc {proc.returncode}\n{proc.stdout[-3000:]}\n{proc.stderr[-5000:]}"
    res = lines[-1]
    names = {"skeleton.png", "surface.png", "blocks.png", "mesh.png", "quality.png", "histogram.png"}
    assert set(res["pictures"]) == names
    assert {p.name for p in tmp_path.glob("*.png")} == names
    assert min(res["pictures"].values()) > 0.01, res["pictures"]
    m = res["mesh"]
    assert m["invalid"] == 0 and m["scaled_jacobian_min"] > 0 and m["elements"] > m["blocks"] > 50
    assert res["seconds"] < LIMIT
