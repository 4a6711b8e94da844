"""Shared helpers of the FE accuracy and peer benchmarks (poisson_convergence.py, vs_peers.py).

Domains, meshing with a validity verdict (never raises), case paths, table printing and rate
fits. numpy + tubemesh only; mfem / gmsh / matplotlib are imported by the scripts that need them.
"""
from __future__ import annotations

import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
CASES = ROOT.parent / "shared" / "cases"


def parse_range(text, default=()):
    """'1-3,7' -> [1, 2, 3, 7] (the --cases / --n / --p syntax of the benchmark scripts);
    empty text -> list(default)."""
    if not text:
        return list(default)
    out = []
    for part in text.split(","):
        if "-" in part:
            a, b = part.split("-")
            out += list(range(int(a), int(b) + 1))
        else:
            out.append(int(part))
    return out
SYNTHAORTA = CASES / "synthaorta"
AORTA1_SKELETON = SYNTHAORTA / "aorta_001_skeleton.vtp"
ILIAC_CENTERLINE = CASES / "iliac_bifurcation_vmtk" / "aorta-centerline.vtp"
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

# Exact-solution cylinder: radius R, length L (3 skeleton segments, blocks about R long).
CYL_R, CYL_L, CYL_SEGMENTS = 1.0, 3.0, 3
# Curved tube: arc of a circle of radius TORUS_MAJOR in the xy plane, tube radius 1.
TORUS_MAJOR, TORUS_ANGLE, TORUS_SEGMENTS = 3.0, 0.5 * np.pi, 6


def have(module: str) -> bool:
    """True when `module` is importable (mfem.ser, gmsh, matplotlib)."""
    try:
        __import__(module)
        return True
    except Exception:  # noqa: BLE001 - any import failure means "not available"
        return False


# ------------------------------------------------------------------ domains
def arc_skeleton(major=TORUS_MAJOR, angle=TORUS_ANGLE, n_segments=TORUS_SEGMENTS, radius=1.0):
    """Skeleton along a circular arc in the xy plane (centre origin, major radius `major`)."""
    from tubemesh.skeleton import Skeleton
    phi = np.linspace(0.0, angle, n_segments + 1)
    pts = np.c_[major * np.cos(phi), major * np.sin(phi), np.zeros_like(phi)]
    e = np.c_[np.arange(n_segments), np.arange(1, n_segments + 1)]
    return Skeleton(pts, np.full(len(pts), float(radius)), e, name="arc")


def skeleton_of(domain: str):
    """Skeleton of a named domain, or None when its case file is absent.

    cylinder: straight tube (mesh on the exact CylinderSurface); torus: arc; y90: the Y
    bifurcation of tests/core/blockcases.py; aorta1: SynthAorta case 1; iliac: VMTK centerline.
    """
    from tubemesh.skeleton import straight_tube
    if domain == "cylinder":
        return straight_tube(CYL_SEGMENTS, CYL_L, CYL_R)
    if domain == "torus":
        return arc_skeleton()
    if domain == "y90":
        from tests.core.blockcases import y_bifurcation
        return y_bifurcation(90)
    path = {"aorta1": AORTA1_SKELETON, "iliac": ILIAC_CENTERLINE}.get(domain)
    if path is None:
        raise ValueError(f"unknown domain {domain!r}")
    if not path.exists():
        return None
    from tubemesh.vtkio.skeleton_io import read_skeleton
    return read_skeleton(str(path))


@dataclass
class MeshResult:
    """Outcome of meshing one (domain, order, elements); mesh is None when meshing failed."""

    domain: str
    order: int
    elements: int
    mesh: object = None
    n_invalid: int = -1
    min_scaled_jacobian: float = float("nan")
    volume: float = float("nan")
    seconds: float = float("nan")
    error: str = ""
    extra: dict = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return self.mesh is not None and self.n_invalid == 0

    @property
    def status(self) -> str:
        if self.mesh is None:
            return f"FAILED ({self.error})"
        return "valid" if self.n_invalid == 0 else f"INVALID ({self.n_invalid} elements)"


#: extra keywords of mesh_blocks for every benchmark mesh (e.g. {"quality_floor": 0.0})
MESH_OPTIONS = {}


def mesh_with_report(blocks, surface, order, elements):
    """mesh_blocks(...) -> (HexMesh, report dict); the report (validity fallback: blocks whose
    wall curvature was reduced, max wall offset from the surface) is {} on a mesher without it."""
    from tubemesh.mesher import mesh_blocks
    report = {}
    try:
        mesh = mesh_blocks(blocks, surface, order=order, elements=elements, report=report, **MESH_OPTIONS)
    except TypeError as e:
        if "report" not in str(e):
            raise
        mesh = mesh_blocks(blocks, surface, order=order, elements=elements)
    return mesh, report


def fallback_text(report: dict) -> str:
    """'-' or '<blocks> blk, off <max wall offset>' for the mesher's validity fallback."""
    nb = int(report.get("fallback_blocks", 0) or 0)
    if not nb and not report.get("straight_edges"):
        return "-"
    return f"{nb} blk, off {report.get('max_wall_offset', float('nan')):.2g}"


class Mesher:
    """Meshes a domain at (order, elements); block structure and surface built once per domain."""

    def __init__(self, domain: str):
        self.domain = domain
        self.skeleton = skeleton_of(domain)
        self._bs = self._surf = None
        self.setup_error = ""
        self.setup_seconds = 0.0

    @property
    def available(self) -> bool:
        return self.skeleton is not None

    def _setup(self):
        if self._bs is not None or self.setup_error:
            return
        from tubemesh import pipeline
        t = time.perf_counter()
        try:
            if self.domain == "cylinder":
                from tubemesh.surface import CylinderSurface
                self._surf = CylinderSurface(CYL_R)
            else:
                self._surf = pipeline.convolution_surface(self.skeleton)
            self._bs = pipeline.block_structure(self.skeleton, self._surf)
        except Exception as e:  # noqa: BLE001 - reported, never raised
            self.setup_error = f"{type(e).__name__}: {e}"
        self.setup_seconds = time.perf_counter() - t

    @property
    def surface(self):
        self._setup()
        return self._surf

    @property
    def blocks(self):
        self._setup()
        return self._bs

    def mesh(self, order: int, elements: int) -> MeshResult:
        """Mesh + validity (tubemesh.quality) + Gauss volume; exceptions become res.error."""
        from tubemesh.quality import element_quality, element_volumes
        res = MeshResult(self.domain, int(order), int(elements))
        self._setup()
        if self.setup_error:
            res.error = self.setup_error
            return res
        t = time.perf_counter()
        try:
            mesh, res.extra = mesh_with_report(self._bs, self._surf, order, elements)
        except Exception as e:  # noqa: BLE001
            res.error = f"{type(e).__name__}: {str(e)[:200]}"
            return res
        res.seconds = time.perf_counter() - t
        q = element_quality(mesh)
        res.mesh, res.n_invalid = mesh, q.n_invalid
        res.min_scaled_jacobian = float(q.scaled_jacobian.min())
        res.volume = float(element_volumes(mesh).sum())
        return res


def write_vtu_for_mfem(mesh, path):
    """VTU of a HexMesh that MFEM reads: tubemesh's grid, raw appended data without compression.

    MFEM 4.10's VTU reader fails ("Error uncompressing") on some zlib-compressed files that
    tubemesh.vtkio.hexmesh.write_vtu writes (VTK's default 32 KiB blocks; e.g. the order-3
    cylinder at n = 4); uncompressed files always read.
    """
    from vtkmodules.vtkIOXML import vtkXMLUnstructuredGridWriter

    from tubemesh.vtkio.hexmesh import hexmesh_to_vtk
    w = vtkXMLUnstructuredGridWriter()
    w.SetInputData(hexmesh_to_vtk(mesh))
    w.SetFileName(str(path))
    w.SetCompressorTypeToNone()
    w.SetHeaderTypeToUInt64()
    w.SetDataModeToAppended()
    w.EncodeAppendedDataOff()
    if w.Write() != 1:
        raise OSError(f"could not write {path}")
    return path


def boundary_face_points(mesh, face, uv):
    """Points of boundary faces of an order-p HexMesh at face parameters.

    face: (m,) int rows of mesh.boundary_faces; uv: (m, 2) in [0, 1]^2 (u along the face's i
    nodes, v along j). Returns (m, 3), each face's Lagrange map at its own (u, v).
    """
    from tubemesh.lagrange import equispaced_nodes, lagrange_basis
    p = int(mesh.order)
    X = mesh.points[np.asarray(mesh.boundary_faces)[face]].reshape(-1, p + 1, p + 1, 3)   # (m, j, i, 3)
    pu = lagrange_basis(equispaced_nodes(p), uv[:, 0])
    pv = lagrange_basis(equispaced_nodes(p), uv[:, 1])
    return np.einsum("mi,mj,mjix->mx", pu, pv, X)


def boundary_triangles(mesh, subdivisions):
    """Closed triangulation of the boundary of an order-p HexMesh (wall and caps).

    Each boundary face is evaluated with its Lagrange map at (s + 1)^2 equispaced points,
    s = subdivisions, and split into 2 s^2 triangles (normal i x j, outward); points shared
    between faces are merged. Returns verts (nv, 3), tris (nt, 3) int, tri_face (nt,) int (the
    boundary face of each triangle, so mesh.boundary_ids[tri_face] is its tag) and tri_uv
    (nt, 3, 2) (the face parameters of its three corners, for curving edge midpoints).
    """
    from tubemesh.lagrange import equispaced_nodes, lagrange_basis
    p, m = int(mesh.order), int(subdivisions)
    phi = lagrange_basis(equispaced_nodes(p), np.linspace(0.0, 1.0, m + 1))         # (m+1, p+1)
    X = mesh.points[np.asarray(mesh.boundary_faces)].reshape(-1, p + 1, p + 1, 3)   # (nf, j, i, 3)
    S = np.einsum("ai,bj,fjix->fbax", phi, phi, X, optimize=True).reshape(-1, 3)    # (nf (m+1)^2, 3)
    g = np.arange((m + 1) ** 2).reshape(m + 1, m + 1)                                # [b (j), a (i)]
    q00, q10, q11, q01 = g[:-1, :-1].ravel(), g[:-1, 1:].ravel(), g[1:, 1:].ravel(), g[1:, :-1].ravel()
    local = np.r_[np.c_[q00, q10, q11], np.c_[q00, q11, q01]]                        # (2 m^2, 3)
    nf = len(mesh.boundary_faces)
    tris = (local[None] + (np.arange(nf) * (m + 1) ** 2)[:, None, None]).reshape(-1, 3)
    tri_face = np.repeat(np.arange(nf), len(local))
    uv = np.c_[(g.ravel() % (m + 1)), (g.ravel() // (m + 1))] / m                    # (grid point) -> (u, v)
    tri_uv = np.broadcast_to(uv[local], (nf,) + local.shape + (2,)).reshape(-1, 3, 2)
    tol = 1e-9 * float(np.ptp(S, axis=0).max())
    _, first, inv = np.unique(np.round(S / tol).astype(np.int64), axis=0, return_index=True, return_inverse=True)
    return S[first], inv.ravel()[tris], tri_face, tri_uv


# ------------------------------------------------------------------ analysis / output
def segment_distance(x, a, b):
    """Distance of points x to segments a-b, all (..., 3) arrays broadcast together: (...)."""
    ab = b - a
    w = x - a
    t = np.clip(np.sum(w * ab, axis=-1) / np.maximum(np.sum(ab * ab, axis=-1), 1e-300), 0.0, 1.0)
    return np.linalg.norm(w - t[..., None] * ab, axis=-1)


def fit_rate(x, y, last: int = 3) -> float:
    """Slope of log y against log x over the last `last` finite positive points (NaN if < 2)."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    m = np.isfinite(x) & np.isfinite(y) & (x > 0) & (y > 0)
    x, y = x[m][-last:], y[m][-last:]
    if len(x) < 2 or np.ptp(np.log(x)) == 0:
        return float("nan")
    return float(np.polyfit(np.log(x), np.log(y), 1)[0])


def loglog_at(x, y, x0: float) -> float:
    """log-log interpolation of y(x) at x0 inside the sampled range (NaN outside)."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    m = np.isfinite(y) & (y > 0)
    x, y = x[m], y[m]
    if len(x) < 2 or not (x.min() <= x0 <= x.max()):
        return float("nan")
    o = np.argsort(x)
    return float(np.exp(np.interp(np.log(x0), np.log(x[o]), np.log(y[o]))))


def fmt(v, spec: str = ".3e") -> str:
    if isinstance(v, str):
        return v
    if v is None or (isinstance(v, float) and not np.isfinite(v)):
        return "-"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    return format(float(v), spec)


def print_table(headers, rows, out=None):
    """Plain fixed-width table (also valid Markdown) on `out` (default: the current sys.stdout)."""
    out = out or sys.stdout
    cells = [[fmt(c) for c in r] for r in rows]
    w = [max(len(h), *(len(r[i]) for r in cells)) if cells else len(h) for i, h in enumerate(headers)]
    line = lambda r: "| " + " | ".join(s.rjust(w[i]) for i, s in enumerate(r)) + " |"  # noqa: E731
    print(line(headers), file=out)
    print("|" + "|".join("-" * (x + 2) for x in w) + "|", file=out)
    for r in cells:
        print(line(r), file=out)
    out.flush()


def warn(msg: str):
    print(f"[bench] {msg}", file=sys.stderr, flush=True)

