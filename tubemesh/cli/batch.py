"""`tubemesh batch INPUTS... -o OUTDIR`: many skeletons meshed as `tubemesh mesh` meshes one, serially
or on Dask distributed (tubemesh.batch), with OUTDIR/summary.csv and summary.json."""
from __future__ import annotations

import os
from pathlib import Path

from ..options import BatchOptions, BlockOptions, MeshOptions, ReadOptions, SurfaceOptions
from . import InputError, Progress, add_common, emit
from ._common import BLOCK_CLI, READ_CLI, SURFACE_CLI
from ._options import add_options, check_options, options_of
from .mesh import MESH_CLI


def register(subparsers):
    p = subparsers.add_parser(
        "batch", help="mesh many skeletons (serially or on Dask), one summary row per case",
        description="Each input skeleton -> OUTDIR/<stem>.vtu and OUTDIR/<stem>_boundary.vtu, as `tubemesh mesh` "
                    "writes them; OUTDIR/summary.csv and summary.json get one row per case (status, reason, "
                    "counts, quality, seconds). A failing case never stops the batch; the exit code is 0 only "
                    "if every case succeeded, else 1.",
        epilog="examples:\n  tubemesh batch 'cases/*.vtp' -o meshes --order 3 --workers 4\n"
               "  tubemesh batch manifest.csv -o meshes --scheduler tcp://10.0.0.1:8786 --resume\n"
               "  tubemesh batch 'aortas/*.vtp' -o meshes --order 3 --elements 2 --consistent")
    p.add_argument("inputs", nargs="+", metavar="INPUT",
                   help="skeleton files, glob patterns (quote them), or CSV/JSON manifests: a column/key 'input' "
                        "and optional per-case mesh options (order, elements, grading, ...)")
    p.add_argument("-o", "--output", required=True, help="output directory (created if missing)")
    where = p.add_mutually_exclusive_group()
    where.add_argument("--workers", type=int, default=os.cpu_count() or 1,
                       help="run on a Dask LocalCluster of N worker processes (default: the cores of this machine, "
                            f"{os.cpu_count()}); 1: one case after another in this process")
    where.add_argument("--scheduler", metavar="ADDRESS",
                       help="run on a running Dask scheduler (dask scheduler / dask worker ADDRESS, dask-jobqueue)")
    p.add_argument("--resume", action="store_true", help="skip the cases whose outputs and 'ok' summary row exist")
    add_options(p, BatchOptions, BATCH_CLI)
    add_batch_options(p)
    add_common(p)
    p.set_defaults(func=run)


#: the BatchOptions fields `tubemesh batch` takes
BATCH_CLI = ("consistent",)
#: the `tubemesh mesh` options a batch passes to every case, by spec (its --help order)
BATCH_OPTIONS = ((ReadOptions, READ_CLI), (SurfaceOptions, SURFACE_CLI), (BlockOptions, BLOCK_CLI),
                 (MeshOptions, MESH_CLI))


def add_batch_options(p):
    """The mesh options, generated from the specs as `tubemesh mesh` has them."""
    for spec, names in BATCH_OPTIONS:
        add_options(p, spec, names)
    p.add_argument("--strict", action="store_true", help="a case fails (nothing written) unless every element is "
                                                         "certified valid and the boundary does not cross itself")


def mesh_options(args) -> dict:
    """{field name: value} of the mesh options given (range-checked first: exit 2 naming the flag)."""
    out = {"strict": args.strict}
    for spec, names in BATCH_OPTIONS:
        check_options(args, spec, names)
        out.update(options_of(args, spec, names))
    return out


def client_of(args):
    """A Dask Client on --scheduler ADDRESS, or None (mesh_many then uses --workers)."""
    from ..batch import NO_DASK, dask_available
    if args.scheduler is None:
        return None
    if not dask_available():
        Progress.warning(f"{NO_DASK}; --scheduler ignored, the cases run one after another")
        return None
    from dask.distributed import Client
    try:
        return Client(args.scheduler, timeout="20s")
    except (OSError, TimeoutError) as exc:
        raise InputError(f"--scheduler {args.scheduler}: cannot connect ({exc})") from None


def run(args):
    from ..batch import mesh_many, print_report
    if args.workers < 1:
        raise InputError(f"--workers must be an integer >= 1, got {args.workers}")
    options = mesh_options(args)
    outdir = Path(args.output)
    client = client_of(args)
    try:
        rows = mesh_many(args.inputs, outdir, client=client, workers=args.workers, resume=args.resume,
                         report=None if args.quiet else print_report,
                         **options_of(args, BatchOptions, BATCH_CLI), **options)
    finally:
        if client is not None:
            client.close()
    failed = [r for r in rows if r["status"] != "ok"]
    for r in failed:              # even with --quiet: a failed case is never silent
        Progress.warning(f"case {r['case']} failed: {r['reason']}")
    summary = {"cases": len(rows), "ok": len(rows) - len(failed), "failed": len(failed),
               "summary": str(outdir / "summary.csv"), "elements": sum(r.get("elements") or 0 for r in rows)}
    if args.consistent:
        alone = [r["case"] for r in rows if r["status"] == "ok" and not r.get("joined")]
        for case in alone:        # a case outside its class's numbering is never silent either
            Progress.warning(f"case {case}: {next(r['cohort_note'] for r in rows if r['case'] == case)}")
        summary.update(classes=len({r["topology_class"] for r in rows if r.get("topology_class") not in (None, "")}),
                       joined=sum(bool(r.get("joined")) for r in rows), alone=len(alone))
    emit(summary, args.json)
    return 1 if failed else 0
