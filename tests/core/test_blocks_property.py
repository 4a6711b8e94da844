"""Property test: random vessel trees give a valid block structure or a named error."""
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tubemesh.blocks import BlockStructureError
from tubemesh.pipeline import block_structure
from tubemesh.skeleton import Skeleton

OUTCOMES = {"valid": 0, "error": 0}
#: share of the random trees that must give a valid block structure (measured 9 / 12 = 0.75;
#: the floor lets one more of the 12 be refused)
VALID_SHARE_FLOOR = 0.65


def random_directions(rng, k, base, min_angle):
    """k unit vectors at least min_angle (deg) apart and from -base (the parent branch)."""
    out = []
    cos_min = np.cos(np.radians(min_angle))
    for _ in range(2000):
        d = rng.standard_normal(3)
        d /= np.linalg.norm(d)
        if d @ base < -0.2:          # not back into the parent
            continue
        if all(d @ o < cos_min for o in out) and d @ -base < cos_min:
            out.append(d)
            if len(out) == k:
                return np.array(out)
    return None


def random_tree(seed, max_degree, min_angle, max_ratio, depth):
    rng = np.random.default_rng(seed)
    pts, rad, edges = [np.zeros(3)], [1.0], []

    def grow(start, direction, r, level):
        n = int(rng.integers(4, 7))
        idx = start
        for i in range(n):
            p = pts[idx] + r * 1.0 * direction + 0.1 * r * rng.standard_normal(3)
            direction = (p - pts[idx]) / np.linalg.norm(p - pts[idx])
            pts.append(p)
            rad.append(r)
            edges.append((idx, len(pts) - 1))
            idx = len(pts) - 1
        if level < depth:
            k = int(rng.integers(2, max_degree))  # children: junction degree k + 1 <= max_degree
            dirs = random_directions(rng, k, direction, min_angle)
            if dirs is None:
                return
            for d in dirs:
                ratio = rng.uniform(1.0, max_ratio)
                grow(idx, d, max(r / ratio, 0.25), level + 1)

    grow(0, np.array([0, 0, 1.0]), 1.0, 0)
    return Skeleton(np.array(pts), np.array(rad), np.array(edges))


@pytest.mark.slow
@settings(max_examples=12, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 10 ** 6), max_degree=st.integers(3, 6), depth=st.integers(1, 2))
def test_random_trees_valid_or_named_error(seed, max_degree, depth):
    sk = random_tree(seed, max_degree, min_angle=20.0, max_ratio=4.0, depth=depth).validate()
    try:
        bs = block_structure(sk)
    except BlockStructureError as exc:
        OUTCOMES["error"] += 1
        assert "skeleton point" in str(exc)
        return
    OUTCOMES["valid"] += 1
    bs.validate()
    assert bs.corner_scaled_jacobian().min() > 0
    assert len(bs.boundary_names) == 1 + len(sk.endpoints)


@pytest.mark.slow
def test_share_of_valid_random_trees():
    """Most random trees get a block structure, not a refusal: 9 of the 12 drawn above were valid
    when this floor was set (2026-12), so a builder change that refuses more of them fails here even
    though each refusal names its skeleton point."""
    if sum(OUTCOMES.values()) == 0:       # run on its own (-k): draw the same trees here
        test_random_trees_valid_or_named_error()
    total = sum(OUTCOMES.values())
    share = OUTCOMES["valid"] / total
    assert share >= VALID_SHARE_FLOOR, (f"only {OUTCOMES['valid']} of {total} random trees gave a valid "
                                        f"block structure ({share:.0%} < {VALID_SHARE_FLOOR:.0%})")
