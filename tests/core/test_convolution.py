"""Radius-controlled convolution surface: field constant, radius control, gradient, projection,
spatial culling against the all-segments evaluation."""
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import quad

from tubemesh import Skeleton, star_junction, straight_tube
from tubemesh.convolution import ConvolutionSurface, clenshaw_curtis, line_field, rho_star, segment_radii
from tubemesh.surface import ProjectionError


def ring_points(z, radius, n_theta=8, scale=1.0):
    """Points on circles of the given radius around the z axis, (len(z) * n_theta, 3)."""
    th = np.linspace(0.0, 2 * np.pi, n_theta, endpoint=False)
    Z, T = np.meshgrid(z, th, indexing="ij")
    R = np.broadcast_to(np.asarray(radius, float)[..., None] if np.ndim(radius) else radius, Z.shape) * scale
    return np.c_[(R * np.cos(T)).ravel(), (R * np.sin(T)).ravel(), Z.ravel()]


def aorta_skeleton():
    from tests.conftest import case_path
    from tubemesh.vtkio.skeleton_io import read_skeleton
    return read_skeleton(case_path("synthaorta", "aorta_001_skeleton.vtp"))


# ------------------------------------------------------------------ constants
def test_line_field_constant_is_two_times_w_to_the_seven_halves():
    """int K(sqrt(delta^2 + u^2)) du over the real line = 2 (1 - delta^2)^(7/2) (independent quad)."""
    K = lambda q: 35 / 16 * (1 - q * q) ** 3 if q <= 1 else 0.0
    for delta in (0.0, 0.2, 0.5, 0.75, 0.95):
        w = np.sqrt(1 - delta ** 2)
        v = quad(lambda u: K(np.sqrt(delta ** 2 + u ** 2)), -w, w)[0]
        assert v == pytest.approx(2 * (1 - delta ** 2) ** 3.5, rel=1e-12)
        assert line_field(delta, 1.0) == pytest.approx(v, rel=1e-12)


@pytest.mark.parametrize("iso", [0.01, 0.1, 0.5, 1.0, 1.9])
def test_rho_star_puts_line_field_at_iso(iso):
    rho = rho_star(iso)
    assert line_field(rho, 1.0) == pytest.approx(iso, rel=1e-13)


@pytest.mark.parametrize("iso", [0.0, -0.1, 2.0, 3.0])
def test_rho_star_rejects_iso_outside_open_interval(iso):
    with pytest.raises(ValueError, match=r"\(0, 2\)"):
        rho_star(iso)


@pytest.mark.parametrize("n", [2, 3, 6, 8, 11])
def test_clenshaw_curtis_exact_to_degree_n(n):
    t, w = clenshaw_curtis(n)
    assert len(t) == n + 1 and np.all(np.diff(t) > 0)
    for k in range(n + 1):
        exact = 0.0 if k % 2 else 2.0 / (k + 1)
        assert w @ t ** k == pytest.approx(exact, abs=1e-14)


# ------------------------------------------------------------- field values
def test_field_of_long_tube_matches_line_formula_and_naive():
    cs = ConvolutionSurface(straight_tube(25, 25.0, 1.0), iso=0.1)
    d = np.linspace(0, 1.6, 17)
    x = np.c_[d, np.zeros_like(d), np.full_like(d, 12.3)]
    f, g = cs.value_and_gradient(x)
    np.testing.assert_allclose(f, line_field(d, 1.0 / cs.rho), rtol=1e-12, atol=1e-15)
    assert f[0] > cs.iso and f[-1] == 0.0  # inside > C, outside the support 0
    fn, gn = cs.naive_value_and_gradient(x)
    np.testing.assert_allclose(fn, f, rtol=1e-13, atol=1e-15)


@pytest.mark.parametrize("radius", [0.3, 1.0, 7.5])
@pytest.mark.parametrize("iso", [0.1, 1.0])
def test_straight_tube_surface_at_radius_away_from_ends(radius, iso):
    """Acceptance: constant radius r, iso-surface within 0.5 % of r away from the ends (measured ~1e-10)."""
    L = 25.0 * radius
    for sk in (straight_tube(1, L, radius), straight_tube(25, L, radius)):
        cs = ConvolutionSurface(sk, iso=iso)
        lam = radius / cs.rho
        z = np.linspace(lam, L - lam, 15)
        start = np.r_[ring_points(z, radius, scale=0.6), ring_points(z, radius, scale=1.4)]
        pr = cs.project_to_surface(start)
        d = np.hypot(pr.points[:, 0], pr.points[:, 1])
        assert np.abs(d / radius - 1).max() < 0.005
        assert np.abs(d / radius - 1).max() < 1e-8


def test_tapered_segment_surface_at_radius():
    """Acceptance: radius 1 -> 2 along the segment; within 1 % of r(z) away from the ends."""
    L = 20.0
    for sk in (straight_tube(1, L, (1.0, 2.0)), straight_tube(10, L, (1.0, 2.0))):
        cs = ConvolutionSurface(sk, iso=0.1)
        z = np.linspace(1.0 / cs.rho, L - 2.0 / cs.rho, 25)
        start = ring_points(z, 1 + z / L, scale=1.2)
        pr = cs.project_to_surface(start)
        d = np.hypot(pr.points[:, 0], pr.points[:, 1])
        err = np.abs(d / (1 + pr.points[:, 2] / L) - 1)
        assert err.max() < 0.01
        assert err.max() < 0.002  # measured 0.14 % for slope 0.05


@settings(max_examples=25, deadline=None, derandomize=True)
@given(r0=st.floats(0.2, 5.0), ratio=st.floats(0.5, 2.0), length=st.floats(12.0, 40.0),
       iso=st.sampled_from([0.05, 0.1, 0.3, 1.0]), nseg=st.integers(1, 6))
def test_property_surface_follows_radius(r0, ratio, length, iso, nseg):
    """Random tapers with slope |dr/dz| <= 0.1: the surface is within 1 % of r(z) away from the ends."""
    r1 = r0 * ratio
    L = length * max(r0, r1)
    if abs(r1 - r0) / L > 0.1:
        r1 = r0 + np.sign(r1 - r0) * 0.1 * L
    cs = ConvolutionSurface(straight_tube(nseg, L, (r0, r1)), iso=iso)
    lam = max(r0, r1) / cs.rho
    z = np.linspace(1.5 * lam, L - 1.5 * lam, 9)
    rz = r0 + (r1 - r0) * z / L
    pr = cs.project_to_surface(ring_points(z, rz, n_theta=3, scale=1.1))
    d = np.hypot(pr.points[:, 0], pr.points[:, 1])
    r = r0 + (r1 - r0) * pr.points[:, 2] / L
    assert np.abs(d / r - 1).max() < 0.01


# ----------------------------------------------------------------- gradient
def _central_difference(cs, x, h):
    g = np.empty_like(x)
    for c in range(3):
        dx = np.zeros(3)
        dx[c] = h
        g[:, c] = (cs.value(x + dx) - cs.value(x - dx)) / (2 * h)
    return g


@pytest.mark.parametrize("branch_radius", ["own", "linear"])
def test_gradient_matches_central_differences(branch_radius):
    rng = np.random.default_rng(1)
    sk = star_junction([[0, 0, 1], [1, 0, -0.3], [-0.5, 0.8, -0.4]], lengths=8.0,
                       radii=[1.5, 1.2, 0.6, 0.8], points_per_branch=5)
    cs = ConvolutionSurface(sk, iso=0.1, branch_radius=branch_radius)
    x = sk.points[rng.integers(0, sk.n_points, 400)] + rng.normal(scale=0.8, size=(400, 3))
    f, g = cs.value_and_gradient(x)
    x, g = x[f > 1e-3], g[f > 1e-3]
    assert len(x) > 150
    gfd = _central_difference(cs, x, 1e-5)
    rel = np.linalg.norm(g - gfd, axis=1) / np.linalg.norm(g, axis=1)
    assert rel.max() < 1e-6


def test_gradient_matches_central_differences_on_aorta():
    sk = aorta_skeleton()
    cs = ConvolutionSurface(sk, iso=0.1)
    rng = np.random.default_rng(2)
    k = rng.integers(0, sk.n_points, 300)
    x = sk.points[k] + rng.normal(size=(300, 3)) * sk.radii[k, None]
    f, g = cs.value_and_gradient(x)
    x, g = x[f > 1e-3], g[f > 1e-3]
    gfd = _central_difference(cs, x, 1e-4)
    rel = np.linalg.norm(g - gfd, axis=1) / np.linalg.norm(g, axis=1)
    assert len(x) > 100 and rel.max() < 1e-6


# --------------------------------------------------------------- projection
@pytest.mark.parametrize("iso", [0.01, 0.1, 0.5, 1.0])
def test_projection_converges_within_ten_steps_from_half_radius(iso):
    """Acceptance: |f - C| < 1e-10 in <= 10 Newton steps from within 0.5 r of the surface."""
    sk = straight_tube(8, 20.0, (1.0, 1.6))
    cs = ConvolutionSurface(sk, iso=iso)
    z = np.linspace(3.0, 17.0, 8)
    r = 1.0 + 0.6 * z / 20.0
    start = np.concatenate([ring_points(z, r, n_theta=5, scale=s) for s in (0.5, 0.75, 0.95, 1.05, 1.25, 1.5)])
    pr = cs.project_to_surface(start, tol=1e-10, max_iter=10)
    assert pr.converged.all()
    assert pr.iterations.max() <= 10
    assert np.abs(cs.value(pr.points) - iso).max() < 1e-10


def test_projection_near_junction_and_failure_reported():
    sk = star_junction([[0, 0, 1], [1, 0, -0.3], [-0.5, 0.8, -0.4]], lengths=8.0,
                       radii=[1.5, 1.2, 0.6, 0.8], points_per_branch=5)
    cs = ConvolutionSurface(sk, iso=0.1)
    rng = np.random.default_rng(3)
    seg, s, d, r = cs.closest_segment(sk.points)
    assert np.all(d < 1e-12)
    k = rng.integers(0, sk.n_points, 200)
    v = rng.normal(size=(200, 3))
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    start = sk.points[k] + v * (sk.radii[k] * rng.uniform(0.6, 1.4, 200))[:, None]
    pr = cs.project_to_surface(start, max_iter=10)
    assert pr.converged.all() and np.abs(cs.value(pr.points) - 0.1).max() < 1e-10
    with pytest.raises(ProjectionError) as err:
        cs.project_to_surface(start[:5], max_iter=0)
    assert len(err.value.indices) == 5


# ------------------------------------------------------------------ culling
def test_culled_equals_naive_on_aorta():
    """Acceptance: grid-culled value/gradient identical (1e-12) to all-segments evaluation."""
    sk = aorta_skeleton()
    for branch in ("own", "linear"):
        cs = ConvolutionSurface(sk, iso=0.1, branch_radius=branch, chunk_size=1000)
        rng = np.random.default_rng(4)
        k = rng.integers(0, sk.n_points, 5000)
        x = sk.points[k] + rng.normal(size=(5000, 3)) * 1.2 * sk.radii[k, None]
        f, g = cs.value_and_gradient(x)
        fn, gn = cs.naive_value_and_gradient(x)
        scale = np.abs(fn).max()
        assert (f > 0).sum() > 2000
        assert np.abs(f - fn).max() < 1e-12 * scale
        assert np.abs(g - gn).max() < 1e-12 * np.abs(gn).max()


def test_culled_equals_naive_star_and_threads_agree():
    sk = star_junction([[0, 0, 1], [1, 0, -0.3], [-0.5, 0.8, -0.4], [0, -1, 0]], lengths=[8, 6, 5, 4],
                       radii=[1.5, 1.2, 0.6, 0.8, 0.5], points_per_branch=4)
    rng = np.random.default_rng(5)
    x = rng.uniform(-9, 9, size=(20000, 3))
    one = ConvolutionSurface(sk, iso=0.3, n_threads=1, chunk_size=1 << 30)
    many = ConvolutionSurface(sk, iso=0.3, n_threads=2, chunk_size=777, cell_size=0.4)
    f1, g1 = one.value_and_gradient(x)
    f2, g2 = many.value_and_gradient(x)
    fn, gn = one.naive_value_and_gradient(x)
    assert (f1 > 0).sum() > 200
    np.testing.assert_allclose(f2, f1, rtol=0, atol=1e-13)
    np.testing.assert_allclose(g2, g1, rtol=0, atol=1e-13)
    np.testing.assert_allclose(fn, f1, rtol=0, atol=1e-13)
    np.testing.assert_allclose(gn, g1, rtol=0, atol=1e-13)


def test_quadrature_converges_on_tapering_segments():
    """The default order is accurate to ~1e-10 relative against a 64-interval rule."""
    sk = star_junction([[0, 0, 1], [1, 0, -0.3], [-0.5, 0.8, -0.4]], lengths=8.0,
                       radii=[1.5, 1.2, 0.6, 0.8], points_per_branch=3)
    rng = np.random.default_rng(6)
    x = sk.points[rng.integers(0, sk.n_points, 2000)] + rng.normal(size=(2000, 3))
    ref = ConvolutionSurface(sk, iso=0.1, branch_radius="linear", quadrature_order=64).value(x)
    f = ConvolutionSurface(sk, iso=0.1, branch_radius="linear").value(x)
    assert np.abs(f - ref).max() < 1e-9 * ref.max()


# ---------------------------------------------------------------- conventions
def test_segment_radius_conventions():
    sk = star_junction([[0, 0, 1], [1, 0, 0], [0, 1, 0]], lengths=3.0, radii=[2.0, 1.5, 0.5, 0.7],
                       points_per_branch=3)
    lin = segment_radii(sk, "linear")
    own = segment_radii(sk, "own")
    np.testing.assert_array_equal(lin, sk.radii[sk.edges])
    at_junction = (sk.edges == 0).any(1)
    assert np.all(lin[at_junction].max(1) == 2.0)
    np.testing.assert_array_equal(own[at_junction], [[1.5, 1.5], [0.5, 0.5], [0.7, 0.7]])
    np.testing.assert_array_equal(own[~at_junction], lin[~at_junction])
    with pytest.raises(ValueError, match="branch_radius"):
        segment_radii(sk, "junction")


def reference_field(skeleton, x, iso, convention="own", n=20001):
    """Independent brute-force eq. 5-9: trapezoidal rule on n points per edge, no clipping."""
    lam = segment_radii(skeleton, convention) / rho_star(iso)
    s = np.linspace(0.0, 1.0, n)
    f = np.zeros(len(x))
    for (i, j), (l0, l1) in zip(skeleton.edges, lam):
        a, b = skeleton.points[i], skeleton.points[j]
        gamma = a + s[:, None] * (b - a)
        ls = l0 + s * (l1 - l0)
        q2 = ((x[:, None, :] - gamma[None]) ** 2).sum(-1) / ls ** 2
        k = 35 / 16 * np.clip(1 - q2, 0, None) ** 3
        trapezoid = getattr(np, "trapezoid", None) or np.trapz  # numpy >= 2 / 1.24
        f += trapezoid(k * np.linalg.norm(b - a) / ls, s, axis=1)
    return f


@pytest.mark.slow
def test_field_matches_brute_force_integration_on_a_junction():
    sk = star_junction([[0, 0, 1], [1, 0, -0.3], [-0.5, 0.8, -0.4]], lengths=4.0,
                       radii=[1.5, 1.2, 0.6, 0.8], points_per_branch=2)
    rng = np.random.default_rng(7)
    x = rng.normal(size=(60, 3)) * 1.5
    for conv in ("own", "linear"):
        for iso in (0.1, 1.0):
            f = ConvolutionSurface(sk, iso=iso, branch_radius=conv).value(x)
            ref = reference_field(sk, x, iso, conv)
            assert (f > 0).sum() > 20
            np.testing.assert_allclose(f, ref, rtol=0, atol=1e-7)


def test_degenerate_segment_radius_faster_than_length_is_exact():
    """|lambda1 - lambda0| >= L: nested support balls, still one interval; matches brute force."""
    sk = Skeleton([[0, 0, 0], [0, 0, 1.0], [0, 0, 2.0]], [0.1, 2.0, 0.3], [[0, 1], [1, 2]])
    cs = ConvolutionSurface(sk, iso=0.1, branch_radius="linear")
    assert cs.seg_degenerate.any()
    rng = np.random.default_rng(8)
    x = rng.normal(size=(50, 3)) * [1.5, 1.5, 1.5] + [0, 0, 1.0]
    f, g = cs.value_and_gradient(x)
    assert (f > 0).sum() > 25
    np.testing.assert_allclose(f, reference_field(sk, x, 0.1, "linear", n=40001), rtol=0, atol=1e-7)
    np.testing.assert_allclose(cs.naive_value_and_gradient(x)[0], f, rtol=0, atol=1e-13)
    m = f > 1e-3
    gfd = _central_difference(cs, x[m], 1e-6)
    rel = np.linalg.norm(g[m] - gfd, axis=1) / np.linalg.norm(g[m], axis=1)
    assert rel.max() < 1e-6


def test_projection_from_axis_far_away_and_empty_input():
    cs = ConvolutionSurface(straight_tube(6, 12.0, 1.0), iso=0.1)
    pr = cs.project_to_surface([[0.0, 0.0, 6.0], [30.0, 0.0, 6.0], [0.0, 0.0, 6.0 + 1e-9]], max_iter=10)
    np.testing.assert_allclose(np.hypot(pr.points[:, 0], pr.points[:, 1]), 1.0, rtol=1e-9)
    np.testing.assert_allclose(pr.points[:, 2], 6.0, atol=1e-6)
    assert pr.iterations.max() <= 3
    empty = cs.project_to_surface(np.zeros((0, 3)))
    assert empty.points.shape == (0, 3) and empty.converged.shape == (0,)
    f, g = cs.value_and_gradient(np.zeros((0, 3)))
    assert f.shape == (0,) and g.shape == (0, 3)
    edge, s, d, r = cs.closest_edge([[0.5, 0.0, 5.0]])
    assert edge[0] == 2 and s[0] == pytest.approx(0.5) and d[0] == pytest.approx(0.5) and r[0] == 1.0


def test_split_edges_keep_edge_parameters_and_field():
    """An edge with radius 1 -> 2 is split into sub-segments (ratio <= 1.2): same edge mapping, and
    the field equals that of the skeleton refined by hand at the same split points."""
    sk = straight_tube(1, 10.0, (1.0, 2.0))
    cs = ConvolutionSurface(sk, iso=0.1)
    assert len(cs.seg_a) == 4 and np.all(cs.seg_edge == 0)
    assert np.all(cs.seg_radii[:, 1] / cs.seg_radii[:, 0] <= 1.2 + 1e-12)
    edge, s, d, r = cs.closest_edge([[0.3, 0.0, 7.0]])
    assert edge[0] == 0 and s[0] == pytest.approx(0.7) and d[0] == pytest.approx(0.3) and r[0] == pytest.approx(1.7)
    z = np.r_[cs.seg_s[:, 0], 1.0] * 10.0
    by_hand = Skeleton(np.c_[np.zeros((5, 2)), z], 1.0 + z / 10.0, [[0, 1], [1, 2], [2, 3], [3, 4]])
    x = np.random.default_rng(9).normal(size=(500, 3)) * [1.5, 1.5, 4] + [0, 0, 5]
    f, g = cs.value_and_gradient(x)
    f2, g2 = ConvolutionSurface(by_hand, iso=0.1, branch_radius="linear").value_and_gradient(x)
    np.testing.assert_allclose(f, f2, rtol=0, atol=1e-14)
    np.testing.assert_allclose(g, g2, rtol=0, atol=1e-13)


def test_end_extensions_give_an_endless_tube_inside_the_cap_and_reach_no_farther_than_needed():
    """pipeline.convolution_surface extends each end by END_EXTENSION kernel supports: on the
    inner side of the cap plane the field is the same as with a much longer extension (the kernel
    reaches one support), and a tube passing 3.5 radii beyond an end (inside the reach of the
    former 3-support extension, SynthAorta's descending aorta beside the ascending one) keeps
    its round section instead of growing a fin towards the phantom."""
    from tubemesh import pipeline
    from tubemesh.convolution import ConvolutionSurface, rho_star
    from tubemesh.skeleton import Skeleton
    z = np.linspace(0.0, 10.0, 6)
    end = Skeleton(np.c_[np.zeros(6), np.zeros(6), z], np.ones(6), np.c_[np.arange(5), np.arange(1, 6)])
    short = pipeline.convolution_surface(end)
    long_ = ConvolutionSurface(end.extended_ends(6.0 / rho_star(short.iso)), iso=short.iso)
    rng = np.random.default_rng(0)
    x = np.c_[rng.uniform(-1.5, 1.5, (400, 2)), rng.uniform(7.0, 10.0, 400)]     # inside the cap plane z = 10
    assert np.allclose(short.value(x), long_.value(x), rtol=0, atol=1e-12)
    lam = 1.0 / rho_star(short.iso)
    beyond = np.c_[np.zeros(50), np.zeros(50), np.linspace(10 + (pipeline.END_EXTENSION + 1) * lam + 1e-6, 20, 50)]
    assert (short.value(beyond) == 0).all()
    # a second tube along x at z = 14.5, radius 1: its lower wall stays at radius 1
    xs = np.linspace(-10.0, 10.0, 9)
    both = Skeleton(np.r_[end.points, np.c_[xs, np.zeros(9), np.full(9, 14.5)]], np.ones(15),
                    np.r_[end.edges, 6 + np.c_[np.arange(8), np.arange(1, 9)]])
    surf = pipeline.convolution_surface(both)
    pr = surf.project_to_surface(np.array([[0.0, 0.0, 13.6], [0.0, 0.0, 15.4]]))
    assert np.allclose(pr.points[:, 2], [13.5, 15.5], atol=2e-3)
