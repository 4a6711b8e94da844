"""The layering, checked on the source (AST, every import including those inside functions):
only tubemesh.filters (and plugin/, outside the package) imports tubemesh.filters, and only
tubemesh.vtkio and tubemesh.filters import VTK; the core and the CLI reach VTK through vtkio."""
import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "tubemesh"
VTK_TOP = ("vtk", "vtkmodules", "paraview")


def _modules():
    for path in sorted(PACKAGE.rglob("*.py")):
        rel = path.relative_to(PACKAGE.parent).with_suffix("")
        parts = rel.parts[:-1] if rel.name == "__init__" else rel.parts
        yield path, ".".join(parts), path.name == "__init__.py"


def imported(path: Path, module: str, is_package: bool) -> set:
    """Absolute names of every module (and `from m import name` candidates m.name) path imports."""
    package = module if is_package else module.rpartition(".")[0]
    out = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[:len(base) - (node.level - 1)]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module
            out.add(target)
            out.update(f"{target}.{a.name}" for a in node.names)
    return out


def _within(name: str, prefix: str) -> bool:
    return name == prefix or name.startswith(prefix + ".")


MODULES = list(_modules())


def test_the_scan_sees_the_package():
    names = {m for _, m, _ in MODULES}
    assert {"tubemesh.cli.surface", "tubemesh.cli.demo", "tubemesh.filters.convolution_source",
            "tubemesh.vtkio.contour"} <= names
    path, module, pkg = next(m for m in MODULES if m[1] == "tubemesh.filters.convolution_source")
    assert "tubemesh.vtkio.contour" in imported(path, module, pkg)      # relative imports resolved


def _offenders(allowed, forbidden) -> dict:
    """{module: [forbidden names it imports]} of the modules outside the allowed packages."""
    out = {}
    for path, module, is_package in MODULES:
        if any(_within(module, a) for a in allowed):
            continue
        bad = sorted(n for n in imported(path, module, is_package) if any(_within(n, f) for f in forbidden))
        if bad:
            out[module] = bad
    return out


def test_only_filters_import_filters():
    assert _offenders(["tubemesh.filters"], ["tubemesh.filters"]) == {}, "move what they need into tubemesh.vtkio"


def test_only_vtkio_and_filters_import_vtk():
    assert _offenders(["tubemesh.vtkio", "tubemesh.filters"], VTK_TOP) == {}, "VTK belongs in tubemesh.vtkio"
