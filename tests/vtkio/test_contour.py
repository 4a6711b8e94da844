"""vtkio.contour: the one contouring behind ConvolutionSurfaceSource, `tubemesh surface` and demo."""
import numpy as np
import pytest

from tubemesh import pipeline, star_junction
from tubemesh.options import SurfaceOptions
from tubemesh.vtkio.arrays import from_vtk_array, points_of
from tubemesh.vtkio.contour import contour_skeleton
from tubemesh.vtkio.errors import VTKError, one_line_errors


def _y():
    return star_junction([[0, 0, 1], [1, 0, -0.3], [-1, 0, -0.3]], lengths=4.0, radii=1.0, name="y")


def test_a_given_surface_is_contoured_instead_of_built_again():
    sk = _y()
    o = SurfaceOptions(sample_spacing=0.3)
    own = contour_skeleton(sk, o)
    reused = contour_skeleton(sk, o, surface=own.world_surface)
    assert reused.world_surface is own.world_surface
    assert np.array_equal(points_of(own.surface), points_of(reused.surface))
    assert from_vtk_array(own.surface.GetFieldData().GetArray("IsoValue"))[0] == o.iso
    # the mesher's surface (open ends) is the same as the contour's own
    mesh_surface = pipeline.mesh_skeleton(sk, order=1).surface
    from_mesh = contour_skeleton(sk, o, surface=mesh_surface)
    assert np.array_equal(points_of(own.surface), points_of(from_mesh.surface))


def test_a_surface_built_with_other_options_is_refused():
    sk = _y()
    c = contour_skeleton(sk, SurfaceOptions(sample_spacing=0.3))
    with pytest.raises(ValueError, match="iso"):
        contour_skeleton(sk, SurfaceOptions(iso=0.2, sample_spacing=0.3), surface=c.world_surface)


def test_errors_become_one_line_naming_the_input():
    with pytest.raises(VTKError, match=r"^y\.csv: the convolution surface of .* is empty"):
        with one_line_errors("y.csv"):
            contour_skeleton(_y(), SurfaceOptions(sample_spacing=5.0))
