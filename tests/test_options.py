"""Every option's default and range is written once, in tubemesh.options: the filters, the
ParaView plugin (loaded here with a stand-in for ParaView's decorators), the CLI and the core's
own signatures must all agree with that spec."""
import dataclasses
import importlib.util
import inspect
import sys
import types

import pytest

from tubemesh.options import (
    STAGES,
    BatchOptions,
    BlockOptions,
    MeshOptions,
    SkeletonOptions,
    SurfaceOptions,
    check_option,
)
from tubemesh.safety import InputError

ROOT = __import__("pathlib").Path(__file__).resolve().parents[1]


def _fields(key):
    return [pytest.param(spec, f, id=f"{spec.__name__}.{f.name}") for spec in STAGES for f in spec.spec_fields(key)]


def _bad_values(f):
    """Values just outside f's range (or not among its choices)."""
    m = f.metadata
    if m["choices"] is not None:
        return ["nonsense"]
    out = []
    if m["lo"] is not None:
        out.append(m["lo"] if m["lo_open"] else m["lo"] - 1)
    if m["hi"] is not None:
        out.append(m["hi"] if m["hi_open"] else m["hi"] + 1)
    return out


@pytest.mark.parametrize("spec, f", _fields(None))
def test_spec_fields_are_documented_and_their_defaults_valid(spec, f):
    assert f.metadata["doc"] and "\n" not in f.metadata["doc"]
    check_option(f, f.default)
    for bad in _bad_values(f):
        with pytest.raises(InputError, match=f.name):
            check_option(f, bad)
    with pytest.raises(dataclasses.FrozenInstanceError):
        setattr(spec(), f.name, f.default)


def test_validate_names_the_bad_option():
    with pytest.raises(InputError, match="min_angle must be a finite number in \\[0, 180\\), got 200"):
        BlockOptions(min_angle=200).validate()
    with pytest.raises(InputError, match="elements takes N or 3 counts"):
        MeshOptions(elements=(1, 2)).validate()
    assert MeshOptions(elements=(1, 2, 3)).validate().elements == (1, 2, 3)


# ----------------------------------------------------------------------------------- filters
def _filters():
    from tubemesh.filters.block_structure import BlockStructureFilter
    from tubemesh.filters.convolution_source import ConvolutionSurfaceSource
    from tubemesh.filters.hex_mesher import HighOrderHexMesher
    from tubemesh.filters.skeleton_from_surface import SkeletonFromSurface
    from tubemesh.filters.skeleton_reader import SkeletonReader
    return [BlockStructureFilter, ConvolutionSurfaceSource, HighOrderHexMesher, SkeletonFromSurface, SkeletonReader]


def test_filters_properties_follow_the_spec():
    pytest.importorskip("vtkmodules")
    from tubemesh.filters._base import to_vtk
    checked = 0
    for cls in _filters():
        f_obj = cls()
        for f in cls.option_fields():
            name = f.metadata["vtk"]
            assert getattr(f_obj, "Get" + name)() == to_vtk(f, f.default), (cls.__name__, name)
            t = f_obj.GetMTime()
            getattr(f_obj, "Set" + name)(to_vtk(f, f.default))          # unchanged: no Modified()
            assert f_obj.GetMTime() == t, (cls.__name__, name)
            for bad in _bad_values(f):
                if bad == f.metadata["none_as"]:                       # Inlet -1 is "automatic" in VTK
                    bad -= 1
                with pytest.raises(ValueError, match=name):
                    getattr(f_obj, "Set" + name)(bad)
            checked += 1
    assert checked >= 30


def test_block_structure_filter_keeps_its_old_name():
    pytest.importorskip("vtkmodules")
    from tubemesh.filters import block_structure
    assert block_structure.BlockStructure is block_structure.BlockStructureFilter


# ------------------------------------------------------------------------------------ plugin
class _Recorder:
    """Stands in for ParaView's smproperty/smdomain/smhint/smproxy: every decorator records its
    name and keywords on the decorated object and returns it unchanged."""

    def __init__(self, kind):
        self.kind = kind

    def __getattr__(self, name):
        def factory(*args, **kwargs):
            def decorate(obj):
                calls = obj.__dict__.get("_calls") if isinstance(obj, type) else getattr(obj, "_calls", None)
                if calls is None:
                    calls = []
                    setattr(obj, "_calls", calls)
                calls.append((f"{self.kind}.{name}", args, kwargs))
                return obj
            return decorate
        return factory


@pytest.fixture
def plugin(monkeypatch):
    pytest.importorskip("vtkmodules")
    fake = types.ModuleType("paraview.util.vtkAlgorithm")
    for kind in ("smproperty", "smdomain", "smhint", "smproxy"):
        setattr(fake, kind, _Recorder(kind))
    for name, mod in (("paraview", types.ModuleType("paraview")), ("paraview.util", types.ModuleType("paraview.util")),
                      ("paraview.util.vtkAlgorithm", fake)):
        monkeypatch.setitem(sys.modules, name, mod)
    spec = importlib.util.spec_from_file_location("tubemesh_plugin_under_test", ROOT / "plugin" / "tubemesh_plugin.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    assert module.SKIPPED == {}
    return module


def test_plugin_properties_follow_the_spec(plugin):
    """Each proxy declares its filter's options once, with the spec's default and range."""
    from tubemesh.filters._base import paraview_property
    checked = 0
    for label, proxy in plugin.AVAILABLE.items():
        cls = getattr(plugin, proxy)
        base = cls.__mro__[1]
        for f in getattr(base, "option_fields", lambda: ())():
            want = paraview_property(f)
            if want is None:
                continue
            method = cls.__dict__["Set" + f.metadata["vtk"]]
            calls = {k: kw for k, _, kw in method._calls}
            args = {k: a for k, a, _ in method._calls}
            got = calls[f"smproperty.{want['kind']}"]
            assert got["name"] == f.metadata["vtk"] and got["default_values"] == want["attrs"]["default_values"]
            if want["domain"] is not None:
                kind, kw = want["domain"]
                assert (args["smdomain.xml"][-1] == kw) if kind == "xml" else (calls[f"smdomain.{kind}"] == kw)
            # the ParaView default is what the filter itself starts with
            value = getattr(base(), "Get" + f.metadata["vtk"])()
            default = got["default_values"]
            assert value == default or [value] * f.metadata["components"] == default, (label, f.name)
            checked += 1
    assert checked >= 25


def test_plugin_ranges_come_from_the_spec():
    """The ranges of the former hand-written plugin that drifted (Grading +-0.95 vs (-1, 1))."""
    from tubemesh.filters._base import paraview_property
    grading = paraview_property(next(f for f in MeshOptions.spec_fields() if f.name == "grading"))
    assert grading["domain"] == ("doublerange", {"min": -0.99, "max": 0.99})
    iso = paraview_property(next(f for f in SurfaceOptions.spec_fields() if f.name == "iso"))
    assert iso["domain"] == ("doublerange", {"min": 0.01, "max": 1.99})


# --------------------------------------------------------------------------------------- CLI
CLI = {"mesh": ["x.csv", "-o", "y.vtu"], "blocks": ["x.csv", "-o", "y.vtu"], "surface": ["x.csv", "-o", "y.vtp"],
       "skeleton": ["x.stl", "-o", "y.vtp"], "demo": [], "batch": ["x.csv", "-o", "out"]}


def _cli_options(command):
    """[(spec, field names)] of the options a command takes."""
    from tubemesh.cli import _common, batch, demo, mesh, skeleton
    from tubemesh.options import ReadOptions
    skeleton_based = [(ReadOptions, _common.READ_CLI), (SurfaceOptions, _common.SURFACE_CLI)]
    return {"mesh": skeleton_based + [(BlockOptions, _common.BLOCK_CLI), (MeshOptions, mesh.MESH_CLI)],
            "batch": skeleton_based + [(BlockOptions, _common.BLOCK_CLI), (MeshOptions, mesh.MESH_CLI),
                                       (BatchOptions, batch.BATCH_CLI)],
            "blocks": skeleton_based + [(BlockOptions, _common.BLOCK_CLI)],
            "surface": skeleton_based + [(SurfaceOptions, ("sample_spacing",))],
            "skeleton": [(ReadOptions, _common.READ_CLI), (SkeletonOptions, skeleton.SKELETON_CLI)],
            "demo": [(MeshOptions, demo.DEMO_CLI)]}[command]


@pytest.mark.parametrize("command", sorted(CLI))
def test_cli_defaults_and_ranges_follow_the_spec(command):
    from tubemesh.cli import build_parser
    from tubemesh.cli._options import check_options
    from tubemesh.cli.demo import DEMO_DEFAULTS
    parse = lambda: build_parser().parse_args([command, *CLI[command]])    # noqa: E731
    args, checked = parse(), 0
    for spec, names in _cli_options(command):
        for f in (f for f in spec.spec_fields() if f.name in names):
            want = DEMO_DEFAULTS.get(f.name, f.default) if command == "demo" else f.default
            assert getattr(args, f.name) == want, (command, f.name)
            for bad in _bad_values(f):
                bad_args = parse()
                setattr(bad_args, f.name, bad)
                with pytest.raises(InputError, match=f.metadata["cli"]):
                    check_options(bad_args, spec, (f.name,))
            checked += 1
    assert checked == sum(len(names) for _, names in _cli_options(command))


# ------------------------------------------------------------------------------------- core
def _defaults(func):
    return {k: p.default for k, p in inspect.signature(func).parameters.items()
            if p.default is not inspect.Parameter.empty}


def test_core_signatures_use_the_spec_defaults():
    from tubemesh import pipeline
    from tubemesh.blocks.builder import _build_block_structure
    from tubemesh.extraction import ExtractionOptions
    from tubemesh.mesher import mesh_blocks
    mesh = _defaults(mesh_blocks)
    for f in MeshOptions.spec_fields():
        assert mesh[f.name] == f.default, f.name
    blocks = _defaults(_build_block_structure)
    for f in BlockOptions.spec_fields():
        assert blocks[f.name] == f.default, f.name
    surf = _defaults(pipeline.convolution_surface)
    assert (surf["iso"], surf["quadrature_order"]) == (SurfaceOptions.iso, SurfaceOptions.quadrature_order)
    assert (ExtractionOptions().spacing, ExtractionOptions().prune_length) == (SkeletonOptions.spacing,
                                                                               SkeletonOptions.prune_length)
