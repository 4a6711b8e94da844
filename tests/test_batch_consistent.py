"""`tubemesh batch --consistent` / mesh_many(consistent=True): same-topology cases share their
cells array byte for byte (perturbed Ys, real and perturbed SynthAorta cases), another topology
is another class, and a case that cannot take its class's plan is meshed on its own and flagged."""
import json

import numpy as np
import pytest

from tests.conftest import case_path
from tests.core.test_cohort import perturbed_y
from tests.test_batch import read_summary
from tubemesh.batch import mesh_many
from tubemesh.cli import main
from tubemesh.skeleton import Skeleton, straight_tube, write_json


def vtu_cells(path) -> bytes:
    """The connectivity array of a written mesh, as bytes."""
    from vtkmodules.util.numpy_support import vtk_to_numpy

    from tubemesh.vtkio.hexmesh import read_vtu
    return vtk_to_numpy(read_vtu(path).GetCells().GetConnectivityArray()).astype(np.int64).tobytes()


@pytest.mark.slow
def test_ys_share_their_cells_a_tube_is_its_own_class_a_short_branch_is_flagged(tmp_path, capsys):
    write_json(perturbed_y(1, 8), tmp_path / "y1.json")
    write_json(perturbed_y(2, 6), tmp_path / "y2.json")          # fewer points: fewer sections of its own
    write_json(perturbed_y(5, 8, lengths=(8.0, 8.0, 1.6), jitter=0.0), tmp_path / "yshort.json")  # 1 section
    write_json(straight_tube(6, 6.0), tmp_path / "tube.json")
    out = tmp_path / "out"
    code = main(["batch", *(str(tmp_path / f"{n}.json") for n in ("y1", "y2", "yshort", "tube")), "-o", str(out),
                 "--order", "1", "--elements", "1", "--workers", "1", "--consistent", "--json"])
    captured = capsys.readouterr()
    assert code == 0, captured.err
    assert json.loads(captured.out) | {"summary": None} == {
        "cases": 4, "ok": 4, "failed": 0, "summary": None, "elements": 2 * 117 + 97 + 30,
        "classes": 2, "joined": 3, "alone": 1}
    rows = read_summary(out)
    assert {n: (r["topology_class"], r["joined"]) for n, r in rows.items()} == {
        "y1": ("1", "True"), "y2": ("1", "True"), "yshort": ("1", "False"), "tube": ("2", "True")}
    assert rows["y1"]["cells_sha1"] == rows["y2"]["cells_sha1"] and len(rows["y1"]["cells_sha1"]) == 40
    assert int(rows["y1"]["elements"]) == int(rows["y2"]["elements"]) == 117
    assert vtu_cells(out / "y1.vtu") == vtu_cells(out / "y2.vtu")
    assert rows["yshort"]["cohort_note"] == ("meshed on its own: branch 2 has room for 1 of the 5 cross-sections "
                                             "of its class")
    assert rows["yshort"]["cells_sha1"] == "" and int(rows["yshort"]["elements"]) == 97
    assert "case yshort: meshed on its own: branch 2 has room for 1" in captured.err
    for r in rows.values():
        assert int(r["certified_valid"]) == int(r["elements"]) and float(r["min_scaled_jacobian"]) > 0.3


def perturbed(sk: Skeleton, seed: int, jitter=0.02) -> Skeleton:
    """sk with its points moved by up to jitter radii and its radii scaled by up to 2 % (seeded)."""
    rng = np.random.default_rng(seed)
    pts = sk.points + rng.uniform(-jitter, jitter, sk.points.shape) * sk.radii[:, None]
    return Skeleton(pts, sk.radii * rng.uniform(0.98, 1.02, sk.n_points), sk.edges, name=f"{sk.name}_p{seed}")


@pytest.mark.slow
def test_synthaorta_cases_and_a_perturbed_copy_share_their_cells(tmp_path):
    from tubemesh.vtkio.skeleton_io import read_skeleton
    paths = [case_path("synthaorta", f"aorta_{k:03d}_skeleton.vtp") for k in (1, 7, 31)]
    write_json(perturbed(read_skeleton(paths[0]), 3), tmp_path / "aorta_001_perturbed.json")
    rows = mesh_many([*paths, tmp_path / "aorta_001_perturbed.json"], tmp_path / "out", workers=1, consistent=True,
                     order=1, elements=1)
    assert [r["status"] for r in rows] == ["ok"] * 4
    # with --consistent one class, inlet point 20 for all, the median sections of these four:
    # 212 blocks each (182 before the arch branches' second edges were split,
    # topology.SECOND_EDGE_DEPTH)
    assert {(r["topology_class"], r["joined"], r["blocks"], r["elements"]) for r in rows} == {(1, True, 212, 212)}
    assert len({r["cells_sha1"] for r in rows}) == 1
    cells = {vtu_cells(tmp_path / "out" / f"{r['case']}.vtu") for r in rows}
    assert len(cells) == 1
    assert all(r["certified_valid"] == 212 and r["min_scaled_jacobian"] > 0.35 for r in rows)
