"""Failure safety shared by the CLI and the filters: one-line refusals, option range checks,
output-path checks and atomic writes (numpy-free, VTK-free).

Convention (README "Exit codes and refusals"): a refusal is an :class:`InputError` (a
ValueError), reported as one line naming the file / point / option and the cause; the CLI
exits 2 on it. Checks run before any work starts, so a refusal costs nothing and writes nothing.
"""
from __future__ import annotations

import math
import os
import tempfile
from contextlib import contextmanager
from pathlib import Path


class InputError(ValueError):
    """Bad user input: reported as one line, exit code 2."""


def one_line(exc: BaseException) -> str:
    """The first non-empty line of an exception's message (its type name if it has none).

    The CLI prints it after "tubemesh CMD: error: "; the filters put the same text in their
    ErrorEvent, so both say the same thing about the same input.
    """
    lines = [line.strip() for line in str(exc).splitlines() if line.strip()]
    return lines[0] if lines else type(exc).__name__


def check_number(option: str, value, lo=None, hi=None, lo_open=False, hi_open=False, integer=False):
    """Refuse a non-finite value or one outside [lo, hi] (open ends if lo_open / hi_open).

    option: the name the user typed (e.g. "--min-angle"), so the message names it.
    None means "not given" and passes. Returns value.
    """
    if value is None:
        return value
    ok = isinstance(value, (int, float)) and math.isfinite(value) and not isinstance(value, bool)
    if ok and integer:
        ok = float(value).is_integer()
    if ok and lo is not None:
        ok = value > lo if lo_open else value >= lo
    if ok and hi is not None:
        ok = value < hi if hi_open else value <= hi
    if not ok:
        raise InputError(f"{option} must be {range_text(lo, hi, lo_open, hi_open, integer)}, got {value}")
    return value


def range_text(lo, hi, lo_open, hi_open, integer) -> str:
    """E.g. "a finite number in (0, 2)", "an integer >= 1" (the words of check_number)."""
    kind = "an integer" if integer else "a finite number"
    if lo is not None and hi is not None:
        return f"{kind} in {'(' if lo_open else '['}{lo:g}, {hi:g}{')' if hi_open else ']'}"
    if lo is not None:
        return f"{kind} {'>' if lo_open else '>='} {lo:g}"
    if hi is not None:
        return f"{kind} {'<' if hi_open else '<='} {hi:g}"
    return kind


def check_output_path(path, kind, inputs=(), what="output", option="-o") -> Path:
    """Refuse an output path that cannot or must not be written, before any work is done.

    kind: what is written, a kind of the format registry (tubemesh.formats: "skeleton",
    "polydata", "image", "grid", "mesh"); its writers' suffixes are the known extensions.
    inputs: paths read by the run; writing over one of them would destroy it.
    Checks: known extension, not a directory, parent exists and is a writable directory, not
    an input. Returns the path.
    """
    from .formats import suffix_of, suffixes
    path, suffixes = Path(path), suffixes(kind, "write")
    if suffix_of(path) not in suffixes:
        raise InputError(f"{option} {path}: unknown extension '{path.suffix}' for a {what} "
                         f"(use {', '.join(suffixes)})")
    if path.is_dir():
        raise InputError(f"{option} {path}: is a directory")
    check_writable_dir(path.parent, option=f"{option} {path}")
    for src in inputs:
        if src is not None and _same_file(path, Path(src)):
            raise InputError(f"{option} {path}: is the input file; it would be overwritten")
    return path


def check_writable_dir(folder, option="-o") -> Path:
    """Refuse a folder that does not exist, is not a directory or is not writable."""
    folder = Path(folder) if str(folder) else Path(".")
    if not folder.exists():
        raise InputError(f"{option}: directory {folder} does not exist")
    if not folder.is_dir():
        raise InputError(f"{option}: {folder} is not a directory")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise InputError(f"{option}: directory {folder} is not writable")
    return folder


def _same_file(a: Path, b: Path) -> bool:
    if a.exists() and b.exists():
        return os.path.samefile(a, b)
    return a.resolve() == b.resolve()


@contextmanager
def atomic_outputs(*paths):
    """Write a set of files so that they all land, or none does and old files stay as they were.

    Yields one temporary path per target, in the target's directory and with its extension
    (writers choose the format by extension). On a clean exit every temporary is renamed onto
    its target with os.replace (atomic per file on POSIX; the renames run only after every file
    is complete). On any exception the temporaries are removed and the exception propagates.
    """
    targets = [Path(p) for p in paths]
    temps = []
    try:
        for t in targets:
            fd, name = tempfile.mkstemp(dir=t.parent if str(t.parent) else ".",
                                        prefix=f".{t.stem}.", suffix=f".tmp{t.suffix}")
            os.close(fd)
            temps.append(Path(name))
        yield temps
        mode = 0o666 & ~_umask()                   # what open() would have given the file
        for tmp, t in zip(temps, targets):
            os.chmod(tmp, mode)
        for tmp, t in zip(temps, targets):
            os.replace(tmp, t)
    finally:
        for tmp in temps:
            if tmp.exists():
                tmp.unlink()


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask
