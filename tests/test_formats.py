"""tubemesh.formats: one registry of readers and writers by suffix, read by vtkio and the CLI."""
import re
from pathlib import Path

import pytest

from tubemesh import formats
from tubemesh.safety import InputError, check_output_path

ALL = [f for kind in formats.FORMATS.values() for f in kind.values()]


@pytest.mark.parametrize("fmt", ALL, ids=[f"{f.kind}{f.suffix}" for f in ALL])
def test_every_registered_reader_and_writer_exists(fmt):
    assert fmt.reader or fmt.writer
    for ref in (fmt.reader, fmt.writer):
        if ref:
            assert callable(formats._load(ref)), ref


def test_unknown_suffix_names_the_known_ones():
    with pytest.raises(ValueError, match=r"x\.foo: unknown polydata format '\.foo' \(use \.vtp, \.stl, \.vtk\)"):
        formats.find("x.foo", "polydata", "write")
    with pytest.raises(ValueError, match="unknown surface format"):
        formats.find("x.stl", "surface", "write")          # surfaces are read as surfaces, written as polydata
    assert formats.find("a/B.NII.GZ", "image", "read").suffix == ".nii.gz"


@pytest.mark.parametrize("kind", ["skeleton", "polydata", "image", "grid", "mesh"])
def test_cli_output_check_reads_the_registry(kind, tmp_path):
    for s in formats.suffixes(kind, "write"):
        assert check_output_path(tmp_path / f"out{s}", kind) == tmp_path / f"out{s}"
    with pytest.raises(InputError, match=re.escape(f"(use {', '.join(formats.suffixes(kind, 'write'))})")):
        check_output_path(tmp_path / "out.foo", kind, what=kind)


def test_no_suffix_chains_left_in_vtkio():
    """Dispatch by suffix goes through the registry, not if/elif chains on the extension."""
    root = Path(formats.__file__).parent
    for path in [*(root / "vtkio").glob("*.py"), root / "skeleton.py"]:
        chains = re.findall(r"elif (?:suffix|s) (?:==|in) ", path.read_text())
        assert not chains, f"{path.name}: {chains}"
