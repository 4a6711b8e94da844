"""VTK node order of Lagrange cells, HexMesh <-> vtkUnstructuredGrid, VTU / legacy files."""
import numpy as np
import pytest
from vtkmodules.vtkCommonCore import reference
from vtkmodules.vtkCommonDataModel import (
    VTK_HEXAHEDRON,
    VTK_LAGRANGE_HEXAHEDRON,
    VTK_LAGRANGE_QUADRILATERAL,
    VTK_QUAD,
    VTK_TETRA,
    VTK_TRIQUADRATIC_HEXAHEDRON,
    vtkTriQuadraticHexahedron,
    vtkUnstructuredGrid,
)

from tubemesh.hexmesh import HexMesh, MeshError
from tubemesh.lagrange import gauss_legendre_01, hex_basis, hex_ijk, quad_ij
from tubemesh.vtkio.arrays import from_vtk_array, points_of, to_cell_array, to_vtk_points
from tubemesh.vtkio.hexmesh import (
    boundary_to_vtk,
    hexmesh_to_vtk,
    read_vtu,
    vtk_lagrange_hex_permutation,
    vtk_lagrange_quad_permutation,
    vtk_to_hexmesh,
    write_vtu,
)


# ---------------------------------------------------------------- helpers
def documented_vtk_hex_order(p):
    """(i, j, k) of each VTK node, written out from the rules in vtk-paraview-facts.md."""
    r = range(1, p)
    out = [(0, 0, 0), (p, 0, 0), (p, p, 0), (0, p, 0), (0, 0, p), (p, 0, p), (p, p, p), (0, p, p)]
    for k in (0, p):
        out += [(t, 0, k) for t in r] + [(p, t, k) for t in r] + [(t, p, k) for t in r] + [(0, t, k) for t in r]
    for i, j in ((0, 0), (p, 0), (p, p), (0, p)):
        out += [(i, j, t) for t in r]
    for i in (0, p):
        out += [(i, a, b) for b in r for a in r]
    for j in (0, p):
        out += [(a, j, b) for b in r for a in r]
    for k in (0, p):
        out += [(a, b, k) for b in r for a in r]
    out += [(a, b, c) for c in r for b in r for a in r]
    return np.array(out)


def lattice_mesh(p, n=(2, 1, 1), h=1.0):
    """Structured block of n[0] x n[1] x n[2] order-p elements with shared nodes, tubemesh order."""
    nx, ny, nz = (np.array(n) * p + 1)
    g = np.stack(np.meshgrid(np.arange(nx), np.arange(ny), np.arange(nz), indexing="ij"), -1).reshape(-1, 3)
    gid = lambda i, j, k: i * ny * nz + j * nz + k  # noqa: E731
    e = np.stack(np.meshgrid(*[np.arange(m) for m in n], indexing="ij"), -1).reshape(-1, 3) * p
    ijk = hex_ijk(p)
    cells = gid(e[:, None, 0] + ijk[None, :, 0], e[:, None, 1] + ijk[None, :, 1], e[:, None, 2] + ijk[None, :, 2])
    return HexMesh(points=g * (h / p), cells=cells, order=p,
                   cell_data={"BlockId": np.arange(len(cells)), "BranchId": np.zeros(len(cells), np.int64)})


def curved(points):
    """A smooth bend: the reference block wrapped around the z axis."""
    x, y, z = points.T
    r, t = 2.0 + x, 0.6 * y + 0.1 * z * z
    return np.c_[r * np.cos(t), r * np.sin(t), z + 0.2 * x * y]


def gauss_volume(mesh):
    q, w = gauss_legendre_01(mesh.order + 2)
    xi = np.stack(np.meshgrid(q, q, q, indexing="ij"), -1).reshape(-1, 3)
    wt = np.einsum("a,b,c->abc", w, w, w).ravel()
    _, dN = hex_basis(mesh.order, xi, derivative=True)
    X = mesh.points[mesh.cells]                     # (nc, n, 3)
    J = np.einsum("dqn,enx->eqxd", dN, X)           # (nc, nq, 3, 3)
    return np.einsum("eq,q->e", np.linalg.det(J), wt)


# ---------------------------------------------------------------- permutations
@pytest.mark.parametrize("p", range(1, 7))
def test_hex_permutation_follows_documented_rules(p):
    perm = vtk_lagrange_hex_permutation(p)
    assert sorted(perm) == list(range((p + 1) ** 3))
    assert np.array_equal(hex_ijk(p)[perm], documented_vtk_hex_order(p))
    inv = np.argsort(perm)
    a = np.arange((p + 1) ** 3)[None] * 7 + 3
    assert np.array_equal(a[:, perm][:, inv], a)   # round trip


def test_p1_is_linear_hex_and_p2_is_triquadratic_order():
    ijk1 = hex_ijk(1)[vtk_lagrange_hex_permutation(1)]
    assert np.array_equal(ijk1, [[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0, 0, 1], [1, 0, 1], [1, 1, 1], [0, 1, 1]])
    pc = vtkTriQuadraticHexahedron().GetParametricCoords()
    tq = np.array([pc[i] for i in range(81)]).reshape(27, 3)
    assert np.array_equal(hex_ijk(2)[vtk_lagrange_hex_permutation(2)] / 2.0, tq)


@pytest.mark.parametrize("p", range(1, 6))
def test_quad_permutation(p):
    perm = vtk_lagrange_quad_permutation(p)
    ij = quad_ij(p)[perm]
    r = list(range(1, p))
    expect = [(0, 0), (p, 0), (p, p), (0, p)] + [(t, 0) for t in r] + [(p, t) for t in r] \
        + [(t, p) for t in r] + [(0, t) for t in r] + [(a, b) for b in r for a in r]
    assert np.array_equal(ij, expect)


# ---------------------------------------------------------------- grids
@pytest.mark.parametrize("p", [2, 3, 4])
def test_vtk_interpolates_our_curved_cell_like_we_do(p):
    """VTK's own Lagrange map of the written cell equals ours at random parametric points."""
    mesh = lattice_mesh(p, (1, 1, 1))
    mesh.points = curved(mesh.points)
    grid = hexmesh_to_vtk(mesh)
    assert grid.GetCellType(0) == VTK_LAGRANGE_HEXAHEDRON
    cell = grid.GetCell(0)
    xi = np.random.default_rng(1).random((20, 3))
    ours = hex_basis(p, xi) @ mesh.points[mesh.cells[0]]
    loc = []
    for x in xi:  # 20 points
        pt, w = [0.0, 0.0, 0.0], [0.0] * (p + 1) ** 3
        cell.EvaluateLocation(reference(0), list(x), pt, w)
        loc.append(pt)
    assert np.abs(np.array(loc) - ours).max() < 1e-12


def test_p3_curved_cell_round_trip_identical_points(tmp_path):
    mesh = lattice_mesh(3, (2, 1, 1))
    mesh.points = curved(mesh.points)
    grid = hexmesh_to_vtk(mesh)
    deg = from_vtk_array(grid.GetCellData().GetHigherOrderDegrees())
    assert grid.GetCellData().GetHigherOrderDegrees().GetName() == "HigherOrderDegrees"
    assert deg.shape == (2, 3) and (deg == 3).all() and grid.GetCellData().GetHigherOrderDegrees().GetDataType() == 6
    back = vtk_to_hexmesh(grid)
    assert back.order == 3 and np.array_equal(back.cells, mesh.cells)
    assert np.array_equal(back.points[back.cells], mesh.points[mesh.cells])
    assert np.array_equal(back.cell_data["BlockId"], [0, 1]) and "HigherOrderDegrees" not in back.cell_data
    f = write_vtu(mesh, tmp_path / "m.vtu")
    again = vtk_to_hexmesh(read_vtu(f))
    assert np.abs(again.points[again.cells] - mesh.points[mesh.cells]).max() <= 1e-12
    assert np.array_equal(again.cell_data["BranchId"], [0, 0])
    assert np.allclose(gauss_volume(again), gauss_volume(mesh), rtol=0, atol=1e-12)


def test_cell_types_are_an_explicit_array():
    # VTK 9.7 keeps SetCells(type, cells) implicit, and its XML writer then asks each cell for
    # its type (5x slower writes); set_cells stores the array, the same file bytes
    mesh = lattice_mesh(3, (2, 1, 1))
    ijk = hex_ijk(3)
    mesh.boundary_faces = mesh.cells[:, ijk[:, 2] == 3]              # the top faces
    mesh.boundary_ids, mesh.boundary_names = np.array([0, 0]), ("wall",)
    for grid, kind in ((hexmesh_to_vtk(mesh), VTK_LAGRANGE_HEXAHEDRON), (boundary_to_vtk(mesh), VTK_LAGRANGE_QUADRILATERAL)):
        types = grid.GetCellTypes()           # an implicit one is a vtkConstantArray
        assert types.GetClassName() == "vtkTypeUInt8Array" and types.GetNumberOfTuples() == grid.GetNumberOfCells()
        assert set(from_vtk_array(types).tolist()) == {kind}


def test_linear_mesh_as_hexahedron_or_lagrange():
    mesh = lattice_mesh(1, (2, 2, 1))
    g = hexmesh_to_vtk(mesh)
    assert {g.GetCellType(i) for i in range(4)} == {VTK_HEXAHEDRON}
    assert g.GetCellData().GetHigherOrderDegrees() is None
    g2 = hexmesh_to_vtk(mesh, linear_as_hexahedron=False)
    assert g2.GetCellType(0) == VTK_LAGRANGE_HEXAHEDRON
    for grid in (g, g2):
        m = vtk_to_hexmesh(grid)
        assert m.order == 1 and np.array_equal(m.cells, mesh.cells)
    assert np.allclose(gauss_volume(mesh), 1.0)


def test_triquadratic_and_lagrange_p2_have_equal_gauss_volume():
    mesh = lattice_mesh(2, (2, 1, 1))
    mesh.points = curved(mesh.points)
    lag = hexmesh_to_vtk(mesh)
    tq = vtkUnstructuredGrid()
    tq.SetPoints(to_vtk_points(mesh.points))
    conn = mesh.cells[:, vtk_lagrange_hex_permutation(2)]
    tq.SetCells(VTK_TRIQUADRATIC_HEXAHEDRON, to_cell_array(conn.ravel(), np.arange(3) * 27))
    m_tq, m_lag = vtk_to_hexmesh(tq), vtk_to_hexmesh(lag)
    assert m_tq.order == m_lag.order == 2
    v_tq, v_lag = gauss_volume(m_tq), gauss_volume(m_lag)
    assert np.abs(v_tq - v_lag).max() < 1e-14 * np.abs(v_lag).max()
    # and VTK's triquadratic map agrees with ours (so the shared order is real)
    cell, xi = tq.GetCell(1), np.array([0.2, 0.7, 0.4])
    pt, w = [0.0] * 3, [0.0] * 27
    cell.EvaluateLocation(reference(0), list(xi), pt, w)
    assert np.allclose(pt, hex_basis(2, xi[None]) @ mesh.points[mesh.cells[1]], atol=1e-12)
    # exact volume of the bend: det = (2 + x)(0.6 - 0.04 x z) over [0,2]x[0,1]^2 -> 3.6 - 0.04 * (20/3) / 2
    exact = 3.6 - 0.04 * (20.0 / 3.0) / 2.0
    assert 1e-5 < abs(v_lag.sum() - exact) < 2e-3   # p = 2 interpolation of a non-polynomial map


def test_wrong_cells_are_named():
    g = vtkUnstructuredGrid()
    g.SetPoints(to_vtk_points(np.eye(4, 3)))
    g.SetCells(VTK_TETRA, to_cell_array(np.arange(4), np.array([0, 4])))
    with pytest.raises(MeshError, match="cell 0 is vtkTetra"):
        vtk_to_hexmesh(g)
    a, b = hexmesh_to_vtk(lattice_mesh(2, (1, 1, 1))), hexmesh_to_vtk(lattice_mesh(3, (1, 1, 1)))
    from vtkmodules.vtkFiltersCore import vtkAppendFilter
    app = vtkAppendFilter()
    app.AddInputData(a)
    app.AddInputData(b)
    app.Update()
    with pytest.raises(MeshError, match="cell 1 has order 3 but cell 0 has order 2"):
        vtk_to_hexmesh(app.GetOutput())


def test_boundary_grid_round_trip():
    p = 2
    mesh = lattice_mesh(p, (1, 1, 1))
    ijk = hex_ijk(p)
    # bottom face k = 0 (normal -z: i x j must point outward -> swap i, j) and top face k = p
    bot = mesh.cells[0][(ijk[:, 2] == 0)].reshape(p + 1, p + 1).T.ravel()
    top = mesh.cells[0][(ijk[:, 2] == p)]
    mesh.boundary_faces = np.stack([bot, top])
    mesh.boundary_ids = np.array([1, 2])
    mesh.boundary_names = ("wall", "inlet", "outlet_1")
    b = boundary_to_vtk(mesh)
    assert b.GetNumberOfCells() == 2 and b.GetCellType(0) == VTK_LAGRANGE_QUADRILATERAL
    assert b.GetNumberOfPoints() == 18
    assert np.array_equal(from_vtk_array(b.GetCellData().GetArray("BoundaryId")), [1, 2])
    names = b.GetFieldData().GetAbstractArray("BoundaryNames")
    assert [names.GetValue(i) for i in range(names.GetNumberOfValues())] == ["wall", "inlet", "outlet_1"]
    # VTK's quad normal (from its corner order) points outward for both faces
    pts = points_of(b)
    for c, sign in ((0, -1), (1, 1)):
        ids = [b.GetCell(c).GetPointId(i) for i in range(3)]
        n = np.cross(pts[ids[1]] - pts[ids[0]], pts[ids[2]] - pts[ids[1]])
        assert np.sign(n[2]) == sign
    m = vtk_to_hexmesh(hexmesh_to_vtk(mesh), boundary=b)
    assert np.array_equal(m.boundary_faces, mesh.boundary_faces) and np.array_equal(m.boundary_ids, [1, 2])
    assert m.boundary_names == ("wall", "inlet", "outlet_1")
    mesh1 = lattice_mesh(1, (1, 1, 1))
    mesh1.boundary_faces = mesh1.cells[:, :4]
    assert boundary_to_vtk(mesh1).GetCellType(0) == VTK_QUAD


def test_vtu_file_is_binary_compressed_and_legacy_is_51(tmp_path):
    mesh = lattice_mesh(3, (2, 2, 2))
    mesh.points = curved(mesh.points)
    f = write_vtu(hexmesh_to_vtk(mesh), tmp_path / "m.vtu")
    head = f.read_bytes()[:400].decode("latin1")
    assert 'compressor="vtkZLibDataCompressor"' in head and 'version="2.' in head
    assert 'format="appended"' in f.read_bytes().decode("latin1")
    back = vtk_to_hexmesh(read_vtu(f))
    assert np.abs(back.points - mesh.points).max() <= 1e-12
    leg = write_vtu(mesh, tmp_path / "m.vtk")
    assert leg.read_bytes()[:30].startswith(b"# vtk DataFile Version 5.1")
    back = vtk_to_hexmesh(read_vtu(leg))
    assert np.abs(back.points[back.cells] - mesh.points[mesh.cells]).max() <= 1e-12
    assert np.array_equal(back.cell_data["BlockId"], np.arange(8))
    with pytest.raises(FileNotFoundError):
        read_vtu(tmp_path / "missing.vtu")


def test_meshio_reads_legacy_51(tmp_path):
    meshio = pytest.importorskip("meshio")
    mesh = lattice_mesh(2, (2, 1, 1))
    mesh.points = curved(mesh.points)
    # meshio 5.3.5 fails on binary legacy files with cell fields (np.fromfile on a buffered
    # file); ASCII 5.1 is read right, with VTK's ~11 significant digits.
    for binary, tol in ((False, 1e-9),):
        m = meshio.read(write_vtu(mesh, tmp_path / f"m{binary}.vtk", binary=binary))
        block = m.cells[0]
        assert block.type == "VTK_LAGRANGE_HEXAHEDRON" and block.data.shape == (2, 27)
        assert np.abs(m.points[block.data] - mesh.points[mesh.cells][:, vtk_lagrange_hex_permutation(2)]).max() < tol
        assert np.array_equal(m.cell_data["BlockId"][0], [0, 1])


def test_anisotropic_orders_are_refused():
    grid = hexmesh_to_vtk(lattice_mesh(2, (2, 1, 1)))
    deg = grid.GetCellData().GetHigherOrderDegrees()
    deg.SetTuple3(1, 2, 2, 1)
    with pytest.raises(MeshError, match=r"cell 1 has orders \(2, 2, 1\) by direction"):
        vtk_to_hexmesh(grid)
