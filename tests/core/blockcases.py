"""Synthetic skeletons for block-structure tests (the shapes the issue lists)."""
import numpy as np

from tubemesh.skeleton import Skeleton, star_junction


def y_bifurcation(angle_deg=60.0, length=8.0, points=8, radii=1.0):
    a = np.radians(angle_deg) / 2
    return star_junction([[0, 0, -1], [np.sin(a), 0, np.cos(a)], [-np.sin(a), 0, np.cos(a)]],
                         lengths=length, radii=radii, points_per_branch=points, name=f"Y{angle_deg:g}")


def nonplanar_trifurcation():
    return star_junction([[0, 0, -1], [1, 0, 1], [-0.5, 0.87, 1], [-0.5, -0.87, 0.6]], lengths=8,
                         points_per_branch=8, name="trifurcation")


def six_furcation(tilted=True):
    d = ([[1, .2, 0], [-1, 0, .3], [0, 1, 0], [0.3, -1, 0], [0, 0, 1], [0, 0.4, -1]] if tilted
         else np.r_[np.eye(3), -np.eye(3)])
    return star_junction(d, lengths=8, points_per_branch=8, name="six")


def spread_directions(k):
    """(k, 3) unit vectors spread evenly over the sphere (Fibonacci lattice; smallest angle 72,
    66, 62, 58 degrees for k = 7..10)."""
    i = np.arange(k) + 0.5
    z = 1 - 2 * i / k
    phi = np.pi * (3 - np.sqrt(5)) * i
    return np.c_[np.sqrt(1 - z * z) * np.cos(phi), np.sqrt(1 - z * z) * np.sin(phi), z]


def random_directions(k, seed, min_angle=35.0):
    """(k, 3) seeded random unit vectors at least min_angle degrees apart (rejection sampling)."""
    rng = np.random.default_rng(seed)
    out = []
    while len(out) < k:
        v = rng.standard_normal(3)
        v /= np.linalg.norm(v)
        if all(v @ o <= np.cos(np.radians(min_angle)) for o in out):
            out.append(v)
    return np.asarray(out)


def crowded_star(directions, radii=1.0, name="crowded"):
    """A junction of len(directions) straight branches (8 radii long, 8 points each)."""
    return star_junction(directions, lengths=8, radii=radii, points_per_branch=8, name=name)


def side_branch(ratio=5.0):
    return star_junction([[1, 0, 0], [-1, 0, 0], [0, 1, 0]], lengths=[20, 20, 8],
                         radii=[2.5, 2.5, 2.5, 2.5 / ratio], points_per_branch=8, name=f"side{ratio:g}")


def ring_with_two_branches(R=6.0, r=1.0, n=16, L=6.0):
    t = np.linspace(0, 2 * np.pi, n, endpoint=False)
    ring = np.c_[R * np.cos(t), R * np.sin(t), 0 * t]
    out = np.linspace(R + 1, R + L, 6)
    pts = np.r_[ring, np.c_[out, 0 * out, 0 * out], np.c_[-out, 0 * out, 0 * out]]
    e = ([[i, (i + 1) % n] for i in range(n)] + [[0, n]] + [[n + i, n + i + 1] for i in range(5)]
         + [[n // 2, n + 6]] + [[n + 6 + i, n + 7 + i] for i in range(5)])
    return Skeleton(pts, np.full(len(pts), r), e, name="ring")


def close_junctions(gap=1.5, r=1.0):
    """A trunk along x with two side branches whose junctions are gap * r apart."""
    xs = np.r_[np.linspace(-8, 0, 9), gap, np.linspace(gap + 1, gap + 8, 8)]
    trunk = np.c_[xs, 0 * xs, 0 * xs]
    up = np.c_[np.zeros(7), np.linspace(1, 7, 7), np.zeros(7)]
    dn = np.c_[np.full(7, gap), -np.linspace(1, 7, 7), 0.3 * np.linspace(1, 7, 7)]
    pts = np.r_[trunk, up, dn]
    nt = len(trunk)
    e = ([[i, i + 1] for i in range(nt - 1)] + [[8, nt]] + [[nt + i, nt + i + 1] for i in range(6)]
         + [[9, nt + 7]] + [[nt + 7 + i, nt + 8 + i] for i in range(6)])
    return Skeleton(pts, np.full(len(pts), r), e, name=f"close{gap:g}")


CASES = {
    "Y60": lambda: y_bifurcation(60),
    "Y90": lambda: y_bifurcation(90),
    "Y15": lambda: y_bifurcation(15, length=16, points=16),
    "T": lambda: star_junction([[1, 0, 0], [-1, 0, 0], [0, 1, 0]], lengths=8, points_per_branch=8, name="T"),
    "trifurcation": nonplanar_trifurcation,
    "six": six_furcation,
    "side5to1": side_branch,
    "ring": ring_with_two_branches,
    "close1.5": lambda: close_junctions(1.5),
}
