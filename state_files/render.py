"""Load tubemesh states (.py state scripts or .pvsm) in pvbatch and save their layouts as PNGs.

    PYTHONPATH=<checkout>:<checkout>/plugin xvfb-run -a -s "-screen 0 1920x1080x24" \
        pvbatch state_files/render.py [--size 1500x560] STATE PNG [STATE PNG ...]

Each STATE is loaded into a fresh session (ResetSession) and its layout saved as PNG.

A .pvsm is loaded after the plugin, with its data files looked up in tubemesh/data or
$TUBEMESH_DATA (``LoadState(..., data_directory=...)``: a .pvsm stores absolute file names).
Prints one line ``RESULT {json}`` with the seconds taken, the skeleton files read and, per
view of the layout (left to right), the fraction of pixels that differ from the white
background, so callers can check that every view really shows something.
"""
import json
import os
import runpy
import sys
import time

from paraview.simple import (GetLayoutByName, GetLayouts, GetSources, GetViewsInLayout, LoadPlugin,
                             LoadState, Render, ResetSession, SaveScreenshot)

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.environ.get("TUBEMESH_ROOT") or os.path.dirname(HERE)
DATA = os.environ.get("TUBEMESH_DATA") or os.path.join(ROOT, "tubemesh", "data")


def load(state):
    """Build the pipeline and views of a .py state script or a .pvsm; returns the layout."""
    if state.endswith(".py"):
        runpy.run_path(state, run_name="__main__")
    else:
        LoadPlugin(os.path.join(ROOT, "plugin", "tubemesh_plugin.py"), remote=False, ns=globals())
        LoadState(state, data_directory=DATA)
    layout = GetLayoutByName("tubemesh")
    if layout is None:
        layouts = list(GetLayouts().values())
        if not layouts:
            raise RuntimeError(f"{state}: no layout")
        layout = layouts[0]
    return layout


def view_fill(png, n_views):
    """Fraction of non-white pixels in each of n_views equal-width columns of a PNG."""
    from vtkmodules.vtkIOImage import vtkPNGReader
    from vtkmodules.util.numpy_support import vtk_to_numpy
    r = vtkPNGReader()
    r.SetFileName(png)
    r.Update()
    img = r.GetOutput()
    w, h, _ = img.GetDimensions()
    a = vtk_to_numpy(img.GetPointData().GetScalars()).reshape(h, w, -1)[:, :, :3].astype(int)
    ink = (np.abs(a - 255).sum(axis=2) > 30)
    cols = np.array_split(np.arange(w), n_views)
    return [round(float(ink[:, c].mean()), 4) for c in cols]


def render(state, png, size):
    """Load one state into a fresh session, save its layout to png; returns the result dict."""
    t = time.time()
    ResetSession()
    layout = load(os.path.abspath(state))
    views = GetViewsInLayout(layout)
    for v in views:
        Render(v)
    SaveScreenshot(png, layout, ImageResolution=size)
    files = sorted(str(p.FileName) for p in GetSources().values() if p.GetXMLName() == "TubemeshSkeletonReader")
    return {"state": os.path.basename(state), "png": png, "views": len(views), "files": files,
            "seconds": round(time.time() - t, 2), "fill": view_fill(png, len(views))}


def main(argv):
    args = list(argv[1:])
    size = [1500, 560]
    if len(args) >= 2 and args[0] == "--size":
        size = [int(v) for v in args[1].split("x")]
        args = args[2:]
    if not args or len(args) % 2:
        sys.stderr.write(__doc__)
        return 2
    for state, png in zip(args[::2], args[1::2]):
        print("RESULT " + json.dumps(render(state, png, size)), flush=True)
    return 0


import numpy as np  # noqa: E402  (after paraview.simple, which sets up ParaView's Python)

if __name__ == "__main__":
    rc = main(sys.argv)
    if rc:  # plain return otherwise: sys.exit() here trips a GLXBadContext in 5.11's teardown
        sys.exit(rc)
