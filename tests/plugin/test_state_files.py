"""Each state loads in pvbatch under xvfb and renders three non-empty views: the Python state
script, and the .pvsm with its data in a moved directory (it must render the same picture)."""
import json
import shutil

import pytest

from tests.plugin.pvrun import DATA, LIMIT, ROOT, pv_env, require, run_xvfb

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
    proc = run_xvfb(["pvbatch",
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


@pytest.mark.slow  # ~18 s: the ParaView GUI under xvfb loading both states of one case
def test_states_load_in_the_paraview_gui(tmp_path):
    """The real GUI (paraview --script ... --exit, plugin from PV_PLUGIN_PATH) loads the .pvsm
    (as File > Load State does, data re-pointed) and runs the .py state: three views with the
    vessel in each."""
    require("paraview", xvfb=True)
    case = "aorta_demo"
    out = tmp_path / "gui.txt"
    wrapper = tmp_path / "gui_states.py"
    argv = ["render.py", "--size", "1200x450", str(STATES / f"{case}.pvsm"), str(tmp_path / "pvsm.png"),
            str(STATES / f"{case}.py"), str(tmp_path / "py.png")]
    # the GUI sends Python's stdout to its output window: write the RESULT lines to a file
    wrapper.write_text(
        "import runpy, sys\n"
        f"sys.stdout = open({str(out)!r}, 'w')\n"
        f"sys.argv = {argv!r}\n"
        f"runpy.run_path({str(STATES / 'render.py')!r}, run_name='__main__')\n"
        "sys.stdout.flush()\n")
    env = pv_env()
    env["PV_PLUGIN_PATH"] = str(ROOT / "plugin")
    proc = run_xvfb(["paraview", "--dr",
                           f"--script={wrapper}", "--exit"], capture_output=True, text=True, timeout=180,
                          cwd=tmp_path, env=env)
    text = out.read_text() if out.exists() else ""
    lines = [json.loads(l[7:]) for l in text.splitlines() if l.startswith("RESULT ")]
    assert proc.returncode == 0 and len(lines) == 2, f"rc {proc.returncode}\n{text[-2000:]}\n{proc.stderr[-3000:]}"
    for res in lines:
        assert res["views"] == 3 and res["files"] == [str(DATA / f"{case}.csv")], res
        # measured 0.06-0.10 (.pvsm: its saved cameras frame the arch smaller in the GUI) and
        # 0.19-0.21 (.py) of each view's pixels; titles alone are ~0.3 %
        assert min(res["fill"]) > 0.03, res


def _poiseuille_vtu(path):
    """An order-3 tube (R = 1, L = 3, along z) with the exact Poiseuille Velocity and Pressure
    at its Lagrange nodes, written as benchmarks/flow.py writes its solutions."""
    import sys
    sys.path.insert(0, str(ROOT / "benchmarks"))
    import flow
    from _common import CYL_L, CYL_R, Mesher
    mesh = Mesher("cylinder").mesh(3, 1).mesh
    u, p = flow.poiseuille(mesh.points, CYL_R, 1.0, 1.0, CYL_L)
    return flow.write_solution_vtu(mesh, u, p, path)


@pytest.mark.slow  # ~6 s: two pvbatch runs
def test_flow_state_shows_velocity_and_pressure_of_a_solution_and_names_a_missing_one(tmp_path):
    require("pvbatch", xvfb=True)
    vtu = _poiseuille_vtu(tmp_path / "poiseuille.vtu")
    env = pv_env()
    env["TUBEMESH_FLOW_VTU"] = str(vtu)
    png = tmp_path / "flow.png"
    proc = run_xvfb(["pvbatch", str(STATES / "render.py"), "--size", "1200x450", str(STATES / "flow_demo.py"),
                     str(png)], capture_output=True, text=True, timeout=120, cwd=tmp_path, env=env)
    lines = [json.loads(l[7:]) for l in proc.stdout.splitlines() if l.startswith("RESULT ")]
    assert proc.returncode == 0 and len(lines) == 1, f"rc {proc.returncode}\n{proc.stdout[-2000:]}\n{proc.stderr[-3000:]}"
    res = lines[0]
    # two views, the clipped tube coloured by |u| and its wall by p: measured 0.33 / 0.34 of the pixels
    assert res["views"] == 2 and min(res["fill"]) > 0.15, res
    assert png.stat().st_size > 20_000 and res["seconds"] < LIMIT
    env["TUBEMESH_FLOW_VTU"] = str(tmp_path / "absent.vtu")
    proc = run_xvfb(["pvbatch", str(STATES / "render.py"), str(STATES / "flow_demo.py"), str(png)],
                    capture_output=True, text=True, timeout=120, cwd=tmp_path, env=env)
    assert proc.returncode != 0 and "absent.vtu not found" in proc.stdout + proc.stderr
    assert "benchmarks/flow.py --study aorta" in proc.stdout + proc.stderr
