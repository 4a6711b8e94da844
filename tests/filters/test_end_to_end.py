"""Surface -> skeleton -> block structure -> curved mesh, on real vessel surfaces."""
import pytest

from tests.conftest import case_path


@pytest.mark.parametrize("parts,junctions,endpoints", [
    (("coronary_left_dfemtoolz", "m1_fluid.stl"), 5, 7),
    (("carotid_bifurcation_gmsh", "artery.stl"), 1, 3),
])
@pytest.mark.slow
def test_surface_to_valid_mesh(parts, junctions, endpoints):
    from tubemesh.filters.skeleton_from_surface import extract_skeleton
    from tubemesh.pipeline import mesh_skeleton
    from tubemesh.quality import element_quality
    from tubemesh.vtkio.surface_io import read_surface
    sk = extract_skeleton(read_surface(case_path(*parts)))
    assert (len(sk.junctions), len(sk.endpoints)) == (junctions, endpoints)
    mesh, blocks, _, _ = mesh_skeleton(sk, order=2)
    assert blocks.corner_scaled_jacobian().min() > 0.05
    q = element_quality(mesh)
    assert q.n_invalid == 0 and q.scaled_jacobian.min() >= 0.04
    assert len(mesh.boundary_names) == 1 + endpoints


@pytest.mark.slow
def test_any_length_unit_same_mesh():
    """The bifurcation demo in mm, m and um: same counts, the same mesh up to the scale (the
    block optimiser's path differs by rounding: measured 0.7 % of the smallest radius, SJ 0.01)."""
    import numpy as np

    from tubemesh.cli.demo import example_path
    from tubemesh.pipeline import mesh_skeleton
    from tubemesh.quality import element_quality
    from tubemesh.skeleton import Skeleton, read_csv
    sk = read_csv(example_path("bifurcation_demo"))
    ref = None
    for s in (1.0, 1e-3, 1e3):
        mesh, bs, _, _ = mesh_skeleton(Skeleton(sk.points * s, sk.radii * s, sk.edges), order=3, elements=1)
        q = element_quality(mesh)
        got = (mesh.n_cells, mesh.n_points, mesh.points / s, q.scaled_jacobian, q.n_invalid)
        if ref is None:
            ref = got
            continue
        assert got[:2] == ref[:2] and got[4] == ref[4] == 0
        assert np.abs(got[2] - ref[2]).max() < 0.02 * sk.radii.min()
        assert np.abs(got[3] - ref[3]).max() < 0.03
