"""tubemesh: structured higher-order hexahedral meshes of tubular structures.

The core (this package outside `tubemesh.vtkio` and `tubemesh.filters`) uses numpy and
scipy only; `import tubemesh` never imports VTK.
"""
from .blocks import BlockStructure, BlockStructureError
from .hexmesh import HexMesh, MeshError
from .skeleton import Skeleton, SkeletonError, star_junction, straight_tube
from .surface import ImplicitSurface, Projection, ProjectionError

__version__ = "0.1.0"
__all__ = ["Skeleton", "SkeletonError", "straight_tube", "star_junction", "ImplicitSurface",
           "Projection", "ProjectionError", "HexMesh", "MeshError", "BlockStructure",
           "BlockStructureError"]
