"""The skeleton's ends in the input's cap planes on the real SimVascular surfaces
(../shared/cases), checked against their flat cap faces as the model marks them (ModelFaceID),
not against the extraction's own cap detection: the mesh's inlet and outlets then lie in the
input's caps (issue 16)."""
import numpy as np
import pytest

from .conftest import case_path


def marked_caps(poly) -> list:
    """[(centroid (3,), unit normal (3,))] of the ModelFaceID faces that are planes (smallest
    principal axis of their area-weighted centroids below 1e-3 of the largest)."""
    from vtkmodules.util.numpy_support import vtk_to_numpy

    from tubemesh.vtkio.surface_io import polydata_to_triangles
    ids = vtk_to_numpy(poly.GetCellData().GetArray("ModelFaceID"))
    v, f = polydata_to_triangles(poly)
    t = v[f]
    c, a = t.mean(axis=1), 0.5 * np.linalg.norm(np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0]), axis=1)
    caps = []
    for m in np.unique(ids):                      # the model's few faces
        s = ids == m
        if s.sum() < 3:
            continue
        centre = (a[s, None] * c[s]).sum(axis=0) / a[s].sum()
        d = c[s] - centre
        w, u = np.linalg.eigh((a[s, None, None] * d[:, :, None] * d[:, None, :]).sum(axis=0))
        if w[0] < 1e-3 * w[2]:
            caps.append((centre, u[:, 0]))
    return caps


@pytest.mark.slow
@pytest.mark.parametrize("case, n_caps", [(("tree_five_outlets_sv", "model_surface.vtp"), 6),
                                          (("tortuous_coronary_sv", "mesh-complete.exterior.vtp"), 3)])
def test_real_ends_lie_in_the_marked_cap_planes(case, n_caps):
    """Every flat cap: an endpoint at its centroid (within 1 % of the radius) whose end
    direction is its normal (within 1 deg). Before: ends 0.1-1.1 r short of the caps, tilted
    5-27 deg from their normals."""
    from tubemesh.vtkio.extraction_io import extract_skeleton
    from tubemesh.vtkio.surface_io import read_surface
    poly = read_surface(case_path(*case))
    caps = marked_caps(poly)
    assert len(caps) == n_caps
    sk = extract_skeleton(poly)
    ends, directions = sk.end_directions()
    for centre, normal in caps:
        k = int(np.argmin(np.linalg.norm(sk.points[ends] - centre, axis=1)))
        assert np.linalg.norm(sk.points[ends[k]] - centre) < 0.01 * sk.radii[ends[k]]
        assert np.degrees(np.arccos(min(1.0, abs(directions[k] @ normal)))) < 1.0
