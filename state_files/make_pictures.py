"""Render the README pictures with the real pipeline: the tubemesh ParaView plugin in pvbatch.

    PYTHONPATH=$PWD:$PWD/plugin xvfb-run -a -s "-screen 0 1920x1080x24" \
        pvbatch state_files/make_pictures.py [--out state_files/img] [--size 640x720] [--case aorta_demo]

Writes, for the bundled skeleton CASE (default aorta_demo):
  skeleton.png   skeleton points and lines coloured by radius (Tubemesh Skeleton Reader)
  surface.png    convolution surface (Convolution Surface, IsoValue 0.1) over the skeleton
  blocks.png     block structure (Block Structure) inside the translucent surface
  mesh.png       order-3 Lagrange hex mesh, 2 radial layers graded 0.3 (High Order Hex Mesher),
                 drawn with nonlinear subdivision 3
  quality.png    the mesh crinkle-clipped along the vessel plane, coloured by scaled Jacobian
                 (Quality Metrics)
  histogram.png  scaled-Jacobian histogram (Quality Metrics output 1, bar chart)
and the layouts of the two state files (aorta_state.png, bifurcation_state.png), checks that
every picture shows something (non-background pixels) and prints one line
``RESULT {json}`` with the pictures, their fill fractions, the mesh numbers and the seconds.
"""
import argparse
import json
import os
import runpy
import sys
import time

import paraview.simple
from paraview.simple import *  # noqa: F401,F403

paraview.simple._DisableFirstRenderCameraReset()

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.environ.get("TUBEMESH_ROOT") or os.path.dirname(HERE)
DATA = os.path.join(ROOT, "tubemesh", "data")
LoadPlugin(os.path.join(ROOT, "plugin", "tubemesh_plugin.py"), remote=False, ns=globals())
RENDER = runpy.run_path(os.path.join(ROOT, "state_files", "render.py"), run_name="tubemesh_render")

#: per case: camera direction (looking along), view up, clip plane (origin, normal) of the quality view
CASES = {
    "aorta_demo": ([0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [35.0, 5.0, 48.0], [-0.141, 0.99, 0.0]),
    "bifurcation_demo": ([0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [0.0, 0.0, 30.0], [0.0, 1.0, 0.0]),
}


def white_view(size):
    v = CreateView("RenderView")
    v.UseColorPaletteForBackground = 0
    v.Background = [1.0, 1.0, 1.0]
    v.OrientationAxesVisibility = 0
    v.ViewSize = size
    return v


def place_camera(view, source, direction, up):
    b = source.GetDataInformation().GetBounds()
    center = [0.5 * (b[0] + b[1]), 0.5 * (b[2] + b[3]), 0.5 * (b[4] + b[5])]
    radius = 0.5 * ((b[1] - b[0]) ** 2 + (b[3] - b[2]) ** 2 + (b[5] - b[4]) ** 2) ** 0.5
    view.CameraFocalPoint = center
    view.CameraPosition = [c - radius / 0.2588 * d for c, d in zip(center, direction)]
    view.CameraViewUp = up
    view.CameraViewAngle = 30.0


def solid(display, rgb, edges=None):
    display.ColorArrayName = ["POINTS", ""]
    display.AmbientColor = display.DiffuseColor = rgb
    if edges is not None:
        display.Representation = "Surface With Edges"
        display.EdgeColor = edges


def colour_bar(display, view, array, title, lo, hi, preset="Viridis (matplotlib)", association="CELLS"):
    ColorBy(display, (association, array))
    lut = GetColorTransferFunction(array)
    lut.ApplyPreset(preset, True)
    lut.AutomaticRescaleRangeMode = "Never"
    lut.RescaleTransferFunction(lo, hi)
    display.SetScalarBarVisibility(view, True)
    bar = GetScalarBar(lut, view)
    bar.Title, bar.ComponentTitle = title, ""
    bar.TitleColor = bar.LabelColor = [0.1, 0.1, 0.1]
    bar.TitleFontSize = bar.LabelFontSize = 14
    bar.RangeLabelFormat = bar.LabelFormat = "%-#.1f"
    bar.WindowLocation = "Lower Right Corner"
    bar.ScalarBarLength = 0.3


def shoot(view, path, pictures):
    Render(view)
    SaveScreenshot(path, view, ImageResolution=list(view.ViewSize))
    pictures[os.path.basename(path)] = RENDER["view_fill"](path, 1)[0]
    Delete(view)


def main(argv):
    ap = argparse.ArgumentParser(description="README pictures through the tubemesh ParaView plugin")
    ap.add_argument("--out", default=os.path.join(ROOT, "state_files", "img"))
    ap.add_argument("--size", default="640x720", help="WxH of one stage picture")
    ap.add_argument("--case", default="aorta_demo", choices=sorted(CASES))
    ap.add_argument("--no-states", action="store_true", help="skip the two state-file layouts")
    args = ap.parse_args(argv[1:])
    os.makedirs(args.out, exist_ok=True)
    size = [int(v) for v in args.size.split("x")]
    direction, up, clip_origin, clip_normal = CASES[args.case]
    t0 = time.time()
    pictures = {}
    out = lambda name: os.path.join(args.out, name)  # noqa: E731

    skeleton = TubemeshSkeletonReader(FileName=os.path.join(DATA, args.case + ".csv"))
    surface = ConvolutionSurface(Input=skeleton, IsoValue=0.1)
    blocks = BlockStructure(Input=skeleton)
    mesh = HighOrderHexMesher(Input=skeleton, Order=3, ElementsPerBlock=[2, 1, 1], Grading=0.3)
    quality = QualityMetrics(Input=OutputPort(mesh, 0))
    clip = Clip(Input=OutputPort(quality, 0))
    clip.ClipType = "Plane"
    clip.ClipType.Origin, clip.ClipType.Normal = clip_origin, clip_normal
    clip.Crinkleclip, clip.Invert = 1, 0
    surface.UpdatePipeline()

    # 1 skeleton: edges as thin tubes, points as spheres, both coloured by the radius
    v = white_view(size)
    tubes = Tube(Input=skeleton, Radius=1.0, NumberofSides=16)
    d = Show(tubes, v)
    ColorBy(d, ("POINTS", "Radius"))
    d = Show(skeleton, v)
    d.SetRepresentationType("Points")
    d.RenderPointsAsSpheres, d.PointSize = 1, 14.0
    colour_bar(d, v, "Radius", "radius (mm)", 0.0, 14.0, preset="Cool to Warm", association="POINTS")
    place_camera(v, surface, direction, up)
    shoot(v, out("skeleton.png"), pictures)

    # 2 surface
    v = white_view(size)
    d = Show(OutputPort(surface, 0), v)
    solid(d, [0.85, 0.55, 0.5])
    d.Specular = 0.3
    d = Show(skeleton, v)
    solid(d, [0.2, 0.2, 0.2])
    d.LineWidth = 2.0
    place_camera(v, surface, direction, up)
    shoot(v, out("surface.png"), pictures)

    # 3 blocks
    v = white_view(size)
    d = Show(OutputPort(surface, 0), v)
    solid(d, [0.75, 0.75, 0.8])
    d.Opacity = 0.25
    d = Show(OutputPort(blocks, 0), v)
    solid(d, [0.95, 0.75, 0.45], edges=[0.25, 0.15, 0.05])
    place_camera(v, surface, direction, up)
    shoot(v, out("blocks.png"), pictures)

    # 4 curved mesh
    v = white_view(size)
    d = Show(OutputPort(mesh, 0), v)
    solid(d, [0.85, 0.85, 0.9], edges=[0.1, 0.1, 0.35])
    d.NonlinearSubdivisionLevel = 3
    place_camera(v, surface, direction, up)
    shoot(v, out("mesh.png"), pictures)

    # 5 quality
    v = white_view(size)
    d = Show(clip, v)
    d.Representation = "Surface With Edges"
    d.NonlinearSubdivisionLevel = 2
    colour_bar(d, v, "ScaledJacobian", "scaled Jacobian", 0.0, 1.0)
    place_camera(v, surface, direction, up)
    shoot(v, out("quality.png"), pictures)

    # 6 histogram of the scaled Jacobian (Quality Metrics output 1)
    chart = CreateView("XYBarChartView")
    chart.ViewSize = [size[0], size[1] // 2]
    chart.LeftAxisTitle, chart.BottomAxisTitle = "elements", "scaled Jacobian"
    chart.ShowLegend = 0
    d = Show(OutputPort(quality, 1), chart)
    d.UseIndexForXAxis = 0
    d.XArrayName = "ScaledJacobian_BinCenter"
    d.SeriesVisibility = ["ScaledJacobian_Count"]
    d.SeriesColor = ["ScaledJacobian_Count", "0.27", "0.5", "0.7"]
    shoot(chart, out("histogram.png"), pictures)

    g = servermanager.Fetch(quality, idx=0)
    numbers = {"elements": g.GetNumberOfCells(), "nodes": g.GetNumberOfPoints(),
               "blocks": blocks.GetDataInformation(0).GetNumberOfCells(),
               "invalid": int(g.GetFieldData().GetArray("InvalidElements").GetTuple1(0)),
               "scaled_jacobian_min": round(float(quality.CellData["ScaledJacobian"].GetRange()[0]), 3)}

    # 7 the two state-file layouts
    if not args.no_states:
        for case in ("aorta_demo", "bifurcation_demo"):
            png = out(case.replace("_demo", "") + "_state.png")
            res = RENDER["render"](os.path.join(ROOT, "state_files", case + ".py"), png, [1500, 560])
            pictures[os.path.basename(png)] = min(res["fill"])

    empty = {k: f for k, f in pictures.items() if f < 0.01}
    result = {"out": args.out, "case": args.case, "pictures": pictures, "mesh": numbers,
              "seconds": round(time.time() - t0, 1)}
    print("RESULT " + json.dumps(result), flush=True)
    if empty:
        sys.stderr.write(f"make_pictures: pictures with (almost) nothing drawn: {empty}\n")
        return 1
    return 0


if __name__ == "__main__":
    rc = main(sys.argv)
    if rc:  # plain return otherwise: sys.exit() at the end trips a GLXBadContext in 5.11
        sys.exit(rc)
