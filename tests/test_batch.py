"""`tubemesh batch` / tubemesh.batch.mesh_many: rows and summaries, a bad case among good ones,
manifests with per-case options, --resume, and a real two-process Dask cluster (--scheduler)."""
import csv
import json
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tubemesh.batch import mesh_many
from tubemesh.cli import main
from tubemesh.skeleton import straight_tube, write_json

#: straight tubes of unit radius, one element per block at order 1: 5 blocks per axial segment
TUBES = {"tube10": 10, "tube12": 12, "tube14": 14}
BAD_REASON = "JSON skeleton needs keys points, radii, edges; missing ['edges']"


def write_tubes(folder: Path, bad=False) -> list:
    """The TUBES skeletons as JSON files in folder (+ bad.json, a skeleton without edges)."""
    paths = []
    for name, segments in TUBES.items():
        write_json(straight_tube(segments, float(segments)), folder / f"{name}.json")
        paths.append(folder / f"{name}.json")
    if bad:
        (folder / "bad.json").write_text(json.dumps({"points": [[0, 0, 0]], "radii": [1.0]}))
        paths.append(folder / "bad.json")
    return paths


def read_summary(outdir: Path) -> dict:
    """{case: row} of summary.csv, checked against summary.json."""
    with open(outdir / "summary.csv", newline="") as f:
        rows = {r["case"]: r for r in csv.DictReader(f)}
    as_json = {r["case"]: r for r in json.loads((outdir / "summary.json").read_text())}
    assert set(rows) == set(as_json)
    for case, row in as_json.items():
        assert rows[case]["status"] == row["status"] and rows[case]["reason"] == (row["reason"] or "")
    return rows


def test_bad_input_finishes_the_others_and_exits_1(tmp_path, capsys):
    inputs = tmp_path / "in"
    inputs.mkdir()
    write_tubes(inputs, bad=True)
    out = tmp_path / "out"
    code = main(["batch", str(inputs / "*.json"), "-o", str(out), "--order", "1", "--elements", "1",
                 "--workers", "1", "--json"])
    assert code == 1
    captured = capsys.readouterr()
    summary = json.loads(captured.out)
    assert (summary["cases"], summary["ok"], summary["failed"], summary["elements"]) == (4, 3, 1, 180)
    rows = read_summary(out)
    assert rows["bad"]["status"] == "failed"
    assert rows["bad"]["reason"] == f"{inputs / 'bad.json'}: {BAD_REASON}"
    assert not (out / "bad.vtu").exists()
    for name, segments in TUBES.items():
        assert rows[name]["status"] == "ok" and int(rows[name]["elements"]) == 5 * segments
        assert (out / f"{name}.vtu").stat().st_size > 1000 and (out / f"{name}_boundary.vtu").is_file()
        # linear quads over a quarter of the tube: their middles are chords, 0.29 radii inside
        assert 0.2 < float(rows[name]["wall_deviation_max_relative"]) < 0.4
        assert rows[name]["block_retries"] == "0"            # straight tubes: never refused
    assert rows["bad"]["block_retries"] == ""                # a failed case has no mesh report
    assert f"case bad failed: {inputs / 'bad.json'}: {BAD_REASON}" in captured.err


def test_all_good_exits_0_and_quiet_is_silent(tmp_path, capsys):
    paths = write_tubes(tmp_path)[:1]
    assert main(["batch", *map(str, paths), "-o", str(tmp_path / "out"), "--order", "1", "--workers", "1", "-q"]) == 0
    captured = capsys.readouterr()
    assert captured.err == "" and "ok: 1" in captured.out


def test_without_dask_workers_run_serially_and_say_so(tmp_path, monkeypatch):
    import tubemesh.batch
    monkeypatch.setattr(tubemesh.batch, "dask_available", lambda: False)
    paths = write_tubes(tmp_path)[:2]
    lines = []
    rows = mesh_many(paths, tmp_path / "out", workers=2, order=1, report=lines.append)
    assert lines[0] == f"{tubemesh.batch.NO_DASK}; running the 2 cases one after another"
    assert [(r["status"], r["elements"]) for r in rows] == [("ok", 50), ("ok", 60)]


def test_manifest_per_case_options_and_resume(tmp_path):
    write_tubes(tmp_path)
    manifest = tmp_path / "cases.csv"
    manifest.write_text("input,order,elements\ntube10.json,2,\ntube12.json,,1 1 2\n")
    lines = []
    rows = mesh_many([manifest], tmp_path / "out", order=1, report=lines.append)
    assert [(r["case"], r["order"], r["elements"]) for r in rows] == [("tube10", 2, 50), ("tube12", 1, 120)]
    assert len(lines) == 2 and lines[0].startswith("1/2 tube10 ok")
    first_mtime = (tmp_path / "out" / "tube10.vtu").stat().st_mtime_ns
    (tmp_path / "out" / "tube12.vtu").unlink()              # an unfinished case: run again
    lines.clear()
    again = mesh_many([manifest], tmp_path / "out", order=1, resume=True, report=lines.append)
    assert lines[0] == "resume: 1 of 2 cases already done" and lines[1].startswith("2/2 tube12 ok")
    assert again[0] == rows[0] and again[1]["elements"] == 120
    assert (tmp_path / "out" / "tube10.vtu").stat().st_mtime_ns == first_mtime


def test_unknown_manifest_option_is_refused(tmp_path):
    write_tubes(tmp_path)
    (tmp_path / "cases.json").write_text(json.dumps([{"input": "tube10.json", "colour": "red"}]))
    with pytest.raises(ValueError, match="colour: not a `tubemesh mesh` option"):
        mesh_many([tmp_path / "cases.json"], tmp_path)


def dask_command() -> str:
    """The `dask` command of this Python's environment."""
    here = Path(sys.executable).parent / "dask"
    found = str(here) if here.exists() else shutil.which("dask")
    if found is None:
        pytest.skip("the dask command is not installed")
    return found


@pytest.fixture
def dask_cluster(tmp_path):
    """ADDRESS of a real cluster: `dask scheduler` and `dask worker ADDRESS` subprocesses."""
    distributed = pytest.importorskip("distributed")
    dask, scheduler_file = dask_command(), tmp_path / "scheduler.json"
    quiet = {"stdout": subprocess.DEVNULL, "stderr": subprocess.DEVNULL}
    scheduler = subprocess.Popen([dask, "scheduler", "--port", "0", "--no-dashboard", "--scheduler-file",
                                  str(scheduler_file)], **quiet)
    worker = None
    try:
        deadline = time.monotonic() + 60
        while not scheduler_file.exists() and time.monotonic() < deadline:
            time.sleep(0.1)
        address = json.loads(scheduler_file.read_text())["address"]
        worker = subprocess.Popen([dask, "worker", address, "--nworkers", "1", "--nthreads", "1",
                                   "--no-dashboard"], **quiet)
        with distributed.Client(address, timeout="30s") as client:
            client.wait_for_workers(1, timeout=60)
        yield address
    finally:
        for process in (worker, scheduler):
            if process is not None:
                process.terminate()
                process.wait(timeout=30)


def test_scheduler_runs_three_skeletons_on_a_real_cluster(tmp_path, dask_cluster, capsys):
    inputs = tmp_path / "in"
    inputs.mkdir()
    paths = write_tubes(inputs)
    out = tmp_path / "out"
    code = main(["batch", *map(str, paths), "-o", str(out), "--order", "1", "--elements", "1",
                 "--scheduler", dask_cluster, "--json"])
    captured = capsys.readouterr()
    assert code == 0, captured.err
    assert json.loads(captured.out)["elements"] == 5 * sum(TUBES.values())
    rows = read_summary(out)
    assert sorted(rows) == sorted(TUBES)
    for name, segments in TUBES.items():
        row = rows[name]
        assert (row["status"], int(row["elements"]), int(row["order"])) == ("ok", 5 * segments, 1)
        assert int(row["nodes"]) == 8 * (segments + 1) and float(row["min_scaled_jacobian"]) > 0.7
        assert Path(row["output"]) == out / f"{name}.vtu" and (out / f"{name}.vtu").stat().st_size > 1000
        assert Path(row["boundary"]).is_file()
    assert captured.err.count("ok (") == 3                 # a progress line per case
