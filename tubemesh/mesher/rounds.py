"""Optimisation rounds of mesh_blocks: where curved elements are not certified valid or below a
scaled-Jacobian target, patches around them are optimised (tubemesh.mesher.optimise) in rounds of
growing patches and denser samples until every element is certified valid, then quality rounds
that raise the worst scaled Jacobian and are kept only if the minimum rises."""
from __future__ import annotations

import numpy as np

from .errors import not_valid

#: per optimisation round (while any element is still not certified valid): node-neighbour layers
#: of the patches and sample points per axis of the objective as p + this (a fold that hides
#: between the samples of one round, e.g. on a wall edge between two nodes, is seen by a later one)
PATCH_LAYERS = (1, 2, 2, 3)
ROUND_SAMPLES = (1, 2, 2, 2)
#: once every element is certified valid, up to QUALITY_ROUNDS rounds only raise the worst
#: scaled Jacobian (below OPTIMISE_BELOW): one layer around those elements and p + 1 samples per
#: axis (SynthAorta 11, n = 2, p = 3: min SJ 0.083 -> 0.420 in 4 s; with 2 layers and p + 2
#: samples 0.206 in 23 s, the patch objective trading its worst element for the many others);
#: a round must raise the minimum by QUALITY_GAIN, measured as tubemesh.quality measures it, to
#: be kept and to go on; each round tries QUALITY_OBJECTIVES in turn until one is kept: the shape
#: objective alone, then with the barrier on the samples' scaled Jacobian
#: (optimise.sj_barrier_energy, target BARRIER_TARGET_ABOVE above OPTIMISE_BELOW: at the target
#: itself the worst stopped just below it), that keeps the sum from trading the worst element
#: away, then that barrier on the certificate's grid (between sparser samples the worst element
#: can still drop); benchmarks/README.md, issue 13, "quality rounds that lift the worst element"
QUALITY_LAYERS = 1
#: QUALITY_ROUNDS: rounds stop at the first that no objective can keep, so more rounds only
#: continue meshes still improving (the first ones are the same): SynthAorta 45 at n = 4, p = 4
#: 0.187 after 4, 0.467 after 9; 32 at n = 1, p = 2 0.449 -> 0.514
QUALITY_ROUNDS = 10
QUALITY_GAIN = 0.005
BARRIER_TARGET_ABOVE = 0.2
QUALITY_OBJECTIVES = ("shape", "barrier", "barrier on the certificate's grid")


def element_checks(points, cells, p, exact=False):
    """(certified valid (nc,) bool, min scaled Jacobian (nc,)) per element, as tubemesh.quality
    defines them: validity by the Bernstein certificate of det J (uncertain counts as not valid).
    Sub-cubes are split only to settle the sign (rtol = inf): the floor test needs no tight
    minimum, and the final quality check refines anyway; with exact the scaled Jacobian is the
    one tubemesh.quality reports (the certificate's default refinement). Beyond the certified orders
    (tubemesh.validity.MAX_CERTIFIED_ORDER) every element is uncertain, so the fallback goes by
    the sign of det J at the samples there (Gauss points, nodes, the (3p)^3 grid): not a proof."""
    from ..quality import VALID, jacobian_metrics
    from ..validity import MAX_CERTIFIED_ORDER
    m = jacobian_metrics(points, cells, p) if exact else jacobian_metrics(points, cells, p, rtol=np.inf)
    ok = m["validity"] == VALID if p <= MAX_CERTIFIED_ORDER else m["min_det_j"] > 0
    return ok, m["scaled_jacobian"]


def needs_optimising(checks, below) -> bool:
    """Whether element_checks' (ok, sj) hold an element that seeds the rounds (not certified
    valid or below `below`)."""
    ok, sj = checks
    return not ok.all() or bool((sj < below).any())


def optimise_rounds(points, cells, p, qf, qi, surface, tol, lobatto, below, bs, block_id, progress,
                    checks=None) -> dict:
    """Optimise the nodes around elements that are not certified valid or below `below` (in
    place in points): validity rounds growing the patch (PATCH_LAYERS) while any element stays
    not valid, then quality rounds (QUALITY_ROUNDS). checks: None or element_checks(points,
    cells, p) when the caller has them. Returns the report entries; raises ValidityError naming
    the block of an element that stays not valid."""
    from .optimise import boundary_constraints
    ok, sj = element_checks(points, cells, p) if checks is None else (checks[0].copy(), checks[1].copy())
    seeds = ~ok | (sj < below)
    info = {"optimise_rounds": 0, "optimised_elements": 0, "optimise_moved_nodes": 0,
            "optimise_max_move": 0.0, "optimise_iterations": 0}
    if not seeds.any():
        info["worst_element"] = _worst(sj, bs, block_id)
        return info
    run = _Rounds(points, cells, p, boundary_constraints(len(points), qf, qi, points), surface, tol, lobatto,
                  info, progress)
    dense = np.empty(0, np.int64)
    for rnd, layers in enumerate(PATCH_LAYERS):
        if ok.all():
            break
        start = points.copy()
        run.commit(start, *run(run.patch(seeds, layers), ROUND_SAMPLES[rnd], dense, ok, sj))
        # elements still not valid get the coefficient barrier from now on (a fold between the
        # samples of one round cannot hide there again)
        dense = np.union1d(dense, np.flatnonzero(~ok))
        seeds = ~ok
    if not ok.all():
        raise not_valid(ok, sj, bs, block_id, f"after {len(PATCH_LAYERS)} optimisation rounds",
                        "The softening fallback (--fallback if-needed; mesh_blocks' fallback) meshes it "
                        "with its wall off the surface there; more "
                        "elements per block help only where the wall bends within an element (a block "
                        "whose wall edge spans much of its vessel's circumference, as at an oblique "
                        "junction port, stays folded).")
    _quality_rounds(run, ok, sj, below, dense)
    run.finish()
    info["worst_element"] = _worst(sj, bs, block_id)
    return info


def _quality_rounds(run, ok, sj, below, dense):
    """Once every element is valid: rounds that only raise the worst scaled Jacobian (in place in
    run.points, ok, sj), each kept if the mesh stays valid and its minimum rises by QUALITY_GAIN
    (the patch objective is a sum: it may trade one element's quality for its neighbours'), else
    undone. The minimum is the patch's before and after, exactly as tubemesh.quality measures it
    (the patch holds every element below `below`, so the mesh's minimum if it is below): the
    coarse one let a round pass that raised it at the samples and folded an element between them."""
    points, cells, p = run.points, run.cells, run.p
    exact = np.zeros(len(cells), bool)          # sj[e] measured exactly at the current points
    for _ in range(QUALITY_ROUNDS):
        if not (sj < below).any():
            break
        patch = run.patch(sj < below, QUALITY_LAYERS)
        new = patch[~exact[patch]]
        ok[new], sj[new] = element_checks(points, cells[new], p, exact=True)
        exact[patch] = True                     # and stays so: run() re-measures the patch exactly
        start, before = points.copy(), (ok.copy(), sj.copy())
        for objective in QUALITY_OBJECTIVES:
            done = run(patch, 1, dense, ok, sj, exact=True,
                       sj_target=None if objective == "shape" else below + BARRIER_TARGET_ABOVE,
                       sj_dense=objective.endswith("grid"))
            if ok.all() and sj.min() >= before[1].min() + QUALITY_GAIN:
                run.commit(start, *done)
                break
            points[:] = start
            ok[:], sj[:] = before
        else:
            break


def _worst(sj, bs, block_id) -> dict:
    """The report's worst element: its index, scaled Jacobian, block and skeleton point."""
    w = int(np.argmin(sj))
    return {"element": w, "scaled_jacobian": float(sj[w]), "block": int(block_id[w]),
            "skeleton_point": int(bs.block_point[block_id[w]]) if bs.block_point is not None else -1}


class _Rounds:
    """Optimisation rounds over the mesh (points changed in place) and the report's totals of
    the rounds kept."""

    def __init__(self, points, cells, p, con, surface, tol, lobatto, info, progress):
        self.points, self.cells, self.p, self.con = points, cells, p, con
        self.surface, self.tol, self.lobatto, self.info, self.progress = surface, tol, lobatto, info, progress
        self.touched = np.zeros(len(cells), bool)
        self.moved = np.zeros(len(points), bool)

    def patch(self, seeds, layers):
        """(k,) int: the seed elements ((nc,) bool) and `layers` node layers around them."""
        from .optimise import patch_of
        return np.flatnonzero(patch_of(self.cells, len(self.points), np.flatnonzero(seeds), layers))

    def __call__(self, patch, extra_samples, dense, ok, sj, exact=False, sj_target=None, sj_dense=False):
        """Optimise the patch elements with p + extra_samples samples per axis (and the
        coefficient barrier in `dense`, the scaled-Jacobian barrier with sj_target); ok, sj
        updated in place, with exact sj as tubemesh.quality measures it (element_checks).
        Returns (patch, OptimisationReport) for commit()."""
        from .optimise import optimise_nodes
        new, rep = optimise_nodes(self.points, self.cells, self.p, self.con, self.surface, patch, self.tol,
                                  lobatto=self.lobatto, samples=self.p + extra_samples, dense=dense,
                                  sj_target=sj_target, sj_dense=sj_dense)
        self.points[:] = new
        ok[patch], sj[patch] = element_checks(self.points, self.cells[patch], self.p, exact=exact)
        if self.progress is not None:
            self.progress("optimise", min(1.0, (self.info["optimise_rounds"] + 1) / len(PATCH_LAYERS)))
        return patch, rep

    def commit(self, start, patch, rep):
        """Count a kept round in the report (its nodes moved from `start`)."""
        self.moved |= np.linalg.norm(self.points - start, axis=1) > 0
        self.touched[patch] = True
        self.info["optimise_max_move"] = max(self.info["optimise_max_move"], rep.max_move)
        self.info["optimise_iterations"] += rep.iterations
        self.info["optimise_rounds"] += 1

    def finish(self):
        self.info["optimised_elements"] = int(self.touched.sum())
        self.info["optimise_moved_nodes"] = int(self.moved.sum())
