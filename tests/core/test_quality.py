"""Quality metrics of Lagrange hexes against hand-derived values (numpy only, no vtk)."""
import numpy as np
import pytest

from tubemesh.hexmesh import HexMesh
from tubemesh.lagrange import hex_ijk
from tubemesh.quality import (
    METRICS,
    element_quality,
    element_volumes,
    equiangular_skewness,
    histogram,
    jacobians,
    quality_report,
    sample_points,
    scaled_jacobian,
)


def element(p, f=lambda x: x):
    """One order-p element: reference nodes ijk/p mapped by f ((n,3) -> (n,3))."""
    x = f(hex_ijk(p) / float(p))
    return HexMesh(points=np.asarray(x, float), cells=np.arange((p + 1) ** 3)[None], order=p)


def stack(*meshes):
    """Several single-element meshes of one order as one mesh (disjoint nodes)."""
    pts, cells, off = [], [], 0
    for m in meshes:
        pts.append(m.points)
        cells.append(m.cells + off)
        off += len(m.points)
    return HexMesh(points=np.vstack(pts), cells=np.vstack(cells), order=meshes[0].order)


def shear(a, moved=0, by=1):
    """x_moved' = x_moved + a * x_by (default x' = x + a y)."""
    def f(x):
        y = x.copy()
        y[:, moved] += a * x[:, by]
        return y
    return f


@pytest.mark.parametrize("p", [1, 2, 3, 4])
def test_unit_cube_is_ideal(p):
    q = element_quality(element(p))
    assert q.scaled_jacobian[0] == pytest.approx(1.0, abs=1e-13)
    assert q.skewness[0] == pytest.approx(0.0, abs=1e-7)
    assert q.min_det_j[0] == pytest.approx(1.0, abs=1e-12) and q.max_det_j[0] == pytest.approx(1.0, abs=1e-12)
    # the certified ratio is a lower bound through the (3p)^3 Bernstein transform, whose
    # conditioning turns the 1e-15 noise of the samples into ~1e-10 (p = 3) .. 1e-8 (p = 4)
    assert q.jacobian_ratio[0] == pytest.approx(1.0, abs=1e-7) and q.jacobian_ratio[0] <= 1.0 + 1e-13
    assert q.valid.all() and q.n_invalid == 0
    assert element_volumes(element(p))[0] == pytest.approx(1.0, abs=1e-13)


@pytest.mark.parametrize("p", [1, 2, 3])
def test_brick_scaled_rotated_translated(p):
    rng = np.random.default_rng(p)
    R, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    R *= np.sign(np.linalg.det(R))                      # proper rotation
    m = element(p, lambda x: (x * [2.0, 3.0, 0.5]) @ R.T + [10.0, -4.0, 7.0])
    q = element_quality(m)
    assert q.scaled_jacobian[0] == pytest.approx(1.0, abs=1e-12)
    assert q.skewness[0] == pytest.approx(0.0, abs=1e-7)
    assert q.min_det_j[0] == pytest.approx(3.0, rel=1e-12)   # volume 2 * 3 * 0.5 on [0,1]^3
    assert element_volumes(m)[0] == pytest.approx(3.0, rel=1e-12)


@pytest.mark.parametrize("p", [1, 2, 3])
@pytest.mark.parametrize("a", [0.3, 1.0, 2.5])
@pytest.mark.parametrize("moved,by", [(0, 1), (2, 0), (1, 2)])
def test_sheared_hex(p, a, moved, by):
    """x' = x + a y: J_s = (a, 1, 0) -> SJ = 1/sqrt(1+a^2); face angles 90 -/+ atan(a).
    The same in the (x, z) and (y, z) planes."""
    q = element_quality(element(p, shear(a, moved, by)))
    assert q.scaled_jacobian[0] == pytest.approx(1.0 / np.sqrt(1.0 + a * a), abs=1e-12)
    assert q.skewness[0] == pytest.approx(np.arctan(a) / (np.pi / 2), abs=1e-12)
    assert q.min_det_j[0] == pytest.approx(1.0, abs=1e-12) and q.jacobian_ratio[0] == pytest.approx(1.0)
    assert q.valid[0]


def test_curved_order2_parabolic_bend():
    """y' = y + c x^2 (exact at p = 2): J_r = (1, 2cx, 0), det J = 1.

    SJ = min 1/sqrt(1 + 4c^2x^2) = 1/sqrt(1 + 4c^2) at the nodes x = 1; the lattice chord on
    x in [1/2, 1] has slope 1.5 c -> skewness atan(1.5 c) / 90 deg.
    """
    c = 0.4
    q = element_quality(element(2, lambda x: np.c_[x[:, 0], x[:, 1] + c * x[:, 0] ** 2, x[:, 2]]))
    assert q.scaled_jacobian[0] == pytest.approx(1.0 / np.sqrt(1.0 + 4 * c * c), abs=1e-12)
    assert q.skewness[0] == pytest.approx(np.arctan(1.5 * c) / (np.pi / 2), abs=1e-12)
    assert q.min_det_j[0] == pytest.approx(1.0, abs=1e-12) and q.jacobian_ratio[0] == pytest.approx(1.0, abs=1e-12)


def test_curved_order2_stretch_has_varying_det():
    """x' = x + c x^2: det J = 1 + 2 c x in [1, 1 + 2c], columns orthogonal, volume 1 + c."""
    c = 0.3
    m = element(2, lambda x: np.c_[x[:, 0] + c * x[:, 0] ** 2, x[:, 1], x[:, 2]])
    q = element_quality(m)
    assert q.scaled_jacobian[0] == pytest.approx(1.0, abs=1e-12)
    assert q.min_det_j[0] == pytest.approx(1.0, abs=1e-12) and q.max_det_j[0] == pytest.approx(1 + 2 * c, abs=1e-12)
    # certified bounds: det J is linear, so its Bernstein coefficients are its values on the
    # degree-5 lattice and the bounds are exact; the ratio is to det J(centre) = 1 + c
    assert q.det_j_lower[0] == pytest.approx(1.0, abs=1e-9) and q.det_j_upper[0] == pytest.approx(1 + 2 * c, abs=1e-9)
    assert q.jacobian_ratio[0] == pytest.approx(1.0 / (1.0 + c), abs=1e-9)
    assert q.jacobian_ratio_max[0] == pytest.approx((1.0 + 2 * c) / (1.0 + c), abs=1e-9)
    assert q.skewness[0] == pytest.approx(0.0, abs=1e-7)
    assert element_volumes(m)[0] == pytest.approx(1.0 + c, abs=1e-13)


@pytest.mark.parametrize("p", [1, 2, 3])
def test_mirrored_element_is_invalid(p):
    q = element_quality(element(p, lambda x: x * [-1.0, 1.0, 1.0]))
    assert not q.valid[0] and q.n_invalid == 1
    assert q.scaled_jacobian[0] == pytest.approx(-1.0, abs=1e-12)
    assert q.min_det_j[0] == pytest.approx(-1.0, abs=1e-12)
    assert q.validity[0] == 0 and q.n_certified_invalid == 1 and q.n_uncertain == 0
    assert q.jacobian_ratio[0] == pytest.approx(-1.0, abs=1e-8)   # det J / |det J(centre)| = -1 throughout
    assert q.skewness[0] == pytest.approx(0.0, abs=1e-7)   # angles do not see orientation


def test_tangled_order3_element_with_fine_corners():
    """Mid-edge node (1,0,0) of a p = 3 cube pushed past the far corner: the corners (and so
    any linear check) are perfect, but det J < 0 in the middle of that edge."""
    p = 3
    m = element(p)
    m.points[1] = [1.6, 0.0, 0.0]                      # node i=1 (x = 1/3) on the edge j = k = 0
    q = element_quality(m)
    assert not q.valid[0] and q.min_det_j[0] < 0 and q.scaled_jacobian[0] < 0
    corners = HexMesh(points=m.points, cells=m.corner_cells()[:, [0, 1, 3, 2, 4, 5, 7, 6]], order=1)
    qc = element_quality(corners)                       # tubemesh order of the corners
    assert qc.valid[0] and qc.scaled_jacobian[0] == pytest.approx(1.0)
    # on the edge, J = [[dx/dr, *, *], [0, 1, 0], [0, 0, 1]], so det J = dx/dr of the 1D map with
    # nodes x = (0, 1.6, 2/3, 1) at r = (0, 1/3, 2/3, 1). By hand at r = 1/2 with
    # dN/dr(1/2) = (1/8, -27/8, 27/8, -1/8): dx/dr = (-27 * 1.6 + 27 * 2/3 - 1) / 8 = -3.275
    dxdr = np.array([(-27 * 1.6 + 27 * 2 / 3 - 1) / 8])
    from tubemesh.lagrange import equispaced_nodes, lagrange_basis
    _, d = lagrange_basis(equispaced_nodes(3), np.array([0.5]), derivative=True)
    assert np.allclose(d, [[1 / 8, -27 / 8, 27 / 8, -1 / 8]]) and dxdr[0] == pytest.approx(-3.275)
    J = jacobians(m.points, m.cells, 3, np.array([[0.5, 0.0, 0.0]]))
    assert np.linalg.det(J[0, 0]) == pytest.approx(dxdr[0], abs=1e-12)
    # the Gauss points and nodes see det J >= -2.8 only; the certificate's samples include the
    # edge midpoint (-3.275), and its lower bound holds against dense sampling
    g, n, _ = sample_points(3)
    dets = np.linalg.det(jacobians(m.points, m.cells, 3, np.vstack([g, n]))[0])
    assert dets.min() == pytest.approx(-2.8, abs=1e-12)
    assert q.min_det_j[0] <= -3.275 + 1e-12 and q.validity[0] == 0
    t = np.linspace(0, 1, 21)
    dense = np.linalg.det(jacobians(m.points, m.cells, 3, np.stack(np.meshgrid(t, t, t), -1).reshape(-1, 3))[0])
    assert q.det_j_lower[0] <= dense.min() <= q.min_det_j[0] + 1e-12


def test_sample_points_and_p1_definition():
    g, n, e = sample_points(1)
    assert g.shape == (8, 3) and n.shape == (8, 3) and np.array_equal(e, [[0.5, 0.5, 0.5]])
    g3, n3, e3 = sample_points(3)
    assert g3.shape == (64, 3) and n3.shape == (64, 3) and e3.shape == (0, 3)
    # p = 1 SJ (VTK's corners + centre) by hand for a tapered hex: top face shrunk by t
    t = 0.5
    m = element(1, lambda x: np.c_[0.5 + (x[:, 0] - 0.5) * (1 - t * x[:, 2]), 0.5 + (x[:, 1] - 0.5) * (1 - t * x[:, 2]), x[:, 2]])
    X = m.points
    sj_corner = []
    for c in range(8):  # brute force, per corner: edge vectors to the three lattice neighbours
        i, j, k = hex_ijk(1)[c]
        nb = [X[(1 - i) + 2 * j + 4 * k] - X[c], X[i + 2 * (1 - j) + 4 * k] - X[c], X[i + 2 * j + 4 * (1 - k)] - X[c]]
        s = (1 - 2 * i) * (1 - 2 * j) * (1 - 2 * k)
        sj_corner.append(s * np.linalg.det(np.array(nb)) / np.prod(np.linalg.norm(nb, axis=1)))
    Jc = jacobians(X, m.cells, 1, np.array([[0.5, 0.5, 0.5]]))[0, 0]
    sj_centre = np.linalg.det(Jc) / np.prod(np.linalg.norm(Jc, axis=0))
    assert scaled_jacobian(m)[0] == pytest.approx(min(min(sj_corner), sj_centre), abs=1e-14)
    # side edges slanted by (0.25, 0.25) over height 1: corner SJ 1/sqrt(1 + 2 * 0.25^2), centre 1
    assert sj_centre == pytest.approx(1.0, abs=1e-14)
    assert scaled_jacobian(m)[0] == pytest.approx(1 / np.sqrt(1 + 2 * 0.25 ** 2), abs=1e-12)


def test_many_elements_report_and_api_forms():
    meshes = [element(2, shear(a)) for a in np.linspace(0.0, 1.9, 20)]
    meshes.append(element(2, lambda x: x * [-1.0, 1.0, 1.0]))
    m = stack(*meshes)
    q = element_quality(m)
    q_small = element_quality(m.points, m.cells, 2, chunk=3)
    for k, v in q.as_dict().items():
        assert np.allclose(v, q_small.as_dict()[k], rtol=1e-14, atol=1e-14), k
    expected = 1 / np.sqrt(1 + np.linspace(0.0, 1.9, 20) ** 2)
    assert np.allclose(q.scaled_jacobian[:20], expected, atol=1e-12)
    rep = quality_report(m)
    assert rep["elements"] == 21 and rep["invalid"] == 1 and rep["order"] == 2
    assert set(METRICS) <= set(rep)
    sj = np.r_[expected, -1.0]
    assert rep["scaled_jacobian"]["min"] == pytest.approx(-1.0)
    assert rep["scaled_jacobian"]["max"] == pytest.approx(1.0)
    assert rep["scaled_jacobian"]["median"] == pytest.approx(np.median(sj), abs=1e-12)
    assert rep["scaled_jacobian"]["p5"] == pytest.approx(np.percentile(sj, 5), abs=1e-12)
    assert rep["skewness"]["max"] == pytest.approx(np.arctan(1.9) / (np.pi / 2), abs=1e-12)
    assert quality_report(q) == rep
    assert np.array_equal(equiangular_skewness(m), q.skewness)


def test_histogram():
    edges, centres, counts = histogram([0.1, 0.2, 0.2, 0.9, 1.0, -np.inf], bins=9, range=(0.1, 1.0))
    assert len(edges) == 10 and np.allclose(centres, np.linspace(0.15, 0.95, 9))
    assert counts.tolist() == [1, 2, 0, 0, 0, 0, 0, 0, 2]
    e, c, n = histogram(np.full(5, 0.7), bins=4)
    assert n.sum() == 5 and e[0] < 0.7 < e[-1]
