"""Block structures: cross-sections, junction cubes, merging, projection."""
from .structure import CORNERS, EDGES, FACES, BlockStructure, BlockStructureError

__all__ = ["BlockStructure", "BlockStructureError", "CORNERS", "EDGES", "FACES"]
