# ParaView Python state: blood flow solved on a tubemesh mesh, shown on its curved cells.
#
#   make the solution: pip install -e .[flow]; python benchmarks/flow.py --study aorta --out flow_out
#                      (writes flow_out/aorta_p3_n1.vtu: VTK_LAGRANGE_HEXAHEDRON cells with point
#                      data Velocity and Pressure at every Lagrange node)
#   GUI:      File > Load State > state_files/flow_demo.py, with TUBEMESH_FLOW_VTU=flow_out/aorta_p3_n1.vtu
#             in ParaView's environment (or FLOW_VTU below edited)
#   pvpython: TUBEMESH_FLOW_VTU=flow_out/aorta_p3_n1.vtu pvpython state_files/flow_demo.py
#   picture:  TUBEMESH_FLOW_VTU=... xvfb-run -a pvbatch state_files/render.py state_files/flow_demo.py flow.png
#
# Layout "tubemesh" with two linked views: |Velocity| on the mesh crinkle-clipped through its
# middle (whole curved elements, nonlinear subdivision 2) | Pressure on the wall.
# Needs no plugin filter: the VTU is read by ParaView's own XML reader (plugin/tubemesh_state.py
# only styles the views, as for the other states).
import os

from paraview.simple import (AssignViewToLayout, Clip, ColorBy, CreateLayout,
                             GetColorTransferFunction, GetScalarBar, SetActiveSource, SetActiveView, Show,
                             XMLUnstructuredGridReader)

# ------------------------------------------------------------------------- parameters
FLOW_VTU = os.environ.get("TUBEMESH_FLOW_VTU", os.path.join("flow_out", "aorta_p3_n1.vtu"))
# the cut: through the centre of the data's bounding box, normal to its thinnest side (an arch
# or a bifurcation lies roughly in a plane, so the plane through its middle cuts every vessel
# lengthwise); the camera looks along the normal at the cut face
CLIP_NORMAL = None                   # or [nx, ny, nz]
VIEW_UP = None                       # or [ux, uy, uz]; default: the longest side of the box

if not os.path.isfile(FLOW_VTU):
    raise RuntimeError(f"flow_demo: {FLOW_VTU} not found. Make it with `python benchmarks/flow.py --study aorta "
                       "--out flow_out` (pip install -e .[flow]) and point TUBEMESH_FLOW_VTU at "
                       "flow_out/aorta_p3_n1.vtu")

# --------------------------------------------------------------------------- pipeline
flow = XMLUnstructuredGridReader(registrationName=os.path.basename(FLOW_VTU), FileName=[os.path.abspath(FLOW_VTU)])
flow.UpdatePipeline()
bounds = flow.GetDataInformation().GetBounds()
centre = [0.5 * (bounds[2 * i] + bounds[2 * i + 1]) for i in range(3)]
extent = [bounds[2 * i + 1] - bounds[2 * i] for i in range(3)]
axes = sorted(range(3), key=lambda i: extent[i])
normal = CLIP_NORMAL or [1.0 if i == axes[0] else 0.0 for i in range(3)]
up = VIEW_UP or [1.0 if i == axes[2] else 0.0 for i in range(3)]
clip = Clip(registrationName="FlowClip", Input=flow)
clip.ClipType = "Plane"
clip.ClipType.Origin = centre
clip.ClipType.Normal = normal
clip.Crinkleclip = 1       # whole elements, so the field inside them shows on the cut
clip.Invert = 0

# ------------------------------------------------------------------------------ views
layout = CreateLayout("tubemesh")


def _import_state_module():
    """plugin/tubemesh_state.py (the states' shared view styling): on PYTHONPATH
    (<checkout>/plugin), or next to this file's ../plugin."""
    import sys
    try:
        sys.path.append(os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "plugin"))
    except NameError:  # the GUI's Load State may not set __file__
        pass
    import tubemesh_state
    return tubemesh_state


state = _import_state_module()


def _colour(display, view, array, component, title, preset):
    ColorBy(display, ("POINTS", array, component) if component else ("POINTS", array))
    lut = GetColorTransferFunction(array)
    lut.ApplyPreset(preset, True)
    display.RescaleTransferFunctionToDataRange(True, False)
    display.SetScalarBarVisibility(view, True)
    state.style_scalar_bar(GetScalarBar(lut, view), title)


velocity_view = state.titled_view("Velocity magnitude (clipped)")
AssignViewToLayout(velocity_view, layout, 0)
layout.SplitHorizontal(0, 0.5)
pressure_view = state.titled_view("Pressure on the wall")
AssignViewToLayout(pressure_view, layout, 2)

d = Show(clip, velocity_view)
d.Representation = "Surface"
d.NonlinearSubdivisionLevel = 2
_colour(d, velocity_view, "Velocity", "Magnitude", "|u|", "Turbo")
d = Show(flow, pressure_view)
d.Representation = "Surface"
d.NonlinearSubdivisionLevel = 2
_colour(d, pressure_view, "Pressure", None, "p", "Cool to Warm")

# one camera for both views, looking along the cut's normal at the cut face
state.frame_views([velocity_view, pressure_view], bounds, normal, up, link="tubemesh_flow_camera")
SetActiveView(velocity_view)
SetActiveSource(flow)
