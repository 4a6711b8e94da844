"""Offscreen pictures of pipeline outputs (PNG), with VTK's own renderer."""
from __future__ import annotations

import os

import numpy as np


def render_png(path, layers, size=(900, 700), view=None, background=(1, 1, 1)):
    """Render datasets to a PNG without a display.

    layers: list of dicts {data, array=None (cell array to colour by), range=None, color=(r,g,b),
        opacity=1, edges=False, subdivision=2 (nonlinear subdivision for curved cells)}.
    view: (3,) direction the camera looks along; default: the least-spread axis of the points.
    Returns the fraction of pixels that differ from the background.
    """
    os.environ.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow" if not os.environ.get("DISPLAY") else "")
    import vtkmodules.vtkRenderingOpenGL2  # noqa: F401  (registers the OpenGL backend)
    from vtkmodules.util.numpy_support import vtk_to_numpy
    from vtkmodules.vtkFiltersGeometry import vtkDataSetSurfaceFilter
    from vtkmodules.vtkIOImage import vtkPNGWriter
    from vtkmodules.vtkRenderingCore import (
        vtkActor,
        vtkPolyDataMapper,
        vtkRenderer,
        vtkRenderWindow,
        vtkWindowToImageFilter,
    )
    ren = vtkRenderer()
    ren.SetBackground(*background)
    pts = []
    for layer in layers:
        data = layer["data"]
        sf = vtkDataSetSurfaceFilter()
        sf.SetInputData(data)
        sf.SetNonlinearSubdivisionLevel(layer.get("subdivision", 2))
        sf.Update()
        poly = sf.GetOutput()
        if poly.GetNumberOfPoints():
            pts.append(vtk_to_numpy(poly.GetPoints().GetData()))
        m = vtkPolyDataMapper()
        m.SetInputData(poly)
        if layer.get("array"):
            m.SetScalarModeToUseCellFieldData()
            m.SelectColorArray(layer["array"])
            m.ScalarVisibilityOn()
            arr = poly.GetCellData().GetArray(layer["array"])
            m.SetScalarRange(*(layer.get("range") or arr.GetRange()))
            m.GetLookupTable().SetHueRange(0.0, 0.66) if hasattr(m.GetLookupTable(), "SetHueRange") else None
        else:
            m.ScalarVisibilityOff()
        a = vtkActor()
        a.SetMapper(m)
        a.GetProperty().SetColor(*layer.get("color", (0.8, 0.3, 0.3)))
        a.GetProperty().SetOpacity(layer.get("opacity", 1.0))
        if layer.get("edges"):
            a.GetProperty().EdgeVisibilityOn()
            a.GetProperty().SetEdgeColor(0.1, 0.1, 0.1)
        ren.AddActor(a)
    win = vtkRenderWindow()
    win.SetOffScreenRendering(1)
    win.SetSize(*size)
    win.AddRenderer(ren)
    cam = ren.GetActiveCamera()
    P = np.concatenate(pts) if pts else np.zeros((1, 3))
    c = P.mean(0)
    if view is None:
        _, _, vt = np.linalg.svd(P - c, full_matrices=False)
        view, up = vt[2], vt[0]
    else:
        view = np.asarray(view, float)
        up = np.cross(view, [1, 0, 0]) if abs(view[0]) < 0.9 else np.cross(view, [0, 1, 0])
    cam.SetFocalPoint(*c)
    cam.SetPosition(*(c - view * 10 * np.ptp(P, axis=0).max()))
    cam.SetViewUp(*up)
    ren.ResetCamera()
    win.Render()
    grab = vtkWindowToImageFilter()
    grab.SetInput(win)
    grab.Update()
    w = vtkPNGWriter()
    w.SetFileName(str(path))
    w.SetInputConnection(grab.GetOutputPort())
    from .errors import run_vtk
    run_vtk(w, f"could not write {path}", "Write")
    img = vtk_to_numpy(grab.GetOutput().GetPointData().GetScalars())[:, :3].astype(float)
    bg = np.asarray(background) * 255
    return float((np.abs(img - bg).sum(1) > 30).mean())
