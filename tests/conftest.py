"""Shared fixtures: case data location, and VTK errors turned into test failures."""
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
CASES = ROOT.parent / "shared" / "cases"


def case_path(*parts) -> Path:
    """Path of a file in ../shared/cases; skips the test where the folder is absent."""
    p = CASES.joinpath(*parts)
    if not p.exists():
        pytest.skip(f"case data not available: {p}")
    return p


@pytest.fixture(autouse=True)
def vtk_errors_fail():
    """VTK prints errors and carries on; make any VTK error or warning fail the test."""
    try:
        from vtkmodules.vtkCommonCore import vtkCommand, vtkOutputWindow
    except ImportError:  # core tests run without vtk
        yield
        return
    seen = []

    class _Catcher:
        def __call__(self, obj, event):
            seen.append(event)

    win = vtkOutputWindow.GetInstance()
    catcher = _Catcher()
    tags = [win.AddObserver(vtkCommand.ErrorEvent, catcher), win.AddObserver(vtkCommand.WarningEvent, catcher)]
    yield
    for t in tags:
        win.RemoveObserver(t)
    if seen:
        pytest.fail(f"VTK reported {len(seen)} error/warning event(s): {seen[:3]}")
