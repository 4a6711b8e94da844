"""The ParaView plugin loads in the real pvpython (Debian 5.11) and its reader works."""
import shutil
import sys

import pytest

from tests.plugin.pvrun import LIMIT, PLUGIN, ROOT, run

pytestmark = pytest.mark.paraview

READERS = {"Tubemesh Skeleton Reader", "Tubemesh Image Reader"}
ALL_LABELS = READERS | {"Skeleton From Surface", "Convolution Surface", "Block Structure",
                        "High Order Hex Mesher", "Quality Metrics"}


def test_plugin_loads_and_reads_demo_skeletons(tmp_path):
    res, proc, seconds = run('''
        from tubemesh.skeleton import read_csv, write_swc, write_json
        sk = read_csv(DATA + "/aorta_demo.csv")
        write_swc(sk, "a.swc"); write_json(sk, "a.json")
        out = {"available": sorted(tubemesh_plugin.AVAILABLE), "skipped": tubemesh_plugin.SKIPPED}
        for ext in ("csv", "swc", "json"):
            path = DATA + "/aorta_demo.csv" if ext == "csv" else "a." + ext
            r = TubemeshSkeletonReader(FileName=path)
            r.UpdatePipeline()
            di = r.GetDataInformation()
            out[ext] = [di.GetNumberOfPoints(), di.GetNumberOfCells(),
                        list(r.PointData["Radius"].GetRange())]
        # the reader is registered for .swc and .json (ParaView's CSV reader keeps .csv)
        out["open_swc"] = OpenDataFile("a.swc").GetXMLName()
        out["props"] = r.ListProperties()
        out["doc"] = r.GetProperty("MergeTolerance").GetDocumentation().GetDescription()
        out["vtk_file"] = sys.modules["vtkmodules"].__file__
        report(**out)
    ''', tmp_path)
    for ext in ("csv", "swc", "json"):
        assert res[ext] == [32, 31, [3.75, 14.0]], ext
    assert res["open_swc"] == "TubemeshSkeletonReader"
    assert {"FileName", "RadiusArray", "MergeTolerance", "Validate"} <= set(res["props"])
    assert "Range [0, 1], default 0.2" in res["doc"]
    assert res["vtk_file"].startswith("/usr/lib/python3/dist-packages/"), "pip vtk leaked into pvpython"
    assert "Tubemesh Skeleton Reader" in res["available"]
    # every filter either loaded or was skipped with a reason: none silently lost
    assert set(res["available"]) | set(res["skipped"]) == ALL_LABELS
    assert seconds < LIMIT


def test_reader_error_reaches_the_user(tmp_path):
    (tmp_path / "nan.swc").write_text("1 0 0 0 0 1 -1\n2 0 0 0 nan 1 1\n3 0 0 0 2 1 2\n")
    res, proc, _ = run('''
        r = TubemeshSkeletonReader(FileName="nan.swc")
        r.UpdatePipeline()
        report(points=r.GetDataInformation().GetNumberOfPoints())
    ''', tmp_path)
    assert res["points"] == 0
    assert "skeleton point 1 has a non-finite coordinate" in proc.stderr


def test_sitecustomize_workaround_is_needed_and_works(tmp_path):
    """Without plugin/ on PYTHONPATH ParaView 5.11 on Python 3.11 cannot load any .py plugin."""
    script = f'''
        from paraview.simple import *
        import inspect, json
        try:
            LoadPlugin({str(PLUGIN)!r}, remote=False, ns=globals())
            ok = True
        except RuntimeError:
            ok = False
        import paraview
        print("RESULT " + json.dumps({{"ok": ok, "patched": hasattr(inspect, "getargspec"),
               "version": [paraview.servermanager.vtkSMProxyManager.GetVersionMajor(),
                           paraview.servermanager.vtkSMProxyManager.GetVersionMinor()]}}))
    '''
    without, _, _ = run(script, tmp_path, prelude=False, pythonpath=[str(ROOT)])
    with_, _, _ = run(script, tmp_path, prelude=False, pythonpath=[str(ROOT), str(ROOT / "plugin")])
    assert with_["ok"] and with_["patched"]
    if tuple(without["version"]) < (5, 12) and sys.version_info >= (3, 11):
        assert without == {**with_, "ok": False, "patched": False}


def test_plugin_alone_says_how_to_fix(tmp_path):
    """A copy of the plugin without the checkout next to it fails with the fix in the message."""
    alone = tmp_path / "elsewhere"
    alone.mkdir()
    shutil.copy(PLUGIN, alone / "tubemesh_plugin.py")
    res, proc, _ = run(f'''
        from paraview.simple import *
        import json
        try:
            LoadPlugin({str(alone / "tubemesh_plugin.py")!r}, remote=False, ns=globals())
            ok = True
        except RuntimeError:
            ok = False
        print("RESULT " + json.dumps({{"ok": ok}}))
    ''', tmp_path, prelude=False, pythonpath=[str(ROOT / "plugin")])
    assert res == {"ok": False}
    assert "cannot import tubemesh" in proc.stderr
    assert "PYTHONPATH=/path/to/tubemesh:/path/to/tubemesh/plugin" in proc.stderr


def test_plugin_finds_checkout_next_to_itself(tmp_path):
    """Only plugin/ on PYTHONPATH (what the GUI instructions give): the shim adds plugin/..."""
    res, _, _ = run('''
        import tubemesh
        report(where=tubemesh.__file__)
    ''', tmp_path, pythonpath=[str(ROOT / "plugin")])
    assert res["where"] == str(ROOT / "tubemesh" / "__init__.py")


def test_proxy_defaults_match_the_filters(tmp_path):
    """Every documented default in the plugin equals the filter's own default (Get<Name>())."""
    res, _, _ = run('''
        # ParaView-only properties that map onto a core None (see the plugin's docstrings)
        translated = {("Skeleton From Surface", "Threshold"), ("Skeleton From Surface", "AutomaticThreshold")}
        reader = TubemeshSkeletonReader(FileName=DATA + "/aorta_demo.csv")
        out, checked = {}, 0
        for label, name in tubemesh_plugin.AVAILABLE.items():
            if name == "TubemeshImageReader":
                proxy = TubemeshImageReader()         # no property but FileName
            else:
                proxy = reader if name == "TubemeshSkeletonReader" else globals()[label.replace(" ", "")](Input=reader)
            cls = getattr(tubemesh_plugin, name)
            cls = getattr(cls, "_pv_original_func", cls)
            base = cls.__mro__[1]()
            for prop in proxy.ListProperties():
                if prop in ("Input", "Lumen", "FileName", "ReloadPythonModule") or (label, prop) in translated:
                    continue
                getter = getattr(base, "Get" + prop, None)
                value = proxy.GetPropertyValue(prop)
                if hasattr(value, "__len__") and not isinstance(value, str):
                    value = list(value)
                    value = value[0] if len(value) == 1 else value
                if getter is None:
                    out[f"{label}.{prop}"] = ["no getter", value]
                    continue
                want = getter()
                if isinstance(want, tuple):
                    want = list(want)
                if isinstance(want, bool):
                    want = int(want)
                if isinstance(value, list) and isinstance(want, int) and value == [want] * len(value):
                    want = value  # e.g. ElementsPerBlock 1 1 1 == 1
                checked += 1
                if value != want:
                    out[f"{label}.{prop}"] = [value, want]
        report(mismatch=out, checked=checked)
    ''', tmp_path)
    assert res["mismatch"] == {}
    assert res["checked"] >= 10


def test_filters_are_in_the_tubemesh_menu(tmp_path):
    res, _, _ = run('''
        pxm = servermanager.ProxyManager().SMProxyManager
        out = {}
        for label, name in tubemesh_plugin.AVAILABLE.items():
            group = "sources" if name in ("TubemeshSkeletonReader", "TubemeshImageReader") else "filters"
            proto = pxm.GetPrototypeProxy(group, name)
            hints = proto.GetHints()
            menu = hints.FindNestedElementByName("ShowInMenu") if hints else None
            reader = hints.FindNestedElementByName("ReaderFactory") if hints else None
            out[label] = [proto.GetXMLLabel(), menu.GetAttribute("category") if menu else None,
                          reader.GetAttribute("extensions") if reader else None,
                          bool(proto.GetDocumentation().GetDescription())]
        report(**out)
    ''', tmp_path)
    res.pop("seconds")
    assert res.pop("Tubemesh Skeleton Reader") == ["Tubemesh Skeleton Reader", None, "swc csv json", True]
    assert res.pop("Tubemesh Image Reader") == ["Tubemesh Image Reader", None, "mha mhd nrrd nhdr nii nii.gz", True]
    assert len(res) == 5
    for label, (xml_label, category, _, documented) in res.items():
        assert (xml_label, category, documented) == (label, "tubemesh", True), label


def test_gui_autoloads_the_plugin(tmp_path):
    """The ParaView GUI (paraview --script, under xvfb) loads the plugin from PV_PLUGIN_PATH."""
    import json

    from tests.plugin.pvrun import pv_env, require, run_xvfb
    require("paraview", xvfb=True)
    wanted = [("sources", label.replace(" ", "")) for label in sorted(READERS)] + [
        ("filters", "Tubemesh" + label.replace(" ", "")) for label in sorted(ALL_LABELS - READERS)]
    out = tmp_path / "gui.json"
    script = tmp_path / "gui.py"
    script.write_text(
        "import json\nfrom paraview import servermanager as sm\n"
        "pxm = sm.ProxyManager().SMProxyManager\n"
        f"found = [n for g, n in {wanted!r} if pxm.GetPrototypeProxy(g, n) is not None]\n"
        f"open({str(out)!r}, 'w').write(json.dumps(found))\n")
    env = pv_env()
    env["PV_PLUGIN_PATH"] = str(ROOT / "plugin")
    proc = run_xvfb(["paraview",
                           f"--script={script}", "--exit"], capture_output=True, text=True,
                          timeout=120, cwd=tmp_path, env=env)
    assert proc.returncode == 0 and out.exists(), proc.stderr[-3000:]
    assert json.loads(out.read_text()) == [n for _, n in wanted]


def test_a_broken_filter_module_is_skipped_the_rest_loads(tmp_path):
    res, proc, _ = run(f'''
        import importlib.abc, sys, json
        class Broken(importlib.abc.MetaPathFinder):
            def find_spec(self, name, path=None, target=None):
                if name == "tubemesh.filters.block_structure":
                    raise ImportError("simulated: block_structure is broken")
        sys.meta_path.insert(0, Broken())
        from paraview.simple import *
        LoadPlugin({str(PLUGIN)!r}, remote=False, ns=globals())
        import tubemesh_plugin
        r = TubemeshSkeletonReader(FileName={str(ROOT / "tubemesh" / "data" / "bifurcation_demo.csv")!r})
        m = HighOrderHexMesher(Input=r, Order=1)
        m.UpdatePipeline()
        print("RESULT " + json.dumps({{"available": sorted(tubemesh_plugin.AVAILABLE),
              "skipped": tubemesh_plugin.SKIPPED, "cells": m.GetDataInformation().GetNumberOfCells(),
              "has_blocks": "BlockStructure" in globals()}}))
    ''', tmp_path, prelude=False)
    assert sorted(res["skipped"]) == ["Block Structure"]
    assert "simulated: block_structure is broken" in res["skipped"]["Block Structure"]
    assert set(res["available"]) == ALL_LABELS - {"Block Structure"}
    assert not res["has_blocks"] and res["cells"] > 50
    assert "'Block Structure' skipped" in proc.stderr


def test_image_reader_keeps_the_orientation_paraview_drops(tmp_path):
    """Tubemesh Image Reader in pvpython (VTK 9.2): a MetaImage whose TransformMatrix negates x
    and y comes out with that direction (ParaView's own MetaImage reader: identity), and chains
    into Skeleton From Surface."""
    import numpy as np
    n, h = 28, 0.5
    D = np.diag([-1.0, -1.0, 1.0])
    origin = np.array([5.0, -3.0, 2.0])
    ijk = np.stack(np.meshgrid(*(np.arange(n),) * 3, indexing="ij"), -1).reshape(-1, 3)
    xyz = origin + (ijk * h) @ D.T
    centre = origin + D @ np.array([(n - 1) / 2 * h, (n - 1) / 2 * h, (n - 1) / 2 * h])
    # a capsule along z: level set of the distance to a segment, radius 3
    z = np.clip(xyz[:, 2], centre[2] - 3.0, centre[2] + 3.0)
    lev = np.linalg.norm(xyz - np.c_[np.full(len(z), centre[0]), np.full(len(z), centre[1]), z], axis=1) - 3.0
    vol = lev.reshape(n, n, n).transpose(2, 1, 0).astype("<f4")
    head = ("ObjectType = Image\nNDims = 3\nBinaryData = True\nBinaryDataByteOrderMSB = False\n"
            "CompressedData = False\nTransformMatrix = -1 0 0 0 -1 0 0 0 1\n"
            f"Offset = {origin[0]:g} {origin[1]:g} {origin[2]:g}\nElementSpacing = {h} {h} {h}\n"
            f"DimSize = {n} {n} {n}\nElementType = MET_FLOAT\nElementDataFile = LOCAL\n")
    (tmp_path / "capsule.mha").write_bytes(head.encode() + vol.tobytes())
    res, proc, _ = run('''
        r = TubemeshImageReader(FileName="capsule.mha")
        r.UpdatePipeline()
        from paraview import servermanager as sm
        img = sm.Fetch(r)
        m = img.GetDirectionMatrix()
        sk = SkeletonFromSurface(Input=r, Threshold=0.0)
        sk.UpdatePipeline()
        p = sm.Fetch(sk)
        import numpy as np
        from vtkmodules.util.numpy_support import vtk_to_numpy
        pts = vtk_to_numpy(p.GetPoints().GetData())
        report(direction=[m.GetElement(i, i) for i in range(3)], mean=pts.mean(0).tolist(), n=len(pts))
    ''', tmp_path)
    assert res["direction"] == [-1.0, -1.0, 1.0], proc.stderr[-2000:]
    assert res["n"] >= 2
    assert np.linalg.norm(np.array(res["mean"]) - centre) < 0.5, (res["mean"], centre.tolist())
