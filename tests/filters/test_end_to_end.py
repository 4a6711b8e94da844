"""Surface -> skeleton -> block structure -> curved mesh, on real vessel surfaces."""
import pytest

from tests.conftest import case_path


@pytest.mark.parametrize("parts,junctions,endpoints", [
    (("coronary_left_dfemtoolz", "m1_fluid.stl"), 5, 7),
    (("carotid_bifurcation_gmsh", "artery.stl"), 1, 3),
])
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
