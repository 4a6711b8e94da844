import numpy as np
import pytest

from tubemesh.mesher import mesh_blocks
from tubemesh.mesher.grading import check_grading, edge_parameters, first_layer, scaling

from .blockfixtures import straight_tube


@pytest.mark.parametrize("m", [-0.9, -0.3, 0.0, 0.5, 0.9])
def test_quadratic_matches_eq10(m):
    t = np.linspace(-1, 1, 21)
    f = m * t ** 2 / 2 + t + m / 2                          # eq. (10), range [m - 1, m + 1]
    g = scaling((t + 1) / 2, m, "quadratic")
    np.testing.assert_allclose(g, (f - (m - 1)) / 2, atol=1e-15)
    assert np.all(np.diff(g) > 0)


@pytest.mark.parametrize("m", [-0.9, -0.3, 0.0, 0.5, 0.9])
def test_cubic_matches_eq11(m):
    t = np.linspace(-1, 1, 21)
    f = t - m * (t ** 3 - t) / 2                            # eq. (11), range [-1, 1]
    g = scaling((t + 1) / 2, m, "cubic")
    np.testing.assert_allclose(g, (f + 1) / 2, atol=1e-15)
    np.testing.assert_allclose(g + g[::-1], 1.0, atol=1e-15)   # symmetric
    assert np.all(np.diff(g) > 0)


def test_positive_m_crowds_at_start():
    s = edge_parameters(10, 1, 0.5, "quadratic")
    d = np.diff(s)
    assert d[0] < d[-1] and np.all(np.diff(d) > 0)
    assert first_layer(10, 0.5) == pytest.approx((1 - 0.5 + 0.5 / 10) / 10, rel=1e-14)


def test_high_order_nodes_equispaced_in_element():
    n, p, m = 4, 3, 0.6
    s = edge_parameters(n, p, m)
    v = scaling(np.arange(n + 1) / n, m)
    np.testing.assert_allclose(s[::p], v, atol=1e-15)
    for e in range(n):
        np.testing.assert_allclose(np.diff(s[e * p:(e + 1) * p + 1]), (v[e + 1] - v[e]) / p, atol=1e-15)


def test_bad_grading_rejected():
    with pytest.raises(ValueError, match="outside"):
        check_grading(1.0, "quadratic")
    with pytest.raises(ValueError, match="kind"):
        check_grading(0.1, "cubical")


@pytest.mark.parametrize("kind", ["quadratic", "cubic"])
@pytest.mark.parametrize("n,p,m", [(4, 1, 0.5), (3, 2, 0.8), (6, 2, -0.4)])
def test_first_layer_thickness_at_wall(kind, n, p, m):
    bs, surf = straight_tube(2, radius=1.0, side=0.5)
    mesh = mesh_blocks(bs, surf, order=p, elements=n, grading=m, grading_kind=kind)
    # radial line of the outer block at angle 45 deg in the first cross-section (z = 0):
    # inner corner at distance h, wall at 1
    h = 0.5 / 2 * np.sqrt(2)
    P = mesh.points
    on_ray = (np.abs(P[:, 2]) < 1e-12) & (np.abs(P[:, 0] - P[:, 1]) < 1e-12) & (P[:, 0] > 0)
    r = np.sort(np.hypot(P[on_ray, 0], P[on_ray, 1]))
    r = r[r >= h - 1e-12]
    assert len(r) == n * p + 1
    first = (r[-1] - r[-1 - p]) / (1 - h)             # thickness of the element layer at the wall
    expected = first_layer(n, m, kind)
    assert first == pytest.approx(expected, rel=1e-12)
    if m > 0:
        assert first < 1.0 / n
