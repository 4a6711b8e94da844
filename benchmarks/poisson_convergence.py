"""FE accuracy of tubemesh meshes (paper §4.2, Fig. 24): Poisson -Δu = 1 solved with MFEM.

    pip install -e .[fem]            # MFEM's python package `mfem` (reads our VTU as curved geometry)
    python benchmarks/poisson_convergence.py [--domains cylinder torus y90 aorta1]
        [--orders 1 2 3 4] [--elements 1 2 3 4] [--max-dofs 120000] [--out DIR] [--quick]

For every domain, order p (H1 elements of order p on an order-p mesh, isoparametric) and
elements per block n: mesh with tubemesh, check validity with tubemesh.quality (invalid meshes
are flagged and not solved), write the VTU (VTK_LAGRANGE_HEXAHEDRON), read it with
``mfem.ser.Mesh(path, 1, 1)``, solve with CG + symmetric Gauss-Seidel (rel. tol 1e-12) and
measure the energy E_h = ∫|∇u_h|² = u^T A u (also ∫u_h, equal to E_h when u = 0 on the whole
boundary: a check of the solve).

Domains
- cylinder: straight tube of radius R = 1, length 3 on the exact CylinderSurface, exact solution
  u = (R² - r²)/4 prescribed (interpolated) on the whole boundary (u = 0 on the wall);
  E = π L R⁴ / 8. L2 and H1-seminorm errors against u; expected rates h^(p+1), h^p, and h^(2p)
  for the energy: the wall interpolates the surface at each element's Gauss-Lobatto points, so
  the geometric error of the energy is O(h^(2p)) too (with the nodes projected instead it would
  be O(h^(p+1)), O(h^(p+2)) for even p, and cap the energy rate at odd p).
- torus: arc skeleton (major radius 3, 90°, radius 1) through the pipeline (convolution surface).
- y90: Y bifurcation (tests/core/blockcases.py y_bifurcation(90)).
- aorta1: SynthAorta case 1 (skipped when the case data are absent).
For the last three u = 0 on all of ∂Ω and the error is |E_h - E_ref| / E_ref with E_ref the
energy of an overkill mesh (--ref-order, --ref-elements per domain; default order max(orders)+1 up to 4
at the largest n that fits in --ref-max-dofs).

The "fallback" column is the mesher's validity fallback (blocks whose wall curvature was reduced
to make every element valid, and the largest wall-node offset from the surface): such meshes
are valid but no longer interpolate the surface there, which caps their geometric convergence.

Output: one table per domain (DOF, elements, E_h, relative energy error, L2/H1 errors for the
cylinder, seconds), fitted rates in h (slope over the last 3 refinements, h ~ 1/n) and in DOF,
checks "energy error falls with p at fixed n" and "at equal DOF the higher order wins"
(log-log interpolation), a PNG of error vs DOF (when matplotlib imports) and results.json.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import (  # noqa: E402
    CYL_L,
    CYL_R,
    Mesher,
    fallback_text,
    fit_rate,
    fmt,
    have,
    loglog_at,
    print_table,
    warn,
    write_vtu_for_mfem,
)

DOMAINS = ("cylinder", "torus", "y90", "aorta1")
EXACT_ENERGY = math.pi * CYL_L * CYL_R ** 4 / 8.0


# ------------------------------------------------------------------ MFEM
def _exact_coefficients(mfem):
    """(u, grad u) of the cylinder as MFEM coefficients (numba-compiled when available)."""
    R2 = CYL_R ** 2
    try:
        @mfem.jit.scalar
        def u(x):
            return (R2 - x[0] * x[0] - x[1] * x[1]) / 4.0

        @mfem.jit.vector(shape=(3,))
        def gu(x):
            return np.array([-x[0] / 2.0, -x[1] / 2.0, 0.0])
        return u, gu
    except Exception:  # noqa: BLE001 - numba missing: slow Python callbacks
        class U(mfem.PyCoefficient):
            def EvalValue(self, x):
                return (R2 - x[0] ** 2 - x[1] ** 2) / 4.0

        class GU(mfem.VectorPyCoefficient):
            def __init__(self):
                super().__init__(3)

            def EvalValue(self, x):
                return (-x[0] / 2.0, -x[1] / 2.0, 0.0)
        return U(), GU()


def solve_poisson(vtu_path, order: int, exact: bool = False, max_iter: int = 20000) -> dict:
    """Solve -Δu = 1 on the mesh in vtu_path with H1 order `order`.

    exact=False: u = 0 on the whole boundary. exact=True: the cylinder's u = (R² - r²)/4 on the
    boundary; L2 and H1-seminorm errors are returned too.
    Returns {"dofs", "energy" (u^T A u), "integral" (∫u_h), "l2", "h1", "iterations",
    "converged", "seconds"}.
    """
    import mfem.ser as mfem
    t0 = time.perf_counter()
    mesh = mfem.Mesh(str(vtu_path), 1, 1)
    fec = mfem.H1_FECollection(int(order), mesh.Dimension())
    fes = mfem.FiniteElementSpace(mesh, fec)
    bdr = mfem.intArray([1] * max(1, mesh.bdr_attributes.Max()))
    ess = mfem.intArray()
    fes.GetEssentialTrueDofs(bdr, ess)
    one = mfem.ConstantCoefficient(1.0)
    b = mfem.LinearForm(fes)
    b.AddDomainIntegrator(mfem.DomainLFIntegrator(one))
    b.Assemble()
    x = mfem.GridFunction(fes)
    x.Assign(0.0)
    u_ex = gu_ex = None
    if exact:
        u_ex, gu_ex = _exact_coefficients(mfem)
        x.ProjectBdrCoefficient(u_ex, bdr)
    a = mfem.BilinearForm(fes)
    a.AddDomainIntegrator(mfem.DiffusionIntegrator(one))
    a.Assemble()
    a.Finalize()
    K = mfem.SparseMatrix(a.SpMat())          # unconstrained stiffness, for u^T K u
    load = mfem.Vector(b)                     # FormLinearSystem eliminates into b's storage
    A, B, X = mfem.OperatorPtr(), mfem.Vector(), mfem.Vector()
    a.FormLinearSystem(ess, x, b, A, X, B)
    AA = mfem.OperatorHandle2SparseMatrix(A)
    t1 = time.perf_counter()
    cg = mfem.CGSolver()
    cg.SetRelTol(1e-12)
    cg.SetAbsTol(0.0)
    cg.SetMaxIter(max_iter)
    cg.SetPrintLevel(-1)
    prec = mfem.GSSmoother(AA)
    cg.SetPreconditioner(prec)
    cg.SetOperator(AA)
    cg.Mult(B, X)
    a.RecoverFEMSolution(X, b, x)
    t2 = time.perf_counter()
    out = {"dofs": int(fes.GetTrueVSize()), "energy": float(K.InnerProduct(x, x)),
           "integral": float(load * x), "iterations": int(cg.GetNumIterations()),
           "converged": bool(cg.GetConverged()), "l2": float("nan"), "h1": float("nan")}
    if exact:
        out["l2"] = float(x.ComputeL2Error(u_ex))
        out["h1"] = float(x.ComputeGradError(gu_ex))
    out["seconds_assemble"] = t1 - t0
    out["seconds_solve"] = t2 - t1
    out["seconds"] = time.perf_counter() - t0
    return out


def estimate_dofs(mesher: Mesher, order: int, elements: int) -> int:
    """H1 DOF count of a conforming order-p mesh with n^3 elements per block (vertices, edges,
    faces, cells of the block structure counted as in a structured grid)."""
    bs = mesher.blocks
    if bs is None:
        return 0
    m = int(order) * int(elements)
    nv, nb = bs.n_vertices, bs.n_blocks
    ne = len(bs.edge_topology[0])
    nf = len(bs.face_topology[0])
    return nv + ne * (m - 1) + nf * (m - 1) ** 2 + nb * (m - 1) ** 3


# ------------------------------------------------------------------ study
def run_case(mesher: Mesher, order: int, n: int, workdir: str, exact: bool) -> dict:
    row = {"domain": mesher.domain, "order": order, "elements_per_block": n}
    res = mesher.mesh(order, n)
    row.update(status=res.status, mesh_seconds=res.seconds, volume=res.volume,
               min_scaled_jacobian=res.min_scaled_jacobian, fallback=fallback_text(res.extra))
    if res.mesh is not None:
        row["elements"] = int(res.mesh.n_cells)
        row["nodes"] = int(res.mesh.n_points)
    if not res.ok:
        warn(f"{mesher.domain} p={order} n={n}: {res.status}; not solved")
        return row
    path = os.path.join(workdir, f"{mesher.domain}_p{order}_n{n}.vtu")
    write_vtu_for_mfem(res.mesh, path)
    try:
        row.update(solve_poisson(path, order, exact=exact))
    except Exception as e:  # noqa: BLE001 - a failed solve is reported, the study goes on
        row["status"] = f"SOLVE FAILED ({type(e).__name__}: {e})"
        warn(f"{mesher.domain} p={order} n={n}: {row['status']}")
    finally:
        os.remove(path)
    if "converged" in row and not row["converged"]:
        row["status"] = f"CG not converged ({row['iterations']} it)"
    return row


def reference_energy(mesher, args, workdir) -> dict:
    """Overkill energy for a domain without exact solution.

    --ref-order/--ref-elements when given; else the largest n (up to max(elements) + 1) at order
    max(orders) + 1, or max(orders), whose mesh fits in --ref-max-dofs (orders beyond
    MAX_CERTIFIED_ORDER left out: such a mesh is never certified, so never solved).
    """
    from tubemesh.validity import MAX_CERTIFIED_ORDER
    top = max(args.orders)
    if args.ref_order and args.ref_elements:
        p, n = args.ref_order, args.ref_elements
    else:
        cands = [(n, q) for n in range(max(args.elements) + 1, 0, -1)
                 for q in ([args.ref_order] if args.ref_order else
                           [q for q in (top + 1, top) if q <= MAX_CERTIFIED_ORDER] or [top])
                 if estimate_dofs(mesher, q, n) <= args.ref_max_dofs]
        n, p = cands[0] if cands else (1, args.ref_order or top + 1)
    row = run_case(mesher, p, n, workdir, exact=False)
    row["reference"] = True
    return row


def study(domain: str, args, workdir: str) -> dict:
    mesher = Mesher(domain)
    if not mesher.available:
        warn(f"{domain}: case data not found; skipped")
        return {"domain": domain, "skipped": "case data not found"}
    exact = domain == "cylinder"
    rows = []
    for p in args.orders:
        for n in args.elements:
            est = estimate_dofs(mesher, p, n)
            if mesher.setup_error:
                rows.append({"domain": domain, "order": p, "elements_per_block": n,
                             "status": f"FAILED ({mesher.setup_error})"})
                break
            if est > args.max_dofs:
                rows.append({"domain": domain, "order": p, "elements_per_block": n, "dofs": est,
                             "status": f"skipped (~{est} DOF > --max-dofs)"})
                continue
            rows.append(run_case(mesher, p, n, workdir, exact))
            r = rows[-1]
            print(f"  {domain} p={p} n={n}: {r.get('status')} DOF={r.get('dofs', '-')} "
                  f"E={fmt(r.get('energy', float('nan')), '.10g')} {fmt(r.get('seconds', float('nan')), '.2f')} s",
                  flush=True)
    out = {"domain": domain, "rows": rows, "exact": exact,
           "blocks": mesher.blocks.n_blocks if mesher.blocks is not None else None}
    if exact:
        out["reference_energy"] = EXACT_ENERGY
        out["reference"] = "exact: pi L R^4 / 8"
    else:
        ref = reference_energy(mesher, args, workdir)
        print(f"  {domain} reference p={ref['order']} n={ref['elements_per_block']}: {ref.get('status')} "
              f"DOF={ref.get('dofs', '-')} E={fmt(ref.get('energy', float('nan')), '.12g')}", flush=True)
        out["reference_row"] = ref
        out["reference_energy"] = ref.get("energy", float("nan")) if ref.get("status") == "valid" else float("nan")
        out["reference"] = f"overkill p={ref['order']} n={ref['elements_per_block']} ({ref.get('dofs', '?')} DOF)"
    Eref = out["reference_energy"]
    Vref = math.pi * CYL_R ** 2 * CYL_L if exact else out["reference_row"].get("volume", float("nan"))
    out["reference_volume"] = Vref
    for r in rows:
        if "energy" in r and np.isfinite(Eref):
            r["energy_error"] = abs(r["energy"] - Eref) / Eref
        if np.isfinite(r.get("volume", float("nan"))) and np.isfinite(Vref):
            r["volume_error"] = abs(r["volume"] - Vref) / Vref
    out["rates"] = rates(rows, exact)
    return out


def rates(rows, exact) -> dict:
    """Per order: fitted slopes vs n (h-rates, sign flipped) and vs DOF, over the last 3 points."""
    out = {}
    keys = ["energy_error", "volume_error"] + (["l2", "h1"] if exact else [])
    for p in sorted({r["order"] for r in rows}):
        rr = [r for r in rows if r["order"] == p and "energy" in r and r.get("status") == "valid"]
        n = [r["elements_per_block"] for r in rr]
        d = [r["dofs"] for r in rr]
        out[p] = {}
        for k in keys:
            y = [r.get(k, float("nan")) for r in rr]
            out[p][k] = {"h_rate": -fit_rate(n, y), "dof_slope": fit_rate(d, y), "points": len(rr)}
    return out


def checks(res) -> list:
    """(text, passed) pairs: error falls with p at fixed n; higher order wins at equal DOF."""
    rows = [r for r in res["rows"] if "energy_error" in r and r.get("status") == "valid"]
    msgs = []
    ns = sorted({r["elements_per_block"] for r in rows})
    for n in ns:
        e = [(r["order"], r["energy_error"]) for r in sorted(rows, key=lambda r: r["order"])
             if r["elements_per_block"] == n]
        if len(e) >= 2:
            ok = all(b[1] < a[1] for a, b in zip(e, e[1:]))
            seq = ", ".join("p%d %.1e" % (p, v) for p, v in e)
            msgs.append((f"n={n}: energy error falls with p ({seq})", ok))
    orders = sorted({r["order"] for r in rows})
    for p, q in zip(orders, orders[1:]):
        a = [r for r in rows if r["order"] == p]
        b = [r for r in rows if r["order"] == q]
        lo = max(min(r["dofs"] for r in a), min(r["dofs"] for r in b))
        hi = min(max(r["dofs"] for r in a), max(r["dofs"] for r in b))
        if lo > hi:
            continue
        d0 = math.sqrt(lo * hi)
        ea = loglog_at([r["dofs"] for r in a], [r["energy_error"] for r in a], d0)
        eb = loglog_at([r["dofs"] for r in b], [r["energy_error"] for r in b], d0)
        if np.isfinite(ea) and np.isfinite(eb):
            msgs.append((f"at {d0:.0f} DOF: p{q} {eb:.2e} vs p{p} {ea:.2e} (ratio {ea / eb:.3g})", eb < ea))
    return msgs


def report(res, out=None):
    out = out or sys.stdout
    d = res["domain"]
    if "skipped" in res:
        print(f"\n## {d}: skipped ({res['skipped']})", file=out)
        return
    print(f"\n## {d} ({res['blocks']} blocks; reference: {res['reference']}, E_ref = "
          f"{fmt(res['reference_energy'], '.12g')})", file=out)
    exact = res["exact"]
    headers = ["p", "n", "elements", "DOF", "E_h", "|E_h-E|/E", "|E_h-∫u_h|/E", "vol err"]
    if exact:
        headers += ["L2 error", "H1 semi error"]
    headers += ["CG it", "mesh s", "solve s", "fallback", "status"]
    rows = []
    for r in res["rows"]:
        E = r.get("energy", float("nan"))
        chk = abs(E - r["integral"]) / abs(E) if "integral" in r and E else float("nan")
        row = [r["order"], r["elements_per_block"], r.get("elements", "-"), r.get("dofs", "-"),
               fmt(E, ".10g"), r.get("energy_error", float("nan")), chk, r.get("volume_error", float("nan"))]
        if exact:
            row += [r.get("l2", float("nan")), r.get("h1", float("nan"))]
        row += [r.get("iterations", "-"), fmt(r.get("mesh_seconds", float("nan")), ".2f"),
                fmt(r.get("seconds", float("nan")), ".2f"), r.get("fallback", "-"),
                r.get("status", "").splitlines()[0][:48]]
        rows.append(row)
    print_table(headers, rows, out)
    keys = ["energy_error", "volume_error"] + (["l2", "h1"] if exact else [])
    # volume: the Gauss-Lobatto wall (mesh_blocks' default) integrates like the Gauss-Lobatto
    # rule, h^(2p); nodes projected (wall_nodes="equispaced") give h^(p+1), h^(p+2) for even p
    expect = {"energy_error": "2p", "volume_error": "2p", "l2": "p+1", "h1": "p"}
    theory = {"energy_error": lambda p: 2 * p, "volume_error": lambda p: 2 * p,
              "l2": lambda p: p + 1, "h1": lambda p: p}
    print("\nfitted rates in h (h ~ 1/n, last 3 refinements; DOF slope in brackets):", file=out)
    rr = []
    for p, v in res["rates"].items():
        rr.append([p] + [f"{fmt(v[k]['h_rate'], '.2f')} ({fmt(v[k]['dof_slope'], '.2f')})" for k in keys]
                  + [" / ".join(str(theory[k](p)) for k in keys)])
    print_table(["p"] + [f"{k} rate" for k in keys] + ["theory " + " / ".join(expect[k] for k in keys)], rr, out)
    for text, ok in checks(res):
        print(f"  [{'PASS' if ok else 'FAIL'}] {text}", file=out)


def plot(results, path):
    if not have("matplotlib"):
        warn("matplotlib not importable; no plot")
        return None
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    res = [r for r in results if "rows" in r]
    if not res:
        return None
    fig, axes = plt.subplots(1, len(res), figsize=(4.2 * len(res), 3.8), squeeze=False)
    for ax, r in zip(axes[0], res):
        for p in sorted({x["order"] for x in r["rows"]}):
            pts = sorted((x["dofs"], x["energy_error"]) for x in r["rows"]
                         if x["order"] == p and "energy_error" in x and x.get("status") == "valid")
            if pts:
                ax.loglog(*zip(*pts), "o-", label=f"p = {p}")
        ax.set_title(r["domain"])
        ax.set_xlabel("DOF")
        ax.grid(True, which="both", alpha=0.3)
    axes[0][0].set_ylabel("|E_h - E_ref| / E_ref")
    axes[0][0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--domains", nargs="+", default=list(DOMAINS), choices=DOMAINS)
    ap.add_argument("--orders", nargs="+", type=int, default=[1, 2, 3, 4],
                    help="orders p (beyond tubemesh.validity.MAX_CERTIFIED_ORDER no mesh is certified, so none is solved)")
    ap.add_argument("--elements", nargs="+", type=int, default=[1, 2, 3, 4])
    ap.add_argument("--max-dofs", type=int, default=60_000, help="skip study meshes with more DOF")
    ap.add_argument("--ref-order", type=int, default=0, help="overkill order (default max(orders) + 1)")
    ap.add_argument("--ref-elements", type=int, default=0, help="overkill elements per block (default: fit)")
    ap.add_argument("--ref-max-dofs", type=int, default=200_000)
    ap.add_argument("--out", default=None, help="directory for PNG + results.json (default: a temp dir)")
    ap.add_argument("--quick", action="store_true", help="smallest configuration (smoke test)")
    ap.add_argument("--quality-floor", type=float, default=None,
                    help="mesh_blocks quality_floor (default the mesher's 0.05; 0 = validity only, "
                         "the least wall softened by the fallback)")
    args = ap.parse_args(argv)
    if args.quality_floor is not None:
        import _common
        _common.MESH_OPTIONS["quality_floor"] = args.quality_floor
    if args.quick:
        args.domains, args.orders, args.elements = ["cylinder"], [1, 2], [1, 2]
    if not have("mfem.ser"):
        print("mfem is not importable: pip install -e .[fem]", file=sys.stderr)
        return 2
    out_dir = Path(args.out or tempfile.mkdtemp(prefix="poisson_"))
    out_dir.mkdir(parents=True, exist_ok=True)
    results = []
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as work:
        for d in args.domains:
            print(f"[{d}]", flush=True)
            results.append(study(d, args, work))
    for r in results:
        report(r)
    png = plot(results, out_dir / "poisson_convergence.png")
    with open(out_dir / "results.json", "w") as f:
        json.dump(results, f, indent=1, default=lambda o: o.item() if hasattr(o, "item") else str(o))
    print(f"\nplot: {png}\nresults: {out_dir / 'results.json'}\ntotal {time.perf_counter() - t0:.1f} s")
    return 0 if results else 1


if __name__ == "__main__":
    sys.exit(main())
