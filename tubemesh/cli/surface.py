"""`tubemesh surface SKELETON -o SURFACE.vtp`: the convolution iso-surface of a skeleton."""
from __future__ import annotations

from . import Progress, add_common, emit
from ._common import add_skeleton_args, load_skeleton


def register(subparsers):
    p = subparsers.add_parser("surface", help="convolution surface of a skeleton as triangles",
                              description="Sample the radius-controlled convolution field of a skeleton "
                                          "on a grid and contour it (VTP/STL/VTK by extension).")
    add_skeleton_args(p)
    p.add_argument("-o", "--output", required=True, help="surface file (.vtp, .stl, .vtk)")
    p.add_argument("--spacing", type=float, default=0.0, help="grid spacing (default: smallest radius / 4)")
    p.add_argument("--field", default=None, help="also write the sampled field as .vti")
    add_common(p)
    p.set_defaults(func=run)


def run(args):
    from ..filters.convolution_source import ConvolutionSurfaceSource
    from ..vtkio.skeleton_io import skeleton_to_polydata, write_polydata
    progress = Progress(args.quiet)
    sk = load_skeleton(args, progress)
    with progress.stage("surface"):
        f = ConvolutionSurfaceSource()
        f.SetInputDataObject(0, skeleton_to_polydata(sk))
        f.SetIsoValue(args.iso)
        f.SetSampleSpacing(args.spacing)
        f.Update()
        surf = f.GetOutputDataObject(0)
    with progress.stage("write"):
        write_polydata(surf, args.output)
        if args.field:
            from vtkmodules.vtkIOXML import vtkXMLImageDataWriter
            w = vtkXMLImageDataWriter()
            w.SetFileName(args.field)
            w.SetInputData(f.GetOutputDataObject(1))
            w.Write()
    emit({"output": args.output, "triangles": surf.GetNumberOfCells(), "points": surf.GetNumberOfPoints(),
          "seconds": progress.seconds}, args.json)
    return 0
