"""QualityMetrics filter, VTK agreement at p = 1, and the `tubemesh quality` command."""
import json

import numpy as np
import pytest
from vtkmodules.vtkFiltersVerdict import vtkMeshQuality

from tests.conftest import case_path
from tubemesh.cli import main
from tubemesh.filters.quality_metrics import QualityMetrics
from tubemesh.hexmesh import HexMesh
from tubemesh.lagrange import hex_ijk
from tubemesh.quality import element_quality
from tubemesh.vtkio.arrays import from_vtk_array
from tubemesh.vtkio.hexmesh import hexmesh_to_vtk, read_vtu, vtk_to_hexmesh, write_vtu


def vtk_hex_scaled_jacobian(grid):
    mq = vtkMeshQuality()
    mq.SetInputData(grid)
    mq.SetHexQualityMeasureToScaledJacobian()
    mq.Update()
    return from_vtk_array(mq.GetOutput().GetCellData().GetArray("Quality"))


def lattice(p, n, jitter=0.0, seed=0):
    """n^3 order-p elements of a unit-spaced structured block, interior nodes jittered."""
    m = n * p + 1
    g = np.stack(np.meshgrid(*[np.arange(m)] * 3, indexing="ij"), -1).reshape(-1, 3).astype(float) / p
    g += jitter * np.random.default_rng(seed).uniform(-1, 1, g.shape) / p
    e = np.stack(np.meshgrid(*[np.arange(n)] * 3, indexing="ij"), -1).reshape(-1, 3) * p
    ijk = hex_ijk(p)
    c = e[:, None, :] + ijk[None]
    cells = c[..., 0] * m * m + c[..., 1] * m + c[..., 2]
    return HexMesh(points=g, cells=cells, order=p, cell_data={"BlockId": np.arange(len(cells))})


@pytest.mark.parametrize("case", [1, 2, 3])
@pytest.mark.parametrize("ref", [1, 2, 4])
def test_p1_scaled_jacobian_equals_vtk_on_synthaorta(case, ref):
    grid = read_vtu(case_path("synthaorta", f"aorta_00{case}_reference_ref{ref}.vtu"))
    f = QualityMetrics()
    f.SetInputData(grid)
    f.Update()
    ours = from_vtk_array(f.GetOutputDataObject(0).GetCellData().GetArray("ScaledJacobian"))
    theirs = vtk_hex_scaled_jacobian(grid)
    assert len(ours) == {1: 224, 2: 1792, 4: 14336}[ref]
    assert np.abs(ours - theirs).max() < 1e-10
    rep = f.report
    assert rep["invalid"] == 0 and rep["order"] == 1
    s = rep["scaled_jacobian"]   # measured: min 0.11-0.31, p5 0.41-0.66, median 0.83-0.94
    assert 0.11 <= s["min"] <= 0.32 and 0.41 <= s["p5"] <= 0.66 and 0.83 <= s["median"] <= 0.95


def test_p1_equals_vtk_on_distorted_and_inverted_hexes():
    mesh = lattice(1, 6, jitter=0.45, seed=3)        # strong jitter: some elements tangle
    grid = hexmesh_to_vtk(mesh)
    ours = element_quality(mesh).scaled_jacobian
    theirs = vtk_hex_scaled_jacobian(grid)
    assert (theirs < 0).any() and (theirs > 0.5).any()
    assert np.abs(ours - theirs).max() < 1e-10


def test_filter_on_curved_lagrange_grid():
    mesh = lattice(3, 3, jitter=0.25, seed=1)
    x, y, z = mesh.points.T
    mesh.points = np.c_[(2 + x) * np.cos(0.4 * y), (2 + x) * np.sin(0.4 * y), z]
    grid = hexmesh_to_vtk(mesh)
    f = QualityMetrics()
    f.SetInputData(grid)
    f.SetNumberOfBins(12)
    f.Update()
    out, table = f.GetOutputDataObject(0), f.GetOutputDataObject(1)
    assert out.GetNumberOfCells() == 27 and out.GetCellType(0) == 72
    q = element_quality(mesh)
    cd = out.GetCellData()
    assert np.allclose(from_vtk_array(cd.GetArray("ScaledJacobian")), q.scaled_jacobian, rtol=0, atol=1e-14)
    assert np.allclose(from_vtk_array(cd.GetArray("MinDetJ")), q.min_det_j, rtol=1e-13)
    assert np.allclose(from_vtk_array(cd.GetArray("JacobianRatio")), q.jacobian_ratio, rtol=1e-13)
    assert np.allclose(from_vtk_array(cd.GetArray("EquiangularSkewness")), q.skewness, atol=1e-13)
    assert np.array_equal(from_vtk_array(cd.GetArray("Valid")), q.valid.astype(np.uint8))
    assert np.array_equal(from_vtk_array(cd.GetArray("Validity")), q.validity)
    assert np.array_equal(from_vtk_array(cd.GetArray("BlockId")), np.arange(27))   # input arrays kept
    assert np.isnan(vtk_hex_scaled_jacobian(grid)).all()      # why this filter exists
    stats = out.GetFieldData().GetArray("ScaledJacobianStatistics")
    assert stats.GetNumberOfComponents() == 4 and stats.GetComponentName(1) == "p5"
    assert stats.GetTuple(0)[0] == pytest.approx(q.scaled_jacobian.min())
    assert stats.GetTuple(0)[2] == pytest.approx(np.median(q.scaled_jacobian))
    assert out.GetFieldData().GetArray("InvalidElements").GetValue(0) == q.n_invalid
    assert out.GetFieldData().GetArray("CertifiedValid").GetValue(0) == 27 - q.n_invalid
    assert out.GetFieldData().GetArray("WallSelfIntersections").GetValue(0) == 0
    assert out.GetFieldData().GetArray("ElementOrder").GetValue(0) == 3
    assert table.GetNumberOfRows() == 12 and table.GetNumberOfColumns() == 16
    counts = from_vtk_array(table.GetColumnByName("ScaledJacobian_Count"))
    centres = from_vtk_array(table.GetColumnByName("ScaledJacobian_BinCenter"))
    assert counts.sum() == 27 and centres[0] > q.scaled_jacobian.min() and centres[-1] < q.scaled_jacobian.max()
    lower = from_vtk_array(table.GetColumnByName("EquiangularSkewness_BinLower"))
    assert lower[0] == pytest.approx(q.skewness.min())
    # input untouched (shallow copy + new arrays on the output only)
    assert grid.GetCellData().GetArray("ScaledJacobian") is None


def test_filter_flags_tangled_order3_element():
    mesh = lattice(3, 2)
    mesh.points[mesh.cells[0, 1]] += [1.3, 0.0, 0.0]   # a mid-edge node on a block edge (element 0 only) pushed past the corner
    f = QualityMetrics()
    f.SetInputData(hexmesh_to_vtk(mesh))
    f.Update()
    valid = from_vtk_array(f.GetOutputDataObject(0).GetCellData().GetArray("Valid"))
    assert valid.tolist() == [0, 1, 1, 1, 1, 1, 1, 1]
    assert f.report["invalid"] == 1


# ------------------------------------------------------------------ CLI
def test_cli_quality_json_and_strict(tmp_path, capsys):
    good = lattice(2, 2, jitter=0.1)
    write_vtu(good, tmp_path / "good.vtu")
    assert main(["quality", str(tmp_path / "good.vtu"), "--json", "-q", "--strict"]) == 0
    rep = json.loads(capsys.readouterr().out)
    q = element_quality(good)
    assert rep["elements"] == 8 and rep["invalid"] == 0 and rep["order"] == 2
    assert rep["scaled_jacobian"]["min"] == pytest.approx(q.scaled_jacobian.min(), abs=1e-12)
    assert rep["skewness"]["median"] == pytest.approx(np.median(q.skewness), abs=1e-12)

    bad = lattice(1, 2)
    bad.points[bad.cells[0, 0]] = [0.8, 0.8, 0.8]        # corner (0,0,0) of element 0 (its own node) pushed through
    write_vtu(bad, tmp_path / "bad.vtu")
    assert main(["quality", str(tmp_path / "bad.vtu"), "-q"]) == 0
    text = capsys.readouterr().out
    assert "invalid: 1" in text and "scaled_jacobian" in text
    assert main(["quality", str(tmp_path / "bad.vtu"), "-q", "--strict", "--json"]) == 1
    rep = json.loads(capsys.readouterr().out)
    assert rep["invalid"] == 1 and rep["scaled_jacobian"]["min"] < 0
    assert rep["certified_invalid"] == 1 and rep["certified_valid"] == 7 and rep["uncertain"] == 0
    assert rep["jacobian_ratio_min"] < 0


def test_cli_strict_fails_on_a_fold_between_the_samples(tmp_path, capsys):
    """An order-2 element with det J > 0 at every Gauss point and node but < 0 between them
    (tests/core/test_validity.py builds it): the old sampled test passed it."""
    from tests.core.test_validity import element, hidden_fold, sampled_min
    m = element(2, hidden_fold(0.3, 1.1, 2.0))
    assert sampled_min(m)[0] > 0.02
    write_vtu(m, tmp_path / "fold.vtu")
    assert main(["quality", str(tmp_path / "fold.vtu"), "-q", "--strict", "--json"]) == 1
    out = capsys.readouterr()
    rep = json.loads(out.out)
    assert rep["certified_invalid"] == 1 and rep["certified_valid"] == 0 and rep["min_det_j"]["min"] < 0
    assert "not certified valid" in out.err


def test_cli_quality_bad_input(tmp_path, capsys):
    assert main(["quality", str(tmp_path / "none.vtu")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("tubemesh quality: error: no such mesh file")
    (tmp_path / "junk.vtu").write_text("not a mesh")
    assert main(["quality", str(tmp_path / "junk.vtu"), "-q"]) == 2
    assert "junk.vtu" in capsys.readouterr().err
    # wrong cell types: a boundary quad grid
    from tubemesh.vtkio.hexmesh import boundary_to_vtk
    m = lattice(1, 1)
    m.boundary_faces = m.cells[:, :4]
    write_vtu(boundary_to_vtk(m), tmp_path / "quads.vtu")
    assert main(["quality", str(tmp_path / "quads.vtu"), "-q"]) == 2
    line = capsys.readouterr().err.strip().splitlines()[-1]
    assert "cell 0 is vtkQuad" in line and len(line.splitlines()) == 1


def test_round_trip_then_quality_is_unchanged(tmp_path):
    mesh = lattice(4, 2, jitter=0.2, seed=5)
    back = vtk_to_hexmesh(read_vtu(write_vtu(mesh, tmp_path / "m.vtu")))
    a, b = element_quality(mesh), element_quality(back)
    assert np.array_equal(a.scaled_jacobian, b.scaled_jacobian) and np.array_equal(a.skewness, b.skewness)
