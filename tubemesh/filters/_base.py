"""TubemeshAlgorithm: the filters' property boilerplate, generated from the stage specs.

A filter lists the option dataclasses it takes (``OPTIONS``, tubemesh.options); every field with
a ``vtk`` name becomes a ``Set<Name>`` / ``Get<Name>`` pair (PVGeo's AlgorithmBase idea): the
setter converts the VTK value (none_as -> None, a choice by index, 0/1 -> bool), checks it
against the spec (ValueError naming the property) and calls Modified() only when the value
changes; the getter returns the VTK value. ``options(Spec)`` gives the current values as the
core's dataclass.
"""
from __future__ import annotations

import dataclasses

from vtkmodules.util.vtkAlgorithm import VTKPythonAlgorithmBase

from ..options import check_option, help_text


def to_core(f: dataclasses.Field, value):
    """A VTK property value -> the core's value of field f."""
    m = f.metadata
    if m["components"] > 1 and isinstance(value, (tuple, list)) and len(set(value)) == 1:
        value = value[0]                 # one value for every component
    if m["none_as"] is not None and value == m["none_as"]:
        return None
    if value is None:
        return None
    if m["choices"] is not None:
        return m["choices"][value] if isinstance(value, int) else str(value).lower()
    if isinstance(f.default, bool):
        return bool(value)
    if "str" in str(f.type):
        return str(value)
    if m["components"] > 1 and isinstance(value, (tuple, list)):
        return tuple(int(v) for v in value)
    return int(value) if m["integer"] else float(value)


def to_vtk(f: dataclasses.Field, value):
    """The core's value of field f -> its VTK property value."""
    return f.metadata["none_as"] if value is None and f.metadata["none_as"] is not None else value


def _property(f: dataclasses.Field):
    """(setter, getter) of the VTK property of field f."""
    name, components = f.metadata["vtk"], f.metadata["components"]

    def setter(self, *value):
        value = to_core(f, value[0] if len(value) == 1 else value)
        check_option(f, value, label=name)
        if self._options[f.name] != value:
            self._options[f.name] = value
            self.Modified()

    def getter(self):
        return to_vtk(f, self._options[f.name])

    doc = help_text(f)
    if f.metadata["none_as"] is not None:
        doc += f"; {f.metadata['none_as']!r} = automatic"
    setter.__name__, getter.__name__ = f"Set{name}", f"Get{name}"
    setter.__doc__, getter.__doc__ = f"{name}: {doc}.", f"{name} (the VTK value; see Set{name})."
    setter.components = components
    return setter, getter


class TubemeshAlgorithm(VTKPythonAlgorithmBase):
    """VTKPythonAlgorithmBase with Set/Get generated from option specs (``OPTIONS``)."""

    #: the option dataclasses (tubemesh.options) whose vtk-named fields are this filter's
    #: properties; an entry (Spec, ("name", ...)) takes only those fields of Spec
    OPTIONS: tuple = ()

    def __init_subclass__(cls, **kw):
        super().__init_subclass__(**kw)
        for f in cls.option_fields():
            for method in _property(f):
                # a Set/Get the class writes itself wins (the ParaView proxy declares Threshold
                # by hand, its None having no VTK value: generating over it dropped the property)
                if method.__name__ not in cls.__dict__:
                    setattr(cls, method.__name__, method)

    @classmethod
    def option_fields(cls) -> tuple:
        """The spec fields that are properties of this filter, in OPTIONS order."""
        out = []
        for entry in cls.OPTIONS:
            spec, names = entry if isinstance(entry, tuple) else (entry, None)
            out += [f for f in spec.spec_fields("vtk") if names is None or f.name in names]
        return tuple(out)

    def __init__(self, **kw):
        VTKPythonAlgorithmBase.__init__(self, **kw)
        self._options = {f.name: f.default for f in self.option_fields()}

    def options(self, spec):
        """The current values of spec's fields as a spec instance (non-property fields: defaults)."""
        names = {f.name for f in dataclasses.fields(spec)}
        return spec(**{k: v for k, v in self._options.items() if k in names})

    def input_skeleton(self, poly):
        """The Skeleton of skeleton polydata under this filter's ReadOptions: radius array, and
        repaired first if Repair is on (its changes a warning, self.repair_report). Raises
        SkeletonError naming the bad point."""
        from ..options import ReadOptions
        from ..repair import checked_skeleton
        from ..vtkio.skeleton_io import polydata_to_skeleton
        from ._errors import report_warning
        o = {k: v for k, v in ReadOptions.defaults().items()}
        o.update({k: v for k, v in self._options.items() if k in o})
        skeleton, self.repair_report = checked_skeleton(polydata_to_skeleton(poly, o["radius_array"]), o["repair"])
        if self.repair_report.changed:
            report_warning(self, self.repair_report.message())
        return skeleton

    def SetInputData(self, data):
        """Convenience for plain VTK: same as SetInputDataObject(0, data)."""
        self.SetInputDataObject(0, data)


# ------------------------------------------------------------------------ ParaView properties
#: share of a finite range kept clear of an open end by the ParaView slider (ParaView's range
#: domains are closed: IsoValue in (0, 2) gets the slider [0.01, 1.99])
OPEN_END_MARGIN = 0.005


def paraview_property(f: dataclasses.Field) -> dict | None:
    """How the ParaView plugin declares the property of spec field f (None: it cannot, e.g. an
    option whose None has no VTK value): {"kind": smproperty decorator name, "attrs": its
    keywords, "domain": (smdomain decorator name, keywords) or None, "doc": tooltip}. Pure
    Python, so tests compare it with the spec without ParaView."""
    m = f.metadata
    if f.default is None and m["none_as"] is None:
        return None
    default = to_vtk(f, f.default)
    attrs = {"name": m["vtk"], "default_values": [int(default)] * m["components"] if m["components"] > 1
             else (int(default) if isinstance(default, bool) else default)}
    if m["advanced"]:
        attrs["panel_visibility"] = "advanced"
    if m["choices"] is not None:
        values = "".join(f'<String value="{c}" />' for c in m["choices"])
        kind, domain = "stringvector", ("xml", f'<StringListDomain name="list">{values}</StringListDomain>')
    elif isinstance(f.default, bool):
        kind, domain = "intvector", ("xml", '<BooleanDomain name="bool"/>')
    elif "str" in str(f.type):
        kind, domain = "stringvector", None
    else:
        kind = "intvector" if m["integer"] else "doublevector"
        bounds = _slider_bounds(m)
        domain = ("intrange" if m["integer"] else "doublerange", bounds) if bounds else None
    doc = help_text(f) + (f"; {m['none_as']!r} = automatic" if m["none_as"] is not None else "")
    return {"kind": kind, "attrs": attrs, "domain": domain, "doc": doc[0].upper() + doc[1:] + "."}


def _slider_bounds(m) -> dict:
    """{"min": ..., "max": ...} of a number option's ParaView range domain: the spec's range,
    open ends moved inwards (OPEN_END_MARGIN; one step for integers), widened to the VTK value
    that stands for None (Inlet -1)."""
    lo, hi, width = m["lo"], m["hi"], None
    if lo is not None and hi is not None:
        width = hi - lo
    step = 1 if m["integer"] else (OPEN_END_MARGIN * width if width else 0.01)
    out = {}
    if lo is not None:
        out["min"] = lo + step if m["lo_open"] else lo
    if hi is not None:
        out["max"] = hi - step if m["hi_open"] else hi
    if isinstance(m["none_as"], int):
        out["min"] = min(out.get("min", m["none_as"]), m["none_as"])
    return out
