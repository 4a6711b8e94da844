"""Errors of the mesher, and how they name a block (its id and the skeleton point it belongs to)."""
from __future__ import annotations

from ..hexmesh import MeshError


class MeshingError(MeshError):
    """The mesher failed; the message names the block (and its skeleton point)."""


class ValidityError(MeshingError):
    """The node optimisation could not make every element certified valid (names the block)."""


def block_name(bs, b) -> str:
    sp = int(bs.block_point[b]) if bs.block_point is not None else -1
    return f"block {int(b)} (skeleton point {sp})"
