"""Hostile random trees (tests/core/hostile_trees.py) and the adaptive block construction."""
import numpy as np
import pytest

from tubemesh.blocks import BlockStructureError
from tubemesh.blocks.construction import untangle_sections
from tubemesh.frame import LocalFrame
from tubemesh.pipeline import block_structure

from .hostile_trees import TIERS, hostile_tree

#: trees per tier drawn by the property test (seeds 0..N-1)
TREES_PER_TIER = 8
#: share of each tier's trees that must get a valid block structure. Seeds 0-7 gave 8, 8, 8 and 7
#: valid structures with the adaptive construction (before it, commit 2f2f6cd: 8, 7, 7 and 6);
#: each floor lets one more tree of its tier be refused
VALID_FLOOR = {"mild": 7 / 8, "moderate": 7 / 8, "hostile": 7 / 8, "near-colliding": 6 / 8}


@pytest.mark.parametrize("tier", list(TIERS))
def test_trees_are_seeded_valid_skeletons_of_their_tier(tier):
    t = TIERS[tier]
    a, b = hostile_tree(3, tier), hostile_tree(3, tier)
    assert np.array_equal(a.points, b.points) and np.array_equal(a.edges, b.edges)
    c = hostile_tree(4, tier)
    assert c.n_points != a.n_points or not np.allclose(c.points, a.points)
    trees = [hostile_tree(s, tier) for s in range(6)]
    assert all(sk.n_components == 1 and sk.n_cycles == 0 for sk in trees)
    assert max(int(sk.degree.max()) for sk in trees) <= t.max_degree
    assert sum(len(sk.junctions) for sk in trees) >= 6          # trees, not tubes


def test_untangle_drops_the_tilted_section_not_the_rest_of_the_branch():
    """A section tilted against its branch cuts the discs of all its downstream neighbours;
    it goes, not they (a real side branch lost all but one section that way)."""
    x = np.arange(8.0)
    pos = np.c_[x, 0 * x, 0 * x]
    nrm = np.tile([1.0, 0, 0], (8, 1))
    nrm[2] = [np.cos(1.3), np.sin(1.3), 0]
    keep, caps = untangle_sections(pos, np.full(8, 1.0), nrm, np.zeros(8, bool), True, True)
    assert 2 not in keep.tolist() and len(keep) >= 6
    assert caps == {0: False, len(keep) - 1: True}


@pytest.mark.slow
@pytest.mark.parametrize("tier", list(TIERS))
def test_hostile_trees_get_blocks_or_a_named_refusal(tier):
    valid = 0
    for seed in range(TREES_PER_TIER):
        sk = hostile_tree(seed, tier)
        try:
            bs = block_structure(LocalFrame.of(sk).skeleton(sk))
        except BlockStructureError as exc:
            msg = str(exc)
            assert "skeleton point" in msg and "\n" not in msg, msg
            continue
        valid += 1
        assert bs.corner_scaled_jacobian().min() > 0 and bs.trilinear_valid().all()
        assert len(bs.boundary_names) == 1 + len(sk.endpoints)
    assert valid >= VALID_FLOOR[tier] * TREES_PER_TIER, f"{tier}: {valid} of {TREES_PER_TIER} valid"


def test_a_block_that_folds_between_positive_corners_is_bad():
    """A hostile tree's block (mild seed 34, before the frames were transported by rotation):
    corner scaled Jacobian 0.44, volume > 0, yet its trilinear det J is negative mid-face, so
    every curved mesh of it folds; the adaptation sees it (corners rounded to 0.01)."""
    from tubemesh.blocks.adapt import bad_blocks
    from tubemesh.blocks.structure import BlockStructure
    from tubemesh.hexref import CORNERS, corner_nodes
    ijk_order = np.array([[8.19, 4.44, 8.5], [7.93, 4.94, 8.38], [8.05, 4.46, 9.13], [7.77, 4.97, 9.1],
                          [10.01, 4.24, 9.62], [9.49, 4.05, 9.55], [10.07, 4.15, 8.93], [9.58, 3.97, 8.93]])
    one = np.zeros(1, int)
    bs = BlockStructure(ijk_order[corner_nodes(1)], np.arange(8)[None], np.zeros((0, 4), int), np.zeros(0, int),
                        ("wall",), one, one, one)
    assert bs.corner_scaled_jacobian()[0] == pytest.approx(0.436, abs=1e-3) and bs.block_volumes()[0] > 0
    assert not bs.trilinear_valid()[0] and bad_blocks(bs).tolist() == [0]
    cube = BlockStructure(CORNERS.astype(float), np.arange(8)[None], np.zeros((0, 4), int), np.zeros(0, int),
                          ("wall",), one, one, one)
    assert cube.trilinear_valid()[0] and not len(bad_blocks(cube))


@pytest.mark.slow
@pytest.mark.parametrize("tier,seed", [("mild", 34), ("moderate", 1)])
def test_trees_that_gave_folded_meshes_with_exit_0(tier, seed, monkeypatch):
    """Two trees whose default p2 n1 meshes had certified-invalid elements and no error (3 and
    1): mild 34 by a block twisted between two sections across a 98 deg kink (its ring frame was
    transported by projection, which turns wrongly through large bends), moderate 1 by interior
    edges bent into a fold the softened wall could not undo. Now certified valid (min SJ 0.57,
    no fallback; moderate 1 by default refused naming the block, also after the 4 rebuilds of
    the blocks (measured; here without them, for time), 0.052 through the fallback "if-needed",
    its stuck blocks' interior edges straightened)."""
    import tubemesh.pipeline as pipeline
    from tubemesh.mesher import ValidityError
    from tubemesh.pipeline import mesh_skeleton
    from tubemesh.quality import element_quality
    if tier == "moderate":
        monkeypatch.setattr(pipeline, "BLOCK_RETRIES", 0)
        with pytest.raises(ValidityError, match=r"block \d+ \(skeleton point \d+\)"):
            mesh_skeleton(hostile_tree(seed, tier), order=2, elements=1)
    result = mesh_skeleton(hostile_tree(seed, tier), order=2, elements=1,
                           fallback="if-needed" if tier == "moderate" else "never")
    q = element_quality(result.mesh)
    assert q.n_certified_invalid == 0 and q.n_uncertain == 0
    assert q.scaled_jacobian.min() > (0.5 if tier == "mild" else 0.02)


def test_a_mesh_refusal_adapts_the_blocks_where_it_failed():
    """blocks.adapt.after_mesh_refusal: the blocks the mesher could not certify get the remedies
    of a folding block (here the first branch blocks after a port: that section dropped), from
    the adaptations the structure was built with; the rebuild starts from them."""
    from tests.core.blockcases import CASES
    from tubemesh.blocks.adapt import after_mesh_refusal
    from tubemesh.pipeline import convolution_surface
    sk = CASES["Y60"]()
    surf = convolution_surface(sk)
    bs = block_structure(sk, surf)
    assert bs.info["adaptations"] == [] and bs.info["adaptation_state"].log == ()
    prov = bs.info["provenance"]
    after_port = np.flatnonzero((prov[:, 0] == 1) & (prov[:, 1] >= 0))
    ad = after_mesh_refusal(bs, after_port[:1])
    assert ad is not None and len(ad.log) == 1 and ad.log[0].startswith("section at") and len(ad.skip) == 1
    again = block_structure(sk, surf, adaptations=ad)
    assert again.info["adaptations"][:1] == list(ad.log)
    assert next(iter(ad.skip)) not in again.info["provenance"][:, 3:].ravel()   # no section there
    bs.info.pop("adaptation_state")
    assert after_mesh_refusal(bs, after_port[:1]) is None


@pytest.mark.slow
def test_a_tree_the_optimiser_could_not_certify_meshes_after_adapted_blocks():
    """Moderate tree 2: the first blocks' curved elements at junction 17 stay folded after the
    node optimisation (refused with the default fallback "never"); mesh_skeleton rebuilds the
    blocks adapted there and meshes it with the whole wall on the surface (measured: one
    rebuild, min SJ 0.512, 24 s)."""
    from tubemesh.pipeline import mesh_skeleton
    from tubemesh.quality import element_quality
    result = mesh_skeleton(hostile_tree(2, "moderate"), order=2, elements=1)
    q = element_quality(result.mesh)
    assert q.n_certified_invalid == 0 and q.n_uncertain == 0 and q.scaled_jacobian.min() > 0.4
    assert result.report["block_retries"] >= 1 and result.report["fallback_blocks"] == 0
    assert any("dropped" in a or "cube" in a for a in result.report["block_adaptations"])


def test_a_rebuild_that_cannot_be_built_leaves_the_mesher_refusal(monkeypatch):
    """When the blocks rebuilt after a mesh refusal cannot be built, mesh_skeleton raises the
    mesher's ValidityError (the block and skeleton point of the elements it could not certify),
    not the rebuild's error. Y60 with an optimiser that moves nothing: its fill is refused."""
    import tubemesh.mesher.optimise as mod
    import tubemesh.pipeline as pipeline
    from tests.core.blockcases import CASES
    from tubemesh.mesher import ValidityError

    def no_move(points, cells, order, constraints, surface, elements, tol, **kw):
        return np.array(points, float), mod.OptimisationReport(patch_elements=len(elements))
    real = pipeline.local_surface_and_blocks
    rebuilds = []

    def rebuild_fails(*args, **kw):
        if kw.get("adaptations") is not None:
            rebuilds.append(kw["adaptations"])
            raise BlockStructureError("rebuild at skeleton point 0 fails")
        return real(*args, **kw)
    monkeypatch.setattr(mod, "optimise_nodes", no_move)
    monkeypatch.setattr(pipeline, "local_surface_and_blocks", rebuild_fails)
    with pytest.raises(ValidityError, match=r"not certified valid .* block \d+ \(skeleton point \d+\)"):
        pipeline.mesh_skeleton(CASES["Y60"](), order=3, elements=2)
    assert len(rebuilds) == 1 and rebuilds[0].log          # the rebuild was tried, adapted
