"""Seeded random vessel trees, in tiers from mild to near-colliding (issue 14, item 5).

A tree grows from a root branch along +z (radius 1). Each branch is a smooth random polyline
(a bent path, points ~0.7 radii apart); at its end a junction of up to `max_degree` branches
sends children at pairwise angles >= `min_angle`, each thinner than its parent by a factor of
up to `max_ratio`. A child is re-drawn while its tube comes closer to any other tube than
`clearance` * (r_a + r_b) centre to centre (siblings and the parent are exempt where they are
still fused near their junction); children that cannot be placed are dropped. In the
"near-colliding" tier the candidate with the *smallest* admissible clearance is kept, so
branches pass each other just outside the limit.

    tree = hostile_tree(seed, "hostile")        # a validated Skeleton
    TIERS                                      # the tiers' parameters
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from tubemesh.skeleton import Skeleton


@dataclass(frozen=True)
class Tier:
    """Parameters of a tier of random trees.

    max_degree: branches at a junction (parent included), 3..6; min_angle: degrees between two
    children (and a child and the reversed parent); max_ratio: parent radius / child radius up
    to this; depth: (lo, hi) junction levels; clearance: tubes of different branches stay this
    many (r_a + r_b) apart, axis to axis; bend: radians of random turn per radius of length;
    radius_noise: relative jitter of the radii along a branch; closest: keep the candidate
    branch with the smallest admissible clearance (near-colliding branches).
    """

    max_degree: int
    min_angle: float
    max_ratio: float
    depth: tuple
    clearance: float
    bend: float
    radius_noise: float
    closest: bool = False


TIERS = {
    "mild": Tier(max_degree=3, min_angle=45.0, max_ratio=2.0, depth=(1, 2), clearance=2.0, bend=0.05,
                 radius_noise=0.0),
    "moderate": Tier(max_degree=4, min_angle=25.0, max_ratio=3.0, depth=(1, 2), clearance=1.6, bend=0.08,
                     radius_noise=0.03),
    "hostile": Tier(max_degree=6, min_angle=8.0, max_ratio=6.0, depth=(1, 2), clearance=1.4, bend=0.12,
                    radius_noise=0.06),
    "near-colliding": Tier(max_degree=6, min_angle=8.0, max_ratio=6.0, depth=(1, 2), clearance=1.15, bend=0.12,
                           radius_noise=0.06, closest=True),
}

#: candidate paths drawn per child before it is dropped
CANDIDATES = 12
#: radius floor (the root's is 1): ratios compound over the levels
MIN_RADIUS = 0.1
#: point spacing along a branch, in its radii
STEP = 0.7


def _path(rng, start, direction, r, length, bend, straight):
    """(n, 3) points of a bent path from `start` (excluded) of arc length `length`: the first
    `straight` of it along `direction` (fused siblings separate along straight lines), then a
    random turn of ~`bend` radians per radius of length, never more than 60 deg from the start."""
    n = max(int(np.ceil(length / (STEP * r))), 2)
    h = length / n
    s = h * np.arange(1, n + 1)
    kick = rng.standard_normal((n, 3)) * bend * np.sqrt(h / r)
    kick[s <= straight] = 0.0
    d = direction + np.cumsum(kick, axis=0)
    d -= np.minimum(d @ direction - 0.5 * np.linalg.norm(d, axis=1), 0)[:, None] * direction
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    return start + np.cumsum(h * d, axis=0)


def _directions(rng, k, parent, min_angle):
    """(k, 3) unit child directions, pairwise >= min_angle apart and >= min_angle from the
    reversed parent, within 100 deg of the parent's direction; None if none were found."""
    cos_min = np.cos(np.radians(min_angle))
    for _ in range(200):
        d = rng.standard_normal((4 * k, 3))
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        d = d[(d @ parent > -0.17) & (d @ -parent < cos_min)]
        out = []
        for v in d:                         # greedy: a few dozen candidates
            if all(v @ o < cos_min for o in out):
                out.append(v)
            if len(out) == k:
                return np.asarray(out)
    return None


def _fused_length(ra, rb, angle, clearance):
    """Arc length from a junction within which two straight branches at `angle` (rad) are
    closer than clearance * (ra + rb), axis to axis."""
    return clearance * (ra + rb) / (2.0 * np.sin(max(angle, 1e-3) / 2.0)) + max(ra, rb)


def _clearance(P, R, Q, RQ, exempt):
    """Smallest |p - q| / (r_p + r_q) over points P (m, 3) of a new branch and points Q (n, 3) of
    the tree, pairs with exempt (m, n) true left out (inf if all are)."""
    d = np.linalg.norm(P[:, None] - Q[None], axis=2) / (R[:, None] + RQ[None])
    d[exempt] = np.inf
    return float(d.min()) if d.size else np.inf


class _Grower:
    def __init__(self, rng, tier):
        self.rng, self.tier = rng, tier
        self.pts, self.rad, self.edges = [np.zeros(3)], [1.0], []
        self.owner = [0]                 # branch id of every point
        self.n_branches = 0

    def add_branch(self, start, direction, r0, r1, length, straight):
        """Append a branch from point `start`; returns its point ids."""
        P = _path(self.rng, self.pts[start], direction, r0, length, self.tier.bend, straight)
        R = np.interp(np.linspace(0, 1, len(P)), [0, 1], [r0, r1])
        R = R * (1 + self.tier.radius_noise * self.rng.standard_normal(len(P)))
        ids = np.arange(len(self.pts), len(self.pts) + len(P))
        self.pts.extend(P)
        self.rad.extend(np.maximum(R, 0.3 * r1))
        self.edges.extend(zip(np.r_[start, ids[:-1]], ids))
        self.owner.extend([self.n_branches] * len(P))
        self.n_branches += 1
        return ids

    def candidate(self, junction, d, r0, others):
        """A child path from `junction` along d, its clearance to the tree and its radii.

        others: [(direction, radius)] of the siblings and the reversed parent, whose points
        near the junction (within their fused length) are exempt."""
        t, rng = self.tier, self.rng
        r1 = r0 * rng.uniform(0.7, 1.0)
        straight = max(_fused_length(r0, ro, np.arccos(np.clip(d @ do, -1, 1)), t.clearance) for do, ro in others)
        length = straight + rng.uniform(4.0, 10.0) * r0
        P = _path(rng, self.pts[junction], d, r0, length, t.bend, straight)
        R = np.linspace(r0, r1, len(P))
        Q, RQ = np.asarray(self.pts), np.asarray(self.rad)
        X = self.pts[junction]
        near_p = np.linalg.norm(P - X, axis=1)[:, None]
        near_q = np.linalg.norm(Q - X, axis=1)[None, :]
        exempt = (near_p < straight) & (near_q < straight + 2 * RQ.max())
        return P, R, r1, length, straight, _clearance(P, R, Q, RQ, exempt)

    def grow(self, start, direction, r, level, depth):
        """Grow the children of the junction at point `start` (parent direction, radius r);
        below the first level a branch ends without children with probability 1/2 and has at
        most 3 (trees of tens of junctions would make a tier slow, not harder)."""
        t, rng = self.tier, self.rng
        if level > 1 and rng.uniform() < 0.5:
            return
        k = int(rng.integers(2, t.max_degree if level == 1 else min(t.max_degree, 4)))
        dirs = _directions(rng, k, direction, t.min_angle)
        if dirs is None:
            return
        radii = [max(r / rng.uniform(1.0, t.max_ratio), MIN_RADIUS) for _ in dirs]
        placed = [(-direction, r)]
        for i, (d, rc) in enumerate(zip(dirs, radii)):
            others = placed + [(o, ro) for k, (o, ro) in enumerate(zip(dirs, radii)) if k != i]
            best = None
            for _ in range(CANDIDATES):
                cand = self.candidate(start, d, rc, others)
                if cand[-1] < t.clearance:
                    continue
                if best is None or (t.closest and cand[-1] < best[-1]):
                    best = cand
                if not t.closest:
                    break
            if best is None:
                continue
            P, R, r1, length, straight, _ = best
            ids = self._append(start, P, R)
            placed.append((d, rc))
            if level < depth:
                end_dir = (P[-1] - P[-2]) / np.linalg.norm(P[-1] - P[-2])
                self.grow(int(ids[-1]), end_dir, r1, level + 1, depth)

    def _append(self, start, P, R):
        R = R * (1 + self.tier.radius_noise * self.rng.standard_normal(len(P)))
        ids = np.arange(len(self.pts), len(self.pts) + len(P))
        self.pts.extend(P)
        self.rad.extend(np.maximum(R, 0.5 * R.min()))
        self.edges.extend(zip(np.r_[start, ids[:-1]], ids))
        self.owner.extend([self.n_branches] * len(P))
        self.n_branches += 1
        return ids


def hostile_tree(seed: int, tier: str | Tier = "hostile") -> Skeleton:
    """A validated random tree of the given tier (name in TIERS or a Tier), reproducible from seed.

    The root branch is 8-12 radii long (radius 1, along +z from the origin); trees whose
    junctions all failed to place a child are returned as they are (a tube, or fewer branches).
    """
    t = TIERS[tier] if isinstance(tier, str) else tier
    rng = np.random.default_rng([seed, list(TIERS).index(tier) if isinstance(tier, str) else 99])
    g = _Grower(rng, t)
    ids = g.add_branch(0, np.array([0.0, 0.0, 1.0]), 1.0, 1.0, rng.uniform(8.0, 12.0), straight=2.0)
    P = np.asarray(g.pts)
    g.grow(int(ids[-1]), (P[-1] - P[-2]) / np.linalg.norm(P[-1] - P[-2]), 1.0, 1,
           int(rng.integers(t.depth[0], t.depth[1] + 1)))
    name = f"{tier if isinstance(tier, str) else 'custom'}-{seed}"
    return Skeleton(np.asarray(g.pts), np.asarray(g.rad), np.asarray(g.edges), name=name).validate()
