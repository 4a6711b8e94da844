"""tubemesh.hexref: the reference hex, defined once and consistent with every numbering built on it."""
from pathlib import Path

import numpy as np

import tubemesh
from tubemesh import gmsh_io, hexref
from tubemesh.blocks import structure
from tubemesh.lagrange import hex_ijk


def test_faces_point_out_and_edges_run_along_the_axes():
    C = hexref.CORNERS.astype(float)
    for axis, F in enumerate(hexref.FACES.reshape(3, 2, 4)):
        for side, face in enumerate(F):
            assert (C[face, axis] == side).all()
            n = np.cross(C[face[1]] - C[face[0]], C[face[3]] - C[face[0]])
            assert np.sign(n[axis]) == (1 if side else -1)
    d = C[hexref.EDGES[:, 1]] - C[hexref.EDGES[:, 0]]
    assert np.array_equal(d, np.repeat(np.eye(3), 4, axis=0))
    for c, nb in enumerate(hexref.CORNER_NEIGHBOURS):        # right-handed
        e = C[list(nb)] - C[c]
        assert np.linalg.det(e) > 0


def test_every_module_uses_the_one_definition():
    assert structure.CORNERS is hexref.CORNERS and structure.EDGES is hexref.EDGES
    assert structure.FACES is hexref.FACES
    assert hexref.corner_nodes(3).tolist() == [int(np.flatnonzero((hex_ijk(3) == 3 * c).all(1))[0])
                                               for c in hexref.CORNERS]
    # Gmsh's listing: the same edges and faces in another order
    assert {frozenset(e) for e in gmsh_io._HEX_EDGES} == {frozenset(e) for e in hexref.EDGES.tolist()}
    assert {frozenset(f) for f in gmsh_io._HEX_FACES} == {frozenset(f) for f in hexref.FACES.tolist()}
    corner_literal = "[1, 1, 0], [0, 1, 0]"
    copies = [p.name for p in Path(tubemesh.__file__).parent.rglob("*.py")
              if corner_literal in p.read_text() and p.name != "hexref.py"]
    assert copies == []
