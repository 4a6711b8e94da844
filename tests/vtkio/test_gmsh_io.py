import numpy as np
import pytest

from tubemesh.gmsh_io import (
    HEX_TYPES,
    QUAD_TYPES,
    gmsh_hex_ijk,
    gmsh_quad_ij,
    hex_permutation,
    quad_permutation,
    write_msh,
)
from tubemesh.mesher import mesh_blocks

from ..core.blockfixtures import torus_tube
from ..core.meshcheck import volume


def test_orderings_are_permutations_with_corners_first():
    for p in range(1, 10):
        ijk = gmsh_hex_ijk(p)
        assert len(np.unique(ijk, axis=0)) == (p + 1) ** 3 and ijk.min() == 0 and ijk.max() == p
        np.testing.assert_array_equal(ijk[:8] // p, [[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0],
                                                     [0, 0, 1], [1, 0, 1], [1, 1, 1], [0, 1, 1]])
        assert sorted(hex_permutation(p)) == list(range((p + 1) ** 3))
        assert sorted(quad_permutation(p)) == list(range((p + 1) ** 2))
    # the 27-node hex: face centres then the volume centre
    np.testing.assert_array_equal(gmsh_hex_ijk(2)[20:], [[1, 1, 0], [1, 0, 1], [0, 1, 1], [2, 1, 1], [1, 2, 1], [1, 1, 2], [1, 1, 1]])


def test_orderings_match_gmsh_reference_coordinates():
    gmsh = pytest.importorskip("gmsh")
    gmsh.initialize()
    try:
        for p in range(1, 10):
            t = gmsh.model.mesh.getElementType("Hexahedron", p)
            assert t == HEX_TYPES[p]
            x = np.array(gmsh.model.mesh.getElementProperties(t)[4]).reshape(-1, 3)
            np.testing.assert_allclose((x + 1) / 2 * p, gmsh_hex_ijk(p), atol=1e-12)
            t = gmsh.model.mesh.getElementType("Quadrangle", p)
            assert t == QUAD_TYPES[p]
            y = np.array(gmsh.model.mesh.getElementProperties(t)[4]).reshape(-1, 2)
            np.testing.assert_allclose((y + 1) / 2 * p, gmsh_quad_ij(p), atol=1e-12)
    finally:
        gmsh.finalize()


@pytest.mark.parametrize("p,binary", [(1, False), (2, False), (3, True), (4, False), (2, True)])
def test_roundtrip_through_gmsh(tmp_path, p, binary):
    gmsh = pytest.importorskip("gmsh")
    bs, surf, _ = torus_tube(2)
    mesh = mesh_blocks(bs, surf, order=p, elements=2, grading=0.3)
    path = tmp_path / "m.msh"
    write_msh(mesh, str(path), binary=binary)
    gmsh.initialize()
    try:
        gmsh.option.setNumber("General.Terminal", 0)
        gmsh.open(str(path))
        types, tags, nodes = gmsh.model.mesh.getElements(3)
        assert list(types) == [HEX_TYPES[p]] and len(tags[0]) == mesh.n_cells
        ntags, coords, _ = gmsh.model.mesh.getNodes()
        assert len(ntags) == mesh.n_points
        np.testing.assert_allclose(np.asarray(coords).reshape(-1, 3)[np.argsort(ntags)], mesh.points, atol=0)
        # volume by Gauss integration of gmsh's own element map
        lc, w = gmsh.model.mesh.getIntegrationPoints(HEX_TYPES[p], f"Gauss{3 * p}")
        _, det, _ = gmsh.model.mesh.getJacobians(HEX_TYPES[p], lc)
        det = np.asarray(det).reshape(mesh.n_cells, -1)
        assert det.min() > 0
        vol = float((det * np.asarray(w)[None]).sum())
        assert vol == pytest.approx(volume(mesh), rel=1e-12)
        groups = {gmsh.model.getPhysicalName(d, t): (d, t) for d, t in gmsh.model.getPhysicalGroups()}
        assert set(groups) == {"domain", "wall", "inlet", "outlet_1"}
        for name, bid in [("wall", 0), ("inlet", 1), ("outlet_1", 2)]:
            d, t = groups[name]
            ents = gmsh.model.getEntitiesForPhysicalGroup(d, t)
            n = sum(len(gmsh.model.mesh.getElements(2, int(e))[1][0]) for e in ents)
            assert n == int((mesh.boundary_ids == bid).sum())
    finally:
        gmsh.finalize()


def test_order_10_rejected(tmp_path):
    bs, surf, _ = torus_tube(1)
    mesh = mesh_blocks(bs, surf, order=1)
    mesh.order = 10
    with pytest.raises(ValueError, match="order 10"):
        write_msh(mesh, str(tmp_path / "x.msh"))
