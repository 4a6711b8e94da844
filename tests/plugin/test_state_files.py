"""Each state (Python state script and .pvsm) loads in pvbatch under xvfb and renders three
non-empty views; the .pvsm finds its data in a moved data directory and renders like the .py."""
import importlib.util
import shutil

import pytest

from tests.plugin.pvrun import DATA, ROOT, pv_env, require

pytestmark = pytest.mark.paraview

STATES = ROOT / "state_files"
CASES = ["aorta_demo", "bifurcation_demo"]


def _render(tmp_path, state, env_extra=None):
    import json
    import subprocess
    require("pvbatch", xvfb=True)
    if importlib.util.find_spec("tubemesh.filters.block_structure") is None:
        pytest.skip("the BlockStructure filter does not exist yet")
    png = tmp_path / (state.stem + state.suffix.replace(".", "_") + ".png")
    env = pv_env()
    env.update(env_extra or {})
    proc = subprocess.run(["xvfb-run", "-a", "-s", "-screen 0 1920x1080x24", "pvbatch",
                           str(STATES / "render.py"), str(state), str(png), "1200x450"],
                          capture_output=True, text=True, timeout=120, cwd=tmp_path, env=env)
    lines = [l for l in proc.stdout.splitlines() if l.startswith("RESULT ")]
    assert proc.returncode == 0 and lines, f"rc {proc.returncode}\n{proc.stdout[-3000:]}\n{proc.stderr[-5000:]}"
    res = json.loads(lines[-1][7:])
    assert png.stat().st_size > 20_000
    return res


@pytest.mark.parametrize("case", CASES)
def test_python_state_renders_three_views(tmp_path, case):
    res = _render(tmp_path, STATES / f"{case}.py")
    assert res["views"] == 3
    assert res["files"] == [str(DATA / f"{case}.csv")]
    # every view shows the vessel: > 5 % of its pixels are not background (titles alone ~0.3 %)
    assert min(res["fill"]) > 0.05, res["fill"]
    assert res["seconds"] < 20


@pytest.mark.parametrize("case", CASES)
def test_pvsm_loads_from_a_moved_data_directory(tmp_path, case):
    moved = tmp_path / "moved_data"
    moved.mkdir()
    shutil.copy(DATA / f"{case}.csv", moved)
    res = _render(tmp_path, STATES / f"{case}.pvsm", {"TUBEMESH_DATA": str(moved)})
    assert res["files"] == [str(moved / f"{case}.csv")]
    assert res["views"] == 3 and min(res["fill"]) > 0.05, res["fill"]
    # the .pvsm is the saved form of the .py state: same picture, to within anti-aliasing
    ref = _render(tmp_path, STATES / f"{case}.py")
    assert res["fill"] == pytest.approx(ref["fill"], abs=0.005), (res["fill"], ref["fill"])
