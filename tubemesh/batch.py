"""Batches: many skeletons meshed as `tubemesh mesh` meshes one, one task per case, serially or on
Dask distributed (optional extra `tubemesh[batch]`), with a summary row per case.

Each case reads one skeleton file and writes ``OUTDIR/<stem>.vtu`` and ``OUTDIR/<stem>_boundary.vtu``
atomically (tubemesh.safety.atomic_outputs), through the very code of `tubemesh mesh`
(tubemesh.cli.mesh.mesh_summary) and its option parser, so a case's options and its one-line
refusal are those of the single command. A failing case never stops the batch: its row has
status "failed" and the reason. ``OUTDIR/summary.csv`` and ``OUTDIR/summary.json`` are rewritten
(atomically) after every finished case, so `resume=True` after an interruption skips every case
whose outputs and "ok" row exist. Nothing here imports VTK or Dask at import time.
"""
from __future__ import annotations

import argparse
import contextlib
import csv
import functools
import glob
import io
import json
import os
import sys
import time
from collections import Counter
from pathlib import Path

from .allocator import keep_freed_memory
from .options import BatchOptions
from .safety import InputError, atomic_outputs, check_writable_dir, one_line

#: summary columns, in this order (a row may lack the counts: a failed case)
COLUMNS = ("case", "input", "status", "reason", "output", "boundary", "blocks", "elements", "nodes", "order",
           "min_scaled_jacobian", "invalid_elements", "certified_valid", "uncertain", "wall_self_intersections",
           "wall_deviation_max_relative", "block_retries", "seconds")
#: the further columns of a --consistent batch: the case's topology class (1, 2, ... in input
#: order), whether it joined it (its cells are the class's), why not, and its cells' SHA-1
COHORT_COLUMNS = ("topology_class", "joined", "cohort_note", "cells_sha1")
SUMMARY_FILES = ("summary.csv", "summary.json")
NO_DASK = "dask.distributed is not installed (pip install 'tubemesh[batch]')"


# ------------------------------------------------------------------ inputs
def expand_inputs(inputs) -> list:
    """Cases [{"input": path, <option>: value, ...}] of the INPUTS: skeleton files, glob patterns
    (sorted matches), CSV / JSON manifests (see read_manifest), or case dicts as they are.
    Refuses (InputError) a pattern that matches nothing and a missing file."""
    cases = []
    for item in inputs:
        if isinstance(item, dict):
            cases.append(dict(item))
            continue
        paths = sorted(glob.glob(str(item))) if glob.has_magic(str(item)) else [str(item)]
        if not paths:
            raise InputError(f"{item}: the pattern matches no file")
        for path in paths:
            manifest = read_manifest(path)
            cases.extend(manifest if manifest is not None else [{"input": path}])
    return cases


def read_manifest(path) -> list | None:
    """The cases of a manifest, or None if the file is a skeleton (or missing: the case reports it).

    CSV manifest: a header with a column ``input`` (a skeleton CSV starts x,y,z,radius), one case a
    row; JSON manifest: a list of objects with key ``input`` (or {"cases": [...]}; a skeleton JSON is
    an object with points, radii, edges). Other columns / keys are per-case options (the mesh
    option names, e.g. order, elements, grading). Relative inputs are relative to the manifest."""
    path = Path(path)
    if path.suffix.lower() not in (".csv", ".json") or not path.is_file():
        return None
    text = path.read_text()
    if path.suffix.lower() == ".csv":
        rows = list(csv.DictReader(io.StringIO(text)))
        header = next(csv.reader(io.StringIO(text)), [])
        if "input" not in [h.strip() for h in header]:
            return None
        rows = [{k.strip(): v.strip() for k, v in r.items() if k and v is not None and v.strip()} for r in rows]
    else:
        try:
            data = json.loads(text)
        except json.JSONDecodeError:
            return None                   # the case's reader says why
        data = data.get("cases") if isinstance(data, dict) else data
        if not isinstance(data, list) or not any(isinstance(row, dict) and "input" in row for row in data):
            return None                   # not a manifest: a (bad) skeleton, its case says why
        rows = data
    for k, row in enumerate(rows, 1):
        if not isinstance(row, dict) or not row.get("input"):
            raise InputError(f"{path}: case {k} has no input")
        row["input"] = str(path.parent / row["input"]) if not Path(row["input"]).is_absolute() else row["input"]
    return rows


def case_names(cases) -> list:
    """Each case's name: its input's stem (the output files' stem); refuses two cases of one name."""
    names = [Path(c["input"]).stem for c in cases]
    seen = {}
    for name, case in zip(names, cases):
        if name in seen:
            raise InputError(f"{case['input']} and {seen[name]}: two cases named {name!r} would write the "
                             "same output files; rename one")
        seen[name] = case["input"]
    return names


# ------------------------------------------------------------------ one case
class _RefusingParser(argparse.ArgumentParser):
    """The mesh parser in a task: a bad option value is an InputError (a failed row), not an exit."""

    def error(self, message):
        raise InputError(message)


@functools.lru_cache(maxsize=None)
def mesh_parser() -> tuple:
    """(root parser, its `mesh` subparser): `tubemesh mesh`'s arguments, raising InputError
    instead of exiting."""
    from .cli import mesh
    root = _RefusingParser(prog="tubemesh")
    subparsers = root.add_subparsers(dest="command", parser_class=_RefusingParser)
    mesh.register(subparsers)
    return root, subparsers.choices["mesh"]


def options_argv(options: dict) -> list:
    """`tubemesh mesh` arguments of {dest: value} options (dest: the option's field name, e.g.
    order, elements, grading_kind, or its flag without dashes, e.g. grading-kind). A switch takes
    a bool (or "true"/"false" from a manifest); --elements takes N, "N1 N2 N3" or a sequence."""
    actions = {a.dest: a for a in mesh_parser()[1]._actions}
    argv = []
    for key, value in options.items():
        action = actions.get(str(key).replace("-", "_"))
        if action is None or action.dest in ("skeleton", "output", "help"):
            raise InputError(f"{key}: not a `tubemesh mesh` option")
        flag = action.option_strings[-1]
        if isinstance(action, (argparse._StoreTrueAction, argparse._StoreFalseAction)):
            on = value if isinstance(value, bool) else str(value).strip().lower() in ("1", "true", "yes", "on")
            if on != action.default:
                argv.append(flag)
        elif value is not None:
            values = value if isinstance(value, (list, tuple)) else str(value).split() if action.nargs else [value]
            argv += [flag, *map(str, values)]
    return argv


def mesh_case(skeleton, output, argv=(), cohort=None, note=None, inlet=None) -> dict:
    """Mesh one skeleton file into `output` (.vtu) and its _boundary.vtu, as `tubemesh mesh
    SKELETON -o OUTPUT ARGV -q` does. Returns the case's row (COLUMNS); any failure is a row with
    status "failed" and the one-line reason (`tubemesh mesh` prints it after "error: ").

    cohort: a cohort.CohortPlan: the blocks follow it (row "joined" True and "cells_sha1"); if the
    case cannot take it, it is meshed on its own instead ("joined" False, "cohort_note" why).
    inlet: the class's inlet (user point id) for the cohort attempt (with_inlet). note: a case of a
    --consistent batch meshed on its own from the start: why."""
    start = time.perf_counter()
    if cohort is not None:
        row = _mesh_row(skeleton, output, with_inlet(argv, inlet), cohort)
        if row["status"] == "ok":
            row["joined"] = True
        else:
            note = f"meshed on its own: {row['reason']}"
    if cohort is None or row["status"] != "ok":
        row = _mesh_row(skeleton, output, argv, None)
        if note is not None:
            row.update(joined=False, cohort_note=note)
    row["seconds"] = round(time.perf_counter() - start, 3)
    return row


def _mesh_row(skeleton, output, argv, cohort) -> dict:
    from .cli import Progress
    from .cli._common import boundary_path
    from .cli.mesh import mesh_summary
    start = time.perf_counter()
    row = {"case": Path(output).stem, "input": str(skeleton), "status": "failed", "reason": ""}
    try:
        args = case_args(skeleton, argv, output)
        args.cohort = cohort
        summary, code = mesh_summary(args, Progress(quiet=True))
    except Exception as exc:      # noqa: BLE001  (a case never stops the batch; the reason is its row)
        row["reason"] = one_line(exc)
    else:
        row.update({k: v for k, v in summary.items() if k in COLUMNS + COHORT_COLUMNS and not isinstance(v, dict)})
        if "wall_deviation" in summary:      # how far the wall strays between its nodes, / radius
            row["wall_deviation_max_relative"] = summary["wall_deviation"]["max_relative"]
        if "optimisation" in summary:        # blocks rebuilt after a refusal (a cohort's hard cases)
            row["block_retries"] = summary["optimisation"].get("block_retries", 0)
        if code == 0:
            row.update(status="ok", output=str(output), boundary=str(boundary_path(output)))
        else:
            row["reason"] = one_line(summary["error"]) if summary.get("error") else "--strict: not written"
    row["seconds"] = round(time.perf_counter() - start, 3)
    return row


def case_args(skeleton, argv, output=None) -> argparse.Namespace:
    """The parsed `tubemesh mesh SKELETON -o OUTPUT ARGV -q` arguments (InputError if bad)."""
    return mesh_parser()[0].parse_args(["mesh", str(skeleton), "-o", str(output or "probe.vtu"), *argv, "-q"])


def with_inlet(argv, inlet) -> list:
    """argv with --inlet INLET unless it names one (a manifest's inlet wins)."""
    argv = list(argv)
    return argv if inlet is None or "--inlet" in argv else argv + ["--inlet", str(int(inlet))]


# ------------------------------------------------------------------ summary
def write_summary(rows, outdir, columns=COLUMNS):
    """OUTDIR/summary.csv (columns) and summary.json (the rows), written together atomically."""
    outdir = Path(outdir)
    with atomic_outputs(*(outdir / f for f in SUMMARY_FILES)) as (csv_tmp, json_tmp):
        with open(csv_tmp, "w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=columns, extrasaction="ignore")
            writer.writeheader()
            writer.writerows(rows)
        Path(json_tmp).write_text(json.dumps(rows, indent=2, default=float))


def finished_rows(outdir) -> dict:
    """{case: row} of the earlier summary.json's "ok" rows whose output files still exist."""
    path = Path(outdir) / "summary.json"
    try:
        rows = json.loads(path.read_text())
    except (OSError, ValueError):
        return {}
    return {r["case"]: r for r in rows if isinstance(r, dict) and r.get("status") == "ok"
            and all(r.get(k) and Path(r[k]).is_file() for k in ("output", "boundary"))}


# ------------------------------------------------------------------ the batch
def mesh_many(inputs, outdir, client=None, workers=None, resume=False, report=None,
              consistent: bool = BatchOptions.consistent, **options) -> list:
    """Mesh every case of `inputs` (files, globs, manifests or case dicts, see expand_inputs) into
    `outdir` (created if missing); returns the rows (COLUMNS; status "ok" or "failed" with its
    reason), in input order, also written to OUTDIR/summary.csv and summary.json.

    client: a dask.distributed Client (any scheduler); else workers > 1 starts a LocalCluster of
    that many one-thread worker processes; else (or without dask, see NO_DASK) the cases run one
    after another in this process. resume: skip cases with an "ok" row and their outputs.
    report(text): called with one line per finished case (the CLI prints it on stderr).
    consistent: cases of one topology class get the same blocks and node numbering, so their
    meshes share the `cells` array (tubemesh.cohort; rows get COHORT_COLUMNS; see plan_cohort).
    options: `tubemesh mesh` options for every case (field names, e.g. order=3, elements=2 or (1, 2, 1)); a
    manifest's per-case options override them."""
    outdir = Path(outdir)
    outdir.mkdir(parents=True, exist_ok=True)
    check_writable_dir(outdir, option=f"-o {outdir}")
    cases = expand_inputs(inputs)
    names = case_names(cases)
    base = options_argv(options)
    tasks = [(c["input"], outdir / f"{n}.vtu", base + options_argv({k: v for k, v in c.items() if k != "input"}))
             for c, n in zip(cases, names)]
    done = finished_rows(outdir) if resume else {}
    rows = {n: done[n] for n in names if n in done}
    report = report or (lambda text: None)
    columns = COLUMNS + COHORT_COLUMNS if consistent else COLUMNS
    if done:
        report(f"resume: {len(rows)} of {len(names)} cases already done")

    number = {}                   # case -> its topology class (--consistent)

    def finished(name, row):
        if consistent:
            row["topology_class"] = number.get(name, "")
        rows[name] = row
        write_summary([rows[n] for n in names if n in rows], outdir, columns)
        tail = "" if row["status"] == "ok" else f": {row['reason']}"
        report(f"{len(rows)}/{len(names)} {name} {row['status']} ({row['seconds']:.1f} s){tail}")

    todo = [(n, t) for n, t in zip(names, tasks) if n not in done]
    with task_runner(client, workers, len(todo), report) as run:
        if consistent and todo:
            todo, number = plan_cohort(run, names, tasks, report, todo)
        run(mesh_case, todo, finished)
    out = [rows[n] for n in names]
    if consistent:
        check_shared_cells(out)
    write_summary(out, outdir, columns)
    return out


@contextlib.contextmanager
def task_runner(client, workers, n_tasks, report):
    """A run(fn, todo, finished, lost=None) calling fn(*args) for every (name, args) of todo and
    finished(name, result) as each ends: on `client`, on a LocalCluster of `workers` processes
    (kept for every run of the batch), or serially. lost(name, exc) -> result of a task lost with
    its worker (default: a failed row)."""
    if client is None and (workers or 1) > 1 and n_tasks > 1:
        if not dask_available():
            report(f"{NO_DASK}; running the {n_tasks} cases one after another")
        else:
            from dask.distributed import Client, LocalCluster
            with LocalCluster(n_workers=min(workers, n_tasks), threads_per_worker=1, processes=True,
                              dashboard_address=None) as cluster, Client(cluster) as local:
                yield functools.partial(run_on_dask, client=local)
            return
    if client is not None:
        yield functools.partial(run_on_dask, client=client)
        return
    yield run_serially


def as_task(fn, *args):
    """fn(*args) as one batch task: in the process that runs it (a Dask worker, however started,
    or this one) freed memory is kept for the next temporaries first (tubemesh.allocator)."""
    keep_freed_memory()
    return fn(*args)


def run_serially(fn, todo, finished, lost=None):
    for name, args in todo:
        finished(name, as_task(fn, *args))


def _lost_row(name, skeleton, exc) -> dict:
    return {"case": name, "input": str(skeleton), "status": "failed", "seconds": 0.0,
            "reason": f"dask: {one_line(exc)}"}


def run_on_dask(fn, todo, finished, lost=None, client=None):
    """One Dask task per case; a task lost with its worker is lost(name, exc) (a failed row), not a
    stopped batch."""
    from dask.distributed import as_completed
    stage = getattr(fn, "__name__", "task")
    futures = {client.submit(as_task, fn, *args, pure=False, key=f"tubemesh-{stage}-{name}-{os.getpid()}-{time.time_ns()}"): name
               for name, args in todo}
    first = {name: args[0] for name, args in todo}
    for future in as_completed(futures):
        name = futures[future]
        try:
            result = future.result()
        except Exception as exc:   # noqa: BLE001
            result = lost(name, exc) if lost is not None else _lost_row(name, first[name], exc)
        finished(name, result)


# ------------------------------------------------------------------ --consistent
def probe_case(skeleton, argv) -> dict:
    """A --consistent batch's first look at a case: {"key": cohort.topology_key, "inlet": its
    default inlet (the user's point id), "record": its own blocks in canonical order (builder
    cohort_probe; None if they cannot be built)}, or {"error": why it cannot be read}."""
    from . import pipeline
    from .cli._common import block_options
    from .cohort import default_inlet, topology_key
    try:
        args = case_args(skeleton, argv)
        sk = _case_skeleton(args)
    except Exception as exc:      # noqa: BLE001  (the mesh task reports it as its failure)
        return {"error": one_line(exc)}
    key = topology_key(sk)
    if not key:
        return {"key": ""}
    probe = {"key": key, "inlet": int(args.inlet if args.inlet is not None else default_inlet(sk)),
             "endpoints": [int(e) for e in sk.endpoints], "record": None}
    try:
        _, _, bs = pipeline.local_surface_and_blocks(sk, args.iso, cohort_probe=True, **block_options(args))
        probe["record"] = bs.info.get("cohort")
    except Exception as exc:      # noqa: BLE001  (its class's plan may still fit it)
        probe["note"] = one_line(exc)
    return probe


def check_case(skeleton, argv, plan) -> dict:
    """{"record": the case's blocks with `plan` (canonical order, its own turns)} or {"error": why
    it cannot take the plan, "branch": the canonical branch at fault or -1}."""
    from . import pipeline
    from .cli._common import block_options
    try:
        args = case_args(skeleton, argv)
        args.cohort = plan
        _, _, bs = pipeline.local_surface_and_blocks(_case_skeleton(args), args.iso, **block_options(args))
        return {"record": bs.info["cohort"]}
    except Exception as exc:      # noqa: BLE001  (meshed on its own, flagged)
        return {"error": one_line(exc), "branch": int(getattr(exc, "branch", -1))}


def _case_skeleton(args):
    from .cli import Progress
    from .cli.mesh import skeleton_and_lumen
    return skeleton_and_lumen(args, Progress(quiet=True))[0]


def _lost_probe(name, exc) -> dict:
    return {"error": f"dask: {one_line(exc)}", "branch": -1}


def check_members(run, jobs, skeletons, argvs) -> dict:
    """{case: check_case result} of jobs [(class, plan, members)], all in one run (one round of
    tasks however many classes)."""
    checks = {}
    run(check_case, [(n, (skeletons[n], with_inlet(argvs[n], cls.inlets[n]), plan))
                     for cls, plan, members in jobs for n in members], checks.__setitem__, _lost_probe)
    return checks


def settle_plans(run, classes, skeletons, argvs) -> dict:
    """Check every member against its class's plan; where members fail on a branch (no room,
    tangled sections), try one section less there for the whole class and keep it if more members
    take it (the failed members are checked first: if none of them takes it, the others are not
    checked again); the free turns then take the members' majority. Sets each cls.plan; returns
    {case: why it cannot join its class}."""
    from .cohort import fewer_sections, fix_turns
    planned = [c for c in classes if c.plan is not None]
    checks = check_members(run, [(c, c.plan, c.members) for c in planned], skeletons, argvs)
    failed = {cls.number: [n for n in cls.members if "error" in checks[n]] for cls in planned}
    retry = [(cls, fewer_sections(cls.plan, [checks[n]["branch"] for n in failed[cls.number]]))
             for cls in planned if failed[cls.number]]
    retry = [(cls, plan) for cls, plan in retry if plan is not None]
    again = check_members(run, [(cls, plan, failed[cls.number]) for cls, plan in retry], skeletons, argvs)
    retry = [(cls, plan) for cls, plan in retry if any("error" not in again[n] for n in failed[cls.number])]
    again.update(check_members(run, [(cls, plan, [n for n in cls.members if n not in failed[cls.number]])
                                     for cls, plan in retry], skeletons, argvs))
    for cls, plan in retry:
        if sum("error" in again[n] for n in cls.members) < len(failed[cls.number]):
            cls.plan = plan
            checks.update({n: again[n] for n in cls.members})
    for cls in planned:
        cls.plan = fix_turns(cls.plan, [checks[n]["record"] for n in cls.members if "record" in checks[n]])
    return {n: c["error"] for n, c in checks.items() if "error" in c}


def plan_cohort(run, names, tasks, report, todo) -> list:
    """The mesh tasks of a --consistent batch: every case probed (probe_case), grouped into
    topology classes (cohort.group_cases), the classes' plans settled (settle_plans); a case joins
    with its class's plan and inlet, or is meshed on its own with a note (no class, no plan, or
    its check failed). Every case is probed (--resume too), so the plans do not depend on which
    cases are left. Returns (todo as [(name, mesh_case arguments)], {case: class number})."""
    from .cohort import group_cases
    skeletons = {n: t[0] for n, t in zip(names, tasks)}
    argvs = {n: tuple(t[2]) for n, t in zip(names, tasks)}
    report(f"consistent: probing the topology of {len(names)} cases")
    probes = {}
    run(probe_case, [(n, (skeletons[n], list(argvs[n]))) for n in names], probes.__setitem__, _lost_probe)
    classes, alone = group_cases({n: probes[n] for n in names}, argvs)
    notes = {n: f"meshed on its own: {why}" for n, why in alone.items()}
    failed = settle_plans(run, classes, skeletons, argvs)
    notes.update({n: f"meshed on its own: {why}" for n, why in failed.items()})
    joins = {}
    for cls in classes:
        if cls.plan is None:
            notes.update({n: "meshed on its own: no member of its class has a block structure of its own"
                          for n in cls.members})
            continue
        joins.update({n: cls for n in cls.members if n not in failed})
        inlets = ", ".join(map(str, sorted(set(cls.inlets.values()))))
        report(f"consistent: class {cls.number}: {len(cls.members)} cases, "
               f"{sum(n not in failed for n in cls.members)} join (inlet {inlets}; {sum(cls.plan.sections)} "
               "cross-sections)")
    number = {n: cls.number for cls in classes for n in cls.members}
    out = []
    for name, (skeleton, output, argv) in todo:
        cls = joins.get(name)
        args = (skeleton, output, argv, cls.plan if cls else None, notes.get(name), cls.inlets[name] if cls else None)
        out.append((name, args))
    return out, number


def check_shared_cells(rows):
    """Every joined row of a class has the class's cells (SHA-1); one that does not is flagged
    (never expected: the plan fixes the blocks, hence the cells)."""
    by_class = {}
    for r in rows:
        if r.get("joined") and r.get("cells_sha1"):
            by_class.setdefault(r.get("topology_class"), []).append(r)
    for members in by_class.values():
        common = Counter(r["cells_sha1"] for r in members).most_common(1)[0][0]
        for r in members:
            if r["cells_sha1"] != common:
                r.update(joined=False, cohort_note="its cells differ from its class's (please report this)")


def dask_available() -> bool:
    """True if dask.distributed can be imported (the `batch` extra)."""
    try:
        import dask.distributed  # noqa: F401
    except ImportError:
        return False
    return True


def print_report(text):
    """The CLI's progress line on stderr."""
    print(f"[tubemesh] batch {text}", file=sys.stderr, flush=True)
