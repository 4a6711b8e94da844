"""Run scripts in Debian's pvpython / pvbatch (a subprocess) and collect their JSON results.

Tests that use this skip when pvpython (or xvfb-run, for rendering) is absent. The child gets
PYTHONPATH=<repo>:<repo>/plugin only (plugin/ for the ParaView 5.11 sitecustomize workaround),
no user site and no virtualenv, so pip's vtk can never reach ParaView's Python.

A script reports by printing one line ``RESULT <json>``; :func:`run` returns that object.
"""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import textwrap
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
PLUGIN = ROOT / "plugin" / "tubemesh_plugin.py"
DATA = ROOT / "tubemesh" / "data"

#: Seconds a pvpython script (or one state in pvbatch) may take before a test fails. Each takes
#: 2-8 s on an idle 2-core machine (target < 20 s); the bound is loose because the tests share
#: the machine with the rest of the suite and must not fail on load alone, only on a hang or a
#: gross slowdown.
LIMIT = 60

#: Prepended to every script: load the plugin into the script's namespace, report helper.
PRELUDE = f'''
import json, sys, time
_t0 = time.time()
from paraview.simple import *
LoadPlugin({str(PLUGIN)!r}, remote=False, ns=globals())
import tubemesh_plugin
DATA = {str(DATA)!r}
def report(**kw):
    kw.setdefault("seconds", round(time.time() - _t0, 2))
    print("RESULT " + json.dumps(kw), flush=True)
'''


def pv_env(pythonpath=None) -> dict:
    env = {k: v for k, v in os.environ.items()
           if k not in ("PYTHONPATH", "PYTHONHOME", "VIRTUAL_ENV", "PYTHONSTARTUP")}
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), str(ROOT / "plugin")] if pythonpath is None else pythonpath)
    env["PYTHONNOUSERSITE"] = "1"
    env["PATH"] = os.pathsep.join(p for p in env.get("PATH", "").split(os.pathsep)
                                  if ".venv" not in p and "pyenv" not in p) or "/usr/bin:/bin"
    env.setdefault("OMP_NUM_THREADS", "2")
    return env


def require(exe="pvpython", xvfb=False):
    if shutil.which(exe) is None:
        pytest.skip(f"{exe} not installed (apt-get install paraview python3-paraview python3-scipy)")
    if xvfb and shutil.which("xvfb-run") is None:
        pytest.skip("xvfb-run not installed (apt-get install xvfb)")


def run_xvfb(cmd, screen="1920x1080x24", **kw):
    """subprocess.run(["xvfb-run", "-a", ...] + cmd, **kw), once more if the X server was not
    up (xvfb-run -a can hand over a display that is not ready: "bad X server connection",
    rc 134, seen once in about 30 CI runs); any other failure is returned as it is."""
    full = ["xvfb-run", "-a", "-s", f"-screen 0 {screen}"] + list(cmd)
    proc = subprocess.run(full, **kw)
    if proc.returncode != 0 and "bad X server connection" in (proc.stderr or ""):
        proc = subprocess.run(full, **kw)
    return proc


def run(script: str, tmp_path: Path, exe="pvpython", xvfb=False, prelude=True, pythonpath=None,
        timeout=120, expect_ok=True):
    """Run `script` in pvpython/pvbatch; returns (result dict or None, CompletedProcess, seconds)."""
    require(exe, xvfb)
    path = Path(tmp_path) / "pv_script.py"
    path.write_text((PRELUDE if prelude else "") + textwrap.dedent(script))
    cmd = [exe]
    if exe == "pvbatch":
        cmd += ["--force-offscreen-rendering"] if not xvfb else []
    cmd += [str(path)]
    t = time.time()
    kw = dict(capture_output=True, text=True, timeout=timeout, cwd=tmp_path, env=pv_env(pythonpath))
    proc = run_xvfb(cmd, "1280x1024x24", **kw) if xvfb else subprocess.run(cmd, **kw)
    seconds = time.time() - t
    results = [json.loads(l[7:]) for l in proc.stdout.splitlines() if l.startswith("RESULT ")]
    if expect_ok:
        assert proc.returncode == 0 and results, (
            f"{exe} failed (rc {proc.returncode}):\nSTDOUT:\n{proc.stdout[-4000:]}\nSTDERR:\n{proc.stderr[-6000:]}")
    return (results[-1] if results else None), proc, seconds
