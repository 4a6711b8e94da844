"""Regression: the SimVascular side-branch vessel (../shared/cases/vessel_side_branch_sv) meshes
certified valid at default options (it was refused: "3 blocks are inverted at a corner")."""
import json

import pytest

from tubemesh.cli import main

from .conftest import case_path


@pytest.fixture(scope="module")
def side_branch_skeleton(tmp_path_factory):
    surface = case_path("vessel_side_branch_sv", "model-2-70-deg.vtp")
    out = tmp_path_factory.mktemp("side") / "side.vtp"
    assert main(["skeleton", str(surface), "-o", str(out), "-q"]) == 0
    return out


@pytest.mark.slow
@pytest.mark.parametrize("order, elements", [(2, 1), (3, 2)])
def test_side_branch_meshes_certified_valid(side_branch_skeleton, tmp_path, capsys, order, elements):
    capsys.readouterr()
    rc = main(["mesh", str(side_branch_skeleton), "-o", str(tmp_path / "m.vtu"), "--order", str(order),
               "--elements", str(elements), "--json", "-q"])
    out = capsys.readouterr().out
    summary = json.loads(out[out.index("{"):])
    assert rc == 0, summary
    assert summary["certified_invalid"] == 0 and summary["uncertain"] == 0
    assert summary["certified_valid"] == summary["elements"]
    # every end of the vessel keeps its cap (3 ends: the branch is not cut short)
    assert set(summary["boundary"]) >= {"wall", "inlet", "outlet_1", "outlet_2"}
    # the branch keeps its cross-sections (it once shrank to one, the cap, at its root)
    assert summary["blocks"] >= 60
