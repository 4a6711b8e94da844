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
import csv
import functools
import glob
import io
import json
import os
import sys
import time
from pathlib import Path

from .safety import InputError, atomic_outputs, check_writable_dir, one_line

#: summary columns, in this order (a row may lack the counts: a failed case)
COLUMNS = ("case", "input", "status", "reason", "output", "boundary", "blocks", "elements", "nodes", "order",
           "min_scaled_jacobian", "invalid_elements", "certified_valid", "uncertain", "wall_self_intersections",
           "seconds")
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


def mesh_case(skeleton, output, argv=()) -> dict:
    """Mesh one skeleton file into `output` (.vtu) and its _boundary.vtu, as `tubemesh mesh
    SKELETON -o OUTPUT ARGV -q` does. Returns the case's row (COLUMNS); any failure is a row with
    status "failed" and the one-line reason (`tubemesh mesh` prints it after "error: ")."""
    from .cli import Progress
    from .cli._common import boundary_path
    from .cli.mesh import mesh_summary
    start = time.perf_counter()
    row = {"case": Path(output).stem, "input": str(skeleton), "status": "failed", "reason": ""}
    try:
        args = mesh_parser()[0].parse_args(["mesh", str(skeleton), "-o", str(output), *argv, "-q"])
        summary, code = mesh_summary(args, Progress(quiet=True))
    except Exception as exc:      # noqa: BLE001  (a case never stops the batch; the reason is its row)
        row["reason"] = one_line(exc)
    else:
        row.update({k: v for k, v in summary.items() if k in COLUMNS and not isinstance(v, dict)})
        if code == 0:
            row.update(status="ok", output=str(output), boundary=str(boundary_path(output)))
        else:
            row["reason"] = one_line(summary["error"]) if summary.get("error") else "--strict: not written"
    row["seconds"] = round(time.perf_counter() - start, 3)
    return row


# ------------------------------------------------------------------ summary
def write_summary(rows, outdir):
    """OUTDIR/summary.csv (COLUMNS) and summary.json (the rows), written together atomically."""
    outdir = Path(outdir)
    with atomic_outputs(*(outdir / f for f in SUMMARY_FILES)) as (csv_tmp, json_tmp):
        with open(csv_tmp, "w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=COLUMNS, extrasaction="ignore")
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
def mesh_many(inputs, outdir, client=None, workers=None, resume=False, report=None, **options) -> list:
    """Mesh every case of `inputs` (files, globs, manifests or case dicts, see expand_inputs) into
    `outdir` (created if missing); returns the rows (COLUMNS; status "ok" or "failed" with its
    reason), in input order, also written to OUTDIR/summary.csv and summary.json.

    client: a dask.distributed Client (any scheduler); else workers > 1 starts a LocalCluster of
    that many one-thread worker processes; else (or without dask, see NO_DASK) the cases run one
    after another in this process. resume: skip cases with an "ok" row and their outputs.
    report(text): called with one line per finished case (the CLI prints it on stderr).
    options: `tubemesh mesh` options for every case (field names: order=2, elements=1, ...); a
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
    todo = [(n, t) for n, t in zip(names, tasks) if n not in done]
    report = report or (lambda text: None)
    if done:
        report(f"resume: {len(rows)} of {len(names)} cases already done")

    def finished(name, row):
        rows[name] = row
        write_summary([rows[n] for n in names if n in rows], outdir)
        tail = "" if row["status"] == "ok" else f": {row['reason']}"
        report(f"{len(rows)}/{len(names)} {name} {row['status']} ({row['seconds']:.1f} s){tail}")

    run_cases(todo, finished, client, workers, report)
    write_summary([rows[n] for n in names], outdir)
    return [rows[n] for n in names]


def run_cases(todo, finished, client, workers, report):
    """Run [(name, (skeleton, output, argv))] with mesh_case, calling finished(name, row) as each
    ends: on `client`, on a LocalCluster of `workers` processes, or serially."""
    if client is None and (workers or 1) > 1 and len(todo) > 1:
        if not dask_available():
            report(f"{NO_DASK}; running the {len(todo)} cases one after another")
        else:
            from dask.distributed import Client, LocalCluster
            with LocalCluster(n_workers=min(workers, len(todo)), threads_per_worker=1, processes=True,
                              dashboard_address=None) as cluster, Client(cluster) as local:
                return run_on_dask(todo, finished, local)
    if client is not None:
        return run_on_dask(todo, finished, client)
    for name, task in todo:
        finished(name, mesh_case(*task))


def run_on_dask(todo, finished, client):
    """One Dask task per case; a task lost with its worker is a failed row, not a stopped batch."""
    from dask.distributed import as_completed
    futures = {client.submit(mesh_case, *task, pure=False, key=f"tubemesh-{name}-{os.getpid()}-{time.time_ns()}"): name
               for name, task in todo}
    skeletons = {name: task[0] for name, task in todo}
    for future in as_completed(futures):
        name = futures[future]
        try:
            row = future.result()
        except Exception as exc:   # noqa: BLE001
            row = {"case": name, "input": str(skeletons[name]), "status": "failed", "seconds": 0.0,
                   "reason": f"dask: {one_line(exc)}"}
        finished(name, row)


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
