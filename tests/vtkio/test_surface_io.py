"""Surfaces and segmentation images -> numpy triangles."""
import numpy as np
import pytest

from tests.conftest import case_path
from tubemesh.extraction import boundary_loops
from tubemesh.vtkio.surface_io import (
    decimate,
    image_to_surface,
    is_image_file,
    load_triangles,
    polydata_to_triangles,
    read_image,
    read_surface,
    triangles_to_polydata,
)


def test_sphere_image_to_surface_radius():
    from vtkmodules.vtkCommonDataModel import vtkImageData

    from tubemesh.vtkio.arrays import to_vtk_array
    n = 40
    img = vtkImageData()
    img.SetDimensions(n, n, n)
    img.SetSpacing(0.5, 0.5, 0.5)
    img.SetOrigin(-10, -10, -10)
    g = np.mgrid[0:n, 0:n, 0:n].astype(float) * 0.5 - 10
    lev = np.sqrt(g[0] ** 2 + g[1] ** 2 + g[2] ** 2) - 6.0  # level set, inside < 0
    img.GetPointData().SetScalars(to_vtk_array(lev.transpose(2, 1, 0).ravel(), "levelset"))
    v, f = polydata_to_triangles(image_to_surface(img, threshold=0.0))
    r = np.linalg.norm(v, axis=1)
    assert abs(np.mean(r) - 6.0) < 0.1 and r.std() < 0.1
    assert len(boundary_loops(f)[0]) == 0
    mask = (lev < 0).astype(np.uint8)
    img.GetPointData().SetScalars(to_vtk_array(mask.transpose(2, 1, 0).ravel(), "mask"))
    v2, _ = polydata_to_triangles(image_to_surface(img, label=1))
    assert abs(np.mean(np.linalg.norm(v2, axis=1)) - 6.0) < 0.4
    with pytest.raises(ValueError, match="outside the image range"):
        image_to_surface(img, threshold=5.0)


def test_metaimage_direction_matrix_is_applied(tmp_path):
    """A MetaImage whose TransformMatrix rotates the axes: the surface of a level-set sphere
    lands around the sphere's physical centre, whichever VTK reads it (VTK 9.2, the one in
    ParaView 5.11, ignores the header's matrix; the contour filters may ignore the direction)."""
    n, h = 30, 0.5
    D = np.array([[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])     # rows as in the header
    origin = np.array([5.0, -3.0, 2.0])
    ijk = np.stack(np.meshgrid(*(np.arange(n),) * 3, indexing="ij"), -1).reshape(-1, 3)   # i slowest
    centre = origin + D @ (np.full(3, (n - 1) / 2) * h)
    xyz = origin + (ijk * h) @ D.T
    lev = np.linalg.norm(xyz - centre, axis=1) - 5.0
    vol = lev.reshape(n, n, n).transpose(2, 1, 0).astype("<f4")                 # x fastest on disk
    head = ("ObjectType = Image\nNDims = 3\nBinaryData = True\nBinaryDataByteOrderMSB = False\n"
            "CompressedData = False\nTransformMatrix = " + " ".join(f"{x:g}" for x in D.ravel()) + "\n"
            f"Offset = {origin[0]:g} {origin[1]:g} {origin[2]:g}\nElementSpacing = {h} {h} {h}\n"
            f"DimSize = {n} {n} {n}\nElementType = MET_FLOAT\nElementDataFile = LOCAL\n")
    path = tmp_path / "sphere.mha"
    path.write_bytes(head.encode() + vol.tobytes())
    img = read_image(path)
    m = img.GetDirectionMatrix()
    assert [[m.GetElement(i, j) for j in range(3)] for i in range(3)] == D.tolist()
    v, _ = polydata_to_triangles(image_to_surface(img, threshold=0.0, smoothing_iterations=0))
    r = np.linalg.norm(v - centre, axis=1)
    assert abs(r.mean() - 5.0) < 0.05 and r.std() < 0.05, (r.mean(), r.std())


def test_nifti_orientation_is_applied(tmp_path):
    """A NIfTI whose qform rotates and shifts the voxel grid: the level-set sphere's surface
    lands around the sphere's world centre (VTK's reader alone leaves it at the origin)."""
    from vtkmodules.vtkCommonDataModel import vtkImageData
    from vtkmodules.vtkCommonMath import vtkMatrix4x4
    from vtkmodules.vtkIOImage import vtkNIFTIImageWriter

    from tubemesh.vtkio.arrays import to_vtk_array
    n, h = 30, 0.5
    img = vtkImageData()
    img.SetDimensions(n, n, n)
    img.SetSpacing(h, h, h)
    g = np.mgrid[0:n, 0:n, 0:n].astype(float) * h                      # data coordinates
    c = np.full(3, (n - 1) / 2 * h)
    lev = np.sqrt(((g - c[:, None, None, None]) ** 2).sum(0)) - 5.0
    img.GetPointData().SetScalars(to_vtk_array(lev.transpose(2, 1, 0).ravel().astype(np.float32), "levelset"))
    R = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    t = np.array([40.0, -25.0, 12.0])
    m = vtkMatrix4x4()
    for i in range(3):
        for j in range(3):
            m.SetElement(i, j, R[i, j])
        m.SetElement(i, 3, t[i])
    w = vtkNIFTIImageWriter()
    w.SetInputData(img)
    w.SetFileName(str(tmp_path / "sphere.nii"))
    w.SetQFormMatrix(m)
    w.Write()
    v, _ = polydata_to_triangles(image_to_surface(read_image(tmp_path / "sphere.nii"), threshold=0.0,
                                                  smoothing_iterations=0))
    r = np.linalg.norm(v - (t + R @ c), axis=1)
    assert abs(r.mean() - 5.0) < 0.05 and r.std() < 0.05, (r.mean(), r.std())


@pytest.mark.parametrize("layers", [0, 2])
def test_nrrd_space_directions_and_layers(tmp_path, layers):
    """NRRD (3D Slicer's format): gzip data, space origin and rotated, anisotropic space
    directions; with layers, a 4D .seg.nrrd-like mask whose union is the sphere. The surface
    lands around the sphere's world centre with its world radius."""
    import gzip
    n = (24, 26, 28)
    D = np.array([[0.0, -0.5, 0.0], [0.45, 0.0, 0.0], [0.0, 0.0, 0.4]])     # columns = axis vectors
    origin = np.array([-12.0, 7.0, 3.0])
    ijk = np.stack(np.meshgrid(*(np.arange(k) for k in n), indexing="ij"), -1)   # (i, j, k, 3)
    xyz = origin + ijk @ D.T
    centre = origin + D @ ((np.array(n) - 1) / 2.0)
    lev = np.linalg.norm(xyz - centre, axis=-1) - 4.0
    if layers:
        mask = (lev < 0).astype(np.uint8)
        half = xyz[..., 0] < centre[0]
        vol = np.stack([mask * half, mask * ~half], 0)                   # (layer, i, j, k)
        # NRRD: the first axis (the layers) varies fastest
        data, typ, sizes, dirs = vol.transpose(3, 2, 1, 0), "uint8", f"{layers} {n[0]} {n[1]} {n[2]}", "none "
        thr = 0.5
    else:
        data, typ, sizes, dirs, thr = lev.transpose(2, 1, 0).astype("<f4"), "float", f"{n[0]} {n[1]} {n[2]}", "", 0.0
    dirs += " ".join("(" + ",".join(f"{x:g}" for x in D[:, a]) + ")" for a in range(3))
    head = (f"NRRD0004\ntype: {typ}\ndimension: {len(sizes.split())}\nspace: left-posterior-superior\n"
            f"sizes: {sizes}\nspace directions: {dirs}\nendian: little\nencoding: gzip\n"
            f"space origin: ({origin[0]:g},{origin[1]:g},{origin[2]:g})\n\n")
    path = tmp_path / "sphere.nrrd"
    path.write_bytes(head.encode() + gzip.compress(np.ascontiguousarray(data).tobytes()))
    img = read_image(path)
    assert img.GetDimensions() == n
    v, _ = polydata_to_triangles(image_to_surface(img, threshold=thr, smoothing_iterations=0 if not layers else 20))
    r = np.linalg.norm(v - centre, axis=1)
    # measured: level set 3.998 +- 0.002; union of two binary layers 3.996 +- 0.044 (voxel ~0.45)
    assert abs(r.mean() - 4.0) < 0.02 and r.std() < (0.01 if not layers else 0.1), (r.mean(), r.std())


def test_triangles_roundtrip_and_decimate():
    from vtkmodules.vtkFiltersSources import vtkSphereSource
    s = vtkSphereSource()
    s.SetThetaResolution(80)
    s.SetPhiResolution(80)
    s.Update()
    v, f = polydata_to_triangles(s.GetOutput())
    poly = triangles_to_polydata(v, f)
    assert poly.GetNumberOfPolys() == len(f)
    small = decimate(poly, 1000)
    assert 800 <= small.GetNumberOfPolys() <= 1100
    big = decimate(triangles_to_polydata(*polydata_to_triangles(small)), 10000)  # subdivided first
    assert big.GetNumberOfPolys() >= 4000


def test_read_case_surfaces():
    v, f = load_triangles(case_path("carotid_bifurcation_gmsh", "artery.stl"), target_triangles=0)
    assert len(f) == 11594 and v.max() < 0.1  # metres
    _, lab = boundary_loops(f)
    assert lab.max() + 1 == 3  # three open ends
    v, f = load_triangles(case_path("iliac_bifurcation_vmtk", "aorta-surface.vtp"), target_triangles=5000)
    assert 4500 <= len(f) <= 5100 and len(boundary_loops(f)[0]) == 0


def test_read_vtu_boundary_and_image_kinds():
    vtu = case_path("synthaorta", "aorta_001_reference_ref1.vtu")
    surf = read_surface(vtu)
    v, f = polydata_to_triangles(surf)
    assert len(boundary_loops(f)[0]) == 0 and len(f) > 100
    mha = case_path("iliac_bifurcation_vmtk", "aorta-final-levelset.mha")
    assert is_image_file(mha) and not is_image_file(vtu)
    img = read_image(mha)
    assert img.GetDimensions() == (157, 393, 34)
    assert is_image_file("x.nii.gz") and is_image_file("x.nrrd") and is_image_file("x.vti")
