"""ParaView 5.11 + Python 3.11 workaround: restore ``inspect.getargspec``.

ParaView 5.11.0's ``paraview/detail/pythonalgorithm.py`` (the module behind every Python
plugin) calls ``inspect.getargspec``, which Python 3.11 removed, so *every* ``.py`` plugin fails
with "Problem loading plugin". The plugin file itself cannot patch this because ParaView
imports the broken module before it. Python imports ``sitecustomize`` at start-up from the
first ``sys.path`` entry that has one, so putting this folder on ``PYTHONPATH`` fixes the GUI,
pvpython and pvbatch alike::

    PYTHONPATH=/path/to/tubemesh:/path/to/tubemesh/plugin paraview

ParaView >= 5.12 does not need it; there the patch is a no-op (``getargspec`` exists or is
never used). After patching, the distribution's own ``sitecustomize`` (Debian's apport hook,
for example) is still run, so shadowing it changes nothing else.
"""
import inspect as _inspect

if not hasattr(_inspect, "getargspec"):
    _inspect.getargspec = _inspect.getfullargspec


def _chain_next_sitecustomize():
    """Run the next ``sitecustomize`` on sys.path (the one this file shadows), if any."""
    import importlib.machinery
    import importlib.util
    import os
    import sys

    here = os.path.dirname(os.path.abspath(__file__))
    rest = [p for p in sys.path if os.path.abspath(p or os.curdir) != here]
    spec = importlib.machinery.PathFinder.find_spec("sitecustomize", rest)
    if spec is None or spec.origin is None or os.path.dirname(os.path.abspath(spec.origin)) == here:
        return
    module = importlib.util.module_from_spec(spec)
    try:
        spec.loader.exec_module(module)
    except Exception:  # a broken distribution hook must not stop ParaView
        pass


_chain_next_sitecustomize()
del _chain_next_sitecustomize
