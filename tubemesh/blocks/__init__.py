"""Block structures: cross-sections, junction cubes, merging, projection."""
from .structure import BlockStructure, BlockStructureError, CORNERS, EDGES, FACES

__all__ = ["BlockStructure", "BlockStructureError", "CORNERS", "EDGES", "FACES"]
