"""MFEM (optional `.[fem]` extra) reads our curved VTU as curved geometry of the right volume."""
import numpy as np
import pytest

mfem = pytest.importorskip("mfem.ser")


def test_mfem_reads_order3_tube(tmp_path):
    from tubemesh.pipeline import mesh_skeleton
    from tubemesh.quality import element_volumes
    from tubemesh.skeleton import straight_tube
    from tubemesh.vtkio.hexmesh import write_vtu
    mesh, *_ = mesh_skeleton(straight_tube(6, 3.0, 1.0), order=3, elements=4)
    write_vtu(mesh, tmp_path / "m.vtu")
    m = mfem.Mesh(str(tmp_path / "m.vtu"), 1, 1)
    assert m.GetNE() == mesh.n_cells
    fec = mfem.H1_FECollection(1, 3)
    fes = mfem.FiniteElementSpace(m, fec)
    one = mfem.GridFunction(fes)
    one.Assign(1.0)
    lf = mfem.LinearForm(fes)
    lf.AddDomainIntegrator(mfem.DomainLFIntegrator(mfem.ConstantCoefficient(1.0), 2 * 3 + 2))
    lf.Assemble()
    vol = lf.Sum()
    ours = element_volumes(mesh.points, mesh.cells, 3).sum()
    assert np.isclose(vol, ours, rtol=1e-9)
    assert abs(vol - np.pi * 3.0) / (np.pi * 3.0) < 1e-4
