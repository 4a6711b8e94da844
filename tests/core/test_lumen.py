"""The wall on the patient's lumen: the IMLS surface of the input triangles (tubemesh.lumen)."""
import threading

import numpy as np
import pytest

from tubemesh.extraction import InsideTest, cap_boundary_loops
from tubemesh.lumen import LumenSurface, end_cap_faces
from tubemesh.skeleton import straight_tube

from .test_medial_paths import jittered_tube


def elliptic_tube(a=1.15, b=0.9, length=12.0, n_around=48, n_along=96):
    """Closed triangulated tube along z with an elliptic cross-section (semi-axes a, b)."""
    th = np.linspace(0, 2 * np.pi, n_around, endpoint=False)
    z = np.linspace(0, length, n_along + 1)
    T, Z = np.meshgrid(th, z)
    pts = np.c_[a * np.cos(T).ravel(), b * np.sin(T).ravel(), Z.ravel()]
    i, j = np.meshgrid(np.arange(n_along), np.arange(n_around), indexing="ij")
    p00, p01 = i * n_around + j, i * n_around + (j + 1) % n_around
    faces = np.vstack([np.c_[p00.ravel(), p01.ravel(), (p01 + n_around).ravel()],
                       np.c_[p00.ravel(), (p01 + n_around).ravel(), (p00 + n_around).ravel()]])
    pts, faces, _, _ = cap_boundary_loops(pts, faces)
    return pts, faces


@pytest.fixture(scope="module")
def tube_lumen():
    pts, faces = jittered_tube(length=10.0, radius=1.0, n_along=60, n_around=48)
    return LumenSurface(pts, faces, InsideTest(pts, faces))


def test_lumen_is_the_signed_distance_near_the_wall(tube_lumen):
    rng = np.random.default_rng(3)
    theta, z = rng.uniform(0, 2 * np.pi, 200), rng.uniform(3, 7, 200)
    for rho in (0.85, 1.0, 1.1):
        x = np.c_[rho * np.cos(theta), rho * np.sin(theta), z]
        f, g = tube_lumen.value_and_gradient(x)
        assert np.abs(f - (1.0 - rho)).max() < 0.03, rho            # inside positive, |grad| = 1
        radial = np.c_[np.cos(theta), np.sin(theta), np.zeros_like(z)]
        assert np.einsum("ij,ij->i", g, -radial).min() > 0.9, rho     # jittered facets tilt it


def test_lumen_gradient_is_the_derivative_of_its_value(tube_lumen):
    x = np.array([[0.9, 0.1, 4.0], [-0.3, 0.95, 6.2], [0.0, -1.05, 5.0]])
    _, g = tube_lumen.value_and_gradient(x)
    h = 1e-6
    fd = np.stack([(tube_lumen.value(x + h * e) - tube_lumen.value(x - h * e)) / (2 * h) for e in np.eye(3)], 1)
    assert np.abs(g - fd).max() < 2e-3


def test_reused_neighbourhoods_give_the_fresh_field_bit_for_bit():
    # the rows of a batch keep their triangle neighbourhoods between evaluations (lumen
    # _Neighbourhoods): after a walk of small and large moves, each point's value and gradient
    # are those of a surface that never saw the batch, exactly
    pts, faces = jittered_tube(length=10.0, radius=1.0, n_along=60, n_around=48)
    walked = LumenSurface(pts, faces, InsideTest(pts, faces))
    rng = np.random.default_rng(11)
    x = np.c_[rng.uniform(-0.7, 0.7, (300, 2)), rng.uniform(2, 8, 300)]
    walked.value_and_gradient(x)
    evaluate = walked.evaluator(len(x))
    reused = {}
    for size in (1e-6, 1e-3, 0.05, 1e-4, 0.3, 1e-5):
        x = x + rng.normal(scale=size, size=x.shape)
        rows = np.sort(rng.choice(len(x), 200, replace=False))
        hoods = walked._hoods[(threading.get_ident(), len(x))]
        before = hoods.x0[rows].copy()
        f, g = evaluate(x[rows], rows)
        reused[size] = int((hoods.x0[rows] == before).all(axis=1).sum())
        fresh = LumenSurface(pts, faces, InsideTest(pts, faces))
        f0, g0 = fresh.value_and_gradient(x[rows])
        assert np.array_equal(f, f0) and np.array_equal(g, g0), size
    assert reused[1e-6] > 190 and reused[1e-5] > 100 and reused[0.3] < 5, reused


def test_threads_sharing_a_lumen_get_the_fresh_field():
    # two threads walk batches of the same size through one surface at once: each keeps its
    # own neighbourhoods, so neither sees the other's rows
    from concurrent.futures import ThreadPoolExecutor
    pts, faces = jittered_tube(length=10.0, radius=1.0, n_along=60, n_around=48)
    shared = LumenSurface(pts, faces, InsideTest(pts, faces))
    fresh = LumenSurface(pts, faces, InsideTest(pts, faces))
    rng = np.random.default_rng(5)
    starts = [np.c_[rng.uniform(-0.7, 0.7, (400, 2)), rng.uniform(2, 8, 400)] for _ in range(2)]

    def walk(x):
        out = []
        for step in range(20):
            x = x + 1e-4 * np.sin(step + x)
            out.append((x, *shared.value_and_gradient(x)))
        return out
    with ThreadPoolExecutor(2) as pool:
        walks = list(pool.map(walk, starts))
    for x, f, g in (item for w in walks for item in w):
        f0, g0 = fresh.value_and_gradient(x)
        assert np.array_equal(f, f0) and np.array_equal(g, g0)


def test_a_coarse_tube_is_fitted_between_its_vertices_and_its_facets():
    # 10 triangles around a unit circle: vertices at radius 1, facet centres at cos(18 deg) =
    # 0.951. Plain IMLS puts the surface outside the vertices (every triangle lies inside its
    # neighbours' planes); the bias correction brings it between the two (BIAS_PASSES)
    pts, faces = elliptic_tube(a=1.0, b=1.0, length=12.0, n_around=10, n_along=24)
    lumen = LumenSurface(pts, faces, InsideTest(pts, faces), wall=~end_cap_faces(pts, faces, straight_tube(12, 12.0, 1.0)))
    theta = np.linspace(0, 2 * np.pi, 40, endpoint=False)
    rho = np.ones_like(theta)
    for _ in range(8):                      # Newton along the ray: f is the signed distance there
        f = lumen.value(np.c_[rho * np.cos(theta), rho * np.sin(theta), np.full_like(theta, 6.0)])
        rho += f
    assert np.abs(f).max() < 1e-6
    assert rho.min() > 0.951 and rho.max() < 1.0, (rho.min(), rho.max())


def test_end_caps_of_a_closed_tube_are_found():
    pts, faces = jittered_tube(length=10.0, radius=1.0)
    sk = straight_tube(10, length=10.0, radius=1.0)
    cap = end_cap_faces(pts, faces, sk)
    fan = np.arange(len(faces)) >= 2 * 80 * 24          # cap_boundary_loops appends the two fans
    assert (cap == fan).all()


def test_mesh_wall_on_an_elliptic_lumen():
    """A round skeleton, an elliptic patient lumen (1.15 x 0.9): with the lumen the wall
    nodes lie on the ellipse, every element certified valid; the convolution wall is round."""
    from tubemesh.hexmesh import WALL
    from tubemesh.pipeline import mesh_skeleton
    from tubemesh.quality import element_quality
    pts, faces = elliptic_tube()
    sk = straight_tube(12, length=12.0, radius=1.0)
    off = {}
    for lumen in (None, (pts, faces)):
        mesh = mesh_skeleton(sk, order=2, elements=1, lumen=lumen).mesh
        q = element_quality(mesh)
        assert q.n_invalid == 0
        wall = np.unique(mesh.boundary_faces[mesh.boundary_ids == WALL])
        x = mesh.points[wall]
        inner = (x[:, 2] > 1) & (x[:, 2] < 11)
        ellipse = np.hypot(x[inner, 0] / 1.15, x[inner, 1] / 0.9)
        off[lumen is None] = np.abs(ellipse - 1.0).max()
    assert off[False] < 0.02 and off[True] > 0.1, off


def test_automatic_elements_go_twice_around_a_lumen():
    """Elements not given: one per block edge on the convolution wall (round sections), two
    around the circumference on the lumen (options.AUTOMATIC_ELEMENTS): on the 1.15 x 0.9
    elliptic lumen the wall between its nodes comes three times closer (measured: 1.5 % -> 0.5 %
    of the radius), 2.4x the elements (5 -> 12 per section)."""
    from tubemesh.pipeline import mesh_skeleton
    from tubemesh.wall_fidelity import mesh_wall_deviation
    pts, faces = elliptic_tube()
    sk = straight_tube(12, length=12.0, radius=1.0)
    assert mesh_skeleton(sk, order=2).report["elements_per_block"] == [1, 1, 1]
    strays, cells = {}, {}
    for elements in (1, None):
        r = mesh_skeleton(sk, order=2, elements=elements, lumen=(pts, faces))
        strays[elements] = mesh_wall_deviation(r.mesh, r.wall, r.blocks.block_point, r.skeleton.radii).relative.max()
        cells[elements] = r.mesh.n_cells
        assert r.report["elements_per_block"] == ([1, 1, 1] if elements else [1, 2, 1])
    assert cells[None] * 5 == cells[1] * 12
    assert strays[1] > 0.012 and strays[None] < strays[1] / 2.5, strays


@pytest.mark.slow
def test_random_elliptic_lumens_mesh_on_their_wall():
    """Property: straight lumens of random elliptic sections (semi-axes 1.0-1.35 by 0.75-1.0, axis
    ratio up to 1.8) on a round skeleton of the smaller radius, automatic elements: at least 7 of
    8 certified valid with the wall within 3 % of the radius of the lumen between its nodes and
    min SJ above 0.7 (measured on seed 11, axis ratios 1.06-1.62: all 8, deviation <= 1.6 %,
    min SJ >= 0.786)."""
    from tubemesh.pipeline import mesh_skeleton
    from tubemesh.quality import element_quality
    from tubemesh.wall_fidelity import mesh_wall_deviation
    rng = np.random.default_rng(11)
    good = 0
    for a, b in zip(rng.uniform(1.0, 1.35, 8), rng.uniform(0.75, 1.0, 8)):
        pts, faces = elliptic_tube(a, b)
        r = mesh_skeleton(straight_tube(12, length=12.0, radius=float(b)), order=2, lumen=(pts, faces))
        q = element_quality(r.mesh)
        strays = mesh_wall_deviation(r.mesh, r.wall, r.blocks.block_point, r.skeleton.radii).relative
        good += bool(q.n_invalid == 0 and np.nanmax(strays) < 0.03 and q.scaled_jacobian.min() > 0.7)
    assert good >= 7, good
