"""tubemesh: structured higher-order hexahedral meshes of tubular structures.

The core (this package outside `tubemesh.vtkio` and `tubemesh.filters`) uses numpy and
scipy only; `import tubemesh` never imports VTK. The public names below load on first use, so
`import tubemesh` alone imports no numpy either: the command line (tubemesh.cli) can pin the
BLAS thread count before numpy loads its BLAS.
"""
from importlib import import_module

__version__ = "0.1.0"
#: public name -> the module that defines it
_EXPORTS = {"Skeleton": ".skeleton", "SkeletonError": ".skeleton", "straight_tube": ".skeleton",
            "star_junction": ".skeleton", "ImplicitSurface": ".surface", "Projection": ".surface",
            "ProjectionError": ".surface", "HexMesh": ".hexmesh", "MeshError": ".hexmesh",
            "BlockStructure": ".blocks", "BlockStructureError": ".blocks"}
__all__ = list(_EXPORTS)


def __getattr__(name):
    if name in _EXPORTS:
        value = getattr(import_module(_EXPORTS[name], __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
