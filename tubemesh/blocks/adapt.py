"""Adapt the block construction where it fails, instead of refusing the skeleton.

The builder places junction cubes, ports and cross-sections by fixed rules. On real and random
skeletons those rules sometimes give inverted blocks (a first cross-section tilted against its
port, a cube too big for a kinked branch) or a cross-section whose plane misses the surface.
Such failures are local, so the remedy is local too: the blocks that fail name the junction,
port or cross-sections they come from (the builder's per-block provenance), and the next
attempt changes only those:

* a block between two cross-sections, or between a port and the first section of its branch:
  that section is dropped (the branch's next point takes it), up to MAX_SKIPS per branch end;
* a block of a junction cube or port (or a port whose sections are used up): the port is
  turned fully towards its branch, then the junction's ports are made plain, then the cube is
  shrunk (SIZE_STEPS);
* a cross-section that misses the surface in its plane is dropped.

Attempts stop at the first structure without an inverted block, or when no change is left; the
last error is then raised with what was tried.
"""
from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field, replace

import numpy as np

from ..skeleton import MAX_JUNCTION_DEGREE
from .structure import BlockStructureError

#: cube size factors tried, in turn, at a junction whose blocks stay inverted
SIZE_STEPS = (0.8, 0.62, 0.48)
#: cross-sections dropped at most per failing location before the junction is adapted instead
MAX_SKIPS = 3
#: small-angle thresholds (degrees, blocks.topology.split_small_angles) tried in turn at a
#: junction whose cube is used up: its branches are then split where their tubes separate (or not)
ANGLE_STEPS = (40.0, 80.0, 25.0)
#: attempts of one build (each a whole construction: ~0.1-1 s)
MAX_ATTEMPTS = 16


@dataclass(frozen=True)
class Adaptations:
    """Changes to the construction rules, keyed by point ids of the builder's skeleton.

    skip: points that get no cross-section; tilt: (junction, first branch point) -> fraction of
    the port normal turned towards the branch (JunctionGeometry.tilt otherwise); plain_ports:
    junctions whose thin branches get plain, not nested, ports; size_step: junction -> index
    into SIZE_STEPS (cube size factor); min_angle: junction of the *user's* skeleton -> index
    into ANGLE_STEPS (its small-angle threshold; changes the builder's skeleton, so the other
    changes start afresh); log: what was changed, for the report.
    """

    skip: frozenset = frozenset()
    tilt: dict = field(default_factory=dict)
    plain_ports: frozenset = frozenset()
    size_step: dict = field(default_factory=dict)
    min_angle: dict = field(default_factory=dict)
    log: tuple = ()

    def size_scale(self, junction: int) -> float:
        k = self.size_step.get(int(junction))
        return 1.0 if k is None else SIZE_STEPS[k]


class SectionMissError(BlockStructureError):
    """A cross-section's ring does not meet the surface in its plane; point: the builder's
    skeleton point of the section."""

    def __init__(self, message, point):
        super().__init__(message)
        self.point = int(point)


def bad_blocks(bs, tol: float = 1e-12) -> np.ndarray:
    """Indices of blocks that validate() would refuse for their shape (a corner scaled Jacobian
    <= 0 or a volume <= tol * (extent)^3) or that fold between their corners (not
    bs.trilinear_valid(): no mesh of them is valid)."""
    scale = np.ptp(bs.vertices, axis=0).max()
    return np.flatnonzero((bs.corner_scaled_jacobian() <= 0) | (bs.block_volumes() <= tol * scale ** 3)
                          | ~bs.trilinear_valid())


def _adapt_junction(ad: Adaptations, x: int, port: int, has_nested: bool) -> Adaptations | None:
    """The next change at junction x (port: first point of the failing branch, -1 for the cube):
    full tilt of the port, plain ports, then smaller cubes; None when all are used."""
    if port >= 0 and ad.tilt.get((x, port), 0.0) < 1.0:
        return replace(ad, tilt={**ad.tilt, (x, port): 1.0}, log=ad.log + (f"port {x}->{port} turned",))
    if has_nested and x not in ad.plain_ports:
        return replace(ad, plain_ports=ad.plain_ports | {x}, log=ad.log + (f"junction {x} plain ports",))
    k = ad.size_step.get(x, -1) + 1
    if k < len(SIZE_STEPS):
        return replace(ad, size_step={**ad.size_step, x: k}, log=ad.log + (f"junction {x} cube x{SIZE_STEPS[k]}",))
    return None


def _next_angle(ad: Adaptations, user_junction: int) -> Adaptations | None:
    """A fresh start with the next small-angle threshold at a user junction, or None."""
    k = ad.min_angle.get(user_junction, -1) + 1
    if k >= len(ANGLE_STEPS):
        return None
    return Adaptations(min_angle={**ad.min_angle, user_junction: k},
                       log=ad.log + (f"junction at skeleton point {user_junction}: min angle {ANGLE_STEPS[k]:g}",))


def next_adaptations(ad: Adaptations, provenance: np.ndarray, bad: np.ndarray, degree: np.ndarray,
                     skips: dict, has_nested: bool, origin: np.ndarray, fixed: bool = False) -> Adaptations | None:
    """Adaptations for the next attempt, from the failing blocks, or None if nothing is left.

    provenance: (nb, 5) int per block, the builder's (kind, junction, port, a, b): kind 0 a block
    of junction's cube (port: the first point of the branch whose port it belongs to, or -1),
    kind 1 a block between the sections of points a and b (a junction id for a port section;
    junction/port: the port it touches, or -1). bad: failing block ids; degree: (n_points,) of
    the builder's skeleton; skips: {location: sections dropped there}, updated in place (and
    cleared on a new threshold); origin: (n_points,) user point of each builder point.
    Each failing location changes once per attempt; a junction with nothing left to change gets
    the next small-angle threshold (alone: that attempt starts afresh). fixed: the block topology
    is a cohort's (tubemesh.cohort): no section is dropped and no threshold changed, only ports
    turned and cubes shrunk.
    """
    new, changed = ad, False
    for kind, j, port, a, b in sorted({tuple(map(int, provenance[i])) for i in bad}):
        step = None
        if kind == 1:
            # between two sections: drop one that is not a cap (a port section stays)
            key = j if j >= 0 else a
            drop = [p for p in (b, a) if degree[p] == 2 and p not in new.skip]
            if drop and skips.get(key, 0) < MAX_SKIPS and not fixed:
                skips[key] = skips.get(key, 0) + 1
                step = replace(new, skip=new.skip | {drop[0]}, log=new.log + (f"section at {drop[0]} dropped",))
        if step is None and j >= 0:
            step = _adapt_junction(new, j, port, has_nested)
            if step is None and not fixed:
                fresh = _next_angle(ad, int(origin[j]))
                if fresh is not None:
                    skips.clear()
                    return fresh
        if step is not None:
            new, changed = step, True
    return new if changed else None


def after_mesh_refusal(bs, blocks, has_nested: bool = False, fixed: bool = False) -> Adaptations | None:
    """The adaptations of a rebuild after the mesher could not certify the curved elements of
    `blocks` ((k,) ids into bs) with the wall on the surface: the same remedies as for a block
    that folds (next_adaptations: that block's section dropped, its port turned or made plain,
    its cube shrunk, another small-angle threshold), from the adaptations bs was built with.
    None when there is nothing left to change, or bs does not say how it was built (several
    skeleton parts merged). fixed: a cohort's topology (next_adaptations)."""
    info = bs.info
    if "adaptation_state" not in info or "provenance" not in info:
        return None
    return next_adaptations(info["adaptation_state"], info["provenance"], np.asarray(blocks, np.int64),
                            info["builder_degree"], {}, has_nested, info["builder_origin"], fixed)


def refusal_message(bs, bad: np.ndarray, ad: Adaptations) -> str:
    """One line for a structure whose blocks still fold after the adaptations: where (the user's
    skeleton point of the worst block, and whether it is a junction), how badly, what was tried,
    and what in the skeleton to change."""
    sj = bs.corner_scaled_jacobian()
    worst = int(bad[np.argmin(sj[bad])])
    kind = int(bs.info["provenance"][worst, 0]) if "provenance" in bs.info else 1
    where = (f"at the junction at skeleton point {bs.block_point[worst]}" if kind == 0
             else f"near skeleton point {bs.block_point[worst]}")
    crowded = _crowded_junction(bs, worst)
    if crowded is not None:
        where = f"at the junction of {crowded[1]} branches at skeleton point {crowded[0]}"
    tried = Counter(entry.split(" ")[0] if not entry.startswith("junction at") else "angle" for entry in ad.log)
    parts = [f"{tried['section']} cross-sections dropped" if tried["section"] else "",
             f"{tried['port'] + tried['junction']} junction ports or cubes changed" if tried["port"] + tried["junction"] else "",
             f"{tried['angle']} small-angle thresholds tried" if tried["angle"] else ""]
    parts = ", ".join(p for p in parts if p) or "nothing left to change there"
    advice = ("the skeleton bends, kinks or changes radius sharply there, or branches leave a junction almost "
              "together; smooth or resample the skeleton there")
    if crowded is not None:
        advice = (f"a junction cube takes at most {MAX_JUNCTION_DEGREE} branches and the glued cubes it was "
                  "split into do not fit these; spread them apart, or split the junction into close junctions of "
                  f"at most {MAX_JUNCTION_DEGREE} branches in the skeleton")
    # bad blocks are inverted at a corner, or fold inside between positive corners (trilinear_valid)
    state = (f"{len(bad)} blocks inverted or folded inside, worst corner scaled Jacobian {sj[worst]:.2g}"
             if sj[worst] <= 0 else
             f"{len(bad)} blocks folded inside between corners of scaled Jacobian >= {sj[worst]:.2g}")
    return (f"the hex blocks fold {where} ({state}) "
            f"even after adapting the construction ({parts}): {advice}")


def _crowded_junction(bs, block: int):
    """(user point, branches) of the junction of more than MAX_JUNCTION_DEGREE branches that the
    builder split (info["split_junctions"]) whose cubes or ports a block belongs to, or None."""
    split = bs.info.get("split_junctions") or {}
    junction = int(bs.info["provenance"][block, 1]) if "provenance" in bs.info else -1
    if junction < 0:
        return None
    point = int(bs.info["builder_origin"][junction])
    return (point, split[point]) if point in split else None
