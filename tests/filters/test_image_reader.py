"""ImageReader: the VTK source of tubemesh.vtkio.surface_io.read_image (orientation kept)."""
import numpy as np
import pytest

from tubemesh.filters.image_reader import ImageReader


def test_image_reader_keeps_the_metaimage_direction(tmp_path):
    n = 8
    head = ("ObjectType = Image\nNDims = 3\nBinaryData = True\nBinaryDataByteOrderMSB = False\n"
            "CompressedData = False\nTransformMatrix = 0 1 0 -1 0 0 0 0 1\nOffset = 1 2 3\n"
            f"ElementSpacing = 0.5 0.5 2\nDimSize = {n} {n} {n}\nElementType = MET_FLOAT\nElementDataFile = LOCAL\n")
    path = tmp_path / "img.mha"
    path.write_bytes(head.encode() + np.arange(n ** 3, dtype="<f4").tobytes())
    r = ImageReader()
    r.SetFileName(str(path))
    r.Update()
    img = r.GetOutputDataObject(0)
    m = img.GetDirectionMatrix()
    assert [[m.GetElement(i, j) for j in range(3)] for i in range(3)] == [[0, 1, 0], [-1, 0, 0], [0, 0, 1]]
    assert img.GetDimensions() == (n, n, n) and img.GetOrigin() == (1, 2, 3) and img.GetSpacing() == (0.5, 0.5, 2)
    assert img.GetPointData().GetScalars().GetRange() == (0, n ** 3 - 1)
    with pytest.raises(Exception):
        bad = ImageReader()
        bad.SetFileName(str(tmp_path / "missing.mha"))
        bad.read()
