"""tubemesh ParaView plugin: the tubemesh filters and a skeleton reader, menu "tubemesh".

Load it
  GUI:       Tools > Manage Plugins > Load New... > plugin/tubemesh_plugin.py
             (tick "Auto Load" to keep it), or start with PV_PLUGIN_PATH=<checkout>/plugin
  pvpython:  LoadPlugin("<checkout>/plugin/tubemesh_plugin.py", remote=False, ns=globals())

ParaView 5.11 on Python 3.11 (Debian bookworm) cannot load ANY Python plugin unless
``<checkout>/plugin`` is on PYTHONPATH, because plugin/sitecustomize.py restores the
``inspect.getargspec`` that ParaView 5.11 still calls (fixed upstream in 5.12)::

    PYTHONPATH=<checkout>:<checkout>/plugin paraview      # or pvpython / pvbatch

The filters run tubemesh's numpy/scipy core inside ParaView's own Python with ParaView's VTK:
never put a pip-installed ``vtk`` on that Python's path (two VTKs in one process crash).

Each proxy below is a thin decorated subclass of a plain ``VTKPythonAlgorithmBase`` filter in
``tubemesh.filters``; the properties of the filters' options (defaults, ranges, choices,
tooltips) are generated from their spec in ``tubemesh.options`` (``_spec_properties``).
A filter module that is missing or fails to import is skipped (a warning names it) and the
others still load; ``AVAILABLE`` and ``SKIPPED`` list what happened.
"""
import importlib
import os
import sys


# ----------------------------------------------------------------- find the tubemesh package
def _import_tubemesh():
    """Import tubemesh; else retry with the checkout that holds this file (plugin/..)."""
    try:
        import tubemesh  # noqa: F401
        return tubemesh
    except ImportError as exc:
        first = exc
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    if first.name in (None, "tubemesh") and os.path.isfile(os.path.join(root, "tubemesh", "__init__.py")):
        if root not in sys.path:
            sys.path.insert(0, root)
        try:
            import tubemesh  # noqa: F401
            return tubemesh
        except ImportError as exc:
            first = exc
    missing = first.name or "tubemesh"
    if missing.split(".")[0] != "tubemesh":
        hint = (f"tubemesh needs the Python package '{missing}' in ParaView's Python "
                f"({sys.executable}, Python {sys.version.split()[0]}); on Debian/Ubuntu: "
                f"apt-get install python3-numpy python3-scipy. Do not pip-install vtk there.")
    else:
        hint = ("put the tubemesh checkout on ParaView's Python path: start ParaView/pvpython with "
                "PYTHONPATH=/path/to/tubemesh:/path/to/tubemesh/plugin, or load "
                "tubemesh_plugin.py from the plugin/ folder of the checkout (it then finds "
                f"../tubemesh itself; looked in {root}).")
    raise ImportError(f"tubemesh ParaView plugin: cannot import tubemesh ({first}). {hint}") from first


tubemesh = _import_tubemesh()

from paraview.util.vtkAlgorithm import smdomain, smhint, smproperty, smproxy  # noqa: E402

paraview_plugin_name = "tubemesh"
paraview_plugin_version = tubemesh.__version__

MENU = '<ShowInMenu category="tubemesh" />'

#: label -> proxy name of every proxy this plugin registered; filled below.
AVAILABLE = {}
#: label -> reason, for every filter whose module could not be imported.
SKIPPED = {}


def _base(label, module, cls):
    """The filter class tubemesh.filters.<module>.<cls>, or None (recorded in SKIPPED)."""
    try:
        return getattr(importlib.import_module(f"tubemesh.filters.{module}"), cls)
    except Exception as exc:  # ImportError, AttributeError, or an error inside the module
        SKIPPED[label] = f"tubemesh.filters.{module}.{cls}: {type(exc).__name__}: {exc}"
        return None


def _documented(func):
    """Decorator (place right below an smproperty decorator): the method's docstring becomes
    the property's <Documentation> (the tooltip in the GUI, `help` in pvpython)."""
    from xml.sax.saxutils import escape
    original = getattr(func, "_pv_original_func", func)
    text = " ".join((original.__doc__ or "").split())
    return smdomain.xml(f"<Documentation>{escape(text)}</Documentation>")(func) if text else func


def _proxy_doc(short, long):
    """Class decorator: proxy <Documentation> (short help in menus, long help in the GUI)."""
    from xml.sax.saxutils import escape, quoteattr
    return smproperty.xml(f"<Documentation short_help={quoteattr(short)} long_help={quoteattr(short)}>"
                          f"{escape(' '.join(long.split()))}</Documentation>")


def _tooltip(text):
    """Decorator: text becomes the property's <Documentation> (tooltip in the GUI, `help` in pvpython)."""
    from xml.sax.saxutils import escape
    return smdomain.xml(f"<Documentation>{escape(text)}</Documentation>")


def _forwarder(base, name, components):
    """A Set<name> method calling base's (the signature tells ParaView the number of elements)."""
    setter = getattr(base, "Set" + name)
    if components == 3:
        def method(self, a, b, c):
            return setter(self, a, b, c)
    else:
        def method(self, value):
            return setter(self, value)
    method.__name__ = method.__qualname__ = "Set" + name
    return method


def _spec_properties(base, advanced=()):
    """Class decorator, the innermost one (right above ``class``): one ParaView property per option
    of the filter ``base`` (its ``option_fields()``), with the default, range, choices and tooltip
    of the spec in tubemesh.options (tubemesh.filters._base.paraview_property), so the plugin
    writes none of them. advanced: field names shown only under the gear button here."""
    from tubemesh.filters._base import paraview_property

    def add(cls):
        for f in base.option_fields():
            spec = paraview_property(f)
            if spec is None:          # the core's None has no VTK value: the proxy declares it itself
                continue
            attrs = dict(spec["attrs"])
            if f.name in advanced:
                attrs["panel_visibility"] = "advanced"
            func = _tooltip(spec["doc"])(_forwarder(base, attrs["name"], f.metadata["components"]))
            if spec["domain"] is not None:
                kind, kw = spec["domain"]
                func = (smdomain.xml(kw) if kind == "xml" else getattr(smdomain, kind)(**kw))(func)
            setattr(cls, "Set" + attrs["name"], getattr(smproperty, spec["kind"])(**attrs)(func))
        return cls
    return add


# ===================================================================== Tubemesh Skeleton Reader
_SkeletonReader = _base("Tubemesh Skeleton Reader", "skeleton_reader", "SkeletonReader")
if _SkeletonReader is not None:
    @smproxy.reader(name="TubemeshSkeletonReader", label="Tubemesh Skeleton Reader",
                    extensions=["swc", "csv", "json"], file_description="tubemesh skeleton (SWC, CSV, JSON)")
    @_proxy_doc("Reads a vessel skeleton (centerline with radii) for the tubemesh filters.",
                """Skeleton file (.swc, .csv, .json; also .vtp/.vtk polylines when FileName is
                set from Python) -> skeleton polydata: one line per skeleton edge, point arrays
                Radius (file units) and Degree (edges at the point). Repair fixes zero / NaN radii
                and duplicate points instead of refusing the file.""")
    @_spec_properties(_SkeletonReader)
    class TubemeshSkeletonReader(_SkeletonReader):
        """ParaView proxy of tubemesh.filters.skeleton_reader.SkeletonReader."""

        @smproperty.stringvector(name="FileName", panel_visibility="never")
        @smdomain.filelist()
        @_documented
        @smhint.filechooser(extensions=["swc", "csv", "json"], file_description="tubemesh skeleton (SWC, CSV, JSON)")
        def SetFileName(self, name):
            """Skeleton file; .swc (id type x y z radius parent), .csv (x,y,z,radius + edges),
            .json (points, radii, edges), or .vtp/.vtk polylines with a radius array."""
            return _SkeletonReader.SetFileName(self, name)

        @smproperty.stringvector(name="RadiusArray", default_values="", panel_visibility="advanced")
        @_documented
        def SetRadiusArray(self, name):
            """Name of the radius point array of .vtp/.vtk polylines. Empty (default): try
            Radius, radius, radii, Radii, MaximumInscribedSphereRadius."""
            return _SkeletonReader.SetRadiusArray(self, name)

        @smproperty.doublevector(name="MergeTolerance", default_values=0.2, panel_visibility="advanced")
        @smdomain.doublerange(min=0.0, max=1.0)
        @_documented
        def SetMergeTolerance(self, tol):
            """VTK polylines only: points of a later polyline within this fraction of the
            radius of an earlier one's centerline are merged into it (VMTK centerlines repeat
            the trunk up to each bifurcation). Range [0, 1], default 0.2."""
            return _SkeletonReader.SetMergeTolerance(self, tol)

        @smproperty.intvector(name="Validate", default_values=1)
        @smdomain.xml('<BooleanDomain name="bool"/>')
        @_documented
        def SetValidate(self, flag):
            """Check the skeleton (finite points, radius > 0, no duplicate edges or coincident
            points, junction degree <= 6) and fail naming the bad point. Default on."""
            return _SkeletonReader.SetValidate(self, flag)

    AVAILABLE["Tubemesh Skeleton Reader"] = "TubemeshSkeletonReader"


# ======================================================================= Tubemesh Image Reader
_IMAGE_EXT = ["mha", "mhd", "nrrd", "nhdr", "nii", "nii.gz"]
_ImageReader = _base("Tubemesh Image Reader", "image_reader", "ImageReader")
if _ImageReader is not None:
    @smproxy.reader(name="TubemeshImageReader", label="Tubemesh Image Reader", extensions=_IMAGE_EXT,
                    file_description="segmentation image with orientation (tubemesh)")
    @_proxy_doc("Reads a segmentation image with its orientation, for Skeleton From Surface.",
                """MetaImage (.mha/.mhd: TransformMatrix applied), NRRD (.nrrd/.nhdr: space origin
                and directions, gzip, 3D Slicer segment layers as their union) or NIfTI (sform,
                else qform) -> vtkImageData placed where tubemesh's command line puts it.
                ParaView 5.11's own readers drop the MetaImage and NRRD orientation.""")
    class TubemeshImageReader(_ImageReader):
        """ParaView proxy of tubemesh.filters.image_reader.ImageReader."""

        @smproperty.stringvector(name="FileName", panel_visibility="never")
        @smdomain.filelist()
        @_documented
        @smhint.filechooser(extensions=_IMAGE_EXT, file_description="segmentation image with orientation (tubemesh)")
        def SetFileName(self, name):
            """Image file: .mha, .mhd, .nrrd, .nhdr, .nii or .nii.gz."""
            return _ImageReader.SetFileName(self, name)

    AVAILABLE["Tubemesh Image Reader"] = "TubemeshImageReader"


# ========================================================================= Convolution Surface
_Convolution = _base("Convolution Surface", "convolution_source", "ConvolutionSurfaceSource")
if _Convolution is not None:

    @smproxy.filter(name="TubemeshConvolutionSurface", label="Convolution Surface")
    @smhint.xml(MENU)  # above the smproperty.input: hints below it go into the Input property
    @_proxy_doc("Smooth vessel surface of a skeleton: iso-surface of a radius-controlled convolution field.",
                """Skeleton polydata (lines + radius point array) -> output 0 Surface: the
                triangulated iso-surface {f = IsoValue} with outward Normals; output 1 Field:
                the sampled field (vtkImageData, point array ConvolutionField). On a long
                straight segment the surface sits at the skeleton radius for any IsoValue.""")
    @smproperty.xml('<OutputPort name="Surface" index="0" />')
    @smproperty.xml('<OutputPort name="Field" index="1" />')
    @smproperty.input(name="Input", port_index=0)
    @smdomain.datatype(dataTypes=["vtkPolyData"], composite_data_supported=False)
    @_spec_properties(_Convolution)
    class TubemeshConvolutionSurface(_Convolution):
        """ParaView proxy of tubemesh.filters.convolution_source.ConvolutionSurfaceSource."""

    AVAILABLE["Convolution Surface"] = "TubemeshConvolutionSurface"


# ============================================================================ Quality Metrics
_Quality = _base("Quality Metrics", "quality_metrics", "QualityMetrics")
if _Quality is not None:

    @smproxy.filter(name="TubemeshQualityMetrics", label="Quality Metrics")
    @smhint.xml(MENU)  # above the smproperty.input: hints below it go into the Input property
    @_proxy_doc("Scaled Jacobian, det J, Jacobian ratio, validity and skewness of (Lagrange) hexes.",
                """Hexahedral or Lagrange-hexahedral unstructured grid -> output 0 Mesh: the grid
                with cell arrays ScaledJacobian, MinDetJ, JacobianRatio, Validity (certified:
                1 valid, 0 invalid, -1 uncertain), Valid and
                EquiangularSkewness, evaluated on the curved map (vtkMeshQuality returns NaN
                for Lagrange cells); output 1 Histogram: a table per metric (M_BinCenter,
                M_Count; show it in a Bar Chart View).""")
    @smproperty.xml('<OutputPort name="Mesh" index="0" />')
    @smproperty.xml('<OutputPort name="Histogram" index="1" />')
    @smproperty.input(name="Input", port_index=0)
    @smdomain.datatype(dataTypes=["vtkUnstructuredGrid"], composite_data_supported=False)
    class TubemeshQualityMetrics(_Quality):
        """ParaView proxy of tubemesh.filters.quality_metrics.QualityMetrics."""

        @smproperty.intvector(name="NumberOfBins", default_values=20)
        @smdomain.intrange(min=1, max=200)
        @_documented
        def SetNumberOfBins(self, n):
            """Histogram bins per metric over that metric's finite data range; >= 1,
            default 20."""
            return _Quality.SetNumberOfBins(self, n)

    AVAILABLE["Quality Metrics"] = "TubemeshQualityMetrics"


# ======================================================================= Skeleton From Surface
_SkeletonFromSurface = _base("Skeleton From Surface", "skeleton_from_surface", "SkeletonFromSurface")
if _SkeletonFromSurface is not None:

    @smproxy.filter(name="TubemeshSkeletonFromSurface", label="Skeleton From Surface")
    @smhint.xml(MENU)  # above the smproperty.input: hints below it go into the Input property
    @_proxy_doc("Skeleton (centerline with radii) of a vessel surface or segmentation image.",
                """Closed or open vessel surface (polydata), any dataset (its surface is used) or a
                segmentation / level-set image -> skeleton polydata: one line per skeleton edge,
                point arrays Radius and Degree, by mesh contraction. A centerline that already
                has a radius array (e.g. VMTK MaximumInscribedSphereRadius) passes through.""")
    @smproperty.input(name="Input", port_index=0)
    @smdomain.datatype(dataTypes=["vtkPolyData", "vtkImageData", "vtkDataSet"], composite_data_supported=False)
    @_spec_properties(_SkeletonFromSurface)
    class TubemeshSkeletonFromSurface(_SkeletonFromSurface):
        """ParaView proxy of tubemesh.filters.skeleton_from_surface.SkeletonFromSurface.

        ParaView has no 'None' for a number: the core's Threshold=None (automatic) is the
        AutomaticThreshold check box here; Threshold is used only when it is off."""

        def __init__(self):
            _SkeletonFromSurface.__init__(self)
            self._pv_threshold = 0.0
            self._pv_auto = True

        @smproperty.intvector(name="AutomaticThreshold", default_values=1)
        @smdomain.xml('<BooleanDomain name="bool"/>')
        @_documented
        def SetAutomaticThreshold(self, flag):
            """Images only: pick the iso-value automatically (default on); off = use
            Threshold."""
            self._pv_auto = bool(flag)
            return _SkeletonFromSurface.SetThreshold(self, None if self._pv_auto else self._pv_threshold)

        @smproperty.doublevector(name="Threshold", default_values=0.0)
        @_documented
        def SetThreshold(self, t):
            """Images only: iso-value of the vessel boundary (e.g. 0 for a level set), used
            when AutomaticThreshold is off; default 0."""
            self._pv_threshold = float(t)
            return _SkeletonFromSurface.SetThreshold(self, None if self._pv_auto else self._pv_threshold)

    AVAILABLE["Skeleton From Surface"] = "TubemeshSkeletonFromSurface"


# ============================================================================= Block Structure
_BlockStructure = _base("Block Structure", "block_structure", "BlockStructureFilter")
if _BlockStructure is not None:

    @smproxy.filter(name="TubemeshBlockStructure", label="Block Structure")
    @smhint.xml(MENU)  # above the smproperty.input: hints below it go into the Input property
    @_proxy_doc("Coarse conforming hex block structure of a vessel skeleton.",
                """Skeleton polydata (lines + radius point array) -> output 0 Blocks: linear hexes
                (5 per cross-section: a core square and four wall blocks; junction cubes at
                branchings), cell data BlockId, SkeletonPointId, SegmentId, BranchId,
                ScaledJacobian; output 1 Boundary: the boundary quads with BoundaryId (0 wall,
                1 inlet, 1 + k outlet k). The wall vertices lie on the convolution surface of
                IsoValue. High Order Hex Mesher builds the same blocks itself.""")
    @smproperty.xml('<OutputPort name="Blocks" index="0" />')
    @smproperty.xml('<OutputPort name="Boundary" index="1" />')
    @smproperty.input(name="Input", port_index=0)
    @smdomain.datatype(dataTypes=["vtkPolyData"], composite_data_supported=False)
    @_spec_properties(_BlockStructure)
    class TubemeshBlockStructure(_BlockStructure):
        """ParaView proxy of tubemesh.filters.block_structure.BlockStructureFilter."""

    AVAILABLE["Block Structure"] = "TubemeshBlockStructure"


# ======================================================================= High Order Hex Mesher
_HexMesher = _base("High Order Hex Mesher", "hex_mesher", "HighOrderHexMesher")
if _HexMesher is not None:

    @smproxy.filter(name="TubemeshHighOrderHexMesher", label="High Order Hex Mesher")
    @smhint.xml(MENU)  # above the smproperty.input: hints below it go into the Input property
    @_proxy_doc("Structured, graded, order-p Lagrange hex mesh of a vessel skeleton.",
                """Skeleton polydata (lines + radius point array) -> output 0 Mesh: a conforming
                vtkUnstructuredGrid of VTK_LAGRANGE_HEXAHEDRON cells (VTK_HEXAHEDRON at Order 1)
                with cell data BlockId, BranchId, WallCurvatureShare (below 1 where the validity fallback
                softened the wall), HigherOrderDegrees; output 1 Boundary: the
                boundary quads with BoundaryId (0 wall, 1 inlet, 1 + k outlet k). Builds the
                convolution surface and the block structure itself. The optional second input
                Lumen (the vessel surface) puts the wall on the patient's lumen (WallSurface
                auto; convolution ignores it). Show the mesh with
                Nonlinear Subdivision Level >= 2 to see the curved elements.""")
    @smproperty.xml('<OutputPort name="Mesh" index="0" />')
    @smproperty.xml('<OutputPort name="Boundary" index="1" />')
    # the second input, declared first (the decorators apply bottom-up): the optional lumen surface
    @smproperty.input(name="Lumen", port_index=1)
    @smdomain.datatype(dataTypes=["vtkPolyData"], composite_data_supported=False)
    @_tooltip("Optional: the patient's lumen surface (triangles, in the skeleton's frame, e.g. the surface "
              "Skeleton From Surface took). With WallSurface auto the wall nodes go onto a smooth fit of it "
              "instead of onto the convolution surface, which still shapes the blocks.")
    @smhint.xml("<Optional />")
    @smproperty.input(name="Input", port_index=0)
    @smdomain.datatype(dataTypes=["vtkPolyData"], composite_data_supported=False)
    # the block-structure options (as on Block Structure: both filters build the same blocks) under the gear
    @_spec_properties(_HexMesher, advanced=("core_ratio", "min_spacing", "min_angle", "inlet"))
    class TubemeshHighOrderHexMesher(_HexMesher):
        """ParaView proxy of tubemesh.filters.hex_mesher.HighOrderHexMesher."""

    AVAILABLE["High Order Hex Mesher"] = "TubemeshHighOrderHexMesher"


# ============================================================================== bookkeeping
if SKIPPED:
    try:
        from paraview import print_warning as _warn
    except ImportError:  # pragma: no cover - outside ParaView
        def _warn(msg):
            sys.stderr.write(msg + "\n")
    for _label, _why in SKIPPED.items():
        _warn(f"tubemesh plugin: '{_label}' skipped ({_why})")
