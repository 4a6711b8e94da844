"""The Bernstein certificate of det J (tubemesh.validity) on elements built by hand, random
curved elements against dense sampling, and against Gmsh's own bound where gmsh is installed."""
import numpy as np
import pytest

from tubemesh import bernstein
from tubemesh.hexmesh import HexMesh
from tubemesh.lagrange import hex_ijk
from tubemesh.quality import INVALID, UNCERTAIN, VALID, element_quality, jacobians, sample_points
from tubemesh.validity import certify


def element(p, f):
    """One order-p element: reference nodes ijk/p mapped by f ((n,3) -> (n,3))."""
    return HexMesh(points=np.asarray(f(hex_ijk(p) / float(p)), float), cells=np.arange((p + 1) ** 3)[None], order=p)


def hidden_fold(peak, c, k):
    """x = (r, s, t + g(r, s) t (t - 1)) with g = -c phi(r) phi(s), phi(r) = 1 - k (r - peak)^2 >= 0.

    Exactly triquadratic, so any order >= 2 represents it. J = [[1,0,0],[0,1,0],[g_r,g_s,1+g(2t-1)]]
    gives det J = 1 + g(r, s)(2t - 1): smallest at t = 1 and r = s = peak, where it is 1 - c;
    at a sample a distance d from the peak phi is smaller by k d^2.
    """
    def f(x):
        r, s, t = x.T
        g = -c * (1.0 - k * (r - peak) ** 2) * (1.0 - k * (s - peak) ** 2)
        return np.c_[r, s, t + g * t * (t - 1.0)]
    return f


def sampled_min(mesh):
    """min det J over the Gauss points and nodes: the validity test before the certificate."""
    g, n, _ = sample_points(mesh.order)
    return np.linalg.det(jacobians(mesh.points, mesh.cells, mesh.order, np.vstack([g, n]))).min(1)


def dense(mesh, k=41):
    t = np.linspace(0.0, 1.0, k)
    xi = np.stack(np.meshgrid(t, t, t, indexing="ij"), -1).reshape(-1, 3)
    return np.linalg.det(jacobians(mesh.points, mesh.cells, mesh.order, xi))


@pytest.mark.parametrize("p,peak,c,k", [(2, 0.3, 1.1, 2.0), (3, 0.2, 1.03, 1.5)])
def test_fold_between_gauss_points_and_nodes_is_certified_invalid(p, peak, c, k):
    # the peak sits between samples (p = 2: Gauss 0.113 / node 0.5; p = 3: Gauss 0.069 / 0.330),
    # 0.13-0.19 away: det J >= 0.02 at every Gauss point and node, 1 - c < 0 at the peak
    m = element(p, hidden_fold(peak, c, k))
    assert sampled_min(m)[0] > 0.02                  # what "valid" meant before: positive at all samples
    assert dense(m).min() == pytest.approx(1.0 - c, abs=2e-3)
    q = element_quality(m)
    assert q.validity[0] == INVALID and not q.valid[0] and q.n_invalid == 1 and q.n_certified_invalid == 1
    assert q.min_det_j[0] < 0 and q.scaled_jacobian[0] < 0        # a point with det J < 0 was found
    assert q.det_j_lower[0] <= 1.0 - c + 1e-9
    # the certificate says where: its smallest det J lies on the fold (t = 1, r = s near the peak)
    b = certify(m.points, m.cells, p)
    assert b.det_min[0] < 0
    at = b.det_min_at[0]
    assert at[2] > 0.9 and np.abs(at[:2] - peak).max() < 0.2


def test_barely_valid_element_is_certified_only_after_subdivision():
    m = element(2, hidden_fold(0.3, 0.98, 2.0))     # det J >= 1 - 0.98 = 0.02 everywhere
    assert dense(m).min() == pytest.approx(0.02, abs=1e-3)
    coarse = certify(m.points, m.cells, 2, max_depth=0)
    assert coarse.validity[0] == UNCERTAIN and coarse.det_lower[0] < 0 and coarse.boxes[0] == 1
    b = certify(m.points, m.cells, 2)
    assert b.validity[0] == VALID and b.boxes[0] > 1
    assert 0 < b.det_lower[0] <= 0.02 + 1e-12 and b.det_min[0] - b.det_lower[0] <= 1e-3 * b.det_max[0] + 1e-12


def test_bernstein_tables_are_exact_on_polynomials():
    rng = np.random.default_rng(0)
    for d in (2, 5, 8, 11):
        c = rng.normal(size=(d + 1, d + 1, d + 1))
        t = bernstein.sample_nodes(d)
        B1 = bernstein.bernstein_basis(d, t)
        samples = np.einsum("ia,jb,kc,abc->ijk", B1, B1, B1, c)
        assert np.allclose(bernstein.to_bernstein(samples), c, atol=1e-8 * np.abs(c).max())
        halves = bernstein.split_octants(c[None])[0]           # octant 4 h0 + 2 h1 + h2
        u = np.linspace(0, 1, 5)
        Bu = bernstein.bernstein_basis(d, u)
        for o, (h0, h1, h2) in enumerate([(a, b, e) for a in (0, 1) for b in (0, 1) for e in (0, 1)]):
            got = np.einsum("ia,jb,kc,abc->ijk", Bu, Bu, Bu, halves[o])
            B0, B1h, B2 = (bernstein.bernstein_basis(d, 0.5 * (u + h)) for h in (h0, h1, h2))
            want = np.einsum("ia,jb,kc,abc->ijk", B0, B1h, B2, c)
            assert np.allclose(got, want, atol=1e-10 * np.abs(c).sum())


@pytest.mark.parametrize("p,noise", [(1, 0.2), (2, 0.06), (3, 0.03), (4, 0.01)])
@pytest.mark.slow
def test_bounds_bracket_dense_samples_of_random_curved_elements(p, noise):
    """Property test: 120-200 random curved elements (a mix of valid and folded ones), placed far
    from the origin; the certified bounds bracket det J on a 13^3-17^3 grid, the verdicts never
    contradict it, and at least 95 % get a definite verdict."""
    rng = np.random.default_rng(p)
    ne, ref = 200 if p < 4 else 120, hex_ijk(p) / p
    pts = ((ref[None] + rng.normal(scale=noise, size=(ne, len(ref), 3))) * 3.0 + 1e4).reshape(-1, 3)
    mesh = HexMesh(points=pts, cells=np.arange(ne * len(ref)).reshape(ne, -1), order=p)
    q = element_quality(mesh)
    d = dense(mesh, 17 if p < 3 else 13)
    scale = np.abs(d).max(1)
    assert (q.det_j_lower <= d.min(1) + 1e-9 * scale).all()
    assert (q.det_j_upper >= d.max(1) - 1e-9 * scale).all()
    assert not (q.valid & (d.min(1) <= 0)).any()                    # never valid where det J <= 0
    assert not ((q.validity == INVALID) & (q.min_det_j > 0)).any()  # invalid only with a sample <= 0
    assert (q.validity != UNCERTAIN).mean() >= 0.95
    assert 0.05 < q.valid.mean() < 0.95                             # the sample really is mixed
    # where det J falls low (below TIGHTEN_BELOW = 0.2 of its max), the refined minimum
    # overestimates the worst spot by at most the subdivision tolerance
    low = q.valid & (d.min(1) < 0.15 * scale)
    assert low.sum() >= 5 and (q.min_det_j[low] - d.min(1)[low] <= 2e-3 * scale[low]).all()


@pytest.mark.parametrize("p,aspect,verdict", [(1, 1e4, VALID), (3, 1e4, VALID), (4, 1e2, VALID),
                                              (4, 1e4, UNCERTAIN)])
def test_stretched_rotated_brick(p, aspect, verdict):
    """Rotated bricks: the Jacobian entries cancel, and the rounding bound follows them; at
    p = 4 the transform's amplification leaves aspect 1e4 unprovable (uncertain, not valid)."""
    rng = np.random.default_rng(7)
    R, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    R *= np.sign(np.linalg.det(R))
    m = element(p, lambda x: (x * [aspect, 1.0, 0.5]) @ R.T + 3 * aspect)
    q = element_quality(m)
    assert q.validity[0] == verdict and q.min_det_j[0] == pytest.approx(aspect / 2, rel=1e-9)


@pytest.mark.parametrize("p", [5, 6])
def test_orders_above_four_are_uncertain_quickly(p):
    """The collocation amplifies rounding too much for a proof; no refinement is tried."""
    b = certify(hex_ijk(p) / float(p), np.arange((p + 1) ** 3)[None], p)
    assert b.validity[0] == UNCERTAIN and b.boxes[0] == 1
    assert b.det_min[0] == pytest.approx(1.0, abs=1e-9)


def test_validity_survives_a_far_origin():
    """Rounding is relative to the element (shifted to its first node): a unit cube at 1e8."""
    m = element(3, lambda x: x + 1e8)
    q = element_quality(m)
    assert q.valid[0] and q.min_det_j[0] == pytest.approx(1.0, abs=1e-6)


@pytest.mark.parametrize("p", [2, 3])
def test_verdicts_agree_with_gmsh_min_det_jac(tmp_path, p):
    gmsh = pytest.importorskip("gmsh")
    from tubemesh.gmsh_io import HEX_TYPES, write_msh
    rng = np.random.default_rng(10 + p)
    ne, ref = 60, hex_ijk(p) / p
    pts = ((ref[None] + rng.normal(scale={2: 0.06, 3: 0.03}[p], size=(ne, len(ref), 3))) * 2.0).reshape(-1, 3)
    mesh = HexMesh(points=pts, cells=np.arange(ne * len(ref)).reshape(ne, -1), order=p,
                   boundary_faces=np.empty((0, (p + 1) ** 2), np.int64), boundary_ids=np.empty(0, np.int64))
    q = element_quality(mesh)
    path = tmp_path / "m.msh"
    write_msh(mesh, str(path))
    gmsh.initialize()
    try:
        gmsh.option.setNumber("General.Terminal", 0)
        gmsh.open(str(path))
        types, tags, _ = gmsh.model.mesh.getElements(3)
        assert list(types) == [HEX_TYPES[p]]
        lo = np.asarray(gmsh.model.mesh.getElementQualities(list(tags[0]), "minDetJac"))
    finally:
        gmsh.finalize()
    definite = q.validity != UNCERTAIN
    assert definite.mean() >= 0.95 and 0.1 < q.valid.mean() < 0.9
    # Gmsh's bound refers to [-1, 1]^3: det J there is ours / 8
    np.testing.assert_array_equal(q.valid[definite], lo[definite] > 0)


@pytest.mark.parametrize("p", [2, 3, 4])
def test_sample_error_bound_covers_the_rounding_of_det_j(p):
    """The bound of det J's rounding at the certificate's samples holds against the same sums in
    extended precision, for curved, stretched, rotated elements of mixed sizes (it is the
    cheap form: max |x| times the weights' tensor-product sums); and it is not vacuous: within
    1e3 of the error measured where the entries cancel most."""
    from tubemesh.validity import det_and_scaled, grid_tables, local_lattice, sample_error_bound, tensor_frames
    rng = np.random.default_rng(p)
    ref = hex_ijk(p) / float(p)
    pts, cells = [], []
    for k in range(40):
        R, _ = np.linalg.qr(rng.normal(size=(3, 3)))
        x = (ref * rng.uniform(0.01, 100, 3) + rng.normal(scale=0.05, size=ref.shape)) @ R.T + rng.normal(size=3) * 1e3
        cells.append(np.arange(len(ref)) + len(ref) * k)
        pts.append(x)
    points, cells = np.concatenate(pts), np.array(cells)
    L = local_lattice(points, cells, p)
    _, V, D = grid_tables(p, "bernstein")
    frames = tensor_frames(L, V, D)
    det = det_and_scaled(*frames)[0]
    bound = sample_error_bound(L, p, *frames, det)
    Ll, Vl, Dl = (a.astype(np.longdouble) for a in (L, V, D))
    exact = det_and_scaled(*tensor_frames(Ll, Vl, Dl))[0]
    err = np.abs(det - exact).astype(float)
    assert (err <= bound).all()
    assert (bound / np.maximum(err, 1e-300)).min() < 1e3
