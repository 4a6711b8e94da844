"""Skeletons by minimal paths over the interior Voronoi diagram, and the extraction self-check."""
import numpy as np
import pytest

from tubemesh.extraction import ExtractionOptions, InsideTest, skeleton_from_triangles, surface_topology
from tubemesh.medial_paths import covering_tree, interior_voronoi
from tubemesh.skeleton import Skeleton
from tubemesh.skeleton_check import check_skeleton

from ..conftest import case_path
from .test_extraction import tube


def jittered_tube(**kwargs):
    """tube() with its vertices moved by up to ~5 % of their spacing (seeded): a perfectly
    regular cylinder is co-circular everywhere, its Delaunay tetrahedra are slivers between
    neighbouring rings, which no scanned or segmented vessel surface is."""
    pts, faces = tube(**kwargs)
    rng = np.random.default_rng(7)
    return pts + rng.normal(scale=0.01, size=pts.shape), faces


def _distance(pts, faces):
    from scipy.spatial import cKDTree
    tree = cKDTree(np.vstack([pts, pts[faces].mean(1)]))
    return lambda p: tree.query(np.atleast_2d(p))[0]


def test_voronoi_vertices_of_a_tube_lie_inside_with_their_radius():
    pts, faces = jittered_tube(length=10.0, radius=1.0, n_along=40)
    graph = interior_voronoi(pts, InsideTest(pts, faces), _distance(pts, faces))
    off_axis = np.hypot(graph.points[:, 0], graph.points[:, 1])
    assert off_axis.max() < 1.03                    # inside the (jittered) unit tube
    # the medial vertices of a tube sit near its axis with the tube's radius
    mid = graph.medial & (graph.points[:, 2] > 2) & (graph.points[:, 2] < 8)
    assert mid.sum() > 20
    assert np.median(off_axis[mid]) < 0.15
    assert np.median(graph.radii[mid]) == pytest.approx(1.0, abs=0.1)


def test_covering_tree_of_a_tube_is_one_path_end_to_end():
    pts, faces = jittered_tube(length=10.0, radius=1.0, n_along=40)
    graph = interior_voronoi(pts, InsideTest(pts, faces), _distance(pts, faces))
    edges = covering_tree(graph)
    sk = Skeleton(graph.points, graph.radii, edges)
    used = np.unique(edges)
    assert len(sk.junctions) == 0 and len(sk.endpoints) == 2
    z = graph.points[used, 2]
    assert z.min() < 2.0 and z.max() > 8.0          # it spans the tube, ends within ~1 radius of the caps


@pytest.mark.parametrize("bend", [0.0, 0.02])
def test_voronoi_skeleton_of_a_tube_is_its_axis(bend):
    pts, faces = jittered_tube(length=20.0, radius=1.0, bend=bend)
    info = {}
    sk = skeleton_from_triangles(pts, faces, ExtractionOptions(method="voronoi"), info=info)
    assert info["method"] == "voronoi" and info["check_passed"]
    assert len(sk.endpoints) == 2 and len(sk.junctions) == 0
    axis_x = bend * sk.points[:, 2] ** 2
    inner = (sk.points[:, 2] > 2) & (sk.points[:, 2] < 18)
    assert np.abs(np.hypot(sk.points[inner, 0] - axis_x[inner], sk.points[inner, 1])).max() < 0.15
    # tube() shears the circles sideways: across the axis the tube is 1 / sqrt(1 + slope^2) wide
    expected = 1.0 / np.sqrt(1.0 + (2 * bend * sk.points[inner, 2]) ** 2)
    assert np.median(sk.radii[inner] / expected) == pytest.approx(1.0, abs=0.05)


def test_check_flags_a_chord_across_a_bend_and_a_lost_half():
    pts, faces = jittered_tube(length=20.0, radius=1.0, bend=0.05)   # the axis bends 20 radii off at the far end
    inside = InsideTest(pts, faces)
    distance = _distance(pts, faces)
    z = np.linspace(0.5, 19.5, 40)
    axis = np.c_[0.05 * z ** 2, np.zeros_like(z), z]
    chain = np.c_[np.arange(39), np.arange(1, 40)]
    good = check_skeleton(Skeleton(axis, np.ones(40), chain), pts, faces, inside, distance)
    assert good.ok, good.problems()
    chord = check_skeleton(Skeleton(axis[[0, -1]], np.ones(2), [[0, 1]]), pts, faces, inside, distance)
    assert chord.chords_outside == 1 and not chord.ok
    half = check_skeleton(Skeleton(axis[:20], np.ones(20), chain[:19]), pts, faces, inside, distance)
    assert half.points_outside == 0 and half.chords_outside == 0
    assert 0.35 < half.uncovered_share < 0.55       # the far half of the wall, by area
    assert half.tube_like_share == pytest.approx(half.uncovered_share)   # all of it a tube
    assert "enclosing patches (a lost branch" in half.problems()[0] and "one-sided" not in half.problems()[0]


@pytest.mark.parametrize("flip", [False, True])
def test_check_tells_a_flattened_or_bulging_section_from_a_lost_branch(flip):
    """The same coverage failure, two causes: a 2.4 : 1 flattened tube and a broad bulge of one
    side (2.5 radii over ~10 radii of length; a narrower one, over 4-6 radii, is a fin whose two
    faces cancel: "enclosing", like a branch), each with the right (round, inscribed) skeleton,
    are one-sided patches, not enclosing ones;
    flip: every other triangle's orientation reversed (as in a careless STL): same answer."""
    pts, faces = jittered_tube(length=20.0, radius=1.0)
    if flip:
        faces = faces.copy()
        faces[::2] = faces[::2, ::-1]
    z = np.linspace(0.5, 19.5, 40)
    axis = Skeleton(np.c_[np.zeros_like(z), np.zeros_like(z), z], np.ones(40), np.c_[np.arange(39), np.arange(1, 40)])
    flat = pts * [2.4, 1.0, 1.0]
    bulge = pts.copy()
    bulge[:, 0] += 2.5 * np.exp(-((pts[:, 2] - 10) / 5.0) ** 2) * np.clip(pts[:, 0], 0, None)
    for shape in (flat, bulge):
        c = check_skeleton(axis, shape, faces, InsideTest(shape, faces), _distance(shape, faces))
        assert c.points_outside == 0 and c.chords_outside == 0
        assert c.uncovered_share > 0.02 and c.tube_like_share < 0.001, (c.uncovered_share, c.tube_like_share)
        assert "one-sided" in c.problems()[0] and "enclosing" not in c.problems()[0]


def test_surface_topology_counts_pieces_loops_and_genus():
    pts, faces = tube(capped=False)
    assert surface_topology(pts, faces) == (1, 2, 0)
    closed, cfaces = tube()
    assert surface_topology(closed, cfaces) == (1, 0, 0)


@pytest.mark.slow
def test_tortuous_coronary_keeps_its_two_side_branches():
    """../shared/cases/tortuous_coronary_sv: 4 ends (3 flat caps, a rounded end), 2 junctions.
    The contraction cuts its U-bend with a chord and loses both side branches (its self-check
    fails: 39 % of the wall uncovered); the Voronoi paths keep them."""
    from tubemesh.vtkio.extraction_io import extract_skeleton
    from tubemesh.vtkio.surface_io import read_surface
    info = {}
    sk = extract_skeleton(read_surface(case_path("tortuous_coronary_sv", "mesh-complete.exterior.vtp")), info=info)
    assert info["method"] == "voronoi" and info["check_passed"], info.get("check_problems")
    assert (len(sk.endpoints), len(sk.junctions), sk.n_cycles) == (4, 2, 0)
    assert info["uncovered_share"] < 0.01 and info["points_outside"] == 0


@pytest.mark.slow
def test_decimation_keeps_the_surface_closed():
    """tree_five_outlets_sv is closed; decimated to 10 000 triangles it tears open (one boundary
    loop, an unattached 'cap'); the decimation backs off (here to the full surface, 14 964
    triangles) rather than change the topology."""
    from tubemesh.vtkio.extraction_io import decimate_keeping_topology
    from tubemesh.vtkio.surface_io import decimate, polydata_to_triangles, read_surface
    surf = read_surface(case_path("tree_five_outlets_sv", "model_surface.vtp"))
    full = polydata_to_triangles(surf)
    assert surface_topology(*polydata_to_triangles(decimate(surf, 10000))) != (1, 0, 0)
    v, f = decimate_keeping_topology(surf, 10000, full)
    assert surface_topology(v, f) == surface_topology(*full) == (1, 0, 0)


def test_closed_ends_reach_the_flat_caps():
    """Extraction stops where the inscribed sphere touches a closed end (about a radius short of
    a flat cap, like VMTK); the skeleton then gets a point on the cap, so the mesh, which ends
    at the endpoint planes, fills the vessel to its outlets."""
    pts, faces = jittered_tube(length=20.0, radius=1.0)
    for method in ("contraction", "voronoi"):
        sk = skeleton_from_triangles(pts, faces, ExtractionOptions(method=method))
        z = np.sort(sk.points[sk.endpoints, 2])
        assert z[0] < 0.1 and z[1] > 19.9, (method, z)
        assert np.allclose(sk.radii[sk.endpoints], 1.0, atol=0.08)


def test_check_flags_a_lost_or_false_loop():
    """A surface of genus 1 (a ring vessel) needs a skeleton with one cycle: a tree is named;
    the loop check is skipped where the genus is not given."""
    pts, faces = tube(length=10.0, radius=1.0, n_along=40)
    inside = InsideTest(pts, faces)
    distance = _distance(pts, faces)
    z = np.linspace(0.5, 9.5, 20)
    axis = np.c_[0 * z, 0 * z, z]
    chain = np.c_[np.arange(19), np.arange(1, 20)]
    tree = Skeleton(axis, np.ones(20), chain)
    assert check_skeleton(tree, pts, faces, inside, distance, surface_loops=0).ok
    lost = check_skeleton(tree, pts, faces, inside, distance, surface_loops=1)
    assert (lost.surface_loops, lost.skeleton_cycles) == (1, 0) and not lost.ok
    assert "1 loop(s)" in lost.problems()[-1] and "0 cycle(s)" in lost.problems()[-1]
    assert check_skeleton(tree, pts, faces, inside, distance).surface_loops is None
