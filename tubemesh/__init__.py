"""tubemesh: structured higher-order hexahedral meshes of tubular structures.

The core (this package outside `tubemesh.vtkio` and `tubemesh.filters`) uses numpy and
scipy only; `import tubemesh` never imports VTK.
"""
from .skeleton import Skeleton, SkeletonError, straight_tube, star_junction
from .surface import ImplicitSurface, Projection, ProjectionError
from .hexmesh import HexMesh, MeshError
from .blocks import BlockStructure, BlockStructureError

__version__ = "0.1.0"
__all__ = ["Skeleton", "SkeletonError", "straight_tube", "star_junction", "ImplicitSurface",
           "Projection", "ProjectionError", "HexMesh", "MeshError", "BlockStructure",
           "BlockStructureError"]
