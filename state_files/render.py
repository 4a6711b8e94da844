"""Load a tubemesh state (.py state script or .pvsm) in pvbatch and save its layout as a PNG.

    PYTHONPATH=<checkout>:<checkout>/plugin xvfb-run -a -s "-screen 0 1920x1080x24" \
        pvbatch state_files/render.py state_files/aorta_demo.pvsm aorta.png [1500x560]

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
                             LoadState, Render, SaveScreenshot)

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


def main(argv):
    if len(argv) < 3:
        sys.stderr.write(__doc__)
        return 2
    state, png = argv[1], argv[2]
    size = [int(v) for v in argv[3].split("x")] if len(argv) > 3 else [1500, 560]
    t = time.time()
    layout = load(os.path.abspath(state))
    views = GetViewsInLayout(layout)
    for v in views:
        Render(v)
    SaveScreenshot(png, layout, ImageResolution=size)
    files = sorted(str(p.FileName) for p in GetSources().values() if p.GetXMLName() == "TubemeshSkeletonReader")
    result = {"state": os.path.basename(state), "png": png, "views": len(views), "files": files,
              "seconds": round(time.time() - t, 2), "fill": view_fill(png, len(views))}
    print("RESULT " + json.dumps(result), flush=True)
    return 0


import numpy as np  # noqa: E402  (after paraview.simple, which sets up ParaView's Python)

if __name__ == "__main__":
    rc = main(sys.argv)
    if rc:  # plain return otherwise: sys.exit() here trips a GLXBadContext in 5.11's teardown
        sys.exit(rc)
