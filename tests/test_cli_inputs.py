"""`tubemesh skeleton` on skeleton files and centerlines: passed through with the usual checks,
--repair for traced trees, VMTK centerlines as one tree."""
import json

import pytest

from tests.conftest import case_path
from tests.core.test_repair import SWC
from tubemesh.cli import main


def _skeleton(capsys, *args):
    """(exit code, JSON summary or None, stderr) of `tubemesh skeleton ARGS --json`."""
    code = main(["skeleton", *map(str, args), "--json"])
    cap = capsys.readouterr()
    return code, (json.loads(cap.out) if code == 0 else None), cap.err


@pytest.mark.parametrize("ext", ["swc", "csv", "json", "vtp"])
def test_skeleton_files_pass_through(tmp_path, capsys, ext):
    """.swc was read as a surface: 'unknown polydata format'."""
    from tubemesh.skeleton import star_junction
    from tubemesh.vtkio.skeleton_io import write_skeleton
    write_skeleton(star_junction([[1, 0, 0], [0, 1, 0], [0, 0, 1]], points_per_branch=4), tmp_path / f"t.{ext}")
    code, s, err = _skeleton(capsys, tmp_path / f"t.{ext}", "-o", tmp_path / "out.vtp", "-q")
    assert code == 0, err
    assert s["kind"] == ("centerline" if ext == "vtp" else "skeleton")
    assert (s["points"], s["endpoints"], s["junctions"], s["cycles"], s["components"]) == (13, 3, 1, 0, 1)
    assert "repaired" not in s


def test_traced_swc_refused_then_repaired(tmp_path, capsys):
    (tmp_path / "tree.swc").write_text(SWC)
    code, _, err = _skeleton(capsys, tmp_path / "tree.swc", "-o", tmp_path / "out.swc")
    assert code == 2 and "skeleton point 5 has a non-finite radius nan; --repair" in err
    assert not (tmp_path / "out.swc").exists()
    code, s, err = _skeleton(capsys, tmp_path / "tree.swc", "-o", tmp_path / "out.swc", "--repair", "-q")
    assert code == 0, err
    # the warning is printed even with -q; it lists every change
    assert "warning:" in err and "1 (0 -> 1.5), 5 (nan -> 0.75), 8 (0 -> 0.6)" in err and "3 into 2" in err
    assert s["repaired"]["radii_replaced"] == {"1": [0.0, 1.5], "5": [None, 0.75], "8": [0.0, 0.6]}
    assert s["repaired"]["points_merged"] == {"3": 2}
    assert (s["points"], s["endpoints"], s["junctions"], s["radius_range"]) == (8, 3, 1, [0.5, 2.0])


def test_mesh_command_takes_repair_too(tmp_path, capsys):
    (tmp_path / "tree.swc").write_text(SWC)
    assert main(["blocks", str(tmp_path / "tree.swc"), "-o", str(tmp_path / "b.vtu"), "-q"]) == 2
    assert "--repair" in capsys.readouterr().err


@pytest.mark.parametrize("name", ["aorta-centerline.vtp", "aorta-centerline-branches.vtp"])
def test_vmtk_centerline_through_the_command(tmp_path, capsys, name):
    code, s, err = _skeleton(capsys, case_path("iliac_bifurcation_vmtk", name), "-o", tmp_path / "c.vtp", "-q")
    assert code == 0, err
    assert (s["kind"], s["endpoints"], s["junctions"], s["cycles"], s["components"]) == ("centerline", 3, 1, 0, 1)


def test_intensity_image_is_refused_with_the_way_out(tmp_path, capsys):
    code, _, err = _skeleton(capsys, case_path("iliac_bifurcation_vmtk", "aorta.mha"), "-o", tmp_path / "c.vtp", "-q")
    assert code == 2 and "give Threshold (--threshold) or Label (--label)" in err


@pytest.mark.slow
def test_skeleton_strict_refuses_a_skeleton_that_fails_its_check(tmp_path):
    """The side-branch SV case's flattened trunk leaves 6.6 % of its wall more than a radius
    from the skeleton's tube: a warning naming where, and with --strict exit 1, nothing written."""
    src = case_path("vessel_side_branch_sv", "model-2-70-deg.vtp")
    out = tmp_path / "sk.vtp"
    assert main(["skeleton", str(src), "-o", str(out), "-q", "--strict"]) == 1
    assert not out.exists()                 # (a run without --strict writes it: the other skeleton CLI tests)


@pytest.mark.slow
def test_mesh_takes_a_surface_and_puts_the_wall_on_it(tmp_path, capsys):
    """`tubemesh mesh vessel.stl`: the skeleton is extracted first and the wall nodes go onto the
    input (an elliptic tube 1.15 x 0.9 whose inscribed radius is 0.9); --wall convolution keeps
    the round convolution surface of the skeleton."""
    import numpy as np

    from tests.core.test_lumen import elliptic_tube
    from tubemesh.hexmesh import WALL
    from tubemesh.vtkio.hexmesh import read_vtu, vtk_to_hexmesh
    from tubemesh.vtkio.skeleton_io import write_stl
    from tubemesh.vtkio.surface_io import triangles_to_polydata
    pts, faces = elliptic_tube()
    rng = np.random.default_rng(5)                      # an irregular triangulation, like a scan's
    stl = tmp_path / "ellipse.stl"
    write_stl(triangles_to_polydata(pts + rng.normal(scale=0.005, size=pts.shape), faces), str(stl))
    off = {}
    for wall in ("auto", "convolution"):
        out = tmp_path / f"{wall}.vtu"
        assert main(["mesh", str(stl), "-o", str(out), "-q", "--json", "--wall", wall]) == 0
        summary = json.loads(capsys.readouterr().out)
        assert summary["wall"] == ("lumen" if wall == "auto" else "convolution")
        assert summary["certified_invalid"] == 0 and summary["uncertain"] == 0
        mesh = vtk_to_hexmesh(read_vtu(out), read_vtu(tmp_path / f"{wall}_boundary.vtu"))
        x = mesh.points[np.unique(mesh.boundary_faces[mesh.boundary_ids == WALL])]
        inner = (x[:, 2] > 1) & (x[:, 2] < 11)
        off[wall] = np.abs(np.hypot(x[inner, 0] / 1.15, x[inner, 1] / 0.9) - 1.0).max()
    assert off["auto"] < 0.03 and off["convolution"] > 0.08, off


def test_surface_of_a_surface_is_the_fitted_lumen(tmp_path, capsys):
    """`tubemesh surface vessel.stl`: the fitted lumen the mesh wall goes on (the input's
    triangles with their wall vertices on the fit, FitOffset how far each moved): on a jittered
    elliptic tube the fit lies on the ellipse, within a fraction of the jitter; --wall
    convolution writes the round convolution surface of the extracted skeleton instead."""
    import numpy as np
    from vtkmodules.util.numpy_support import vtk_to_numpy

    from tests.core.test_lumen import elliptic_tube
    from tubemesh.vtkio.skeleton_io import write_stl
    from tubemesh.vtkio.surface_io import read_surface, triangles_to_polydata
    pts, faces = elliptic_tube()
    rng = np.random.default_rng(5)
    jitter = rng.normal(scale=0.005, size=pts.shape)
    stl = tmp_path / "ellipse.stl"
    write_stl(triangles_to_polydata(pts + jitter, faces), str(stl))
    def ellipse_error(x):                                # (median, p95) away from the caps
        inner = (x[:, 2] > 1) & (x[:, 2] < 11)
        return np.percentile(np.abs(np.hypot(x[inner, 0] / 1.15, x[inner, 1] / 0.9) - 1.0), [50, 95])

    err = {"input": ellipse_error(pts + jitter)}          # measured: 0.0034, 0.0101
    for wall in ("auto", "convolution"):
        out = tmp_path / f"{wall}.vtp"
        assert main(["surface", str(stl), "-o", str(out), "-q", "--json", "--wall", wall]) == 0
        assert json.loads(capsys.readouterr().out)["surface"] == ("lumen" if wall == "auto" else "convolution")
        poly = read_surface(out)
        x = vtk_to_numpy(poly.GetPoints().GetData())
        err[wall] = ellipse_error(x)
        if wall == "auto":
            offset = vtk_to_numpy(poly.GetPointData().GetArray("FitOffset"))
            assert len(offset) == len(x) and 0.001 < np.median(np.abs(offset)) < 0.005   # jitter sigma 0.005
    # the fit smooths part of the jitter away; the round convolution surface misses the ellipse
    assert (err["auto"] < 0.85 * err["input"]).all() and err["auto"][1] < 0.009, err
    assert err["convolution"][1] > 0.08, err
