"""Each state loads in pvbatch under xvfb and renders three non-empty views: the Python state
script, and the .pvsm with its data in a moved directory (it must render the same picture)."""
import json
import shutil
import subprocess

import pytest

from tests.plugin.pvrun import DATA, LIMIT, ROOT, pv_env, require

pytestmark = pytest.mark.paraview

STATES = ROOT / "state_files"


@pytest.mark.slow  # ~12 s each on an idle machine (two pipelines + rendering), ~25 s under load
@pytest.mark.parametrize("case", ["aorta_demo", "bifurcation_demo"])
def test_state_script_and_pvsm_render(tmp_path, case):
    require("pvbatch", xvfb=True)
    moved = tmp_path / "moved_data"
    moved.mkdir()
    shutil.copy(DATA / f"{case}.csv", moved)
    py_png, pvsm_png = tmp_path / f"{case}_py.png", tmp_path / f"{case}_pvsm.png"
    env = pv_env()
    env["TUBEMESH_DATA"] = str(moved)  # where render.py tells LoadState to look for data
    proc = subprocess.run(["xvfb-run", "-a", "-s", "-screen 0 1920x1080x24", "pvbatch",
                           str(STATES / "render.py"), "--size", "1200x450",
                           str(STATES / f"{case}.pvsm"), str(pvsm_png),
                           str(STATES / f"{case}.py"), str(py_png)],
                          capture_output=True, text=True, timeout=120, cwd=tmp_path, env=env)
    lines = [json.loads(l[7:]) for l in proc.stdout.splitlines() if l.startswith("RESULT ")]
    assert proc.returncode == 0 and len(lines) == 2, (
        f"rc {proc.returncode}\n{proc.stdout[-3000:]}\n{proc.stderr[-5000:]}")
    pvsm, py = lines  # .pvsm first: loaded second in one process it takes 2-3x longer
    for res, png in ((py, py_png), (pvsm, pvsm_png)):
        assert png.stat().st_size > 20_000
        assert res["views"] == 3
        # every view shows the vessel: > 5 % of its pixels are not background (titles ~0.3 %)
        assert min(res["fill"]) > 0.05, res
    assert py["files"] == [str(DATA / f"{case}.csv")]        # the script finds the bundled data
    assert pvsm["files"] == [str(moved / f"{case}.csv")]     # the .pvsm is re-pointed to moved data
    # the .pvsm is the saved form of the .py state (make_pvsm.py): the same picture
    assert pvsm["fill"] == pytest.approx(py["fill"], abs=0.005), (
        f"{case}.pvsm renders differently from {case}.py ({pvsm['fill']} vs {py['fill']}): if the .py "
        "changed, regenerate with PYTHONPATH=$PWD:$PWD/plugin pvpython state_files/make_pvsm.py")
    assert py["seconds"] < LIMIT and pvsm["seconds"] < LIMIT  # ~5-10 s each on an idle machine
