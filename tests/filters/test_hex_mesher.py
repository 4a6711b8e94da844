import numpy as np
import pytest

from tubemesh.filters.hex_mesher import HighOrderHexMesher
from tubemesh.quality import element_quality, element_volumes
from tubemesh.skeleton import straight_tube
from tubemesh.vtkio.arrays import from_vtk_array, points_of
from tubemesh.vtkio.hexmesh import cell_types_of, vtk_to_hexmesh
from tubemesh.vtkio.skeleton_io import skeleton_to_polydata


@pytest.fixture(scope="module")
def tube_poly():
    return skeleton_to_polydata(straight_tube(6, 12.0, 1.0))


@pytest.mark.parametrize("p,n,m", [(1, 1, 0.0), (2, 2, 0.5), (3, 1, 0.0)])
def test_mesher_filter_outputs(tube_poly, p, n, m):
    f = HighOrderHexMesher()
    f.SetInputData(tube_poly)
    f.SetOrder(p)
    f.SetElementsPerBlock(n)
    f.SetGrading(m)
    f.Update()
    grid, bnd = f.GetOutputDataObject(0), f.GetOutputDataObject(1)
    mesh = f.mesh
    assert grid.GetNumberOfCells() == f.blocks.n_blocks * n ** 3 == mesh.n_cells
    assert grid.GetNumberOfPoints() == mesh.n_points
    assert set(cell_types_of(grid).tolist()) == ({12} if p == 1 else {72})
    np.testing.assert_array_equal(from_vtk_array(grid.GetCellData().GetArray("BlockId")), mesh.cell_data["BlockId"])
    ids = from_vtk_array(bnd.GetCellData().GetArray("BoundaryId"))
    assert sorted(set(ids.tolist())) == [0, 1, 2]
    assert (ids == 1).sum() == (ids == 2).sum() == 5 * n * n
    # the VTK grid maps back to the same mesh, all elements valid
    back = vtk_to_hexmesh(grid)
    np.testing.assert_array_equal(points_of(grid), mesh.points)
    assert element_volumes(back).sum() == pytest.approx(element_volumes(mesh).sum(), rel=1e-12)
    assert element_quality(mesh).valid.all()
    secs = grid.GetFieldData().GetArray("StageSeconds")
    assert secs.GetNumberOfComponents() == len(f.seconds) and "blocks" in f.seconds


def test_mesher_filter_rejects_bad_properties():
    f = HighOrderHexMesher()
    for setter, value in [("SetOrder", 0), ("SetGrading", 1.0), ("SetGradingKind", "linear"),
                          ("SetElementsPerBlock", -1), ("SetIsoValue", 2.5)]:
        with pytest.raises(ValueError):
            getattr(f, setter)(value)
    f.SetElementsPerBlock(2, 3, 4)
    assert f.GetElementsPerBlock() == (2, 3, 4)
    with pytest.raises(ValueError):    # automatic (0) is for every component or none
        f.SetElementsPerBlock(0, 2, 1)
    f.SetElementsPerBlock(0, 0, 0)     # automatic, as ParaView's default [0, 0, 0] sends it
    assert f.GetElementsPerBlock() == 0 and f._options["elements"] is None
    mt = f.GetMTime()
    f.SetOrder(2)                      # unchanged: no Modified()
    assert f.GetMTime() == mt


def test_mesher_filter_wall_nodes(tube_poly):
    """Order 3, one element per block: the Gauss-Lobatto wall (default) gets the cylinder's
    volume pi r^2 L far closer than nodes projected onto the surface; WallNodes switches."""
    exact = np.pi * 1.0 ** 2 * 12.0
    err = {}
    for kind in ("gauss-lobatto", "equispaced"):
        f = HighOrderHexMesher()
        f.SetInputData(tube_poly)
        f.SetOrder(3)
        if kind == "equispaced":
            f.SetWallNodes(kind)
        assert f.GetWallNodes() == kind
        f.Update()
        err[kind] = abs(element_volumes(f.mesh).sum() - exact) / exact
    assert err["equispaced"] > 5 * err["gauss-lobatto"], err      # measured 1.5e-3 vs 1.9e-4
    assert err["gauss-lobatto"] < 3e-4, err
    with pytest.raises(ValueError):
        HighOrderHexMesher().SetWallNodes("random")


def test_mesher_filter_reports_progress(tube_poly):
    """ParaView's progress bar: ProgressEvents rise from 0 to 1 through the surface, block and
    mesher stages."""
    from vtkmodules.vtkCommonCore import vtkCommand
    f = HighOrderHexMesher()
    f.SetInputData(tube_poly)
    seen = []
    f.AddObserver(vtkCommand.ProgressEvent, lambda obj, ev: seen.append(obj.GetProgress()))
    f.Update()
    assert len(seen) >= 5 and seen == sorted(seen) and seen[-1] == pytest.approx(1.0)


def test_mesher_filter_puts_the_wall_on_a_connected_lumen():
    """Port 1 (optional): a lumen surface; the wall nodes go onto it (an elliptic tube 1.15 x 0.9
    around a round skeleton of radius 1), every element certified valid."""
    from tests.core.test_lumen import elliptic_tube
    from tubemesh.hexmesh import WALL
    from tubemesh.vtkio.surface_io import triangles_to_polydata
    pts, faces = elliptic_tube()
    sk = skeleton_to_polydata(straight_tube(12, length=12.0, radius=1.0))
    f = HighOrderHexMesher()
    f.SetInputDataObject(0, sk)
    f.SetInputDataObject(1, triangles_to_polydata(pts, faces))
    f.SetOrder(2)
    f.Update()
    mesh = f.mesh
    assert element_quality(mesh).n_invalid == 0
    x = mesh.points[np.unique(mesh.boundary_faces[mesh.boundary_ids == WALL])]
    inner = (x[:, 2] > 1) & (x[:, 2] < 11)
    assert np.abs(np.hypot(x[inner, 0] / 1.15, x[inner, 1] / 0.9) - 1.0).max() < 0.02


def test_mesher_filter_wall_surface_convolution_ignores_the_lumen():
    """WallSurface convolution (WallOptions.wall): port 1 stays connected but the wall stays on
    the round convolution surface, > 8 % off the elliptic lumen; the property takes the spec's
    choices only."""
    from tests.core.test_lumen import elliptic_tube
    from tubemesh.hexmesh import WALL
    from tubemesh.vtkio.surface_io import triangles_to_polydata
    pts, faces = elliptic_tube()
    f = HighOrderHexMesher()
    f.SetInputDataObject(0, skeleton_to_polydata(straight_tube(12, length=12.0, radius=1.0)))
    f.SetInputDataObject(1, triangles_to_polydata(pts, faces))
    assert f.GetWallSurface() == "auto"
    f.SetWallSurface("convolution")
    with pytest.raises(ValueError, match="WallSurface"):
        f.SetWallSurface("lumen")
    f.SetOrder(2)
    f.Update()
    x = f.mesh.points[np.unique(f.mesh.boundary_faces[f.mesh.boundary_ids == WALL])]
    inner = (x[:, 2] > 1) & (x[:, 2] < 11)
    assert np.abs(np.hypot(x[inner, 0] / 1.15, x[inner, 1] / 0.9) - 1.0).max() > 0.08


def test_mesher_filter_tells_a_rebuild_in_the_output_messages(tube_poly, monkeypatch):
    """The pipeline's notify (a rebuild after a mesh refusal, which can take minutes) reaches
    ParaView's Output Messages as text, and the filter keeps it in .messages."""
    from tubemesh import pipeline
    real = pipeline.mesh_skeleton

    def refused_once(*args, notify=None, **kw):
        notify("mesh refused (...): building the blocks again, adapted there (rebuild 1 of at most 10)")
        return real(*args, notify=notify, **kw)
    monkeypatch.setattr(pipeline, "mesh_skeleton", refused_once)
    f = HighOrderHexMesher()
    f.SetInputData(tube_poly)
    f.Update()
    assert f.GetOutputDataObject(0).GetNumberOfCells() > 0 and not getattr(f, "warnings", [])
    assert f.messages == ["mesh refused (...): building the blocks again, adapted there (rebuild 1 of at most 10)"]
    f.SetOrder(3)                  # a second run keeps its own messages, not the sum of both runs'
    f.Update()
    assert len(f.messages) == 1
