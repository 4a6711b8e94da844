"""Smoke tests of benchmarks/poisson_convergence.py and benchmarks/vs_peers.py (smallest configs).

They skip when MFEM (`pip install -e .[fem]`) or Gmsh (`.[gmsh]`) is not importable; the
numbers they assert are the exact-solution facts of the cylinder and the closedness of the STL
given to Gmsh, not timings.
"""
import importlib
import math
import sys
from pathlib import Path

import numpy as np
import pytest

from .conftest import case_path

BENCH = Path(__file__).resolve().parents[1] / "benchmarks"


def _load(name):
    if str(BENCH) not in sys.path:
        sys.path.insert(0, str(BENCH))
    return importlib.import_module(name)


def test_common_rate_fit_and_cylinder_mesh():
    c = _load("_common")
    n = np.array([1, 2, 3, 4.0])
    assert c.fit_rate(n, 3 * n ** -2.5) == pytest.approx(-2.5)
    assert math.isnan(c.fit_rate([1], [1]))
    res = c.Mesher("cylinder").mesh(2, 1)
    assert res.ok, res.status
    assert res.volume == pytest.approx(math.pi * c.CYL_R ** 2 * c.CYL_L, rel=2e-2)


def test_poisson_smallest_configuration(tmp_path):
    pytest.importorskip("mfem.ser")
    pc = _load("poisson_convergence")
    c = _load("_common")
    mesher = c.Mesher("cylinder")
    rows = {}
    for p in (1, 2):
        r = pc.run_case(mesher, p, 1, str(tmp_path), exact=True)
        assert r["status"] == "valid", r["status"]
        assert r["dofs"] == pc.estimate_dofs(mesher, p, 1)
        rows[p] = r
    E = pc.EXACT_ENERGY
    e1, e2 = (abs(rows[p]["energy"] - E) / E for p in (1, 2))
    assert e2 < 0.1 * e1 < 0.1                    # order 2 beats order 1 by > 10x on the same blocks
    assert rows[2]["l2"] < 0.2 * rows[1]["l2"]
    assert rows[2]["h1"] < 0.2 * rows[1]["h1"]
    # u = 0 on the whole boundary: discrete energy equals the load integral (Galerkin identity)
    ring = c.Mesher("torus")
    r = pc.run_case(ring, 1, 1, str(tmp_path), exact=False)
    assert r["status"] == "valid"
    assert r["energy"] == pytest.approx(r["integral"], rel=1e-8)


def test_poisson_main_quick(tmp_path, capsys):
    pytest.importorskip("mfem.ser")
    pc = _load("poisson_convergence")
    assert pc.main(["--quick", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "fitted rates" in out and "[PASS] n=1" in out
    assert (tmp_path / "results.json").exists()


def test_vs_peers_surface_and_gmsh(tmp_path):
    pytest.importorskip("gmsh")
    vp = _load("vs_peers")
    c = _load("_common")
    r = c.Mesher("cylinder").mesh(2, 1)
    stl = tmp_path / "cyl.stl"
    seconds, vol, ntri, open_edges = vp.boundary_stl(r.mesh, 4, stl)
    assert open_edges == 0 and ntri == 2 * 16 * len(r.mesh.boundary_faces)
    # chords of the order-2 faces: 16-gon sections inscribed in the mesh boundary
    assert 0.97 * r.volume < vol < r.volume
    g = vp.gmsh_tets(stl)
    assert g["status"] == "ok", g["status"]
    assert g["elements"] > 100 and g["inverted"] == 0
    assert g["volume"] == pytest.approx(vol, rel=1e-9)   # the tets fill exactly the STL polyhedron


@pytest.mark.slow
def test_real_cases_one_case_measures_topology_validity_and_wall_distance():
    """benchmarks/real_cases.py on the VMTK iliac surface (default options): the right
    anatomy, a certified-valid mesh, and the wall within a local radius of the input both ways."""
    real_cases = _load("real_cases")
    case = next(c for c in real_cases.REAL_CASES if c[0] == "iliac surface")
    case_path(*case[1].split("/"))   # skip where ../shared/cases is absent

    class Args:
        order, elements = 2, None          # the defaults of real_cases.py
    import tempfile
    with tempfile.TemporaryDirectory() as tmp:
        row = real_cases.run_case(case, Args, Path(tmp))
    assert "error" not in row, row
    assert row["found"] == (3, 1, 0) and row["certified"] and row["min_sj"] > 0.4
    assert row["in_beyond"] < 0.01 and row["out_beyond"] < 0.01
    assert 0.0 < row["out_median"] < 0.15 and row["in_p95"] < 0.5


def test_hostile_trees_benchmark_classifies_one_tree(capsys):
    """benchmarks/hostile_trees.py on one mild tree: meshed certified valid with the right
    topology, and a refusal's numbers are counted as one kind."""
    ht = _load("hostile_trees")
    sk = ht.generator().hostile_tree(0, "mild")
    assert ht.run_tree(sk, 2, 1) == ("valid", "")
    assert ht.refusal_kind("block 12 near skeleton point 3 (scaled Jacobian -0.05)") == \
        "block # near skeleton point # (scaled Jacobian #)"


def test_real_cases_measures_in_the_radius_of_the_vessel_a_point_lies_on():
    """A trunk of radius 5 along x with a branch of radius 1 up z from the origin: the trunk's wall
    point (3, 0, 5) is nearest the branch's axis (3 away) but lies on the trunk (5 from its axis):
    its local radius is 5, not the nearest skeleton point's 1."""
    from scipy.spatial import cKDTree

    from tubemesh.skeleton import Skeleton
    rc = _load("real_cases")
    x = np.arange(-10.0, 11.0)
    trunk = np.c_[x, 0 * x, 0 * x]
    z = np.arange(1.0, 9.0)
    branch = np.c_[0 * z, 0 * z, z]
    pts = np.r_[trunk, branch]
    edges = np.r_[np.c_[np.arange(20), np.arange(1, 21)], [[10, 21]], np.c_[np.arange(21, 28), np.arange(22, 29)]]
    sk = Skeleton(pts, np.r_[np.full(21, 5.0), np.full(8, 1.0)], edges)
    probe = np.array([[3.0, 0.0, 5.0], [0.0, 1.0, 7.0]])          # trunk wall; branch wall
    assert rc.local_radii(sk, cKDTree(sk.points), probe).tolist() == [5.0, 1.0]


def test_real_cases_error_row_has_the_table_width():
    """A case whose mesh fails prints its error in the table (the row had one cell too many and
    the table crashed, hiding every case's figures)."""
    rc = _load("real_cases")
    good = {"name": "a", "expected": (3, 1, 0), "found": (3, 1, 0), "method": "m", "uncovered": 0.0, "outside": 0,
            "elements": 10, "certified": True, "fallback": 0, "min_sj": 0.5, "t_skeleton": 1.0, "t_mesh": 2.0}
    bad = {"name": "b", "expected": (3, 1, 0), "found": (3, 1, 0), "method": "m", "error": "mesh: error: x"}
    assert len(rc.fmt_row(bad)) == len(rc.fmt_row(good)) == 12
    # a mesh whose wall quads cross between nodes says so beside its certificate
    assert rc.fmt_row(good)[7] == "yes"
    assert rc.fmt_row({**good, "crossings": 2})[7] == "yes, 2 wall crossing(s)"
