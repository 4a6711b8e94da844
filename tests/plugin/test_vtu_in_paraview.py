"""Our VTU of curved Lagrange hexes read by ParaView's own reader: same nodes, same volume."""
import pytest

from tests.plugin.pvrun import run

pytestmark = pytest.mark.paraview


def test_paraview_reader_keeps_the_curved_volume(tmp_path):
    from tests.core.blockcases import y_bifurcation
    from tubemesh.pipeline import mesh_skeleton
    from tubemesh.quality import element_volumes
    from tubemesh.vtkio.hexmesh import write_vtu
    mesh, *_ = mesh_skeleton(y_bifurcation(90), order=3, elements=1, grading=0.3)
    path = tmp_path / "y.vtu"
    write_vtu(mesh, path)
    ours = float(element_volumes(mesh).sum())
    res, _, _ = run(f"""
        from tubemesh.vtkio.hexmesh import vtk_to_hexmesh
        from tubemesh.quality import element_volumes
        r = XMLUnstructuredGridReader(FileName=[{str(path)!r}])
        r.UpdatePipeline()
        grid = servermanager.Fetch(r)
        m = vtk_to_hexmesh(grid)
        report(cells=int(grid.GetNumberOfCells()), type=int(grid.GetCellType(0)), order=int(m.order),
               volume=float(element_volumes(m).sum()))
        """, tmp_path, prelude=True)
    assert (res["cells"], res["type"], res["order"]) == (mesh.n_cells, 72, 3)
    assert abs(res["volume"] - ours) <= 1e-12 * ours
