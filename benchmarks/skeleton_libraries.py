"""Our skeleton extraction vs the public skeletonisers, on the real vessel surfaces (issue 14).

For each surface case of `real_cases.REAL_CASES` (and the iliac label mask, the one input
kimimaro takes) every method runs with its default parameters:

* ours:     tubemesh.vtkio.extraction_io.extract_skeleton (default options);
* pygel3d:  local-separator skeleton of the mesh graph (graph.LS_skeleton, Baerentzen &
            Rotenberg 2021), on the surface with its open ends capped;
* skeletor: skeletonize.by_wavefront (waves=1, step_size=1) on the capped surface (trimesh);
            and "skeletor+contract": after skeletor.pre.contract (its documented pipeline);
* kimimaro: TEASAR on the label image (kimimaro.skeletonize, default teasar_params); label
            images only, so only the mask row; "kimimaro const=10": const 10 (mm) instead of
            the default 300 (made for nm-scale EM neurons).

Each cell: ends/junctions/cycles of the skeleton graph (degree 1 / degree >= 3 / E - V + C),
"ok" when that matches the expected anatomy (junctions None = not stated, not compared), the
share of skeleton points inside the closed surface (tubemesh.extraction.InsideTest; for the
image, the iso-surface our extraction contours), and seconds. Each method runs in a child
process with a time limit (--timeout). Not run by the test suite.

    OMP_NUM_THREADS=1 python benchmarks/skeleton_libraries.py [--only NAME ...] [--timeout 600]
"""
from __future__ import annotations

import argparse
import multiprocessing as mp
import sys
import time
from importlib import metadata
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from _common import CASES, print_table  # noqa: E402
from real_cases import REAL_CASES  # noqa: E402

METHODS = ("ours", "pygel3d", "skeletor", "skeletor+contract", "kimimaro", "kimimaro const=10")
MODULES = {"ours": "tubemesh", "pygel3d": "pygel3d", "skeletor": "skeletor", "skeletor+contract": "skeletor",
           "kimimaro": "kimimaro", "kimimaro const=10": "kimimaro"}
MASK = "iliac label mask"


def available(method: str) -> bool:
    try:
        __import__(MODULES[method])
        return True
    except Exception:  # noqa: BLE001 - any import failure means "not installed"
        return False


def version(method: str) -> str:
    try:
        return metadata.version(MODULES[method])
    except metadata.PackageNotFoundError:
        return "?"


# ------------------------------------------------------------------ graph measures
def topology(n_points: int, edges) -> tuple:
    """(ends, junctions, cycles) of the undirected graph: degree 1, degree >= 3, E - V + C
    (duplicate edges and self-loops dropped first; isolated points count as components)."""
    e = np.asarray(edges, np.int64).reshape(-1, 2)
    e = e[e[:, 0] != e[:, 1]]
    e = np.unique(np.sort(e, axis=1), axis=0)
    deg = np.bincount(e.ravel(), minlength=n_points)
    parent = np.arange(n_points)

    def find(i):
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    for a, b in e:
        ra, rb = find(a), find(b)
        if ra != rb:
            parent[ra] = rb
    used = deg > 0
    components = len({find(i) for i in range(n_points) if used[i]})
    return int((deg == 1).sum()), int((deg >= 3).sum()), int(len(e) - used.sum() + components)


def matches(found, expected) -> bool:
    return all(x is None or x == y for y, x in zip(found, expected))


# ------------------------------------------------------------------ inputs
def case_surface(name: str, path: Path, kind: str):
    """(vertices, faces) of the closed surface: the input with open ends capped, or for the
    image the iso-surface our extraction contours (default threshold)."""
    from tubemesh.extraction import cap_boundary_loops, clean_triangles
    from tubemesh.vtkio.surface_io import image_to_surface, polydata_to_triangles, read_image, read_surface
    poly = image_to_surface(read_image(path)) if kind == "image" else read_surface(path)
    v, f = polydata_to_triangles(poly)
    v, f = clean_triangles(v, f)[:2]
    vc, fc = cap_boundary_loops(v, f)[:2]
    return vc, fc


# ------------------------------------------------------------------ the methods (child process)
def run_ours(path, kind, v, f):
    from tubemesh.vtkio.extraction_io import extract_skeleton
    from tubemesh.vtkio.surface_io import read_image, read_surface
    data = read_image(path) if kind == "image" else read_surface(path)
    s = extract_skeleton(data, info={})
    return s.points, s.edges


def run_pygel3d(path, kind, v, f):
    from pygel3d import graph, hmesh
    m = hmesh.Manifold.from_triangles(v, f)
    s = graph.LS_skeleton(graph.from_mesh(m))
    nodes = list(s.nodes())
    index = {n: i for i, n in enumerate(nodes)}
    pos = np.asarray(s.positions())[nodes]
    edges = [(index[n], index[k]) for n in nodes for k in s.neighbors(n) if k in index and n < k]
    return pos, np.asarray(edges, np.int64).reshape(-1, 2)


def run_skeletor(path, kind, v, f, contract=False):
    import skeletor
    import trimesh
    mesh = trimesh.Trimesh(v, f, process=True)
    if contract:
        mesh = skeletor.pre.contract(mesh, progress=False)
    s = skeletor.skeletonize.by_wavefront(mesh, progress=False)
    return np.asarray(s.vertices, float), np.asarray(s.edges, np.int64)


def run_kimimaro(path, kind, v, f, teasar_params=None):
    if kind != "image":
        raise NotImplementedError("label images only")
    import kimimaro
    import SimpleITK as sitk
    img = sitk.ReadImage(str(path))
    labels = np.ascontiguousarray(sitk.GetArrayFromImage(img).transpose(2, 1, 0) > 0).astype(np.uint32)  # x, y, z
    spacing, origin = np.asarray(img.GetSpacing()), np.asarray(img.GetOrigin())
    direction = np.asarray(img.GetDirection()).reshape(3, 3)
    extra = {} if teasar_params is None else {"teasar_params": teasar_params}
    skels = kimimaro.skeletonize(labels, anisotropy=tuple(spacing), progress=False, parallel=1, **extra)
    pts, edges, n = [], [], 0
    for s in skels.values():
        pts.append(np.asarray(s.vertices, float) @ direction.T + origin)   # the frame read_image gives
        edges.append(np.asarray(s.edges, np.int64) + n)
        n += len(s.vertices)
    if not pts:
        return np.zeros((0, 3)), np.zeros((0, 2), np.int64)
    return np.vstack(pts), np.vstack(edges)


RUNNERS = {"ours": run_ours, "pygel3d": run_pygel3d, "skeletor": run_skeletor,
           "skeletor+contract": lambda *a: run_skeletor(*a, contract=True), "kimimaro": run_kimimaro,
           # the default const (300 physical units) is made for nm-scale EM neurons; 10 mm ~ a vessel diameter
           "kimimaro const=10": lambda *a: run_kimimaro(*a, teasar_params={"scale": 1.5, "const": 10})}


def _child(method, path, kind, v, f, queue):
    t = time.perf_counter()
    try:
        pts, edges = RUNNERS[method](path, kind, v, f)
        queue.put(("ok", pts, edges, time.perf_counter() - t))
    except Exception as exc:  # noqa: BLE001 - a failure is a result
        queue.put(("error", f"{type(exc).__name__}: {str(exc).splitlines()[0][:60] if str(exc) else ''}",
                   None, time.perf_counter() - t))


def measure(method, path, kind, v, f, inside, expected, timeout) -> str:
    """One table cell: 'e/j/c ok|WRONG, NN% in, S s' or why there is none."""
    if method.startswith("kimimaro") and kind != "image":
        return "n/a (label images)"
    if not available(method):
        return "not installed"
    queue = mp.Queue()
    p = mp.Process(target=_child, args=(method, path, kind, v, f, queue))
    t = time.perf_counter()
    p.start()
    try:
        status, a, b, seconds = queue.get(timeout=timeout)
    except Exception:  # noqa: BLE001 - queue.Empty: over the time limit
        p.kill()
        p.join()
        return f"> {timeout:.0f} s (stopped)"
    p.join()
    if status != "ok":
        return f"failed: {a} ({time.perf_counter() - t:.1f} s)"
    pts, edges = a, b
    if len(pts) == 0:
        return f"empty ({seconds:.1f} s)"
    found = topology(len(pts), edges)
    share = float(np.mean(inside(pts)))
    verdict = "ok" if matches(found, expected) else "WRONG"
    return f"{found[0]}/{found[1]}/{found[2]} {verdict}, {100 * share:.0f}% in, {seconds:.1f} s"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--only", nargs="*", help="case names (substring match) to run")
    ap.add_argument("--methods", nargs="*", default=list(METHODS), choices=METHODS)
    ap.add_argument("--timeout", type=float, default=600.0, help="seconds per method and case")
    args = ap.parse_args(argv)

    from tubemesh.extraction import InsideTest
    cases = [c for c in REAL_CASES if c[2] == "surface" or c[0] == MASK]
    if args.only:
        cases = [c for c in cases if any(o.lower() in c[0].lower() for o in args.only)]
    rows = []
    for name, rel, kind, expected, _ in cases:
        path = CASES / rel
        v, f = case_surface(name, path, kind)
        inside = InsideTest(v, f)
        exp = "/".join("?" if x is None else str(x) for x in expected)
        row = [name, f"{len(f)}", exp]
        for method in args.methods:
            cell = measure(method, path, kind, v, f, inside, expected, args.timeout)
            print(f"[bench] {name}: {method}: {cell}", file=sys.stderr, flush=True)
            row.append(cell)
        rows.append(row)
    print("versions: " + ", ".join(f"{m} {version(m) if available(m) else 'not installed'}" for m in args.methods))
    print_table(["case", "triangles", "expected e/j/c", *args.methods], rows)


if __name__ == "__main__":
    main()
