"""tubemesh.wall_fidelity: the wall's distance from its surface between interpolation points."""
import numpy as np
import pytest

from tubemesh.lagrange import equispaced_nodes, lagrange_basis
from tubemesh.mesher import mesh_blocks
from tubemesh.wall_fidelity import mesh_wall_deviation, sample_parameters, wall_deviation

from .blockfixtures import straight_tube


@pytest.fixture(scope="module")
def tube_p3():
    bs, surf = straight_tube(n_segments=3)
    return mesh_blocks(bs, surf, order=3, elements=1), surf


def test_samples_are_midpoints_of_the_interpolation_points():
    t = sample_parameters(3, True)
    assert np.allclose(t, [0.5 * 0.2763932, 0.5, 1 - 0.5 * 0.2763932], atol=1e-7)
    assert np.allclose(sample_parameters(2, True), [0.25, 0.75])          # p <= 2: the nodes


def test_a_tube_wall_is_within_its_chord_error_and_one_bulged_face_is_found(tube_p3):
    """Order-3 faces over a quarter of a unit circle stray by 3.1e-3 at the midpoints (the
    cubic's interpolation error of a quarter arc: the exact radial distance there); pushing one face's middle nodes out by 0.2 makes that face, and only the
    faces sharing them, stray by up to that much times the cubic's weight at the midpoints."""
    mesh, surf = tube_p3
    dev = mesh_wall_deviation(mesh, surf)
    bf = mesh.boundary_faces[dev.faces]
    t = sample_parameters(3, True)
    V = lagrange_basis(equispaced_nodes(3), t)
    Y = np.einsum("aj,bi,fjix->fabx", V, V, mesh.points[bf].reshape(-1, 4, 4, 3)).reshape(len(bf), -1, 3)
    exact = np.abs(np.linalg.norm(Y[..., :2], axis=2) - 1.0).max(1)
    assert len(dev.faces) == 12 and np.allclose(dev.distance, exact, rtol=1e-2)
    assert 1e-3 < dev.distance.max() < 5e-3
    pts = mesh.points.copy()
    mid = bf[0].reshape(4, 4)[1:3, 1:3].ravel()            # the face's 4 inner nodes
    pts[mid] *= np.array([1.2, 1.2, 1.0])                  # radially out by 0.2 (r ~ 1)
    d = wall_deviation(pts, mesh.boundary_faces, mesh.boundary_ids, 3, surf).distance
    w = np.outer(V[:, 1:3].sum(1), V[:, 1:3].sum(1)).max()  # largest weight of the inner nodes
    assert 0.7 * 0.2 * w < d[0] < 0.2 * w                     # the nodes' moves are not parallel
    assert np.flatnonzero(d > 1e-2).tolist() == [0]          # inner nodes belong to one face


def test_relative_deviation_uses_each_blocks_radius(tube_p3):
    mesh, surf = tube_p3
    nb = int(np.asarray(mesh.cell_data["BlockId"]).max()) + 1
    dev = mesh_wall_deviation(mesh, surf, block_point=np.zeros(nb, int), point_radii=np.array([0.5]))
    assert np.allclose(dev.relative, dev.distance / 0.5)
    assert dev.summary()["faces_over_tenth_radius"] == 0 and (dev.block >= 0).all()


def test_a_face_far_off_is_measured_by_projection(tube_p3):
    """Inner nodes pushed to 4 radii: f = R^2 - r^2 makes the first-order estimate (r^2 - 1) / 2r
    short of the true r - 1; such samples (beyond a quarter of the face's size) are projected."""
    mesh, surf = tube_p3
    dev = mesh_wall_deviation(mesh, surf)
    bf = mesh.boundary_faces[dev.faces]
    pts = mesh.points.copy()
    mid = bf[0].reshape(4, 4)[1:3, 1:3].ravel()
    pts[mid] *= np.array([4.0, 4.0, 1.0])
    d = wall_deviation(pts, mesh.boundary_faces, mesh.boundary_ids, 3, surf).distance
    V = lagrange_basis(equispaced_nodes(3), sample_parameters(3, True))
    Y = np.einsum("aj,bi,jix->abx", V, V, pts[bf[0]].reshape(4, 4, 3)).reshape(-1, 3)
    exact = (np.linalg.norm(Y[:, :2], axis=1) - 1.0).max()
    assert exact > 1.0 and d[0] == pytest.approx(exact, rel=1e-6)
