"""Junction cubes: orientation of the cube and its 7 hexahedra with ports (paper Fig. 8).

A junction cube around skeleton point X has an inner cube and one block per face. A face
that takes a branch gets a *port*: its block is split into 6 blocks so that its outer face
shows the 5-quad pattern of a cross-section (centre square + 4 trapezoids) while the inner
cube face and the lateral faces stay whole, so each port changes only its own face block.
"""
from __future__ import annotations

import numpy as np
from scipy.optimize import linear_sum_assignment, minimize
from scipy.spatial.transform import Rotation

#: Face normals of the unit cube in local coordinates: +x, -x, +y, -y, +z, -z.
FACE_NORMALS = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], float)


def face_frame(face: int):
    """(u, v, n) local unit vectors of a cube face with u x v = n (outward)."""
    n = FACE_NORMALS[face]
    a = int(np.argmax(np.abs(n)))
    u = np.zeros(3)
    u[(a + 1) % 3] = 1.0
    v = np.cross(n, u)
    return u, v, n


#: Corner k of a section or port sits at angle 45 + 90 k degrees in its (u, v) frame.
SQUARE = np.array([[1, 1], [-1, 1], [-1, -1], [1, -1]], float)


def assign_faces(R: np.ndarray, dirs: np.ndarray, weights: np.ndarray):
    """Best one-to-one assignment of branch directions to cube faces for rotation R.

    R: (3, 3) columns = cube axes in world; dirs: (k, 3) unit; weights: (k,).
    Returns (faces (k,) int, score float) maximising sum w_i cos(angle(d_i, normal)).
    """
    if len(dirs) > len(FACE_NORMALS):
        raise ValueError(f"a cube has {len(FACE_NORMALS)} faces, not enough for {len(dirs)} branches")
    normals = FACE_NORMALS @ R.T                       # (6, 3) world normals
    cos = dirs @ normals.T                             # (k, 6)
    rows, cols = linear_sum_assignment(-(weights[:, None] * cos))
    faces = np.empty(len(dirs), int)
    faces[rows] = cols
    return faces, float((weights * cos[np.arange(len(dirs)), faces]).sum())


def orient_cube(dirs: np.ndarray, weights: np.ndarray):
    """Rotation (3, 3) of the junction cube and the face of each branch.

    Candidates align the heaviest branch with a face and a second branch as well as possible;
    the best is then refined by a local optimisation of the rotation with the assignment fixed.
    Deterministic for a given input.
    """
    dirs = np.asarray(dirs, float)
    k = len(dirs)
    order = np.argsort(-weights, kind="stable")
    cands = []
    for i in order[: min(k, 3)]:
        for j in range(k):
            if j == i:
                continue
            e1 = dirs[i]
            w = dirs[j] - (dirs[j] @ e1) * e1
            if np.linalg.norm(w) < 1e-8:
                continue
            w /= np.linalg.norm(w)
            # second branch into an adjacent face, or halfway (45 deg) between two faces
            for ang in (0.0, np.pi / 4):
                e2 = np.cos(ang) * w + np.sin(ang) * np.cross(e1, w)
                cands.append(np.c_[e1, e2, np.cross(e1, e2)])
            # both branches symmetric about a face edge (small angles)
            b = dirs[i] + dirs[j]
            if np.linalg.norm(b) > 1e-8:
                b /= np.linalg.norm(b)
                m = np.cross(b, w)
                cands.append(np.c_[(b + w) / np.linalg.norm(b + w), (b - w) / np.linalg.norm(b - w), m])
    if not cands:  # one direction only (or all parallel)
        e1 = dirs[0]
        a = np.eye(3)[np.argmin(np.abs(e1))]
        e2 = np.cross(e1, a)
        e2 /= np.linalg.norm(e2)
        cands.append(np.c_[e1, e2, np.cross(e1, e2)])
    best = None
    for R in cands:
        U, _, Vt = np.linalg.svd(R)
        R = U @ Vt
        if np.linalg.det(R) < 0:
            R[:, 2] *= -1
        faces, score = assign_faces(R, dirs, weights)
        if best is None or score > best[2] + 1e-12:
            best = (R, faces, score)
    R0, faces, _ = best

    def objective(rv):
        R = Rotation.from_rotvec(rv).as_matrix() @ R0
        n = FACE_NORMALS[faces] @ R.T
        return -(weights * np.einsum("ij,ij->i", n, dirs)).sum()

    res = minimize(objective, np.zeros(3), method="Nelder-Mead", options={"xatol": 1e-9, "fatol": 1e-12, "maxiter": 2000})
    R = Rotation.from_rotvec(res.x).as_matrix() @ R0
    faces2, _ = assign_faces(R, dirs, weights)
    return R, faces2


class JunctionGeometry:
    """Vertex positions of a junction cube, in fractions of its size s around centre X.

    inner: half-size of the inner cube; port_depth/port_half: position of the port square on
    the outer face; mid_depth/mid_half: the square inside a port's face block.
    """

    inner = 0.30
    mid_depth, mid_half = 0.55, 0.22
    port_depth, port_half = 0.95, 0.30
    nest_ratio = 0.6  # branches thinner than this times the cube size get a nested port
    nest_ring = 1.1   # radius of a nested port's ring, in branch radii
    tilt = 0.5  # port normal turned this far from the face normal towards the branch
    corner = 1.0  # outer corners start at distance `corner * s` from X (then projected)
