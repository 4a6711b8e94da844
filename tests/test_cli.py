"""The `tubemesh` command: demo outputs, summaries, exit code 2 with a one-line reason."""
import json
import re
import subprocess
import sys

import numpy as np
import pytest

from tubemesh.cli import main


def run(*args):
    p = subprocess.run([sys.executable, "-m", "tubemesh", *args], capture_output=True, text=True, timeout=300)
    return p.returncode, p.stdout, p.stderr


@pytest.mark.slow
def test_demo_writes_every_stage(tmp_path):
    code, out, err = run("demo", "-o", str(tmp_path), "--json", "--order", "2", "--elements", "1")
    assert code == 0, err
    s = json.loads(out)
    for f in ("skeleton.vtp", "surface.vtp", "blocks.vtu", "mesh.vtu", "mesh_boundary.vtu", "mesh.msh",
              "quality.json", "mesh.png"):
        assert (tmp_path / f).stat().st_size > 500, f
    assert s["elements"] == s["blocks"] and s["order"] == 2
    assert s["skeleton"]["junctions"] == 3 and s["skeleton"]["endpoints"] == 5
    report = json.loads((tmp_path / "quality.json").read_text())
    assert report["elements"] == s["elements"]
    assert "[tubemesh] blocks done" in err


def test_mesh_json_summary(tmp_path):
    from tubemesh.skeleton import straight_tube, write_csv
    write_csv(straight_tube(25), tmp_path / "tube.csv")
    out = tmp_path / "tube.vtu"
    assert main(["mesh", str(tmp_path / "tube.csv"), "-o", str(out), "--order", "2", "-q", "--json", "--strict"]) == 0
    from tubemesh.vtkio.hexmesh import read_vtu
    g = read_vtu(out)
    assert (g.GetNumberOfCells(), g.GetNumberOfPoints()) == (125, 1275)     # paper Table 1 (a)
    assert g.GetCellType(0) == 72
    b = read_vtu(tmp_path / "tube_boundary.vtu")
    assert b.GetNumberOfCells() == 110


@pytest.mark.slow
def test_blocks_and_surface(tmp_path):
    from tubemesh.skeleton import star_junction, write_json
    write_json(star_junction(np.eye(3), lengths=6, points_per_branch=6), tmp_path / "t.json")
    code, out, err = run("blocks", str(tmp_path / "t.json"), "-o", str(tmp_path / "b.vtu"), "--json", "-q")
    assert code == 0, err
    assert json.loads(out)["min_scaled_jacobian"] > 0.2
    code, out, err = run("surface", str(tmp_path / "t.json"), "-o", str(tmp_path / "s.vtp"), "--json", "-q")
    assert code == 0, err and json.loads(out)["triangles"] > 1000


@pytest.mark.parametrize("content,reason", [
    (None, "no such file"),
    ("x,y,z,radius\n0,0,0,1\n1,0,0,1\n2,0,0,-1\nedges\n0,1\n1,2\n", "point 2 has radius -1"),
    ("x,y,z,radius\n0,0,0,1\n1,nan,0,1\n2,0,0,1\nedges\n0,1\n1,2\n", "point 1 has a non-finite coordinate"),
])
def test_bad_input_exit_2_one_line(tmp_path, content, reason):
    path = tmp_path / "s.csv"
    if content is not None:
        path.write_text(content)
    code, out, err = run("mesh", str(path), "-o", str(tmp_path / "m.vtu"), "-q")
    assert code == 2
    lines = [l for l in err.splitlines() if l.strip()]
    assert len(lines) == 1 and reason in lines[0], err


def test_missing_radius_array(tmp_path):
    from tubemesh.skeleton import straight_tube
    from tubemesh.vtkio.skeleton_io import skeleton_to_polydata, write_polydata
    poly = skeleton_to_polydata(straight_tube(4))
    poly.GetPointData().RemoveArray("Radius")
    write_polydata(poly, tmp_path / "s.vtp")
    code, out, err = run("blocks", str(tmp_path / "s.vtp"), "-o", str(tmp_path / "b.vtu"), "-q")
    assert code == 2 and "no radius point array" in err and len(err.strip().splitlines()) == 1


@pytest.mark.slow
def test_mesh_reports_the_validity_fallback(tmp_path):
    """--fallback softens blocks (reported; the demo's bent mesh needs it only for a floor of 0.2);
    --no-optimise is the plain curved mesh."""
    from tubemesh.cli.demo import example_path
    code, out, err = run("mesh", str(example_path("aorta_demo")), "-o", str(tmp_path / "m.vtu"),
                         "--order", "3", "--elements", "2", "--json", "-q", "--strict", "--fallback", "always",
                         "--quality-floor", "0.2")
    assert code == 0, err
    s = json.loads(out)
    assert s["invalid_elements"] == 0
    fb = s["fallback"]
    assert fb["fallback_blocks"] > 0 and 0 < fb["moved_wall_nodes"] < 0.2 * fb["wall_nodes"]
    code, out, err = run("mesh", str(example_path("aorta_demo")), "-o", str(tmp_path / "m.vtu"),
                         "--order", "3", "--elements", "2", "--json", "-q", "--no-optimise")
    s2 = json.loads(out)
    assert s2["fallback"].get("fallback_blocks", 0) == 0 and s2["elements"] == s["elements"]


@pytest.mark.slow
def test_wall_self_intersections_warn_and_fail_strict(tmp_path, monkeypatch, capsys):
    from tests.core.test_intersections import _two_tubes
    from tubemesh.skeleton import straight_tube, write_csv
    from tubemesh.vtkio.hexmesh import write_vtu
    mesh, _, _ = _two_tubes([1.5, 0.0, 3.0], n_segments=4, length=4.0)     # overlapping tubes
    write_vtu(mesh, tmp_path / "two.vtu")
    code, out, err = run("quality", str(tmp_path / "two.vtu"), "--json", "-q")
    assert code == 0, err
    n = json.loads(out)["wall_self_intersections"]
    assert n > 0
    warn = [l for l in err.splitlines() if "self-intersections" in l]
    assert len(warn) == 1 and warn[0].startswith(f"[tubemesh] warning: boundary self-intersections: {n} pairs")
    assert "blocks" in warn[0]                                               # BlockId read back from the VTU
    # mesh: 0 on a straight tube; --strict exits 1 when the check reports a crossing
    write_csv(straight_tube(4, 4.0), tmp_path / "tube.csv")
    args = ["mesh", str(tmp_path / "tube.csv"), "-o", str(tmp_path / "tube.vtu"), "-q", "--json", "--strict"]
    code, out, err = run(*args)
    assert code == 0 and json.loads(out)["wall_self_intersections"] == 0, err
    import tubemesh.intersections as ti
    real = ti.self_intersections
    monkeypatch.setattr(ti, "self_intersections", lambda m, **kw: real(_two_tubes([1.5, 0.0, 3.0], 4, 4.0)[0]))
    capsys.readouterr()
    good = (tmp_path / "tube.vtu").read_bytes()
    (tmp_path / "tube.vtu").write_bytes(good[:-1] + b" ")                   # mark the earlier file
    assert main(args) == 1
    out, err = capsys.readouterr()
    assert json.loads(out)["wall_self_intersections"] == n and "warning: boundary self-intersections" in err
    assert json.loads(out)["output"] is None and "not written" in err       # --strict writes no failing mesh
    assert (tmp_path / "tube.vtu").read_bytes() == good[:-1] + b" "
    assert main(args[:-1]) == 0                                             # without --strict: warn only
    assert (tmp_path / "tube.vtu").read_bytes() != good[:-1] + b" "


@pytest.mark.slow
def test_mesh_curved_placement_flag(tmp_path):
    """--curved-placement reaches the builder: the bundled bifurcation meshes valid with it and
    the blocks differ from the default ones."""
    from tubemesh.cli.demo import example_path
    outs = {}
    for flag in ([], ["--curved-placement"]):
        out = tmp_path / f"m{len(flag)}.vtu"
        code, text, err = run("mesh", str(example_path("bifurcation_demo")), "-o", str(out), "--order", "2",
                              "--json", "-q", "--strict", *flag)
        assert code == 0, err
        outs[len(flag)] = json.loads(text)
    assert outs[0]["elements"] == outs[1]["elements"]
    assert outs[1]["invalid_elements"] == 0
    assert outs[0]["min_scaled_jacobian"] != outs[1]["min_scaled_jacobian"]


@pytest.mark.slow
def test_mesh_refuses_naming_the_block_unless_fallback_if_needed(tmp_path, monkeypatch, capsys):
    """When the node optimisation cannot certify every element (here: it moves nothing), the
    blocks are rebuilt adapted where it failed (Y60: then certified with the whole wall on the
    surface, `block_retries` in --json); without rebuilds left, by default (--fallback never)
    exit 1, naming the block and skeleton point and how to get a softened mesh, nothing
    written; --fallback if-needed writes the softened mesh, warns, and says why in --json."""
    import tubemesh.mesher.optimise as mod
    import tubemesh.pipeline as pipeline
    from tests.core.blockcases import CASES
    from tubemesh.cli import main
    from tubemesh.skeleton import write_csv

    def no_move(points, cells, order, constraints, surface, elements, tol, **kw):
        return np.array(points, float), mod.OptimisationReport(patch_elements=len(elements))
    monkeypatch.setattr(mod, "optimise_nodes", no_move)
    write_csv(CASES["Y60"](), tmp_path / "y.csv")
    out = tmp_path / "m.vtu"
    args = ["mesh", str(tmp_path / "y.csv"), "-o", str(out), "--order", "3", "--elements", "2", "--json", "-q"]
    assert main(args[:-1]) == 0                     # not quiet: the refusal and the rebuild are told
    cap = capsys.readouterr()
    s = json.loads(cap.out)
    assert s["optimisation"]["block_retries"] >= 1 and s["optimisation"]["block_adaptations"]
    assert "[tubemesh] mesh failed after" in cap.err and "[tubemesh] mesh done in" in cap.err
    assert re.search(r"mesh refused \(.*block \d+ \(skeleton point \d+\)\): building the blocks again, "
                     r"adapted there \(rebuild 1 of at most \d+\)", cap.err)
    # --json seconds are the stages' totals: the refused mesh and the one after the rebuild
    tried = [float(m) for m in re.findall(r"mesh (?:failed after|done in) ([0-9.]+) s", cap.err)]
    assert len(tried) == s["optimisation"]["block_retries"] + 1
    assert s["seconds"]["mesh"] == pytest.approx(sum(tried), abs=0.02 * len(tried))
    assert s["invalid_elements"] == 0 and s["fallback"]["fallback_blocks"] == 0
    out.unlink()
    monkeypatch.setattr(pipeline, "BLOCK_RETRIES", 0)
    assert main(args) == 1
    cap = capsys.readouterr()
    assert not out.exists()
    assert re.search(r"block \d+ \(skeleton point \d+\)", cap.err) and json.loads(cap.out)["output"] is None
    assert "--fallback if-needed" in cap.err
    assert main(args + ["--fallback", "if-needed"]) == 0
    cap = capsys.readouterr()
    s = json.loads(cap.out)
    assert out.exists() and s["invalid_elements"] == 0 and s["fallback"]["fallback_blocks"] > 0
    assert "not certified valid" in s["optimisation"]["optimisation_failed"]
    assert "could not certify every element" in cap.err


def test_mesh_reports_how_far_the_wall_strays_and_warns_when_far(tmp_path, monkeypatch, capsys):
    """--json has wall_deviation: an order-2 tube's faces stray < 1 % of the radius between their
    interpolation points (no warning); faces 0.3 radii off (as a scrambled face is) get one
    stderr line naming the block and skeleton point."""
    from tubemesh.skeleton import straight_tube, write_csv
    write_csv(straight_tube(4, 4.0), tmp_path / "tube.csv")
    args = ["mesh", str(tmp_path / "tube.csv"), "-o", str(tmp_path / "tube.vtu"), "-q", "--json", "--order", "2"]
    assert main(args) == 0
    out, err = capsys.readouterr()
    dev = json.loads(out)["wall_deviation"]
    assert 0 < dev["max_relative"] < 0.01 and dev["faces_over_tenth_radius"] == 0
    assert "leaves the surface" not in err
    import tubemesh.wall_fidelity as wf
    real = wf.wall_deviation

    def far(*a, **kw):                      # every face 0.3 radii off, as a scrambled face would be
        d = real(*a, **kw)
        d.distance[:] = 0.3 * d.radius
        return d
    monkeypatch.setattr(wf, "wall_deviation", far)
    assert main(args) == 0
    out, err = capsys.readouterr()
    assert json.loads(out)["wall_deviation"]["faces_over_tenth_radius"] > 0
    line = [ln for ln in err.splitlines() if "leaves the surface" in ln]
    assert len(line) == 1 and "(30% of the radius 1)" in line[0] and "skeleton point" in line[0]


@pytest.mark.parametrize("user_env, expected", [({}, "1 1 1"), ({"OMP_NUM_THREADS": "3"}, "- 3 -")])
def test_the_command_line_pins_blas_to_one_thread_before_numpy_loads(user_env, expected):
    """`import tubemesh` loads no numpy, so tubemesh.cli sets one BLAS thread before numpy loads
    its BLAS (reproducible meshes: the optimiser's path depends on threaded rounding); a thread
    count the user set is left alone."""
    import os
    env = {k: v for k, v in os.environ.items() if k not in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS",
                                                            "MKL_NUM_THREADS")}
    code = ("import os, sys, tubemesh; assert 'numpy' not in sys.modules, 'numpy loaded'; "
            "import tubemesh.cli; assert 'numpy' in sys.modules; print(*(os.environ.get(v, '-') for v in "
            "('OPENBLAS_NUM_THREADS', 'OMP_NUM_THREADS', 'MKL_NUM_THREADS')))")
    out = subprocess.run([sys.executable, "-c", code], env={**env, **user_env}, capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == expected.split()
