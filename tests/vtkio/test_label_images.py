"""Label images as users bring them: labels 0..N (threshold 0.5: every label is vessel), several
connected pieces (all kept, or --largest), intensity images refused with the way out."""
import numpy as np
import pytest

from tests.conftest import case_path
from tubemesh.vtkio.surface_io import image_to_surface, read_image


def _label_image(tmp_path, labels=(1, 12), speck=2):
    """NIfTI, 1 mm voxels, 64 x 40 x 40: two parallel tubes (radius 5 along x at y = 10 and
    y = 30, labels[0] and labels[1]) and one voxel of label speck far from both."""
    from vtkmodules.vtkIOImage import vtkNIFTIImageWriter

    from tubemesh.vtkio.image import to_image_data
    x, y, z = np.mgrid[0:64, 0:40, 0:40].astype(float)
    lab = np.zeros(x.shape, np.uint8)
    for value, yc in zip(labels, (10.0, 30.0)):
        lab[(np.hypot(y - yc, z - 20.0) < 5.0) & (x > 4) & (x < 60)] = value
    lab[2, 20, 20] = speck
    w = vtkNIFTIImageWriter()
    w.SetInputData(to_image_data(lab.transpose(2, 1, 0).ravel(), (0.0, 0.0, 0.0), (1.0, 1.0, 1.0), lab.shape, "labels"))
    path = tmp_path / "labels.nii"
    w.SetFileName(str(path))
    w.Write()
    return path


def test_labels_0_to_12_get_threshold_half_and_every_piece(tmp_path):
    """Labels 0..12: the old automatic threshold 0 was outside the range (refused); only the
    largest piece was kept without a word."""
    info = {}
    surf = image_to_surface(read_image(_label_image(tmp_path)), info=info)
    assert info["image_threshold"] == 0.5 and info["image_kind"].startswith("label image (values 0..12)")
    assert len(info["image_pieces"]["kept"]) == 3 and info["image_pieces"]["dropped"] == []
    from tubemesh.vtkio.surface_io import surface_pieces
    assert len(surface_pieces(surf)) == 3
    info = {}
    image_to_surface(read_image(_label_image(tmp_path)), largest=True, info=info)
    assert len(info["image_pieces"]["kept"]) == 1 and len(info["image_pieces"]["dropped"]) == 2


def test_intensity_images_need_a_threshold():
    ct = read_image(case_path("iliac_bifurcation_vmtk", "aorta.mha"))          # float CT, 0..2570
    with pytest.raises(ValueError, match=r"from 0 to 2570.* no automatic vessel boundary; give Threshold"):
        image_to_surface(ct)


@pytest.mark.parametrize("name, threshold", [("aorta-binary-mask.mha", 0.5), ("aorta-final-levelset.mha", 0.0)])
def test_iliac_mask_and_level_set_thresholds(name, threshold):
    info = {}
    image_to_surface(read_image(case_path("iliac_bifurcation_vmtk", name)), info=info)
    assert info["image_threshold"] == threshold
    assert len(info["image_pieces"]["kept"]) == 1 and info["image_pieces"]["dropped"] == []


@pytest.mark.slow
def test_every_piece_gets_its_skeleton_and_specks_are_reported(tmp_path):
    from tubemesh.vtkio.extraction_io import extract_skeleton
    image = read_image(_label_image(tmp_path))
    info = {}
    sk = extract_skeleton(image, info=info)
    assert (sk.n_components, len(sk.endpoints), len(sk.junctions), sk.n_cycles) == (2, 4, 0, 0)
    assert len(info["image_pieces"]["kept"]) == 2 and info["image_pieces"]["dropped"] == [8]   # the voxel
    assert len(info["warnings"]) == 1 and "image piece 2" in info["warnings"][0] and "too small" in info["warnings"][0]
    assert np.allclose(np.sort(np.unique(np.round(sk.points[:, 1] / 10) * 10)), [10, 30])
    info = {}
    sk = extract_skeleton(image, info=info, largest=True)
    assert sk.n_components == 1 and len(info["image_pieces"]["dropped"]) == 2 and "warnings" not in info


def test_a_surface_of_several_pieces_says_which_is_skeletonized():
    """Surfaces still give the skeleton of their largest piece (tubemesh.extraction), but say so."""
    from vtkmodules.vtkFiltersSources import vtkSphereSource

    from tubemesh.vtkio.extraction_io import report_surface_pieces
    from tubemesh.vtkio.surface_io import append_polydata, triangulate
    spheres = []
    for centre, resolution in (((0, 0, 0), 20), ((10, 0, 0), 8)):
        s = vtkSphereSource()
        s.SetCenter(*centre)
        s.SetThetaResolution(resolution)
        s.SetPhiResolution(resolution)
        s.Update()
        spheres.append(triangulate(s.GetOutput()))
    info = {}
    report_surface_pieces(append_polydata(spheres), info)
    assert info["surface_pieces"] == {"kept": [720], "dropped": [96]}
    assert "2 separate pieces; only the largest (720 triangles)" in info["warnings"][0]
    info = {}
    report_surface_pieces(spheres[0], info)
    assert info == {}
