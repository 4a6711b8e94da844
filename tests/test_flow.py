"""benchmarks/flow.py (issue 19): the exact Poiseuille formulas, the wall-shear evaluation and the
Gmsh peer's boundary, in numpy; then the MFEM solve itself (skipped without `mfem`, i.e. in CI,
which installs only .[test,batch]) on the straight tube, where the answer is known.
"""
import importlib
import math
import sys
from pathlib import Path

import numpy as np
import pytest

BENCH = Path(__file__).resolve().parents[1] / "benchmarks"


def _load(name):
    if str(BENCH) not in sys.path:
        sys.path.insert(0, str(BENCH))
    return importlib.import_module(name)


flow = _load("flow")
common = _load("_common")


def _disc(n=200):
    """Midpoint rule on the unit disc in polar coordinates: points (m, 3) at z = 0, weights (m,)."""
    r = (np.arange(n) + 0.5) / n
    t = (np.arange(4 * n) + 0.5) * 2 * np.pi / (4 * n)
    R, T = np.meshgrid(r, t, indexing="ij")
    w = (R / n * 2 * np.pi / (4 * n)).ravel()
    return np.c_[(R * np.cos(T)).ravel(), (R * np.sin(T)).ravel(), np.zeros(R.size)], w


def test_poiseuille_profile_flux_pressure_and_wss():
    x, w = _disc()
    u, p = flow.poiseuille(x, 1.0, 0.7, 2.0, 3.0)
    assert w @ u[:, 2] == pytest.approx(math.pi * 0.7, rel=1e-4)          # Q = pi R^2 U
    assert flow.poiseuille(np.array([[0, 0, 0.0]]), 1.0, 0.7, 2.0, 3.0)[0][0, 2] == pytest.approx(1.4)
    assert flow.poiseuille(np.array([[1.0, 0, 3.0]]), 1.0, 0.7, 2.0, 3.0)[1][0] == 0.0
    # p = G (L - z), G = 8 mu U / R^2; WSS = mu |du/dr| at R = 4 mu U / R = 4 mu Q / (pi R^3)
    assert p[0] == pytest.approx(8 * 2.0 * 0.7 * 3.0)
    h = 1e-6
    dudr = (flow.poiseuille(np.array([[1.0 - h, 0, 0]]), 1.0, 0.7, 2.0, 3.0)[0][0, 2]) / h
    assert flow.poiseuille_wss(2.0, math.pi * 0.7, 1.0) == pytest.approx(2.0 * dudr, rel=1e-5)


def test_parabolic_inflow_has_the_mean_velocity_and_points_inward():
    x, w = _disc()
    n = np.array([0, 0, -1.0])                      # outward normal of an inlet at z = 0
    u = flow.parabolic_inflow(x, [0, 0, 0], n, 1.0, 0.5)
    assert w @ u[:, 2] == pytest.approx(math.pi * 0.5, rel=1e-4)
    assert np.abs(u[:, :2]).max() == 0.0 and u[:, 2].min() >= 0.0
    far = flow.parabolic_inflow(np.array([[1.5, 0, 0.0], [0, 0, 5.0]]), [0, 0, 0], n, 1.0, 0.5)
    assert far[0, 2] == 0.0 and far[1, 2] == pytest.approx(1.0)   # distance from the axis, not the centre


def test_tet_p2_basis_is_nodal_and_its_gradient_is_right():
    nodes = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1], [.5, 0, 0], [0, .5, 0], [0, 0, .5],
                      [.5, .5, 0], [.5, 0, .5], [0, .5, .5]])
    N, _ = flow.tet_p2_basis(nodes)
    assert np.allclose(N, np.eye(10), atol=1e-14)
    xi = np.array([[0.2, 0.3, 0.1]])
    _, dN = flow.tet_p2_basis(xi)
    h = 1e-6
    for a in range(3):
        e = np.zeros(3)
        e[a] = h
        fd = (flow.tet_p2_basis(xi + e)[0] - flow.tet_p2_basis(xi - e)[0]) / (2 * h)
        assert np.allclose(dN[a], fd, atol=1e-8)
    # the face rule integrates quadratics on a face exactly: mean of x^2 on face 0 (x + y + z = 1)
    pts, wt = flow.tet_face_points(0)
    assert wt.sum() == pytest.approx(1.0) and np.allclose(pts.sum(1), 1.0)
    assert wt @ pts[:, 0] ** 2 == pytest.approx(1 / 6)


def test_wall_shear_of_a_linear_flow_under_an_affine_map():
    """u = B x on the image x = A xi of the reference cell: du/dxi = B A; the wall shear on the
    image of the face xi_0 = 0 is the tangential part of mu (B + B^T) n, n = -A^-T e_0 normalised."""
    rng = np.random.default_rng(3)
    A = np.eye(3) + 0.3 * rng.standard_normal((3, 3))
    B = rng.standard_normal((3, 3))
    J = np.broadcast_to(A, (5, 3, 3))
    G = np.broadcast_to(B @ A, (5, 3, 3))
    wss, n, area = flow.wall_shear(J, G, 0.8, [-1.0, 0, 0])
    nn = -np.linalg.inv(A).T[:, 0]
    nn /= np.linalg.norm(nn)
    t = 0.8 * (B + B.T) @ nn
    assert np.allclose(n[0], nn) and np.allclose(wss[0], t - (t @ nn) * nn)
    assert abs(wss[0] @ nn) < 1e-12
    # area factor: |det A| |A^-T e_0| is the area of the face's image per unit reference area
    assert area[0] == pytest.approx(np.linalg.norm(np.cross(A[:, 1], A[:, 2])))


def test_hex_wall_samples_of_a_box_shear_flow():
    """One trilinear hex [0,2]x[0,1]x[0,3], u = (0, 0, g x): on the face x = 0 the WSS is mu g
    along -z... (tangential), its area is 3, and the points lie on the face."""
    from tubemesh.lagrange import gauss_lobatto_nodes, hex_ijk
    p = 2
    xi = gauss_lobatto_nodes(p)[hex_ijk(p)]                      # GLL nodes, lexicographic
    X = xi * np.array([2.0, 1.0, 3.0])
    U = np.c_[np.zeros(len(X)), np.zeros(len(X)), 5.0 * X[:, 0]]
    smp = flow.wall_samples_hex(X.T[None], U.T[None], p, p, np.array([[0, 0, 0]]), 0.5, 3)
    assert smp["weight"].sum() == pytest.approx(3.0)
    assert np.allclose(smp["points"][:, 0], 0.0)
    assert np.allclose(smp["normal"], [-1, 0, 0])
    assert np.allclose(smp["wss"], [0, 0, -2.5])                # mu (du_z/dx) n_x along z
    C = flow.element_face_centres_hex(X.T[None], p)[0]
    assert np.allclose(C[0], [0, 0.5, 1.5]) and np.allclose(C[5], [1, 0.5, 3])


def test_match_points_and_cap_frames_of_the_cylinder():
    a = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0.0]])
    assert flow.match_points(a, np.array([[1, 1e-12, 0], [5, 5, 5.0]]), 1e-9).tolist() == [1, -1]
    mesh = common.Mesher("cylinder").mesh(2, 1).mesh
    caps = flow.cap_frames(mesh)
    assert sorted(caps) == [1, 2]
    c, n, r = caps[1]
    assert np.allclose(c, 0, atol=1e-12) and np.allclose(n, [0, 0, -1])
    assert r == pytest.approx(1.0, abs=1e-2)                     # quadratic quarter arcs: area 0.988 pi
    assert np.allclose(caps[2][0], [0, 0, common.CYL_L]) and np.allclose(caps[2][1], [0, 0, 1])


def test_boundary_triangles_are_closed_and_know_their_face():
    mesh = common.Mesher("cylinder").mesh(3, 1).mesh
    V, T, tf, tuv = common.boundary_triangles(mesh, 3)
    assert len(T) == 2 * 9 * len(mesh.boundary_faces)
    e = np.sort(np.r_[T[:, [0, 1]], T[:, [1, 2]], T[:, [2, 0]]], axis=1)
    assert (np.unique(e, axis=0, return_counts=True)[1] == 2).all()
    for c in range(3):
        assert np.allclose(common.boundary_face_points(mesh, tf, tuv[:, c]), V[T[:, c]], atol=1e-12)


def test_schur_cg_solves_a_vector_laplacian_saddle_point_exactly():
    """schur_cg_stokes on a random saddle point with the vector-Laplacian structure A = I_3 (x) L
    (L SPD, B of full row rank): the same u, p as a dense solve to 1e-9, in fewer iterations
    than pressure unknowns (the preconditioner is a mass-like SPD matrix, not S itself)."""
    import scipy.sparse as sp
    rng = np.random.default_rng(3)
    m, n_p = 40, 25
    G = rng.normal(size=(m, m))
    L = sp.csr_matrix(G @ G.T + m * np.eye(m))
    B = sp.csr_matrix(rng.normal(size=(n_p, 3 * m)))
    Mp = sp.csr_matrix(np.diag(rng.uniform(0.5, 2.0, n_p)))
    r_u, r_p = rng.normal(size=3 * m), rng.normal(size=n_p)
    u, p, info = flow.schur_cg_stokes(L, B, Mp, r_u, r_p, mu=0.7)
    A = np.kron(np.eye(3), L.toarray())
    K = np.block([[A, B.toarray().T], [B.toarray(), np.zeros((n_p, n_p))]])
    x = np.linalg.solve(K, np.r_[r_u, r_p])
    assert np.allclose(np.r_[u, p], x, rtol=1e-9, atol=1e-9 * np.abs(x).max())
    assert info["converged"] and info["residual"] < 1e-9 and 1 < info["iterations"] <= 2 * n_p


def test_factorised_solves_definite_and_indefinite_symmetric_matrices():
    """Factorised: Cholesky where it can, LU where the matrix is indefinite (a curved P2 tet with
    a fold gave PARDISO error -4 in the Cholesky), the same answers as a dense solve."""
    import scipy.sparse as sp
    for M in (np.array([[4.0, 1, 0], [1, 3, 1], [0, 1, 2]]), np.array([[1.0, 2, 0], [2, 1, 0], [0, 0, 3]])):
        b = np.array([[1.0, 2], [3, 4], [5, 6]])
        assert np.allclose(flow.Factorised(sp.csr_matrix(M)).solve(b), np.linalg.solve(M, b))


def test_schur_and_direct_stokes_agree_on_the_tube():
    """The two Stokes solvers of FlowSolver on the order-2 tube: the same solution to 1e-9 and
    the Schur one's whole-system residual below 1e-10 (measured with the assembled blocks)."""
    pytest.importorskip("mfem.ser")
    import tempfile
    res = common.Mesher("cylinder").mesh(2, 1)
    with tempfile.TemporaryDirectory() as w:
        s = flow.solve_mesh(res.mesh, 3, 2, w, "t")
    c, n, R = flow.cap_frames(res.mesh)[1]
    g = s.dirichlet(lambda X: flow.parabolic_inflow(X, c, n, R, 1.0))
    states = {}
    for mode in ("direct", "schur"):
        s.stokes_solver = mode
        states[mode] = s.solve(g)[0]
    x, y = states["direct"]["x"], states["schur"]["x"]
    assert np.linalg.norm(x - y) < 1e-9 * np.linalg.norm(x)
    assert states["schur"]["solver"] == "schur-cg" and states["schur"]["residual"] < 1e-10
    assert states["schur"]["converged"] and states["schur"]["iterations"] > 5


def test_poiseuille_quick_line(capsys):
    """`flow.py --quick`: Stokes + Navier-Stokes on the order-3 tube, n = 1; the mean WSS is
    4 mu Q / (pi R^3) to < 0.5 % and the last line says so (~12 s)."""
    pytest.importorskip("mfem.ser")
    assert flow.main(["--quick"]) == 0
    last = capsys.readouterr().out.strip().splitlines()[-1]
    assert last.startswith("poiseuille p=3 n=1 wss relative error: ")
    assert float(last.split(":")[1]) < 5e-3


def test_gmsh_p2_tets_of_the_tube_carry_tags_and_solve_poiseuille(tmp_path):
    """The peer on the tube: tagged P2 tets from our order-4 boundary; Stokes on them gets the
    exact pressure drop 8 mu U L / R^2 = 24 to 1 % and the mean WSS 4 to 5 % at this coarse size."""
    pytest.importorskip("mfem.ser")
    pytest.importorskip("gmsh")
    ref = common.Mesher("cylinder").mesh(4, 1).mesh
    info = flow.gmsh_p2_tets(ref, 2, tmp_path / "t.msh")
    # wall edge midpoints moved by the sagitta of the 45-degree chords (4 faces around, s = 2)
    assert info["tets"] > 100 and info["max_snap"] == pytest.approx(1 - math.cos(math.pi / 8), rel=2e-2)
    s = flow.FlowSolver(tmp_path / "t.msh", 2, 1)
    assert sorted(s.mesh.bdr_attributes.ToList()) == [1, 2, 3] and s.is_tet
    faces = flow.tet_wall_faces(s, info["wall_centroids"])
    rows, _ = flow.run_flow(s, flow.cap_frames(ref)[1], lambda x: flow.wall_samples_tet(*s.evectors(x)[:2], faces, 1.0), [])
    st = rows[0]
    assert st["dp"] == pytest.approx(24.0, rel=1e-2)
    assert st["wss_mean"] == pytest.approx(4.0, rel=5e-2)
    assert st["wall_area"] == pytest.approx(2 * math.pi * 3, rel=2e-3)
    assert st["split_1"] == 1.0


def test_solution_vtu_has_the_poiseuille_fields_on_lagrange_cells(tmp_path):
    """Velocity and Pressure as VTU point data on our order-2 cells (VTK type 72), read back by
    VTK: at the nodes they are the exact Poiseuille fields to the coarse mesh's accuracy."""
    pytest.importorskip("mfem.ser")
    from vtkmodules.util.numpy_support import vtk_to_numpy

    from tubemesh.vtkio.hexmesh import read_vtu
    r = flow.poiseuille_case(2, 1, tmp_path)
    vel, pres = flow.point_values_hex(r["solver"], r["x"], r["mesh"])
    g = read_vtu(flow.write_solution_vtu(r["mesh"], vel, pres, tmp_path / "s.vtu"))
    assert g.GetCellType(0) == 72 and g.GetNumberOfPoints() == r["mesh"].n_points
    V = vtk_to_numpy(g.GetPointData().GetArray("Velocity"))
    P = vtk_to_numpy(g.GetPointData().GetArray("Pressure"))
    ue, pe = flow.poiseuille(vtk_to_numpy(g.GetPoints().GetData()), 1.0, 1.0, 1.0, common.CYL_L)
    assert np.abs(V - ue).max() < 0.025 * 2.0                  # peak velocity 2 U
    assert np.abs(P - pe).max() < 0.05 * 24.0                  # inlet pressure 8 mu U L / R^2
    assert np.abs(V[:, :2]).max() < 0.02 and V[:, 2].max() > 1.9


def _row(mesh, p, n, dofs, seconds, states):
    return {"mesh": mesh, "order": p, "elements_per_block": n, "dofs": dofs, "seconds": seconds,
            "elements": 1, "status": "valid",
            "states": [dict(re=re, dp=dp, wss_mean=w, split_1=s1, split_2=1 - s1, iterations=1, converged=True)
                       for re, dp, w, s1 in states]}


def test_references_errors_and_matched_dof_of_the_aorta_tables(capsys):
    """The reference of each Re is our largest run at that Re (a Stokes-only big run is not the
    Navier-Stokes reference); errors are relative; the peer is matched to our best run with at
    most 1.1x its DOF."""
    rows = [_row("tubemesh", 1, 1, 100, 1.0, [(0, 12.0, 1.2, 0.5), (300, 24.0, 2.4, 0.4)]),
            _row("tubemesh", 3, 1, 400, 4.0, [(0, 10.1, 1.01, 0.6), (300, 20.0, 2.0, 0.5)]),
            _row("tubemesh", 2, 2, 900, 9.0, [(0, 10.0, 1.0, 0.6)]),
            _row("gmsh P2 tets", 2, "s=3", 420, 2.0, [(0, 11.0, 0.9, 0.66), (300, 22.0, 1.8, 0.55)])]
    flow.assign_references(rows)
    s0 = {r["order"]: r["states"][0] for r in rows if r["mesh"] == "tubemesh"}
    assert "dp_error" not in s0[2] and s0[2]["reference"].startswith("p=2 n=2")
    assert s0[3]["dp_error"] == pytest.approx(0.01) and s0[1]["wss_error"] == pytest.approx(0.2)
    assert s0[1]["split_error"] == pytest.approx(1 / 4)            # the worse outlet: 0.5 vs 0.4 (0.5 vs 0.6 is 1/6)
    ns = rows[0]["states"][1]
    assert ns["reference"].startswith("p=3 n=1") and ns["dp_error"] == pytest.approx(0.2)
    tet = rows[3]["states"]
    assert tet[0]["dp_error"] == pytest.approx(0.1) and tet[1]["dp_error"] == pytest.approx(0.1)
    m0 = flow.matched_dof(rows, 0)
    assert m0[0][:4] == ["s=3", 420, "p3 n1 Q4", 400] and m0[0][4:6] == pytest.approx([0.1, 0.01])
    assert m0[0][-1] == "0.50"                                    # seconds tet / ours
    m300 = flow.matched_dof(rows, 300)                              # p3 n1 is the reference there: p1 n1
    assert m300[0][2] == "p1 n1 Q2" and m300[0][4:6] == pytest.approx([0.1, 0.2])
    flow.report_aorta(rows)
    assert "### aorta1, Re = 300" in capsys.readouterr().out


def test_a_diverged_state_is_compared_with_nothing_and_equal_dof_prefer_the_finer_geometry(capsys):
    """Isoparametric pairs (velocity order k = p) give two of our runs the same DOF: the reference
    is the higher-order geometry; a Newton step that did not converge has no error and is never
    the reference, and the report says so instead of printing a number."""
    rows = [_row("tubemesh", 3, 1, 400, 4.0, [(0, 10.2, 1.02, 0.6)]),
            _row("tubemesh", 4, 1, 400, 5.0, [(0, 10.0, 1.0, 0.6), (300, 99.0, 9.9, 0.1)]),
            _row("tubemesh", 2, 1, 100, 1.0, [(0, 11.0, 1.1, 0.6), (300, 20.0, 2.0, 0.5)])]
    for r in rows[:2]:
        r["velocity_order"] = 4
    rows[1]["states"][1]["converged"] = False
    flow.assign_references(rows)
    assert rows[0]["states"][0]["reference"].startswith("p=4 n=1 Q4") and "dp_error" not in rows[1]["states"][0]
    assert rows[0]["states"][0]["dp_error"] == pytest.approx(0.02)
    assert "dp_error" not in rows[1]["states"][1]                     # diverged: no error
    assert rows[2]["states"][1]["reference"].startswith("p=2 n=1 Q3")  # the converged run is the reference
    assert flow.velocity_label(rows[2]) == "Q3" and flow.velocity_label({"mesh": "gmsh P2 tets"}) == ""
    flow.report_aorta(rows)
    cells = next([c.strip() for c in l.split("|")[1:-1]] for l in capsys.readouterr().out.splitlines()
                 if l.count("|") > 10 and "99" in l)
    assert cells[9:12] == ["-", "-", "-"] and "NOT converged" in cells[12]   # dp, split, WSS errors; Newton
