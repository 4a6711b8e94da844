"""High-order node optimisation (tubemesh.mesher.optimise): the objective's maths, the box
minimiser, and the mesher's default path: junctions made certified valid with the wall on the
surface and the caps in their planes."""
import numpy as np
import pytest

from tubemesh.mesher import mesh_blocks
from tubemesh.mesher import optimise as opt
from tubemesh.mesher.core import REL_TOL, ValidityError
from tubemesh.mesher.lbfgs import minimise_in_box
from tubemesh.quality import element_quality


def test_shape_energy_is_zero_for_target_shapes_and_its_gradient_is_exact():
    rng = np.random.default_rng(3)
    m = 50
    lengths = rng.uniform(0.5, 2.0, (3, m))
    # rotations times the target lengths: orthogonal with the target aspect ratio -> mu = 0
    Q, _ = np.linalg.qr(rng.normal(size=(m, 3, 3)))
    Q *= np.sign(np.linalg.det(Q))[:, None, None]
    A = np.einsum("mxa,am->xam", Q, lengths) * 1.7                     # any scale
    mu, _, tau = opt.shape_energy(A, 1.0 / lengths, 1e-9)
    np.testing.assert_allclose(mu, 0.0, atol=1e-9)
    np.testing.assert_allclose(tau, 1.7 ** 3, rtol=1e-12)
    # random (also inverted) Jacobians: analytic derivative against central differences
    A = rng.normal(size=(3, 3, m))
    for delta in (0.3, 1e-3):
        mu, dA, tau = opt.shape_energy(A, 1.0 / lengths, delta)
        assert np.isfinite(mu).all() and (mu >= -1).all()
        if delta < 1e-2:        # sigma ~ tau where tau > 0: mu >= 0 (AM-GM), 0 only for the target
            assert (mu[tau > 0.1] >= -1e-6).all()
        np.testing.assert_allclose(tau, np.linalg.det(np.moveaxis(A, -1, 0)) / lengths.prod(0), rtol=1e-10)
        dX = rng.normal(size=A.shape)
        h = 1e-6
        fd = (opt.shape_energy(A + h * dX, 1.0 / lengths, delta)[0]
              - opt.shape_energy(A - h * dX, 1.0 / lengths, delta)[0]) / (2 * h)
        np.testing.assert_allclose(np.einsum("xam,xam->m", dA, dX), fd, rtol=1e-5, atol=1e-6 * np.abs(fd).max())


def test_shape_energy_stays_finite_for_strongly_inverted_samples():
    """The regularised determinant must not cancel to 0 for tau << -delta (sigma = 2 delta^2 /
    (root - tau)), or the barrier phase's line search sees inf / nan."""
    A = np.diag([-100.0, 1.0, 1.0])[:, :, None]
    mu, dA, _ = opt.shape_energy(A, np.ones((3, 1)), 1e-6)
    assert np.isfinite(mu).all() and np.isfinite(dA).all() and mu[0] > 1e10


def test_size_term_is_zero_at_the_target_and_its_gradient_is_exact():
    """s = (rho + 1/rho) / 2 - 1, rho = sigma / tau_target: 0 where det T equals the target,
    growing both ways (the shape term alone is blind to an element shrinking)."""
    rng = np.random.default_rng(5)
    m = 40
    lengths = rng.uniform(0.5, 2.0, (3, m))
    A = rng.normal(size=(3, 3, m))
    tau = opt.shape_energy(A, 1.0 / lengths, 1e-12)[2]
    A[:, 0] *= np.sign(tau)                                   # positive tau everywhere
    tau = np.abs(tau)
    s = opt.shape_energy(A, 1.0 / lengths, 1e-12, 1.0 / tau)[3]
    np.testing.assert_allclose(s, 0.0, atol=1e-9)
    s_half = opt.shape_energy(A, 1.0 / lengths, 1e-12, 2.0 / tau)[3]        # det at half the target
    np.testing.assert_allclose(s_half, 0.25, rtol=1e-6)
    target = 1.0 / rng.uniform(0.2, 2.0, m)
    for delta in (0.3, 1e-3):
        _, _, _, s, dS = opt.shape_energy(A, 1.0 / lengths, delta, target)
        dX = rng.normal(size=A.shape)
        h = 1e-6
        fd = (opt.shape_energy(A + h * dX, 1.0 / lengths, delta, target)[3]
              - opt.shape_energy(A - h * dX, 1.0 / lengths, delta, target)[3]) / (2 * h)
        np.testing.assert_allclose(np.einsum("xam,xam->m", dS, dX), fd, rtol=1e-5, atol=1e-7 * np.abs(fd).max())


def _curved_hexes(p, n=3, seed=0):
    """n order-p hexes of a row, their shared nodes, randomly perturbed (some folded)."""
    from tubemesh.lagrange import hex_ijk
    rng = np.random.default_rng(seed)
    ijk = hex_ijk(p) / p
    X = np.concatenate([ijk + [e, 0, 0] for e in range(n)])
    pts, inv = np.unique(np.round(X, 9), axis=0, return_inverse=True)
    cells = inv.reshape(n, -1)
    pts = pts * [1.0, 0.7, 1.3] + rng.normal(scale=0.12, size=pts.shape)
    return pts, cells


def test_coefficient_barrier_bounds_like_the_certificate_and_its_gradient_is_exact():
    """The barrier's coefficients are those the certificate bounds det J with (its level-0
    lower bound), and the gradient of the penalty matches central differences."""
    from tubemesh.validity import certify
    p = 3
    pts, cells = _curved_hexes(p)
    D, C = opt._tables(p, False, 0)
    slot = np.arange(len(pts))
    bar = opt._CoefficientBarrier(cells, D, C, opt.corner_index(p), pts, slot, 1.0)
    b, _ = bar.coefficients(pts)
    lower = (b / bar.inv_scale).reshape(-1, len(cells)).min(0)
    cb = certify(pts, cells, p, max_depth=0)
    np.testing.assert_allclose(lower, cb.det_lower, rtol=1e-8, atol=1e-10 * np.abs(cb.det_max).max())
    assert (lower < opt.COEFF_TARGET / bar.inv_scale).any()          # the penalty is active
    f, g, worst = bar.energy(pts, 0.0)
    assert f > 0 and np.isclose(worst, b.min())
    rng = np.random.default_rng(1)
    dX = rng.normal(size=pts.shape)
    h = 1e-6
    fd = (bar.energy(pts + h * dX, 0.0)[0] - bar.energy(pts - h * dX, 0.0)[0]) / (2 * h)
    assert np.isclose((g * dX).sum(), fd, rtol=1e-5)


def test_sj_barrier_is_zero_above_its_target_infinite_at_its_floor_and_its_gradient_is_exact():
    """log((sj - floor) / (target - floor))^2 on the samples below the target: 0 above it, inf
    at or below the floor, and d/dA against central differences."""
    rng = np.random.default_rng(11)
    m = 60
    Q, _ = np.linalg.qr(rng.normal(size=(m, 3, 3)))
    Q *= np.sign(np.linalg.det(Q))[:, None, None]
    A = np.moveaxis(Q, 0, -1) + 0.45 * rng.normal(size=(3, 3, m))    # sheared rotations
    sj = opt.scaled_jacobians(A)
    np.testing.assert_allclose(
        sj, np.linalg.det(np.moveaxis(A, -1, 0)) / np.linalg.norm(A, axis=0).prod(0), rtol=1e-12)
    assert opt.sj_barrier_energy(A, 0.0, sj.min() - 1e-9)[0] == 0.0   # every sample above the target
    assert opt.sj_barrier_energy(A, np.sort(sj)[3], 2.0)[0] == np.inf  # samples at or below the floor
    good = sj > 0.05
    A = A[..., good]
    floor, target = 0.02, 0.8
    f, dA, worst = opt.sj_barrier_energy(A, floor, target)
    assert worst == opt.scaled_jacobians(A).min()
    low = opt.scaled_jacobians(A) < target
    assert 0 < low.sum() < A.shape[-1]
    g = np.log((opt.scaled_jacobians(A)[low] - floor) / (target - floor))
    assert f == pytest.approx(float((g * g).sum()), rel=1e-12)
    assert np.all(dA[..., ~low] == 0)
    dX = rng.normal(size=A.shape)
    h = 1e-7
    fd = (opt.sj_barrier_energy(A + h * dX, floor, target)[0] - opt.sj_barrier_energy(A - h * dX, floor, target)[0]) / (2 * h)
    assert np.einsum("xam,xam->", dA, dX) == pytest.approx(fd, rel=1e-5)


def test_the_barrier_rounds_lift_the_worst_element_of_a_one_element_per_block_aorta():
    """SynthAorta 3 at n = 1, p = 2 (default options): the shape objective's quality rounds left
    one element of the arch at scaled Jacobian 0.219 (their sum traded that element for its
    neighbours); with the rounds that hold the samples' scaled Jacobian up by a barrier 0.511
    (one BLAS thread or two), the mesh certified valid and its median not lowered (0.843)."""
    from tests.conftest import case_path
    from tubemesh.pipeline import local_surface_and_blocks
    from tubemesh.vtkio.skeleton_io import read_skeleton
    _, surf, bs = local_surface_and_blocks(read_skeleton(case_path("synthaorta", "aorta_003_skeleton.vtp")))
    rep = {}
    q = element_quality(mesh_blocks(bs, surf, order=2, elements=1, report=rep))
    assert q.n_invalid == 0 and q.n_uncertain == 0
    assert q.scaled_jacobian.min() > 0.45
    assert np.median(q.scaled_jacobian) > 0.84
    assert rep["worst_element"]["scaled_jacobian"] == pytest.approx(q.scaled_jacobian.min(), abs=1e-9)


@pytest.mark.slow
def test_one_element_per_block_of_order_three_starts_from_the_optimised_quadratic_mesh():
    """SynthAorta 9 at n = 1, p = 3 (default options): from the fill the optimisation certified
    min SJ 0.255; started from the optimised order-2 mesh of the same blocks ("quadratic") 0.518,
    certified valid."""
    from tests.conftest import case_path
    from tubemesh.pipeline import local_surface_and_blocks
    from tubemesh.vtkio.skeleton_io import read_skeleton
    _, surf, bs = local_surface_and_blocks(read_skeleton(case_path("synthaorta", "aorta_009_skeleton.vtp")))
    rep = {}
    q = element_quality(mesh_blocks(bs, surf, order=3, elements=1, report=rep))
    assert q.n_invalid == 0 and q.n_uncertain == 0
    assert rep["optimise_start"] == "quadratic" and rep["optimise_restarts"] == 0
    assert q.scaled_jacobian.min() > 0.45


def test_minimise_in_box_finds_the_constrained_minimum_of_a_quadratic():
    rng = np.random.default_rng(0)
    n = 40
    M = rng.normal(size=(n, n))
    H = M @ M.T + n * np.eye(n)
    b = rng.normal(size=n) * 300                                   # minimum outside the box
    lo, hi = -np.ones(n), np.ones(n)
    lo[:5] = hi[:5] = 0.0                                           # fixed variables

    def fun(x):
        return 0.5 * x @ H @ x - b @ x, H @ x - b
    res = minimise_in_box(fun, np.zeros(n), lo, hi, 500, 1e-14)
    x = res.x
    assert (x >= lo).all() and (x <= hi).all() and (x[:5] == 0).all()
    g = H @ x - b
    # KKT: zero gradient where free, pointing outward where on a bound
    free = (x > lo + 1e-9) & (x < hi - 1e-9)
    assert np.abs(g[free]).max() < 1e-4 * np.abs(b).max()
    box = hi > lo
    assert (g[(x >= hi - 1e-9) & box] <= 1e-6).all() and (g[(x <= lo + 1e-9) & box] >= -1e-6).all()
    assert ((x >= hi - 1e-9) & box).any()                             # the box matters here


def test_patch_of_grows_by_node_neighbours():
    # a row of 5 linear hexes sharing faces: 0 1 2 3 4
    cells = np.array([[4 * i + k for k in (0, 1, 2, 3, 4, 5, 6, 7)] for i in range(5)])
    cells = np.array([[2 * i, 2 * i + 2, 2 * i + 1, 2 * i + 3, 12 + 2 * i, 12 + 2 * i + 2, 12 + 2 * i + 1,
                       12 + 2 * i + 3] for i in range(5)])
    n = cells.max() + 1
    assert opt.patch_of(cells, n, np.array([2]), 0).nonzero()[0].tolist() == [2]
    assert opt.patch_of(cells, n, np.array([2]), 1).nonzero()[0].tolist() == [1, 2, 3]
    assert opt.patch_of(cells, n, np.array([0]), 2).nonzero()[0].tolist() == [0, 1, 2]


def _case(name):
    from tubemesh import pipeline

    from .blockcases import CASES, side_branch
    sk = side_branch(3.0) if name == "side3" else CASES[name]()
    surf = pipeline.convolution_surface(sk)
    return sk, surf, pipeline.block_structure(sk, surf)


@pytest.fixture(scope="module")
def y60():
    return _case("Y60")


def _wall_and_cap_errors(mesh, surf, p):
    """(largest |f - iso| at the wall interpolation points, largest distance of a cap node from
    its cap's plane) of a mesh; the interpolation points are the Gauss-Lobatto points for p >= 3."""
    Y = opt.to_interpolation_nodes(mesh.points, mesh.cells, p, True)
    wall = np.unique(mesh.boundary_faces[mesh.boundary_ids == 0])
    f = np.abs(surf.value(Y[wall]) - surf.iso)
    worst_cap = 0.0
    for b in np.unique(mesh.boundary_ids[mesh.boundary_ids > 0]):
        X = mesh.points[np.unique(mesh.boundary_faces[mesh.boundary_ids == b])]
        c = X.mean(0)
        normal = np.linalg.svd(X - c)[2][-1]
        worst_cap = max(worst_cap, float(np.abs((X - c) @ normal).max()))
    return float(f.max()), worst_cap


@pytest.fixture
def no_coarse_start(monkeypatch):
    """mesh_blocks without its coarse start (the optimisation starts from the fill, as with one
    element per block)."""
    import tubemesh.mesher.core as core
    monkeypatch.setattr(core, "coarse_level", lambda *args, **kw: None)


def _assert_on_the_surface(mesh, surf, bs, p):
    f_err, cap_err = _wall_and_cap_errors(mesh, surf, p)
    _, g = surf.value_and_gradient(mesh.points[:1000])
    L = float(np.linalg.norm(np.ptp(np.asarray(bs.vertices), axis=0)))
    assert f_err <= 10 * REL_TOL * L * np.median(np.linalg.norm(g, axis=1))
    assert cap_err < 1e-9 * L


@pytest.mark.parametrize("name, p", [("Y60", 3), ("side3", 2)])
@pytest.mark.slow
def test_optimisation_makes_junctions_valid_with_the_wall_on_the_surface(name, p, no_coarse_start):
    """Y60 (p = 3) and a 3:1 side branch (p = 2), n = 2, started from the fill: the plain curved
    mesh folds at the junction; the optimised mesh is certified valid everywhere, its wall
    interpolates the surface at the projection tolerance, its caps stay planar, and elements
    away from the patches are exactly the plain ones."""
    _, surf, bs = _case(name)
    raw = mesh_blocks(bs, surf, order=p, elements=2, optimise=False)
    q0 = element_quality(raw)
    assert q0.n_certified_invalid > 0
    rep = {}
    mesh = mesh_blocks(bs, surf, order=p, elements=2, report=rep).validate()
    q = element_quality(mesh)
    assert q.n_invalid == 0 and q.n_uncertain == 0
    assert q.scaled_jacobian.min() > 0.2 > q0.scaled_jacobian.min()
    assert rep["optimise_start"] == "bent" and rep["optimise_restarts"] == 0
    assert rep["optimise_rounds"] >= 1 and 0 < rep["optimised_elements"] < 0.5 * mesh.n_cells
    assert rep["worst_element"]["scaled_jacobian"] == pytest.approx(q.scaled_jacobian.min(), abs=0.05)
    _assert_on_the_surface(mesh, surf, bs, p)
    moved = np.linalg.norm(mesh.points - raw.points, axis=1) > 0
    untouched = ~moved[mesh.cells].any(1)
    assert untouched.mean() > 0.5
    np.testing.assert_array_equal(mesh.points[mesh.cells[untouched]], raw.points[raw.cells[untouched]])


@pytest.mark.parametrize("name, p", [("Y60", 3), ("side3", 2)])
@pytest.mark.slow
def test_the_coarse_start_gives_valid_junctions_with_the_wall_on_the_surface(name, p):
    """The default at n = 2 starts from the optimised one-element-per-block mesh (coarse.py; of
    order 2 first when p > 2): certified valid, the wall at the surface, caps planar, and here no
    fine round needed at all (min SJ 0.506 for Y60, 0.572 for side3 when written; from the fill
    0.503 / 0.569)."""
    _, surf, bs = _case(name)
    rep = {}
    mesh = mesh_blocks(bs, surf, order=p, elements=2, report=rep).validate()
    q = element_quality(mesh)
    assert q.n_invalid == 0 and q.n_uncertain == 0
    assert q.scaled_jacobian.min() > 0.45
    assert rep["optimise_start"] == ("coarse-quadratic" if p > 2 else "coarse") and rep["optimise_restarts"] == 0
    assert rep["optimise_coarse"]["rounds"] >= 1 and rep["optimise_coarse"]["moved_nodes"] > 0
    _assert_on_the_surface(mesh, surf, bs, p)


@pytest.mark.slow
def test_a_junction_the_optimisation_cannot_fix_is_refused_naming_the_block(y60, monkeypatch):
    """If the optimisation leaves an element not certified valid, mesh_blocks (by default,
    fallback="never") raises ValidityError naming the block and its skeleton point;
    fallback="if-needed" falls back to softening, and says so (never a silently invalid or
    silently softened mesh)."""
    _, surf, bs = y60
    import tubemesh.mesher.optimise as mod

    def no_move(points, cells, order, constraints, surface, elements, tol, **kw):
        return np.array(points, float), mod.OptimisationReport(patch_elements=len(elements))
    monkeypatch.setattr(mod, "optimise_nodes", no_move)
    with pytest.raises(ValidityError, match=r"block \d+ \(skeleton point \d+\)"):
        mesh_blocks(bs, surf, order=3, elements=2)
    # if-needed: the softening fallback's mesh instead, valid, and the report says why
    rep = {}
    mesh = mesh_blocks(bs, surf, order=3, elements=2, report=rep, fallback="if-needed")
    assert "not certified valid" in rep["optimisation_failed"] and rep["fallback_blocks"] > 0
    assert element_quality(mesh).n_invalid == 0


def test_a_quality_round_that_lowers_the_minimum_is_undone(y60, monkeypatch, no_coarse_start):
    """Once every element is valid, further rounds only raise the worst scaled Jacobian: a round
    that lowers it (here: one that scrambles its patch) leaves the mesh of the round before."""
    _, surf, bs = y60
    import tubemesh.mesher.optimise as mod
    real = mod.optimise_nodes
    after_first = {}

    def first_real_then_scramble(points, cells, order, constraints, surface, elements, tol, **kw):
        if not after_first:
            out, rep = real(points, cells, order, constraints, surface, elements, tol, **kw)
            after_first["points"] = out.copy()
            return out, rep
        out = np.array(points, float)
        nodes = np.unique(cells[elements])
        free = nodes[constraints.kind[nodes] == mod.FREE]
        out[free] += np.random.default_rng(0).normal(scale=0.3, size=(len(free), 3))
        return out, mod.OptimisationReport(patch_elements=len(elements))
    monkeypatch.setattr(mod, "optimise_nodes", first_real_then_scramble)
    rep = {}
    mesh = mesh_blocks(bs, surf, order=3, elements=2, report=rep, optimise_below=0.99)
    assert rep["optimise_rounds"] == 1 and "optimisation_failed" not in rep
    np.testing.assert_array_equal(mesh.points, after_first["points"])
    assert element_quality(mesh).n_invalid == 0


def test_boundary_constraints_kinds_and_cap_normals():
    from tubemesh import pipeline
    from tubemesh.skeleton import straight_tube
    sk = straight_tube(length=6.0, radius=1.0, n_segments=3)
    surf = pipeline.convolution_surface(sk)
    mesh = mesh_blocks(pipeline.block_structure(sk, surf), surf, order=2, elements=1)
    con = opt.boundary_constraints(mesh.n_points, mesh.boundary_faces, mesh.boundary_ids, mesh.points)
    kind = con.kind
    wall = np.unique(mesh.boundary_faces[mesh.boundary_ids == 0])
    caps = np.unique(mesh.boundary_faces[mesh.boundary_ids > 0])
    assert set(kind[np.setdiff1d(wall, caps)]) == {opt.WALL}
    assert set(kind[np.setdiff1d(caps, wall)]) == {opt.CAP}
    assert set(kind[np.intersect1d(wall, caps)]) == {opt.RIM}
    inner = np.setdiff1d(np.arange(mesh.n_points), np.union1d(wall, caps))
    assert set(kind[inner]) == {opt.FREE}
    # the tube runs along z: both caps' normals are +-z
    np.testing.assert_allclose(np.abs(con.normal[caps, 2]), 1.0, atol=1e-9)


def test_a_failed_start_tries_the_next_coarse_then_bent_then_straight(y60, monkeypatch):
    """The node optimisation's outcome at a hard port depends on its start, so mesh_blocks tries
    them in turn: the coarse starts (n > 1: from order-2 coarse elements when p > 2, then from
    order-p ones with the wall put back in one step, then in steps), the
    fill with bent interior edges (core_turn), the paper's straight ones. A start that fails
    gives the next one exactly the mesh it would have had first (the bent start: the mesh
    without the coarse starts; the straight one: core_turn 0's), so no start adds a softened
    case; when all fail, fallback="if-needed" softens the bent mesh as fallback="always" does, and
    the default ("never") raises. A coarse start certified below RETRY_BELOW tries the next coarse
    one and keeps the best."""
    _, surf, bs = y60
    import tubemesh.mesher.core as core
    real, real_coarse = core.optimise_rounds, core.coarse_level

    def mesh_failing(k, **kw):
        calls = []

        def fails_first_k(*args, **kwargs):
            calls.append(1)
            if len(calls) <= k:
                raise ValidityError(f"start {len(calls)}")
            return real(*args, **kwargs)
        monkeypatch.setattr(core, "optimise_rounds", fails_first_k)
        rep = {}
        mesh = mesh_blocks(bs, surf, order=3, elements=2, report=rep, **kw)
        monkeypatch.setattr(core, "optimise_rounds", real)
        return mesh, rep

    def without_coarse(**kw):
        monkeypatch.setattr(core, "coarse_level", lambda *a, **k: None)
        mesh = mesh_blocks(bs, surf, order=3, elements=2, **kw)
        monkeypatch.setattr(core, "coarse_level", real_coarse)
        return mesh

    quadratic, rep = mesh_failing(0)
    assert rep["optimise_start"] == "coarse-quadratic" and rep["optimise_restarts"] == 0
    assert rep["worst_element"]["scaled_jacobian"] >= core.RETRY_BELOW
    assert rep["optimise_coarse"]["rounds"] >= 1
    first, rep = mesh_failing(1)
    assert rep["optimise_start"] == "coarse" and rep["optimise_restarts"] == 1
    assert not np.array_equal(first.points, quadratic.points)
    stepped, rep = mesh_failing(2)
    assert rep["optimise_start"] == "coarse-stepped" and rep["optimise_restarts"] == 2
    assert not np.array_equal(stepped.points, first.points)
    bent, rep = mesh_failing(3)
    assert rep["optimise_start"] == "bent" and rep["optimise_restarts"] == 3 and "optimisation_failed" not in rep
    np.testing.assert_array_equal(bent.points, without_coarse().points)
    straight, rep = mesh_failing(4)
    assert rep["optimise_start"] == "straight" and rep["optimise_restarts"] == 4
    np.testing.assert_array_equal(straight.points, without_coarse(core_turn=0.0).points)
    softened, rep = mesh_failing(5, fallback="if-needed")
    assert rep["optimisation_failed"] == "start 5"
    np.testing.assert_array_equal(softened.points, mesh_blocks(bs, surf, order=3, elements=2, fallback="always").points)
    with pytest.raises(ValidityError):
        mesh_failing(5)                                 # the default, fallback="never"
    # every certified mesh "poor": all three coarse starts run, the best is kept, the fill's are not tried
    monkeypatch.setattr(core, "RETRY_BELOW", 2.0)
    best, rep = mesh_failing(0)
    names = {"coarse-quadratic": quadratic, "coarse": first, "coarse-stepped": stepped}
    worst = {name: element_quality(m).scaled_jacobian.min() for name, m in names.items()}
    kept = max(worst, key=worst.get)
    np.testing.assert_array_equal(best.points, names[kept].points)
    assert rep["optimise_start"] == kept
