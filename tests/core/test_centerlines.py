"""VMTK-style centerlines (one polyline per inlet -> outlet path) merge into one tree."""
import numpy as np
import pytest

from tubemesh.centerlines import merge_centerline_paths, nearest_on_segments
from tubemesh.skeleton import Skeleton


def _branch(start, direction, length, r0, r1, bend=(0.0, 0.0, 0.0), n=200):
    """(points (n, 3), radii (n,)) of a gently bent branch from start."""
    u = np.linspace(0.0, 1.0, n)[:, None]
    d = np.asarray(direction, float) / np.linalg.norm(direction)
    return np.asarray(start) + length * u * d + 0.2 * length * np.sin(np.pi * u) * np.asarray(bend), np.linspace(r0, r1, n)


def _resampled(points, radii, spacing, phase):
    """The polyline re-sampled every `spacing` of arc length, starting `phase * spacing` in."""
    s = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(points, axis=0), axis=1))]
    t = np.unique(np.r_[0.0, np.arange(phase * spacing if phase else spacing, s[-1], spacing), s[-1]])
    return np.stack([np.interp(t, s, points[:, i]) for i in range(3)], 1), np.interp(t, s, radii)


def _tree(deep: bool):
    """Branches and their parents: a Y (trunk radius 3, bifurcation at (0, 0, 20)), or the Y with
    two more bifurcations (5 outlets)."""
    trunk = _branch((0, 0, 0), (0, 0, 1), 20, 3.0, 2.5)
    left = _branch(trunk[0][-1], (1, 0, 1.7), 20, 2.0, 1.6, bend=(0, 1, 0))
    right = _branch(trunk[0][-1], (-1, 0, 1.7), 20, 2.0, 1.6, bend=(0, -1, 0))
    branches, parent = [trunk, left, right], [-1, 0, 0]
    if deep:
        for p, d in ((1, (1, 0.3, 1)), (1, (0.2, -1, 1)), (2, (-1, 0.5, 1)), (2, (-0.3, -1, 1))):
            branches.append(_branch(branches[p][0][-1], d, 12, 1.5, 1.1))
            parent.append(p)
    return branches, parent


def _paths(deep, spacings, noise=0.0, seed=0):
    """VMTK-like centerlines of _tree: one line per outlet from the inlet, each re-sampled on its
    own (spacing per path, random phase when noise > 0) plus noise * radius of jitter."""
    rng = np.random.default_rng(seed)
    branches, parent = _tree(deep)
    leaves = [i for i in range(len(branches)) if i not in parent]
    pts, rad, lines = [], [], []
    for leaf, h in zip(leaves, np.resize(spacings, len(leaves))):
        chain = [leaf]
        while parent[chain[-1]] >= 0:
            chain.append(parent[chain[-1]])
        P = np.concatenate([branches[c][0][k > 0:] for k, c in enumerate(chain[::-1])])
        R = np.concatenate([branches[c][1][k > 0:] for k, c in enumerate(chain[::-1])])
        Q, S = _resampled(P, R, h, rng.uniform(0.1, 0.9) if noise else 0.0)
        Q = Q + noise * S[:, None] * rng.standard_normal(Q.shape)
        lines.append(sum(len(p) for p in pts) + np.arange(len(Q)))
        pts.append(Q)
        rad.append(S)
    return np.concatenate(pts), np.concatenate(rad), lines


def _topology(s: Skeleton):
    return len(s.endpoints), len(s.junctions), s.n_cycles, s.n_components


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("noise", [0.02, 0.05])
@pytest.mark.parametrize("deep, expected", [(False, (3, 1, 0, 1)), (True, (5, 3, 0, 1))])
def test_resampled_noisy_paths_merge_into_one_tree(deep, expected, noise, seed):
    """Copies of the trunk sampled differently and jittered by 0.02-0.05 r never share a point:
    read point by point they were separate parts (Y: 2 parts, 4 ends, 0 junctions)."""
    s = Skeleton.from_polylines(*_paths(deep, 0.7, noise=noise, seed=seed)).validate()
    assert _topology(s) == expected
    if not deep:   # the junction stays at the bifurcation (trunk radius 2.5 there)
        assert np.linalg.norm(s.points[s.junctions[0]] - [0, 0, 20]) < 0.35 * 2.5


def test_paths_that_touch_at_every_other_point_make_no_ladder():
    """Trunk copies at spacings 0.7 and 0.35 coincide at every second point: merged point by
    point that was a ladder of 28 cycles and 28 junctions. The junction is the bifurcation."""
    s = Skeleton.from_polylines(*_paths(False, [0.7, 0.35])).validate()
    assert _topology(s) == (3, 1, 0, 1)
    assert np.linalg.norm(s.points[s.junctions[0]] - [0, 0, 20]) < 0.25 * 3.0


def test_crossing_lines_stay_apart():
    """Two straight vessels passing 0.05 r apart share no run a radius long: no junction."""
    a = np.c_[np.linspace(-10, 10, 41), np.zeros(41), np.zeros(41)]
    b = np.c_[np.full(41, 0.013), np.linspace(-10, 10, 41) + 0.1, np.full(41, 0.05)]
    s = Skeleton.from_polylines(np.r_[a, b], np.ones(82), [np.arange(41), np.arange(41, 82)])
    assert _topology(s) == (4, 0, 0, 2)


def test_a_line_starting_inside_its_parent_is_attached():
    """A branch-split file whose daughter starts 0.4 r off the parent's end (inside the parent's
    vessel, too far to be shared) is one tree, not a false second part."""
    parent = np.c_[np.zeros(21), np.zeros(21), np.linspace(0, 20, 21)]
    daughter = np.c_[np.linspace(0.8, 10, 11), np.zeros(11), np.linspace(20, 30, 11)]
    s = Skeleton.from_polylines(np.r_[parent, daughter], np.full(32, 2.0), [np.arange(21), np.arange(21, 32)])
    assert _topology(s) == (2, 0, 0, 1)
    assert [20, 21] in s.edges.tolist()


def test_two_point_lines_are_graph_edges():
    """Our own writer stores one 2-point line per edge, a cycle's closing edge too: kept as is."""
    ring = np.c_[np.cos(np.linspace(0, 2 * np.pi, 12, endpoint=False)), np.sin(np.linspace(0, 2 * np.pi, 12, endpoint=False)), np.zeros(12)]
    lines = [np.array([k, (k + 1) % 12]) for k in range(12)]
    used, edges = merge_centerline_paths(ring * 10, np.ones(12), lines)
    assert len(used) == 12 and len(edges) == 12


def test_nearest_on_segments_is_the_exact_projection():
    a = np.array([[0.0, 0, 0], [10, 0, 0]])
    b = np.array([[10.0, 0, 0], [10, 10, 0]])
    d, seg, t, r = nearest_on_segments(np.array([[3.0, 2, 0], [12, 4, 0]]), a, b, np.array([1.0, 2]), np.array([2.0, 4]))
    assert np.allclose(d, [2, 2]) and seg.tolist() == [0, 1] and np.allclose(t, [0.3, 0.4]) and np.allclose(r, [1.3, 2.8])
