"""Shared body of the ParaView Python states in state_files/ (imported by them; pvpython only).

build(...) loads the plugin, makes the pipeline (reader -> Convolution Surface, Block Structure,
High Order Hex Mesher -> Quality Metrics -> crinkle clip) and a layout of three linked views:
block structure | curved mesh (nonlinear subdivision 3) | clipped mesh coloured by scaled Jacobian.
"""
import os

import paraview.simple
from paraview.simple import *  # noqa: F401,F403  (the state's vocabulary)


def _tubemesh_root():
    """The tubemesh checkout: $TUBEMESH_ROOT, this file's ../, or the importable package's ../."""
    candidates = [os.environ.get("TUBEMESH_ROOT", "")]
    try:
        candidates.append(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    except NameError:  # run from the GUI's Load State, which may not set __file__
        pass
    try:
        import tubemesh
        candidates.append(os.path.dirname(os.path.dirname(os.path.abspath(tubemesh.__file__))))
    except ImportError:
        pass
    for root in candidates:
        if root and os.path.isfile(os.path.join(root, "plugin", "tubemesh_plugin.py")):
            return root
    raise RuntimeError("cannot find the tubemesh checkout: set TUBEMESH_ROOT=/path/to/tubemesh "
                       "or start ParaView with PYTHONPATH=/path/to/tubemesh:/path/to/tubemesh/plugin")


def titled_view(title):
    """A white render view without orientation axes, with `title` centred at its top."""
    view = CreateView("RenderView")
    view.UseColorPaletteForBackground = 0
    view.Background = [1.0, 1.0, 1.0]
    view.OrientationAxesVisibility = 0
    label = Text(registrationName="Title " + title, Text=title)
    d = Show(label, view)
    d.WindowLocation = "Upper Center"
    d.FontSize = 14
    d.Color = [0.1, 0.1, 0.1]
    return view


def style_scalar_bar(bar, title):
    """The states' scalar bar: dark text, lower right, a third of the view high."""
    bar.Title = title
    bar.ComponentTitle = ""
    bar.TitleColor = bar.LabelColor = [0.1, 0.1, 0.1]
    bar.WindowLocation = "Lower Right Corner"
    bar.ScalarBarLength = 0.3
    bar.TitleFontSize = bar.LabelFontSize = 12


def frame_views(views, bounds, direction, up, link="tubemesh_camera"):
    """One camera for all `views`, from the data bounds (xmin, xmax, ymin, ymax, zmin, zmax), so
    that a .pvsm saved without rendering stores the same camera: look along `direction` at the
    bounding sphere, `up` up; the views' cameras linked."""
    b = bounds
    center = [0.5 * (b[0] + b[1]), 0.5 * (b[2] + b[3]), 0.5 * (b[4] + b[5])]
    radius = 0.5 * ((b[1] - b[0]) ** 2 + (b[3] - b[2]) ** 2 + (b[5] - b[4]) ** 2) ** 0.5
    distance = radius / 0.2588  # sin(15 deg): the bounding sphere fills the 30-degree view angle
    for view in views:
        view.CameraFocalPoint = center
        view.CameraPosition = [c - distance * d for c, d in zip(center, direction)]
        view.CameraViewUp = up
        view.CameraViewAngle = 30.0
        view.CameraParallelScale = radius
    for k, view in enumerate(views[1:], start=1):
        AddCameraLink(views[0], view, f"{link}_{k}")


def build(CASE, ORDER, ELEMENTS, GRADING, ISO, CLIP_ORIGIN, CLIP_NORMAL, VIEW_DIRECTION, VIEW_UP):
    """Make the pipeline and views of one state (parameters as in the state files)."""
    paraview.simple._DisableFirstRenderCameraReset()  # keep the camera set below (as traces do)
    g = globals()
    ROOT = _tubemesh_root()
    LoadPlugin(os.path.join(ROOT, "plugin", "tubemesh_plugin.py"), remote=False, ns=g)
    DATA = os.path.join(ROOT, "tubemesh", "data")

    # --------------------------------------------------------------------------- pipeline
    skeleton = TubemeshSkeletonReader(registrationName=CASE + ".csv", FileName=os.path.join(DATA, CASE + ".csv"))
    surface = ConvolutionSurface(registrationName="ConvolutionSurface", Input=skeleton, IsoValue=ISO)
    blocks = BlockStructure(registrationName="BlockStructure", Input=skeleton)
    mesh = HighOrderHexMesher(registrationName="HighOrderHexMesher", Input=skeleton, Order=ORDER,
                              ElementsPerBlock=ELEMENTS, Grading=GRADING, IsoValue=ISO)
    quality = QualityMetrics(registrationName="QualityMetrics", Input=OutputPort(mesh, 0))
    clip = Clip(registrationName="QualityClip", Input=OutputPort(quality, 0))
    clip.ClipType = "Plane"
    clip.ClipType.Origin = CLIP_ORIGIN
    clip.ClipType.Normal = CLIP_NORMAL
    clip.Crinkleclip = 1   # whole elements: the interior O-grid and its quality become visible
    clip.Invert = 0        # keep the far side: the camera looks at the cut

    # ------------------------------------------------------------------------------ views
    layout = CreateLayout("tubemesh")
    block_view = titled_view("Block structure")
    AssignViewToLayout(block_view, layout, 0)
    layout.SplitHorizontal(0, 1.0 / 3.0)
    mesh_view = titled_view("Curved mesh, order %d" % ORDER)
    AssignViewToLayout(mesh_view, layout, 2)
    layout.SplitHorizontal(2, 0.5)
    quality_view = titled_view("Scaled Jacobian")
    AssignViewToLayout(quality_view, layout, 6)

    # block structure inside the translucent convolution surface, skeleton on top
    d = Show(OutputPort(surface, 0), block_view)
    d.Representation = "Surface"
    d.ColorArrayName = ["POINTS", ""]
    d.AmbientColor = d.DiffuseColor = [0.75, 0.75, 0.8]
    d.Opacity = 0.25
    d = Show(OutputPort(blocks, 0), block_view)
    d.Representation = "Surface With Edges"
    d.ColorArrayName = ["POINTS", ""]
    d.AmbientColor = d.DiffuseColor = [0.95, 0.75, 0.45]
    d.EdgeColor = [0.25, 0.15, 0.05]
    d = Show(skeleton, block_view)
    d.ColorArrayName = ["POINTS", ""]
    d.AmbientColor = d.DiffuseColor = [0.8, 0.1, 0.1]
    d.LineWidth = 3.0

    # the curved mesh: nonlinear subdivision shows the order-p geometry, edges are element edges
    d = Show(OutputPort(mesh, 0), mesh_view)
    d.Representation = "Surface With Edges"
    d.ColorArrayName = ["POINTS", ""]
    d.AmbientColor = d.DiffuseColor = [0.85, 0.85, 0.9]
    d.EdgeColor = [0.1, 0.1, 0.35]
    d.NonlinearSubdivisionLevel = 3

    # quality: clipped mesh coloured by the scaled Jacobian of each curved element
    d = Show(clip, quality_view)
    d.Representation = "Surface With Edges"
    d.NonlinearSubdivisionLevel = 2
    ColorBy(d, ("CELLS", "ScaledJacobian"))
    lut = GetColorTransferFunction("ScaledJacobian")
    lut.ApplyPreset("Viridis (matplotlib)", True)
    lut.RescaleTransferFunction(0.0, 1.0)
    lut.AutomaticRescaleRangeMode = "Never"
    d.SetScalarBarVisibility(quality_view, True)
    bar = GetScalarBar(lut, quality_view)
    style_scalar_bar(bar, "scaled Jacobian")
    bar.RangeLabelFormat = "%-#.1f"
    bar.LabelFormat = "%-#.1f"

    # one camera for all three views, looking along VIEW_DIRECTION
    surface.UpdatePipeline()
    frame_views([block_view, mesh_view, quality_view], surface.GetDataInformation().GetBounds(),
                VIEW_DIRECTION, VIEW_UP)
    SetActiveView(mesh_view)
    SetActiveSource(mesh)
