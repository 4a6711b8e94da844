"""`tubemesh` command line: one module per subcommand, each with `register(subparsers)`.

Every subcommand prints progress per stage on stderr (unless --quiet), a summary as JSON
with --json, and exits with code 2 and a one-line reason on bad input.
"""
from __future__ import annotations

import os

#: BLAS threads of the command line: one, set before numpy loads its BLAS, unless the user set
#: any of these. The node optimiser's path depends on the rounding of threaded matrix products
#: (SynthAorta 13 at n = 2, p = 2: other node positions with one thread than with two; min SJ
#: 0.419 against 0.521 in the tenth session's code), so one thread gives every machine the
#: meshes benchmarks/README.md reports (all measured so), and is faster on these small products
BLAS_THREAD_VARIABLES = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")
if not any(v in os.environ for v in BLAS_THREAD_VARIABLES):
    os.environ.update(dict.fromkeys(BLAS_THREAD_VARIABLES, "1"))

import argparse  # noqa: E402  (after the BLAS threads are pinned)
import importlib  # noqa: E402
import importlib.util  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402

COMMANDS = ("demo", "skeleton", "surface", "blocks", "mesh", "batch", "quality")

EPILOG = """examples:
  tubemesh demo -o demo_out
  tubemesh skeleton vessel.stl -o skeleton.vtp
  tubemesh mesh skeleton.vtp -o mesh.vtu --order 3 --elements 2 --grading 0.5
  tubemesh quality mesh.vtu --strict
  tubemesh batch 'cases/*.vtp' -o meshes --order 3 --workers 4
"""


from ..allocator import keep_freed_memory
from ..safety import InputError, one_line  # noqa: F401  (InputError: re-exported for the subcommands)
from ..surface import ProjectionError


class Progress:
    """Stage timer that reports on stderr: `with progress.stage("blocks"): ...`. A stage entered
    again (the blocks and mesh of a rebuild after a refusal) adds to its seconds; a stage left by
    an exception says so (the caller may recover, as the rebuild does)."""

    def __init__(self, quiet=False):
        self.quiet = quiet
        self.seconds = {}

    def stage(self, name):
        progress = self

        class _Stage:
            def __enter__(self):
                self.t = time.perf_counter()
                if not progress.quiet:
                    print(f"[tubemesh] {name} ...", file=sys.stderr, flush=True)

            def __exit__(self, *exc):
                dt = time.perf_counter() - self.t
                progress.seconds[name] = round(progress.seconds.get(name, 0.0) + dt, 4)
                if not progress.quiet:
                    outcome = "done in" if exc[0] is None else "failed after"
                    print(f"[tubemesh] {name} {outcome} {dt:.2f} s", file=sys.stderr, flush=True)

        return _Stage()

    def message(self, text):
        if not self.quiet:
            print(f"[tubemesh] {text}", file=sys.stderr, flush=True)

    @staticmethod
    def warning(text):
        """One stderr line, printed even with --quiet: a doubtful mesh is never silent."""
        print(f"[tubemesh] warning: {text}", file=sys.stderr, flush=True)


def emit(summary: dict, as_json: bool):
    """Print the summary: JSON on stdout, or key: value lines."""
    if as_json:
        print(json.dumps(summary, indent=2, default=float))
    else:
        for k, v in summary.items():
            print(f"{k}: {v}")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="tubemesh", description="Structured higher-order hex meshes of blood vessels.",
        epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMANDS:
        if importlib.util.find_spec(f"tubemesh.cli.{name}") is not None:
            importlib.import_module(f"tubemesh.cli.{name}").register(sub)
    return parser


def add_common(p):
    p.add_argument("-q", "--quiet", action="store_true", help="no progress on stderr")
    p.add_argument("-v", "--verbose", action="store_true",
                   help="also print VTK's own messages (captured and summed up in one line otherwise)")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    keep_freed_memory()
    if getattr(args, "verbose", False):
        from ..vtkio import errors
        errors.VERBOSE = True
    try:
        return int(args.func(args) or 0)
    except (ValueError, OSError, ProjectionError) as exc:
        # InputError, SkeletonError, MeshError, VTK reader errors (ValueError); a write that
        # failed (OSError: disk full, permissions; the earlier file is kept, see safety.atomic_outputs)
        print(f"tubemesh {args.command}: error: {one_line(exc)}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
