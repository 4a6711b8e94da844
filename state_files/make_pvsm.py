"""Regenerate the .pvsm states from the Python state scripts next to this file.

    PYTHONPATH=<checkout>:<checkout>/plugin pvpython state_files/make_pvsm.py [script.py ...]

Each script (default: aorta_demo.py and bifurcation_demo.py) is run in a fresh session and
saved with ``SaveState`` as <script>.pvsm beside it. A .pvsm records proxy types and absolute
data file names, not the plugin: load the plugin first, and point ParaView at tubemesh/data
(``LoadState(path, data_directory=...)``, or "Search files under specified directory" in the
GUI's Load State dialog). No display is needed.
"""
import json
import os
import runpy
import sys
import time

from paraview.simple import ResetSession, SaveState

HERE = os.path.dirname(os.path.abspath(__file__))
DEFAULT = ["aorta_demo.py", "bifurcation_demo.py"]


def main(argv):
    scripts = argv[1:] or [os.path.join(HERE, s) for s in DEFAULT]
    done = []
    for script in scripts:
        t = time.time()
        ResetSession()
        runpy.run_path(script, run_name="__main__")
        pvsm = os.path.splitext(script)[0] + ".pvsm"
        SaveState(pvsm)
        done.append({"pvsm": pvsm, "seconds": round(time.time() - t, 2)})
        print(f"{pvsm}: written in {done[-1]['seconds']} s", flush=True)
    print("RESULT " + json.dumps(done), flush=True)


if __name__ == "__main__":
    main(sys.argv)
