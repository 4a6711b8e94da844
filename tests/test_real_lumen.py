"""Regression: the real surfaces of ../shared/cases meshed with the wall on their own lumen
(`tubemesh mesh --lumen`) at default options, certified valid with the whole wall on the lumen:
no softened block. Before the wall geometry was placed on the convolution surface first and
moved onto the lumen from there (MeshBuild.onto_wall), the lumen's own crease at a junction
pulled bisected wall edges up to 2.5 radii away, and the softening fallback took over: SimVascular's
five-outlet tree 11 blocks (min SJ 0.07), Gmsh's carotid artery.stl 6 blocks (0.12)."""
import json

import pytest

from tubemesh.cli import main

from .conftest import case_path


@pytest.mark.slow
@pytest.mark.parametrize("case", [("tree_five_outlets_sv", "model_surface.vtp"),
                                  ("carotid_bifurcation_gmsh", "artery.stl")])
def test_lumen_wall_meshes_certified_without_softening(case, tmp_path, capsys):
    surface = case_path(*case)
    sk = tmp_path / "skeleton.vtp"
    assert main(["skeleton", str(surface), "-o", str(sk), "-q"]) == 0
    capsys.readouterr()
    rc = main(["mesh", str(sk), "-o", str(tmp_path / "m.vtu"), "--lumen", str(surface), "--json", "-q"])
    out = capsys.readouterr().out
    summary = json.loads(out[out.index("{"):])
    assert rc == 0, summary
    assert summary["wall"] == "lumen"
    assert summary["certified_invalid"] == 0 and summary["uncertain"] == 0
    assert summary.get("fallback", {}).get("fallback_blocks", 0) == 0, summary.get("fallback")
    assert summary["min_scaled_jacobian"] > 0.1


@pytest.mark.slow
def test_centerline_with_a_lumen_reports_the_wall_deviation_on_the_moved_skeleton(tmp_path, capsys):
    """VMTK's iliac centerline stops short of the surface's caps; with --lumen its ends are moved
    into the cap planes (320 -> 323 skeleton points) and the blocks index that skeleton: the wall
    deviation's radii come from it (an IndexError before), and the wall on the lumen strays less
    than half a radius between its interpolation points."""
    sk = tmp_path / "c.vtp"
    assert main(["skeleton", str(case_path("iliac_bifurcation_vmtk", "aorta-centerline.vtp")), "-o", str(sk),
                 "-q"]) == 0
    capsys.readouterr()
    rc = main(["mesh", str(sk), "-o", str(tmp_path / "m.vtu"), "--lumen",
               str(case_path("iliac_bifurcation_vmtk", "aorta-surface.vtp")), "--json", "-q"])
    out = capsys.readouterr().out
    summary = json.loads(out[out.index("{"):])
    assert rc == 0 and summary["wall"] == "lumen", summary
    assert 0 < summary["wall_deviation"]["max_relative"] < 0.5
