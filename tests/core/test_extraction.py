"""Skeleton extraction core (numpy/scipy only): synthetic tubes with known axes and radii."""
import numpy as np
import pytest
from scipy.sparse import diags

from tubemesh.extraction import (
    ExtractionError,
    boundary_loops,
    cap_boundary_loops,
    clean_triangles,
    contract_mesh,
    cotangent_laplacian,
    skeleton_from_triangles,
    surface_genus,
)


def tube(length=20.0, radius=1.0, n_around=24, n_along=80, capped=True, bend=0.0, tilt=0.0):
    """Triangulated cylinder along z (optionally bent in x by bend * z^2), capped or open; tilt
    (radians): the far end is cut by the plane z = length + tan(tilt) y instead of z = length."""
    th = np.linspace(0, 2 * np.pi, n_around, endpoint=False)
    z = np.linspace(0, length, n_along + 1)
    T, Z = np.meshgrid(th, z)
    Z = Z * (1.0 + np.tan(tilt) * radius * np.sin(T) / length)
    pts = np.c_[radius * np.cos(T).ravel() + bend * Z.ravel() ** 2, radius * np.sin(T).ravel(), Z.ravel()]
    i, j = np.meshgrid(np.arange(n_along), np.arange(n_around), indexing="ij")
    a = i * n_around + j
    b = i * n_around + (j + 1) % n_around
    c = a + n_around
    d = b + n_around
    faces = np.vstack([np.c_[a.ravel(), b.ravel(), d.ravel()], np.c_[a.ravel(), d.ravel(), c.ravel()]])
    if capped:
        pts, faces, _, _ = cap_boundary_loops(pts, faces)
    return pts, faces


def test_boundary_loops_and_caps_of_open_tube():
    v, f = tube(capped=False)
    he, lab = boundary_loops(f)
    assert len(he) == 48 and lab.max() == 1
    v2, f2, centres, rad = cap_boundary_loops(v, f)
    assert len(centres) == 2 and np.allclose(rad, 1.0, rtol=0.02)
    assert np.allclose(sorted(v2[centres][:, 2]), [0, 20], atol=1e-9)
    assert len(boundary_loops(f2)[0]) == 0
    assert surface_genus(v2, f2) == 0


def test_clean_merges_duplicates_and_drops_degenerate():
    v, f = tube(n_along=10)
    v_dup = np.vstack([v, v[:5]])
    f_bad = np.vstack([f, [[0, 0, 1]], [[len(v), 1, 2]], f[:3]])
    v2, f2 = clean_triangles(v_dup, f_bad)
    assert len(v2) == len(v)
    # [0,0,1] is degenerate; [dup(0),1,2] becomes the new face [0,1,2]; the repeated faces go
    assert len(f2) == len(f) + 1
    assert np.isfinite(v2).all()


def test_cotangent_laplacian_degenerate_is_finite():
    v = np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0], [1, 1e-30, 0]], float)
    f = np.array([[0, 1, 3], [1, 2, 3], [0, 2, 1]])
    lap = cotangent_laplacian(v, f)
    assert np.isfinite(lap.data).all()
    assert np.allclose(np.asarray(lap.sum(axis=1)).ravel(), 0)


def test_contraction_collapses_tube_to_axis():
    v, f = tube()
    res = contract_mesh(v, f)
    assert res.area_ratio < 0.1
    mid = (v[:, 2] > 3) & (v[:, 2] < 17)
    radial = np.linalg.norm(res.points[mid, :2], axis=1)
    assert np.median(radial) < 0.15  # collapsed from radius 1 onto the axis


@pytest.mark.parametrize("scale", [1.0, 1e-3, 10.0])
def test_straight_tube_skeleton_scale_invariant(scale):
    v, f = tube()
    sk = skeleton_from_triangles(v * scale, f)
    assert len(sk.junctions) == 0 and len(sk.endpoints) == 2 and sk.n_components == 1
    off_axis = np.linalg.norm(sk.points[:, :2], axis=1) / scale
    assert off_axis.max() < 0.1
    inner = (sk.points[:, 2] / scale > 2) & (sk.points[:, 2] / scale < 18)
    assert np.allclose(sk.radii[inner] / scale, 1.0, rtol=0.05)
    # spacing ~ one radius
    seg = np.linalg.norm(np.diff(sk.points[np.argsort(sk.points[:, 2])], axis=0), axis=1) / scale
    assert 0.6 < np.median(seg) < 1.5


def test_open_tube_endpoints_at_cap_centres():
    v, f = tube(capped=False)
    sk = skeleton_from_triangles(v, f)
    ends = np.sort(sk.points[sk.endpoints][:, 2])
    assert np.allclose(ends, [0.0, 20.0], atol=1e-6)
    assert np.all(np.linalg.norm(sk.points[sk.endpoints][:, :2], axis=1) < 1e-6)
    assert np.allclose(sk.radii[sk.endpoints], 1.0, rtol=0.05)


@pytest.mark.parametrize("capped", [True, False])
def test_tilted_cap_end_in_the_cap_plane(capped):
    """A tube cut at 25 deg to its axis (flat cap face, or open loop): the skeleton's end is the
    cap's centroid and its end direction the cap's normal, so the mesh's outlet lies in the cap."""
    tilt = np.radians(25.0)
    v, f = tube(length=12.0, n_around=32, n_along=60, capped=capped, tilt=tilt)
    info = {}
    sk = skeleton_from_triangles(v, f, info=info)
    ends, d = sk.end_directions()
    far = int(np.argmax(sk.points[ends][:, 2]))
    normal = np.array([0.0, -np.sin(tilt), np.cos(tilt)])
    # the cap's centroid: (0, 0, 12) for the ellipse the plane cuts from the cylinder
    assert np.linalg.norm(sk.points[ends[far]] - [0.0, 0.0, 12.0]) < 0.02
    assert np.degrees(np.arccos(d[far] @ normal)) < 2.0
    near = 1 - far
    assert np.linalg.norm(sk.points[ends[near]]) < 0.02 and d[near] @ [0, 0, -1] > np.cos(np.radians(2.0))
    assert info["ends_on_caps"] == 2
    assert (sk.points[:, 2] > -1e-9).all() and (sk.points[:, 2] <= 12.0 + np.tan(tilt) * sk.points[:, 1] + 1e-9).all()


def test_bent_tube_stays_on_axis():
    v, f = tube(bend=0.02, capped=False)
    sk = skeleton_from_triangles(v, f)
    assert len(sk.junctions) == 0 and len(sk.endpoints) == 2
    axis_x = 0.02 * sk.points[:, 2] ** 2
    dist = np.hypot(sk.points[:, 0] - axis_x, sk.points[:, 1])
    # the sheared tube's cross-sections are horizontal, so x = 0.02 z^2 is only roughly its axis
    assert dist.mean() < 0.1 and np.percentile(dist, 90) < 0.2


def test_too_small_surface_raises():
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], float)
    f = np.array([[0, 1, 2], [0, 1, 3], [1, 2, 3], [0, 2, 3]])
    with pytest.raises(ExtractionError, match="triangles"):
        skeleton_from_triangles(v, f)


def test_torus_keeps_its_cycle():
    R, r, nu, nv = 10.0, 2.0, 120, 24
    u = np.linspace(0, 2 * np.pi, nu, endpoint=False)
    w = np.linspace(0, 2 * np.pi, nv, endpoint=False)
    U, W = np.meshgrid(u, w, indexing="ij")
    pts = np.c_[((R + r * np.cos(W)) * np.cos(U)).ravel(), ((R + r * np.cos(W)) * np.sin(U)).ravel(),
                (r * np.sin(W)).ravel()]
    i, j = np.meshgrid(np.arange(nu), np.arange(nv), indexing="ij")
    a = i * nv + j
    b = ((i + 1) % nu) * nv + j
    c = i * nv + (j + 1) % nv
    d = ((i + 1) % nu) * nv + (j + 1) % nv
    faces = np.vstack([np.c_[a.ravel(), b.ravel(), d.ravel()], np.c_[a.ravel(), d.ravel(), c.ravel()]])
    assert surface_genus(pts, faces) == 1
    sk = skeleton_from_triangles(pts, faces)
    assert sk.n_cycles == 1 and len(sk.junctions) == 0 and len(sk.endpoints) == 0
    ring = np.hypot(sk.points[:, 0], sk.points[:, 1])
    assert np.abs(ring / R - 1).max() < 0.05
    assert np.abs(sk.radii / r - 1).mean() < 0.15


def test_inside_closed_surface_tube():
    from tubemesh.extraction import inside_closed_surface
    v, f = tube()
    rng = np.random.default_rng(3)
    p = rng.uniform([-1.5, -1.5, -2], [1.5, 1.5, 22], (4000, 3))
    rho = np.hypot(p[:, 0], p[:, 1])
    ins = inside_closed_surface(p, v, f)
    # the 24-gon's inscribed circle has radius cos(pi/24); leave a margin around the wall and caps
    clear_in = (rho < 0.97) & (p[:, 2] > 0.02) & (p[:, 2] < 19.98)
    clear_out = (rho > 1.01) | (p[:, 2] < -0.01) | (p[:, 2] > 20.01)
    assert ins[clear_in].all() and not ins[clear_out].any()
    # orientation does not matter
    assert (inside_closed_surface(p, v, f[:, ::-1]) == ins).all()
    # nor the raster: it only sorts the triangles (its size follows the triangle count)
    from tubemesh.extraction import InsideTest
    for grid in (3, 48, 400):
        assert (InsideTest(v, f, grid=grid)(p) == ins).all(), grid


def test_scaled_cotangents_keep_the_obtuse_sliver_weight():
    """Planar mesh whose two interior vertices C, D sit on obtuse slivers (173 degrees, the
    kind quadric decimation leaves on a vessel wall). The exact cotangent Laplacian of a linear
    function vanishes at interior vertices; clamping the negative cotangent to 0 (the default
    rule) breaks that and pulls C and D off their place, the scaled rule keeps it."""
    v = np.array([[-5, 0, 0], [5, 0, 0], [0, 0.3, 0], [0, -0.3, 0],  # A B C D
                  [-5, 1, 0], [5, 1, 0], [-5, -1, 0], [5, -1, 0]], float)  # E F G H
    A, B, C, D, E, F, G, H = range(8)
    f = np.array([[A, B, C], [B, F, C], [F, E, C], [E, A, C],
                  [B, A, D], [H, B, D], [G, H, D], [A, G, D]])
    interior = [C, D]
    exact = cotangent_laplacian(v, f, obtuse="scale", max_cot=1000.0) @ v
    clamped = cotangent_laplacian(v, f) @ v
    assert np.abs(exact[interior]).max() < 1e-9
    assert np.abs(clamped[interior]).max() > 1.0
    # the scaled rule bounds each cotangent (an edge weight sums two); rows still sum to zero
    lap = cotangent_laplacian(v, f, obtuse="scale", max_cot=5.0)
    off = lap - diags(lap.diagonal())
    assert 5.0 < np.abs(off.data).max() <= 2 * 5.0 + 1e-9
    assert np.allclose(np.asarray(lap.sum(axis=1)).ravel(), 0)


def test_centerline_ends_moved_into_the_lumen_cap_planes_keep_their_ids():
    """A centerline made elsewhere stops a radius short of both caps (one cut at 25 deg):
    ends_in_cap_planes moves each end to its cap's centroid along the cap's normal, every
    point keeps its id (the middle ones their place), and a second pass changes nothing."""
    from tubemesh.extraction.caps import ends_in_cap_planes
    from tubemesh.skeleton import Skeleton
    tilt = np.radians(25.0)
    v, f = tube(length=12.0, n_around=32, n_along=60, tilt=tilt)
    z = np.linspace(1.0, 11.0, 11)
    sk = Skeleton(np.c_[np.zeros(11), np.zeros(11), z], np.ones(11), np.c_[np.arange(10), np.arange(1, 11)])
    out, caps = ends_in_cap_planes(sk, v, f)
    assert sorted(caps) == [0, 10] and len(out.points) >= 11
    assert np.allclose(out.points[[0, 10]], [[0, 0, 0], [0, 0, 12]], atol=1e-3)
    ends, d = out.end_directions()
    normal = {0: np.array([0.0, 0.0, -1.0]), 10: np.array([0.0, -np.sin(tilt), np.cos(tilt)])}
    for e, de in zip(ends, d):
        assert np.degrees(np.arccos(min(1.0, de @ normal[int(e)]))) < 0.5
    assert np.allclose(out.points[5], sk.points[5])            # beyond both blends: untouched
    again, _ = ends_in_cap_planes(out, v, f)
    assert np.array_equal(again.points, out.points) and np.array_equal(again.edges, out.edges)
    # the surface's cap candidates found once serve every skeleton placed on it, to the bit
    from tubemesh.extraction.caps import cap_candidates
    shared = cap_candidates(v, f)
    assert len(shared.loop_centres) == 0 and len(shared.areas) == len(f)     # a closed tube: flat caps
    same, same_caps = ends_in_cap_planes(sk, v, f, shared)
    assert np.array_equal(same.points, out.points) and sorted(same_caps) == sorted(caps)


def test_unique_pairs_is_numpys_row_unique():
    """surface_mesh.unique_pairs returns np.unique(axis=0)'s rows, inverse and counts exactly."""
    from tubemesh.extraction.surface_mesh import unique_pairs
    rng = np.random.default_rng(0)
    for n in (1, 7, 5000):
        p = rng.integers(0, n, (4000, 2))
        rows, inv, counts = np.unique(p, axis=0, return_inverse=True, return_counts=True)
        r2, i2, c2 = unique_pairs(p, return_inverse=True, return_counts=True)
        assert np.array_equal(rows, r2) and np.array_equal(inv.reshape(-1), i2) and np.array_equal(counts, c2)
    assert unique_pairs(np.zeros((0, 2), np.int64)).shape == (0, 2)
