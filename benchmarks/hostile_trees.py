"""Random hostile trees through blocks + mesh at default options: meshed, refused, or wrong.

    OMP_NUM_THREADS=1 python benchmarks/hostile_trees.py --trees 25            # 25 trees per tier
    OMP_NUM_THREADS=1 python benchmarks/hostile_trees.py --trees 25 --baseline ../main

Per tier (tests/core/hostile_trees.py: mild, moderate, hostile, near-colliding; seeds 0..N-1):
the share meshed certified valid (every element: certified_invalid 0, uncertain 0) with the
right topology; the share refused, with the refusal messages counted (numbers replaced by #);
the meshes given without an error that are not certified valid or of the wrong topology (the
boundary is one closed surface of genus 0 with one cap per skeleton endpoint); crashes (an
exception that is not a refusal); seconds. --baseline PATH first runs the same trees with the
tubemesh package of another checkout (e.g. main) and prints both side by side.
"""
from __future__ import annotations

import argparse
import json
import re
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def topology_error(mesh, skeleton) -> str:
    """'' if the mesh's boundary is one closed genus-0 surface with one cap per endpoint (a tree
    of tubes), else what is wrong."""
    caps = len(mesh.boundary_names) - 1
    if caps != len(skeleton.endpoints):
        return f"{caps} caps for {len(skeleton.endpoints)} endpoints"
    missing = sorted(set(range(len(mesh.boundary_names))) - set(np.unique(mesh.boundary_ids).tolist()))
    if missing:
        return f"boundaries {missing} have no faces"
    p = mesh.order
    corners = mesh.boundary_faces[:, [0, p, (p + 1) ** 2 - 1, p * (p + 1)]]   # ij order -> the 4 corners
    edges = np.unique(np.sort(np.stack([corners, np.roll(corners, -1, axis=1)], -1).reshape(-1, 2), axis=1), axis=0)
    chi = len(np.unique(corners)) - len(edges) + len(corners)
    if chi != 2:
        return f"boundary Euler characteristic {chi}, not 2 (not one closed surface of genus 0)"
    return ""


def refusal_kind(message: str) -> str:
    """A refusal message with its numbers replaced by #, for counting."""
    return re.sub(r"-?\d+(\.\d+)?(e-?\d+)?", "#", message.splitlines()[0] if message else "")[:150]


def run_tree(skeleton, order, elements) -> tuple:
    """(outcome, detail): outcome 'valid', 'softened' (certified valid, but the softening fallback
    took blocks' wall off the surface), 'refused', 'invalid' (exit 0, not certified valid or wrong
    topology) or 'crash'; detail the message."""
    from tubemesh.blocks import BlockStructureError
    from tubemesh.hexmesh import MeshError
    from tubemesh.pipeline import mesh_skeleton
    from tubemesh.quality import element_quality
    from tubemesh.safety import InputError
    from tubemesh.skeleton import SkeletonError
    try:
        result = mesh_skeleton(skeleton, order=order, elements=elements)
    except (BlockStructureError, MeshError, SkeletonError, InputError) as exc:
        msg = str(exc)
        named = "skeleton point" in msg and "\n" not in msg.strip()
        return ("refused" if named else "unnamed"), msg
    except Exception as exc:                       # a bug: reported, the run goes on
        return "crash", f"{type(exc).__name__}: {exc}"
    q = element_quality(result.mesh)
    if q.n_certified_invalid or q.n_uncertain:
        return "invalid", f"{q.n_certified_invalid} invalid, {q.n_uncertain} uncertain elements"
    wrong = topology_error(result.mesh, skeleton)
    if wrong:
        return "invalid", wrong
    softened = result.report.get("fallback_blocks", 0)
    return ("softened", f"{softened} blocks softened (wall off the surface by up to "
            f"{result.report.get('max_wall_offset', 0):.3g})") if softened else ("valid", "")


def generator():
    """tests/core/hostile_trees.py of this checkout, loaded by path (a --tubemesh checkout has
    its own tests package, without it)."""
    import importlib.util
    spec = importlib.util.spec_from_file_location("hostile_trees", ROOT / "tests" / "core" / "hostile_trees.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules["hostile_trees"] = mod                  # dataclasses look their module up
    spec.loader.exec_module(mod)
    return mod


def run_tier(tier, trees, order, elements, verbose, first_seed=0) -> dict:
    hostile_tree = generator().hostile_tree
    counts, kinds, t0, examples = Counter(), Counter(), time.perf_counter(), []
    for seed in range(first_seed, first_seed + trees):
        sk = hostile_tree(seed, tier)
        outcome, detail = run_tree(sk, order, elements)
        counts[outcome] += 1
        if outcome != "valid":
            kinds[f"{outcome}: {refusal_kind(detail)}"] += 1
            examples.append((seed, outcome, detail.splitlines()[0][:200] if detail else ""))
        if verbose:
            print(f"  {tier} {seed}: {outcome} {detail.splitlines()[0][:160] if detail else ''}", flush=True)
    return {"trees": trees, "counts": dict(counts), "kinds": dict(kinds), "examples": examples,
            "seconds": time.perf_counter() - t0}


def table(results: dict, label: str = "") -> list:
    lines = []
    for tier, r in results.items():
        n, c = r["trees"], r["counts"]
        lines.append(f"{label}{tier:15s} valid {c.get('valid', 0):3d}/{n} ({c.get('valid', 0) / n:6.1%})  "
                     f"softened {c.get('softened', 0):3d}  refused {c.get('refused', 0):3d}  unnamed {c.get('unnamed', 0):2d}  "
                     f"invalid-exit0 {c.get('invalid', 0):2d}  crash {c.get('crash', 0):2d}  {r['seconds']:7.1f} s")
    return lines


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trees", type=int, default=25, help="trees per tier (seeds S..S+N-1)")
    ap.add_argument("--first-seed", type=int, default=0, help="S, the first seed")
    ap.add_argument("--tiers", default="mild,moderate,hostile,near-colliding")
    ap.add_argument("--order", type=int, default=2)
    ap.add_argument("--elements", type=int, default=1)
    ap.add_argument("--baseline", help="another checkout whose tubemesh package is run first on the same trees")
    ap.add_argument("--tubemesh", help=argparse.SUPPRESS)           # the checkout to import tubemesh from
    ap.add_argument("--json", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("-v", "--verbose", action="store_true", help="one line per tree")
    a = ap.parse_args(argv)
    sys.path.insert(0, str(ROOT))                                   # this checkout's tubemesh ...
    if a.tubemesh:                                                  # ... or another's
        sys.path.insert(0, str(Path(a.tubemesh).resolve()))
    base = None
    if a.baseline:
        cmd = [sys.executable, __file__, "--trees", str(a.trees), "--first-seed", str(a.first_seed),
               "--tiers", a.tiers, "--order", str(a.order),
               "--elements", str(a.elements), "--tubemesh", a.baseline, "--json"]
        base = json.loads(subprocess.run(cmd, check=True, capture_output=True, text=True).stdout.splitlines()[-1])
    import tubemesh
    results = {t: run_tier(t, a.trees, a.order, a.elements, a.verbose and not a.json, a.first_seed)
               for t in a.tiers.split(",")}
    if a.json:
        print(json.dumps(results))
        return
    print(f"tubemesh from {Path(tubemesh.__file__).parent.parent}; order {a.order}, elements {a.elements}")
    for tier in results:
        if base:
            print("\n".join(table({tier: base[tier]}, "before ")))
        print("\n".join(table({tier: results[tier]}, "after  " if base else "")))
    for label, res in ((("before", base), ("after", results)) if base else (("", results),)):
        kinds = Counter()
        for r in res.values():
            kinds.update(r["kinds"])
        print(f"\n{label} outcomes other than valid, all tiers:")
        for k, n in kinds.most_common():
            print(f"  {n:3d}  {k}")
        for tier, r in res.items():
            for seed, outcome, detail in r["examples"]:
                print(f"    {tier} seed {seed}: {outcome}: {detail[:160]}")


if __name__ == "__main__":
    main()
