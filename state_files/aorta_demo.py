# ParaView Python state: the tubemesh pipeline on the bundled aortic-arch skeleton.
#
#   GUI:      File > Load State > state_files/aorta_demo.py   (ParaView started with
#             PYTHONPATH=<checkout>:<checkout>/plugin, see README "In ParaView")
#   pvpython: PYTHONPATH=<checkout>:<checkout>/plugin pvpython state_files/aorta_demo.py
#   picture:  PYTHONPATH=<checkout>:<checkout>/plugin xvfb-run -a pvbatch state_files/render.py state_files/aorta_demo.py aorta.png
#
# Pipeline: Tubemesh Skeleton Reader -> Convolution Surface (translucent wall)
#                                    -> Block Structure (coarse hex blocks)
#                                    -> High Order Hex Mesher (order 3) -> Quality Metrics
# Layout "tubemesh" with three linked views: block structure | curved mesh (nonlinear
# subdivision 3) | mesh crinkle-clipped along the arch plane, coloured by scaled Jacobian.
import os


# ------------------------------------------------------------------------- parameters
CASE = "aorta_demo"                  # tubemesh/data/<CASE>.csv
ORDER = 3                            # element order of the mesh
ELEMENTS = [1, 1, 1]                 # elements per block edge: radial, circumferential, axial
GRADING = 0.0                        # radial grading m in (-1, 1); > 0 thins the wall layers
ISO = 0.1                            # convolution iso value (surface and mesher)
CLIP_ORIGIN = [35.0, 5.0, 48.0]      # plane through the arch (mm) for the quality view
CLIP_NORMAL = [-0.141, 0.99, 0.0]
VIEW_DIRECTION = [0.0, 1.0, 0.0]     # camera looks along +y (anterior view), z up
VIEW_UP = [0.0, 0.0, 1.0]


def _import_state_module():
    """plugin/tubemesh_state.py: on PYTHONPATH (<checkout>/plugin), or next to this file's ../plugin."""
    import sys
    try:
        sys.path.append(os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "plugin"))
    except NameError:  # the GUI's Load State may not set __file__
        pass
    import tubemesh_state
    return tubemesh_state


_import_state_module().build(CASE, ORDER, ELEMENTS, GRADING, ISO, CLIP_ORIGIN, CLIP_NORMAL, VIEW_DIRECTION, VIEW_UP)
