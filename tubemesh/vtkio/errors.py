"""VTK's error messages captured and turned into one exception line.

VTK readers and writers report a failure by printing to the global vtkOutputWindow (and the
vtkLogger on stderr) and carrying on with an empty output, so a corrupt VTP printed ~12 lines
of logger output and then "no points could be read", hiding the cause (the XML parse error).
`captured_vtk_errors` swaps in a vtkStringOutputWindow and silences the logger's stderr sink
for the duration of a call; `first_error` picks the line that names the cause.
"""
from __future__ import annotations

import re
import sys
from contextlib import contextmanager

from vtkmodules.vtkCommonCore import vtkLogger, vtkOutputWindow, vtkStringOutputWindow

#: echo captured VTK messages on stderr (the CLI's --verbose sets it)
VERBOSE = False

# the pipeline's follow-up ("Algorithm X returned failure for request") never names the cause
_FOLLOW_UP = re.compile(r"returned failure for request|aborting|Error parsing input file")


class VTKError(ValueError):
    """A VTK reader or writer reported an error; the message is VTK's first cause line."""


@contextmanager
def captured_vtk_errors():
    """Collect VTK's error and warning text instead of printing it; yields a list that holds
    the captured text (one string) after the block."""
    previous = vtkOutputWindow.GetInstance()
    window = vtkStringOutputWindow()
    verbosity = vtkLogger.GetCurrentVerbosityCutoff()
    vtkOutputWindow.SetInstance(window)
    vtkLogger.SetStderrVerbosity(vtkLogger.VERBOSITY_OFF)
    out = []
    try:
        yield out
    finally:
        vtkOutputWindow.SetInstance(previous)
        vtkLogger.SetStderrVerbosity(verbosity)
        text = window.GetOutput() or ""
        out.append(text)
        if VERBOSE and text.strip():
            print(text.rstrip(), file=sys.stderr)


def first_error(text: str) -> str | None:
    """The message line of the first captured VTK error that names a cause, else of the first
    error, else None. VTK's text is "ERROR: In file.cxx, line N\\nClass (0x...): message"."""
    messages = re.findall(r"(?:ERROR|Warning): In [^\n]*\n([^\n]*)", text)
    messages = [re.sub(r"^\w+ \(0x[0-9a-fA-F]+\): ", "", m).strip() for m in messages]
    causes = [m for m in messages if m and not _FOLLOW_UP.search(m)]
    return (causes or messages or [None])[0]


def run_vtk(algorithm, what: str, method: str = "Update"):
    """Call algorithm.Update() (or .Write()) with VTK's errors captured; raise VTKError
    "{what}: {VTK's cause}" (OSError for a Write: an I/O failure) if VTK reported an error or
    a Write returned 0. Returns the call's value."""
    with captured_vtk_errors() as text:
        result = getattr(algorithm, method)()
    cause = first_error(text[0]) if "ERROR" in text[0] else None
    failed = method == "Write" and result == 0      # image writers return None
    if cause or failed:
        error = OSError if method == "Write" else VTKError
        raise error(f"{what}: {cause or 'VTK could not ' + method.lower() + ' it'}")
    return result


@contextmanager
def one_line_errors(what: str):
    """A plain call (e.g. vtkio.contour.contour_skeleton) with VTK's messages captured, and any
    exception as VTKError "{what}: {its one line}", the words a filter reports in its
    ErrorEvent (filters._errors.fails_cleanly)."""
    from ..safety import one_line
    try:
        with captured_vtk_errors():
            yield
    except Exception as exc:      # noqa: BLE001 - as fails_cleanly: every failure is one line
        raise VTKError(f"{what}: {one_line(exc)}") from None
