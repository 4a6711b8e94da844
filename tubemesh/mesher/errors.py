"""Errors of the mesher, and how they name a block (its id and the skeleton point it belongs to)."""
from __future__ import annotations

import numpy as np

from ..hexmesh import MeshError


class MeshingError(MeshError):
    """The mesher failed; the message names the block (and its skeleton point)."""


class ValidityError(MeshingError):
    """The node optimisation could not make every element certified valid (names the block).
    blocks: (k,) int, the blocks of the elements not certified valid (empty if not known);
    where: how many and where the worst is, one clause for progress lines ("" if not known)."""

    def __init__(self, message, blocks=(), where=""):
        super().__init__(message)
        self.blocks = np.asarray(blocks, np.int64)
        self.where = where


def block_name(bs, b) -> str:
    sp = int(bs.block_point[b]) if bs.block_point is not None else -1
    return f"block {int(b)} (skeleton point {sp})"


def not_valid(ok, sj, bs, block_id, after: str, advice: str) -> ValidityError:
    """The ValidityError for elements not certified valid (ok (nc,) bool, sj (nc,) scaled
    Jacobians, block_id (nc,) their blocks): how many, after what, the worst one's block and
    skeleton point, and what to try."""
    e = int(np.flatnonzero(~ok)[np.argmin(sj[~ok])])
    n, where = int((~ok).sum()), block_name(bs, block_id[e])
    return ValidityError(f"{n} element(s) stay not certified valid {after}; the worst (element {e}, "
                         f"scaled Jacobian {sj[e]:.3g}) is in {where}. {advice}",
                         np.unique(np.asarray(block_id)[~ok]), f"{n} element(s) not certified valid, the worst in {where}")
