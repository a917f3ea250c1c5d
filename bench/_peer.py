"""What the A/B benches share (bench/scoring.py, bench/fit_time.py, bench/sweep_time.py):
the package of this checkout or of another source tree (the peer: an older commit's ``src``,
from a ``git worktree``), run on the finished config/grid.yaml run in results/grid_s1.

Imports nothing numeric, so that a script can set ``OMP_NUM_THREADS`` before numpy loads.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def peer_args(
    doc: str,
    out_help: str,
    compare_help: str,
    more: Callable[[argparse.ArgumentParser], None] | None = None,
) -> argparse.Namespace:
    """``--src``, ``--out``, ``--compare`` (and what ``more`` adds) parsed, and the ``--src``
    tree put first on ``sys.path``, so that ``facedyn`` is imported from it."""
    p = argparse.ArgumentParser(description=doc.splitlines()[0])
    p.add_argument("--src", type=Path, default=REPO / "src", help="the package's source tree")
    p.add_argument("--out", type=Path, required=True, help=out_help)
    p.add_argument("--compare", type=Path, help=compare_help)
    if more is not None:
        more(p)
    args = p.parse_args()
    sys.path.insert(0, str(args.src.resolve()))
    return args


def grid_run() -> Path:
    """results/grid_s1 of a finished run of config/grid.yaml (else exit with what to run)."""
    root = REPO / "results" / "grid_s1"
    if not (root / "train.tsv").is_file():
        sys.exit("results/grid_s1 is not complete: run config/grid.yaml first (README, Speed).")
    return root


def grid_config() -> dict:
    """config/config.yaml with config/grid.yaml laid over it, section by section (what the
    workflow's jobs read for GRID s1)."""
    import yaml

    cfg = yaml.safe_load((REPO / "config" / "config.yaml").read_text())
    for key, value in yaml.safe_load((REPO / "config" / "grid.yaml").read_text()).items():
        if isinstance(value, dict):
            cfg.setdefault(key, {}).update(value)
        else:
            cfg[key] = value
    return cfg
