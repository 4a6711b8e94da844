"""Example skeletons shipped with tubemesh (synthetic, made by tubemesh/data/make_demo_data.py; mm).

- ``aorta_demo.csv``: aortic arch with three supra-aortic branches (32 points, radii 3.75-14 mm).
- ``bifurcation_demo.csv``: carotid-like Y bifurcation (14 points, radii 2.1-3.5 mm).

>>> from tubemesh.data import demo_path
>>> from tubemesh.skeleton import read_csv
>>> read_csv(demo_path("aorta_demo")).n_points
32
"""
from __future__ import annotations

from pathlib import Path

DATA_DIR = Path(__file__).resolve().parent

DEMOS = ("aorta_demo", "bifurcation_demo")


def demo_path(name: str = "aorta_demo") -> Path:
    """Path of a shipped example skeleton; `name` with or without the `.csv` suffix."""
    stem = name[:-4] if name.endswith(".csv") else name
    path = DATA_DIR / f"{stem}.csv"
    if stem not in DEMOS or not path.exists():
        raise FileNotFoundError(f"no example skeleton '{name}' in {DATA_DIR} (have: {', '.join(DEMOS)})")
    return path
