"""The tubemesh filters chained in the real pvpython through the plugin, on bundled data."""
import pytest

from tests.plugin.pvrun import LIMIT, run

pytestmark = pytest.mark.paraview


def test_reader_to_convolution_surface(tmp_path):
    res, _, seconds = run('''
        import numpy as np
        from paraview import servermanager as sm
        from vtkmodules.numpy_interface import dataset_adapter as dsa
        r = TubemeshSkeletonReader(FileName=DATA + "/bifurcation_demo.csv")
        c = ConvolutionSurface(Input=r, SampleSpacing=0.25)
        c.UpdatePipeline()
        out = {"ports": [c.SMProxy.GetOutputPortName(i) for i in range(2)],
               "defaults": [c.IsoValue, c.QuadratureOrder, c.BranchRadius[0]]}
        s = sm.Fetch(c, idx=0)
        f = sm.Fetch(c, idx=1)
        # closed surface: no boundary or non-manifold edges
        fe = FeatureEdges(Input=OutputPort(c, 0), BoundaryEdges=1, NonManifoldEdges=1,
                          FeatureEdges=0, ManifoldEdges=0)
        fe.UpdatePipeline()
        p = dsa.WrapDataObject(s).Points
        # distance of surface points to the common-carotid axis (x = y = 0) on its straight part
        mid = (p[:, 2] > 6) & (p[:, 2] < 20)
        rho = np.hypot(p[mid, 0], p[mid, 1])
        field = dsa.WrapDataObject(f).PointData["ConvolutionField"]
        out.update(surface_points=s.GetNumberOfPoints(), boundary_edges=fe.GetDataInformation().GetNumberOfCells(),
                   rho=[float(rho.min()), float(rho.max())], dims=list(f.GetDimensions()),
                   field_max=float(np.max(field)), normals=s.GetPointData().GetArray("Normals") is not None,
                   spacing=list(f.GetSpacing()))
        report(**out)
    ''', tmp_path)
    assert res["ports"] == ["Surface", "Field"]
    assert res["defaults"] == [0.1, 10, "own"]
    assert res["surface_points"] > 3000 and res["normals"]
    assert res["boundary_edges"] == 0
    # common carotid radius 3.5 mm: the contour sits on it to within the contouring error
    assert 3.4 < res["rho"][0] <= res["rho"][1] < 3.6, res["rho"]
    assert res["spacing"] == [0.25, 0.25, 0.25] and min(res["dims"]) > 20
    assert res["field_max"] > 0.1
    assert seconds < LIMIT


def test_skeleton_from_convolution_surface(tmp_path):
    """Reader -> Convolution Surface -> Skeleton From Surface recovers the Y's topology."""
    res, _, seconds = run('''
        from paraview import servermanager as sm
        from tubemesh.vtkio.skeleton_io import polydata_to_skeleton
        r = TubemeshSkeletonReader(FileName=DATA + "/bifurcation_demo.csv")
        c = ConvolutionSurface(Input=r)
        s = SkeletonFromSurface(Input=OutputPort(c, 0))
        s.UpdatePipeline()
        sk = polydata_to_skeleton(sm.Fetch(s))
        report(summary=sk.summary())
    ''', tmp_path)
    s = res["summary"]
    assert (s["junctions"], s["endpoints"], s["components"], s["cycles"]) == (1, 3, 1, 0)
    # radii between the smallest daughter (2.1 mm) and the common carotid (3.5 mm), give or take
    assert 1.5 < s["radius_range"][0] and s["radius_range"][1] < 3.8, s["radius_range"]
    assert seconds < LIMIT


@pytest.mark.parametrize("case,outlets", [("bifurcation_demo", 2), ("aorta_demo", 4)])
def test_mesher_and_quality_match_the_core(tmp_path, case, outlets):
    """Reader -> High Order Hex Mesher (p = 3) -> Quality Metrics in pvpython gives the same mesh
    as the core in this (pip-VTK-free) process: type-72 cells, same counts, all valid."""
    from tubemesh.data import demo_path
    from tubemesh.pipeline import mesh_skeleton
    from tubemesh.skeleton import read_csv
    mesh, *_ = mesh_skeleton(read_csv(demo_path(case)), order=3)

    res, _, seconds = run(f'''
        import numpy as np
        from paraview import servermanager as sm
        from vtkmodules.util.numpy_support import vtk_to_numpy as np_of
        r = TubemeshSkeletonReader(FileName=DATA + "/{case}.csv")
        m = HighOrderHexMesher(Input=r, Order=3)
        q = QualityMetrics(Input=OutputPort(m, 0))
        q.UpdatePipeline()
        g = sm.Fetch(q, idx=0)
        b = sm.Fetch(m, idx=1)
        h = sm.Fetch(q, idx=1)
        report(ports=[m.SMProxy.GetOutputPortName(i) for i in range(2)],
               cells=g.GetNumberOfCells(), points=g.GetNumberOfPoints(),
               types=np.unique(np_of(g.GetCellTypesArray())).tolist(),
               boundary=b.GetNumberOfCells(),
               boundary_ids=np.unique(np_of(b.GetCellData().GetArray("BoundaryId"))).tolist(),
               valid=int(np_of(g.GetCellData().GetArray("Valid")).sum()),
               invalid=int(np_of(g.GetFieldData().GetArray("InvalidElements"))[0]),
               sj=[float(v) for v in q.CellData["ScaledJacobian"].GetRange()],
               hist=int(np_of(h.GetColumnByName("ScaledJacobian_Count")).sum()),
               stages=[g.GetFieldData().GetArray("StageSeconds").GetComponentName(i)
                       for i in range(g.GetFieldData().GetArray("StageSeconds").GetNumberOfComponents())])
    ''', tmp_path)
    assert res["ports"] == ["Mesh", "Boundary"]
    assert res["types"] == [72]
    assert res["cells"] == len(mesh.cells) and res["points"] == len(mesh.points)
    assert res["boundary"] == len(mesh.boundary_faces)
    assert res["boundary_ids"] == list(range(outlets + 2))  # wall, inlet, outlets
    assert res["valid"] == res["cells"] and res["invalid"] == 0
    assert 0.0 < res["sj"][0] <= res["sj"][1] <= 1.0 + 1e-9
    assert res["hist"] == res["cells"]
    assert "surface" in res["stages"]
    assert seconds < LIMIT


def test_block_structure_matches_the_core_and_the_mesher(tmp_path):
    """Block Structure in pvpython = the core's blocks; the mesher at p = 1, one element per
    block, meshes exactly those blocks."""
    from tubemesh.data import demo_path
    from tubemesh.pipeline import block_structure
    from tubemesh.skeleton import read_csv
    bs = block_structure(read_csv(demo_path("aorta_demo")))

    res, _, seconds = run('''
        import numpy as np
        from paraview import servermanager as sm
        from vtkmodules.util.numpy_support import vtk_to_numpy as np_of
        r = TubemeshSkeletonReader(FileName=DATA + "/aorta_demo.csv")
        b = BlockStructure(Input=r)
        m = HighOrderHexMesher(Input=r, Order=1, ElementsPerBlock=[1, 1, 1])
        g, f, h = sm.Fetch(b, idx=0), sm.Fetch(b, idx=1), sm.Fetch(m, idx=0)
        # the mesher takes the same block options: a non-default MinSpacing changes both alike
        b2 = BlockStructure(Input=r, MinSpacing=1.5)
        m2 = HighOrderHexMesher(Input=r, Order=1, MinSpacing=1.5)
        coarse = [b2.GetDataInformation(0).GetNumberOfCells(), m2.GetDataInformation(0).GetNumberOfCells()]
        report(ports=[b.SMProxy.GetOutputPortName(i) for i in range(2)],
               blocks=g.GetNumberOfCells(), vertices=g.GetNumberOfPoints(),
               types=np.unique(np_of(g.GetCellTypesArray())).tolist(),
               arrays=sorted(g.GetCellData().GetArrayName(i) for i in range(g.GetCellData().GetNumberOfArrays())),
               faces=f.GetNumberOfCells(),
               boundary_ids=np.unique(np_of(f.GetCellData().GetArray("BoundaryId"))).tolist(),
               sj_min=float(np_of(g.GetCellData().GetArray("ScaledJacobian")).min()),
               mesh_cells=h.GetNumberOfCells(), mesh_types=np.unique(np_of(h.GetCellTypesArray())).tolist(),
               coarse=coarse)
    ''', tmp_path)
    assert res["ports"] == ["Blocks", "Boundary"]
    assert res["blocks"] == bs.n_blocks and res["vertices"] == bs.n_vertices
    assert res["faces"] == len(bs.boundary_faces)
    assert res["types"] == [12] and res["mesh_types"] == [12]
    assert {"BlockId", "BranchId", "ScaledJacobian"} <= set(res["arrays"])
    assert res["boundary_ids"] == [0, 1, 2, 3, 4, 5]
    assert res["sj_min"] > 0
    assert res["mesh_cells"] == res["blocks"]
    assert res["coarse"][0] == res["coarse"][1] < res["blocks"]
    assert seconds < LIMIT


def test_five_filters_chain_to_a_valid_mesh(tmp_path):
    """Skeleton From Surface -> Block Structure / High Order Hex Mesher -> Quality Metrics, on the
    convolution surface of the bundled Y (the acceptance chain of the plugin issue)."""
    res, _, seconds = run('''
        import numpy as np
        from paraview import servermanager as sm
        from vtkmodules.util.numpy_support import vtk_to_numpy as np_of
        from tubemesh.vtkio.skeleton_io import polydata_to_skeleton
        r = TubemeshSkeletonReader(FileName=DATA + "/bifurcation_demo.csv")
        c = ConvolutionSurface(Input=r, SampleSpacing=1.0)
        s = SkeletonFromSurface(Input=OutputPort(c, 0), TargetTriangles=5000)
        b = BlockStructure(Input=s)
        m = HighOrderHexMesher(Input=s, Order=3)
        q = QualityMetrics(Input=OutputPort(m, 0))
        q.UpdatePipeline()
        b.UpdatePipeline()
        g = sm.Fetch(q, idx=0)
        sk = polydata_to_skeleton(sm.Fetch(s))
        report(skeleton=sk.summary(), blocks=b.GetDataInformation(0).GetNumberOfCells(),
               cells=g.GetNumberOfCells(), types=np.unique(np_of(g.GetCellTypesArray())).tolist(),
               nodes_per_cell=g.GetCell(0).GetNumberOfPoints(),
               invalid=int(np_of(g.GetFieldData().GetArray("InvalidElements"))[0]),
               sj_min=float(np_of(g.GetCellData().GetArray("ScaledJacobian")).min()),
               boundary_ids=np.unique(np_of(sm.Fetch(m, idx=1).GetCellData().GetArray("BoundaryId"))).tolist())
    ''', tmp_path)
    s = res["skeleton"]
    assert (s["junctions"], s["endpoints"], s["cycles"]) == (1, 3, 0)
    assert res["types"] == [72] and res["nodes_per_cell"] == 64
    assert res["cells"] == res["blocks"] > 50
    assert res["invalid"] == 0 and res["sj_min"] > 0
    assert res["boundary_ids"] == [0, 1, 2, 3]
    assert seconds < LIMIT


def test_plugin_readme_pvpython_example_runs(tmp_path):
    """The pvpython block of plugin/README.md runs as written (from the checkout root)."""
    import re

    from tests.plugin.pvrun import ROOT
    text = (ROOT / "plugin" / "README.md").read_text()
    block = re.search(r"```python\n(# PYTHONPATH=\$PWD:\$PWD/plugin pvpython.*?)```", text, re.S).group(1)
    out = tmp_path / "aorta_p3.vtu"
    block = block.replace('"aorta_p3.vtu"', repr(str(out)))
    block = block.replace('"plugin/', f'"{ROOT}/plugin/').replace('"tubemesh/data/', f'"{ROOT}/tubemesh/data/')
    res, proc, seconds = run(block + '\nimport json\nprint("RESULT " + json.dumps('
                             '{"cells": quality.GetDataInformation().GetNumberOfCells()}))\n',
                             tmp_path, prelude=False)
    assert res["cells"] > 300 and out.stat().st_size > 100_000
    assert seconds < LIMIT


def test_mesher_lumen_input_and_wall_surface(tmp_path):
    """High Order Hex Mesher's optional second input Lumen in pvpython: a round skeleton of
    radius 1 inside an elliptic lumen 1.15 x 0.9; WallSurface auto (the default) puts the wall on
    the ellipse, convolution keeps the round tube; without Lumen the filter runs as before."""

    from tests.core.test_lumen import elliptic_tube
    from tubemesh.skeleton import straight_tube, write_json
    from tubemesh.vtkio.skeleton_io import write_polydata
    from tubemesh.vtkio.surface_io import triangles_to_polydata
    write_json(straight_tube(12, length=12.0, radius=1.0), tmp_path / "tube.json")
    write_polydata(triangles_to_polydata(*elliptic_tube()), str(tmp_path / "lumen.vtp"))
    res, _, seconds = run(f'''
        import numpy as np
        from paraview import servermanager as sm
        from vtkmodules.util.numpy_support import vtk_to_numpy as np_of
        r = TubemeshSkeletonReader(FileName={str(tmp_path / "tube.json")!r})
        lumen = XMLPolyDataReader(FileName=[{str(tmp_path / "lumen.vtp")!r}])
        d = HighOrderHexMesher(Input=r).GetProperty("WallSurface").SMProperty.GetDomain("list")
        hints = HighOrderHexMesher(Input=r).GetProperty("Lumen").SMProperty.GetHints()
        out = {{"choices": [d.GetString(i) for i in range(d.GetNumberOfStrings())],
                "optional": hints is not None and hints.FindNestedElementByName("Optional") is not None}}
        for name, kw in (("auto", dict(Lumen=lumen)), ("convolution", dict(Lumen=lumen, WallSurface="convolution")),
                         ("none", {{}})):
            m = HighOrderHexMesher(Input=r, Order=2, **kw)
            m.UpdatePipeline()
            b = sm.Fetch(m, idx=1)
            x = np_of(b.GetPoints().GetData())
            wall = np_of(b.GetCellData().GetArray("BoundaryId")) == 0
            ids = np.unique(np_of(b.GetCellData().GetArray("BoundaryId")))
            # the wall quads' nodes, from the cells' point ids
            conn = np_of(b.GetCells().GetConnectivityArray()).reshape(b.GetNumberOfCells(), -1)
            p = x[np.unique(conn[wall])]
            inner = (p[:, 2] > 1) & (p[:, 2] < 11)
            out[name] = [float(np.abs(np.hypot(p[inner, 0] / 1.15, p[inner, 1] / 0.9) - 1.0).max()),
                         str(m.WallSurface[0]), ids.tolist()]
        report(**out)
    ''', tmp_path)
    assert res["choices"] == ["auto", "convolution"] and res["optional"]
    assert res["auto"][0] < 0.02 and res["auto"][1] == "auto"
    assert res["convolution"][0] > 0.08 and res["convolution"][1] == "convolution"
    assert res["none"][0] > 0.08 and res["none"][2] == [0, 1, 2]
    assert seconds < LIMIT
