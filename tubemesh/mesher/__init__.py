"""High-order hexahedral mesher (paper Sec. 3.2-3.4): grading, numbering, transfinite maps.

Entry point: :func:`mesh_blocks` (BlockStructure + ImplicitSurface -> HexMesh).
"""
from .core import MeshingError, ValidityError, mesh_blocks, project_in_plane
from .grading import edge_parameters, first_layer, scaling

__all__ = ["mesh_blocks", "MeshingError", "ValidityError", "project_in_plane", "edge_parameters", "first_layer", "scaling"]
