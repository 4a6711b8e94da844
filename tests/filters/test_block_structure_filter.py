import numpy as np
import pytest

from tests.core.blockcases import y_bifurcation
from tubemesh.filters.block_structure import BlockStructureFilter
from tubemesh.filters.hex_mesher import HighOrderHexMesher
from tubemesh.vtkio.arrays import from_vtk_array
from tubemesh.vtkio.skeleton_io import skeleton_to_polydata


def test_block_filter_outputs_and_matches_mesher_blocks():
    sk = y_bifurcation(90)
    f = BlockStructureFilter()
    f.SetInputData(skeleton_to_polydata(sk))
    f.SetMinAngle(45)
    f.Update()
    grid, bnd = f.GetOutputDataObject(0), f.GetOutputDataObject(1)
    assert grid.GetNumberOfCells() == f.blocks.n_blocks and grid.GetCellType(0) == 12
    sj = from_vtk_array(grid.GetCellData().GetArray("ScaledJacobian"))
    assert sj.min() >= 0.2
    ids = from_vtk_array(bnd.GetCellData().GetArray("BoundaryId"))
    assert sorted(np.unique(ids).tolist()) == [0, 1, 2, 3] and (np.bincount(ids)[1:] == 5).all()
    names = bnd.GetFieldData().GetAbstractArray("BoundaryNames")
    assert [names.GetValue(i) for i in range(names.GetNumberOfValues())] == ["wall", "inlet", "outlet_1", "outlet_2"]
    m = HighOrderHexMesher()
    m.SetInputData(skeleton_to_polydata(sk))
    m.SetOrder(1)
    m.SetMinAngle(45)
    m.Update()
    assert m.GetOutputDataObject(0).GetNumberOfCells() == grid.GetNumberOfCells()


@pytest.mark.parametrize("setter,value", [("SetMinSpacing", -1), ("SetMinAngle", 200), ("SetInlet", -5),
                                          ("SetIsoValue", 2.5), ("SetCoreRatio", 0.95)])
def test_bad_properties_raise(setter, value):
    with pytest.raises(ValueError, match="must be"):
        getattr(BlockStructureFilter(), setter)(value)
