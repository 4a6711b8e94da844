"""Failure safety (issue 15): every bad input or option is refused with exit 2 and one stderr
line naming the file / point / option and the cause, no traceback, and every existing file is
left byte-identical; writes are atomic (a simulated disk-full keeps the earlier file); results
do not depend on where the vessel sits or its length unit."""
import json
import os

import numpy as np
import pytest

from tubemesh.cli import main
from tubemesh.skeleton import Skeleton, star_junction, straight_tube, write_csv, write_json, write_swc

SENTINEL = b"an earlier good file\n"


def _polyline_vtp(path, points, lines, radius=True):
    from vtkmodules.vtkCommonDataModel import vtkCellArray, vtkPolyData

    from tubemesh.vtkio.arrays import to_vtk_array, to_vtk_points
    from tubemesh.vtkio.skeleton_io import write_polydata
    poly = vtkPolyData()
    poly.SetPoints(to_vtk_points(points))
    cells = vtkCellArray()
    for line in lines:
        cells.InsertNextCell(len(line))
        for i in line:
            cells.InsertCellPoint(i)
    poly.SetLines(cells)
    if radius:
        poly.GetPointData().AddArray(to_vtk_array(np.ones(len(points)), "Radius"))
    write_polydata(poly, path)


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    """Bad inputs made once: name -> path; plus an existing output set old.vtu/old_boundary.vtu."""
    d = tmp_path_factory.mktemp("bad")
    tube = straight_tube(4, 4.0, 1.0)
    write_csv(tube, d / "tube.csv")
    from tubemesh.vtkio.skeleton_io import write_skeleton
    write_skeleton(tube, d / "tube.vtk")
    write_json(tube, d / "tube.json")
    write_swc(tube, d / "tube.swc")
    text = (d / "tube.csv").read_text()
    (d / "onecol.csv").write_text(text + "3\n")
    (d / "half.csv").write_text(text.replace("edges\n0,1\n", "edges\n0.5,1.5\n"))
    (d / "nan.csv").write_text(text.replace("0,0,2,1", "0,0,nan,1"))
    (d / "negr.csv").write_text(text.replace("0,0,2,1", "0,0,2,-1"))
    (d / "list.json").write_text("[1, 2, 3]")
    js = json.loads((d / "tube.json").read_text())
    js["edges"][0] = [0.5, 1.5]
    (d / "half.json").write_text(json.dumps(js))
    (d / "six.swc").write_text("\n".join(" ".join(l.split()[:6]) for l in (d / "tube.swc").read_text().splitlines()
                                         if not l.startswith("#")))
    write_csv(star_junction(np.r_[np.eye(3), -np.eye(3), [[1, 1, 1]]], lengths=6), d / "star7.csv")
    i = np.arange(16) + 0.5                  # 16 directions spread over the sphere (45 deg apart)
    z, phi = 1 - i / 8, np.pi * (3 - np.sqrt(5)) * i
    write_csv(star_junction(np.c_[np.sqrt(1 - z * z) * np.cos(phi), np.sqrt(1 - z * z) * np.sin(phi), z],
                            lengths=6), d / "star16.csv")
    write_csv(straight_tube(10, 10.0, 1e-6), d / "thin.csv")
    pts = np.c_[np.zeros(11), np.zeros(11), np.arange(11.0)]
    _polyline_vtp(d / "idx50.vtp", pts, [list(range(10)) + [50]])
    _polyline_vtp(d / "line.vtp", pts, [list(range(11))])
    _polyline_vtp(d / "norad.vtp", pts, [list(range(11))], radius=False)
    bad = pts.copy()
    bad[4, 1] = np.nan
    _polyline_vtp(d / "nan.vtp", bad, [list(range(11))])
    raw = (d / "line.vtp").read_bytes()
    (d / "corrupt.vtp").write_bytes(raw[: len(raw) // 2])
    (d / "corrupt.vtu").write_bytes(raw[: len(raw) // 2].replace(b"PolyData", b"UnstructuredGrid"))
    (d / "afile").write_bytes(SENTINEL)
    return d


MESH = ["-q", "--order", "1", "--no-optimise"]
CASES = [  # (command and arguments; {d}: the files folder, {out}: an existing output), reason
    ("mesh {d}/idx50.vtp -o {out}", "polyline 0 refers to point 50, but there are 11 points"),
    ("mesh {d}/onecol.csv -o {out}", "line 12: an edge row needs 2 columns a,b, got 1"),
    ("mesh {d}/list.json -o {out}", "the JSON top level is a list"),
    ("mesh {d}/six.swc -o {out}", "an SWC row needs 7 columns"),
    ("mesh {d}/half.csv -o {out}", "CSV edge 0: 0.5 is not an integer point index"),
    ("mesh {d}/half.json -o {out}", "JSON edge 0: 0.5 is not an integer point index"),
    ("mesh {d}/nan.vtp -o {out}", "nan.vtp: skeleton point 4 has a non-finite coordinate"),
    ("mesh {d}/nan.csv -o {out}", "nan.csv: skeleton point 2 has a non-finite coordinate"),
    ("mesh {d}/negr.csv -o {out}", "point 2 has radius -1"),                 # README: radius
    pytest.param("mesh {d}/star16.csv -o {out}", "the junction of 16 branches at skeleton point 0",  # README: > 6
                 marks=pytest.mark.slow),                                   # ~7.5 s of adaptations
    ("mesh {d}/corrupt.vtp -o {out}", "corrupt.vtp: Error parsing XML"),
    ("mesh {d}/missing.csv -o {out}", "missing.csv: no such file"),
    ("mesh {d}/norad.vtp -o {out}", "no radius point array"),
    ("mesh {d}/tube.csv -o {d}/nodir/m.vtu", "directory {d}/nodir does not exist"),
    ("mesh {d}/tube.csv -o {d}/afile/m.vtu", "afile is not a directory"),
    ("mesh {d}/tube.csv -o {d}", "unknown extension"),
    ("mesh {d}/tube.vtk -o {d}/tube.vtk", "is the input file; it would be overwritten"),
    ("mesh {d}/tube.csv -o {d}/out.foo", "unknown extension '.foo' for a mesh"),
    ("mesh {d}/tube.csv -o {d}/out.stl", "unknown extension '.stl' for a mesh"),
    ("mesh {d}/tube.csv -o {d}/m.msh --order 10", "Gmsh .msh has hexahedra of order 1..9 only"),
    ("mesh {d}/tube.csv -o {out} --min-spacing -1", "--min-spacing must be"),
    ("mesh {d}/tube.csv -o {out} --min-spacing nan", "--min-spacing must be"),
    ("mesh {d}/tube.csv -o {out} --min-angle -5", "--min-angle must be"),
    ("mesh {d}/tube.csv -o {out} --min-angle nan", "--min-angle must be"),
    ("mesh {d}/tube.csv -o {out} --min-angle 400", "--min-angle must be a finite number in [0, 180)"),
    ("mesh {d}/tube.csv -o {out} --quality-floor -1", "--quality-floor must be"),
    ("mesh {d}/tube.csv -o {out} --quality-floor 2", "--quality-floor must be"),
    ("mesh {d}/tube.csv -o {out} --quality-floor nan", "--quality-floor must be"),
    ("mesh {d}/tube.csv -o {out} --optimise-below 2", "--optimise-below must be"),
    ("mesh {d}/tube.csv -o {out} --radius-array=", "--radius-array must name a point array"),
    ("mesh {d}/tube.csv -o {out} --order 11", "--order must be an integer in [1, 10]"),
    ("mesh {d}/tube.csv -o {out} --elements 0", "--elements takes N or 3 counts"),
    ("mesh {d}/tube.csv -o {out} --grading 1", "--grading must be"),
    ("mesh {d}/tube.csv -o {out} --geometry-order 0", "--geometry-order must be"),
    ("mesh {d}/tube.csv -o {out} --iso 2", "--iso must be"),
    ("mesh {d}/tube.csv -o {out} --inlet -1", "--inlet must be"),
    ("blocks {d}/tube.csv -o {d}/b.foo", "unknown extension '.foo' for a block structure"),
    ("blocks {d}/tube.csv -o {out} --min-angle 400", "--min-angle must be"),
    pytest.param("surface {d}/thin.csv -o {d}/s.vtp", "use a larger SampleSpacing",    # was: an empty surface
                 marks=pytest.mark.slow),                                   # ~7 s measured
    ("surface {d}/tube.csv -o {d}/s.vtp --spacing 1e-4", "use a larger SampleSpacing"),
    ("surface {d}/tube.csv -o {d}/s.vtp --spacing -1", "--spacing must be"),
    ("surface {d}/tube.csv -o {d}/s.foo", "unknown extension '.foo' for a surface"),
    ("surface {d}/tube.csv -o {d}/s.vtp --field {d}/f.foo", "unknown extension '.foo' for a sampled field"),
    ("skeleton {d}/line.vtp -o {d}/sk.vtp --target-triangles -5", "--target-triangles must be an integer >= 0"),
    ("skeleton {d}/line.vtp -o {d}/sk.vtp --prune-length -1", "--prune-length must be"),
    ("skeleton {d}/line.vtp -o {d}/sk.vtp --spacing 0", "--spacing must be"),
    ("skeleton {d}/line.vtp -o {d}/line.vtp", "is the input file"),
    ("skeleton {d}/line.vtp -o {d}/sk.foo", "unknown extension '.foo' for a skeleton"),
    ("skeleton {d}/norad.vtp -o {d}/sk.vtp", "no radius point array"),        # not "no polygons"
    ("skeleton {d}/corrupt.vtp -o {d}/sk.vtp", "Error parsing XML"),
    ("demo -o {d}/afile/x --no-picture", "afile is not a directory"),
    ("demo -o {d}/afile --no-picture", "is a file, not a folder"),
    ("demo -o {d}/demo --order 0", "--order must be"),
    ("quality {d}/corrupt.vtu", "corrupt.vtu"),
]


def _case_id(case) -> str:
    command = case.values[0] if hasattr(case, "values") else case[0]      # a pytest.param or a tuple
    return command.split(" -o")[0].replace("{d}/", "") + (" " + command.split(" --", 1)[1] if " --" in command else "")


@pytest.mark.parametrize("command,reason", CASES, ids=[_case_id(c) for c in CASES])
def test_refused_with_one_line_and_nothing_touched(files, tmp_path, capfd, command, reason):
    d = files
    out = tmp_path / "old.vtu"
    out.write_bytes(SENTINEL)
    (tmp_path / "old_boundary.vtu").write_bytes(SENTINEL)
    before = {p: p.read_bytes() for p in list(d.iterdir()) + list(tmp_path.iterdir()) if p.is_file()}
    argv = command.format(d=d, out=out).split()
    argv[1:1] = MESH if argv[0] == "mesh" else ["-q"]        # before the row's own options
    capfd.readouterr()
    code = main(argv)
    _, err = capfd.readouterr()
    lines = [line for line in err.splitlines() if line.strip()]
    assert code == 2, err
    assert len(lines) == 1 and lines[0].startswith(f"tubemesh {argv[0]}: error: "), err
    assert reason.format(d=d) in lines[0] and "Traceback" not in err
    after = {p: p.read_bytes() for p in list(d.iterdir()) + list(tmp_path.iterdir()) if p.is_file()}
    assert after == before                         # nothing written, nothing overwritten, no temporaries


def test_seven_branch_junction_meshes(files, tmp_path):
    """star7.csv (refused while junctions took at most six branches): the builder splits it."""
    assert main(["mesh", str(files / "star7.csv"), "-o", str(tmp_path / "m.vtu"), *MESH]) == 0


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into read-only folders")
def test_read_only_folder_refused_before_meshing(files, tmp_path, capfd):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    assert main(["mesh", str(files / "tube.csv"), "-o", str(ro / "m.vtu"), *MESH]) == 2
    assert "is not writable" in capfd.readouterr().err


def _good_mesh(files, out):
    assert main(["mesh", str(files / "tube.csv"), "-o", str(out), *MESH]) == 0
    return out.read_bytes(), out.with_name(out.stem + "_boundary.vtu").read_bytes()


@pytest.mark.parametrize("fail_on", [1, 2])    # the mesh file, or its boundary file
@pytest.mark.slow
def test_disk_full_keeps_the_earlier_files(files, tmp_path, capfd, monkeypatch, fail_on):
    """A write that dies mid-file (disk full) leaves mesh.vtu and mesh_boundary.vtu as they
    were: both are written to temporaries first and renamed only when both are complete."""
    import tubemesh.vtkio.hexmesh as hexmesh
    out = tmp_path / "mesh.vtu"
    good = _good_mesh(files, out)
    real, calls = hexmesh.write_vtu, []

    def full_disk(grid, path, **kw):
        calls.append(path)
        real(grid, path, **kw)
        if len(calls) == fail_on:
            data = open(path, "rb").read()
            open(path, "wb").write(data[: len(data) // 3])      # what a full disk leaves
            raise OSError(28, "No space left on device", str(path))
    monkeypatch.setattr(hexmesh, "write_vtu", full_disk)
    capfd.readouterr()
    assert main(["mesh", str(files / "tube.csv"), "-o", str(out), *MESH, "--order", "2"]) == 2
    err = capfd.readouterr().err
    assert "No space left on device" in err and "Traceback" not in err and len(err.strip().splitlines()) == 1
    assert (out.read_bytes(), out.with_name("mesh_boundary.vtu").read_bytes()) == good
    assert sorted(p.name for p in tmp_path.iterdir()) == ["mesh.vtu", "mesh_boundary.vtu"]   # no temporaries


def test_strict_failure_writes_nothing(files, tmp_path, capfd, monkeypatch):
    import tubemesh.intersections as ti
    out = tmp_path / "mesh.vtu"
    good = _good_mesh(files, out)
    monkeypatch.setattr(ti, "self_intersections", lambda mesh, **kw: type("C", (), {
        "count": 1, "message": lambda self: "boundary self-intersections: 1 pairs"})())
    assert main(["mesh", str(files / "tube.csv"), "-o", str(out), *MESH, "--order", "2", "--strict"]) == 1
    assert (out.read_bytes(), out.with_name("mesh_boundary.vtu").read_bytes()) == good


def test_outputs_keep_the_usual_permissions(files, tmp_path):
    out = tmp_path / "m.vtu"
    _good_mesh(files, out)
    mask = os.umask(0)
    os.umask(mask)
    assert (out.stat().st_mode & 0o777) == 0o666 & ~mask      # not mkstemp's 0600


def test_filter_fails_with_the_cli_line(files, capfd):
    """The filters: Update() returns 0, the outputs are empty, ErrorEvent carries the CLI's text."""
    from vtkmodules.util import vtkConstants
    from vtkmodules.util.misc import calldata_type
    from vtkmodules.vtkCommonCore import vtkCommand
    from vtkmodules.vtkIOXML import vtkXMLPolyDataReader

    from tubemesh.filters.hex_mesher import HighOrderHexMesher
    reader = vtkXMLPolyDataReader()
    reader.SetFileName(str(files / "norad.vtp"))
    f = HighOrderHexMesher()
    f.SetInputConnection(reader.GetOutputPort())
    messages = []

    @calldata_type(vtkConstants.VTK_STRING)
    def on_error(obj, event, text):
        messages.append(text)
    f.AddObserver(vtkCommand.ErrorEvent, on_error)
    f.GetExecutive().AddObserver(vtkCommand.ErrorEvent, lambda *a: None)   # VTK's "returned failure" echo
    assert not f.Update()
    assert f.GetOutputDataObject(0).GetNumberOfCells() == 0 == f.GetOutputDataObject(1).GetNumberOfCells()
    capfd.readouterr()
    assert main(["mesh", str(files / "norad.vtp"), "-o", str(files / "x.vtu"), "-q"]) == 2
    cli = capfd.readouterr().err.strip()
    assert len(messages) == 1 and cli.endswith(messages[0]) and "no radius point array" in messages[0]


def _tube_volume_and_radius(offset, scale):
    """(volume, mean wall-node distance from the axis) of a radius-1, length-4 tube meshed at
    `offset` and `scale`, in the unscaled units."""
    from tubemesh.pipeline import mesh_skeleton
    from tubemesh.quality import element_volumes
    tube = straight_tube(4, 4.0, 1.0)
    shift = np.array([offset, -0.5 * offset, 0.25 * offset])
    sk = Skeleton(tube.points * scale + shift, tube.radii * scale, tube.edges)
    mesh, *_ = mesh_skeleton(sk, order=2, elements=1, optimise=False)
    local = (mesh.points - shift) / scale                     # the caller's own round-off only
    wall = np.unique(mesh.boundary_faces[mesh.boundary_ids == 0])
    radius = np.linalg.norm(local[wall, :2], axis=1).mean()
    return float(element_volumes(local, mesh.cells, mesh.order).sum()), float(radius)


@pytest.mark.parametrize("offset", [1e3, 1e6, 1e9])
@pytest.mark.parametrize("scale", [1e-6, 1.0, 1e6])
def test_translation_and_scale_invariance(offset, scale):
    """Same tube at offsets 0..1e9 and scales 1e-6..1e6: same volume and wall radius up to the
    round-off of the input itself (offset * 1e-16 relative to the radius)."""
    v0, r0 = _tube_volume_and_radius(0.0, 1.0)
    v, r = _tube_volume_and_radius(offset * scale, scale)
    tol = max(1e-9, 1e-14 * offset)
    assert abs(v / v0 - 1) < tol and abs(r / r0 - 1) < tol, (v, v0, r, r0)
    assert abs(r0 - 1) < 0.02


def test_surface_of_a_far_skeleton_is_not_empty(files, tmp_path, capfd):
    """A skeleton shifted by 1e9 gave an empty surface (exit 0); now the same surface as at 0."""
    tube = straight_tube(4, 4.0, 1.0)
    write_csv(Skeleton(tube.points + 1e9, tube.radii, tube.edges), tmp_path / "far.csv")
    counts = []
    for src in (files / "tube.csv", tmp_path / "far.csv"):
        capfd.readouterr()
        assert main(["surface", str(src), "-o", str(tmp_path / "s.vtp"), "-q", "--json"]) == 0
        counts.append(json.loads(capfd.readouterr().out)["triangles"])
    assert counts[0] > 500 and abs(counts[1] - counts[0]) <= 0.02 * counts[0]


def test_quality_strict_fails_crossing_walls_like_mesh_strict(tmp_path, capfd):
    """quality --strict passed a mesh whose walls cross while mesh --strict failed it."""
    from tests.core.test_intersections import _two_tubes
    from tubemesh.vtkio.hexmesh import write_vtu
    write_vtu(_two_tubes([1.5, 0.0, 3.0], n_segments=4, length=4.0)[0], tmp_path / "two.vtu")
    assert main(["quality", str(tmp_path / "two.vtu"), "-q"]) == 0
    assert main(["quality", str(tmp_path / "two.vtu"), "-q", "--strict"]) == 1
    assert "Traceback" not in capfd.readouterr().err
