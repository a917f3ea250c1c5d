"""The workflow's folder layout, as the command line lists it (``facedyn outputs``).

The workflow parses without importing facedyn, so its rules (workflow/rules/*.smk) write
these patterns themselves; ``tests/workflow/test_layout.py`` checks them against the rules'
outputs, so that the listing cannot drift from what the workflow writes.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

from facedyn.pipeline._common import PathLike

#: Every output of one dataset, its clips' tracks too, is under this folder.
DATASET_DIR = "results/{dataset}"
#: The summary across the datasets of a ``datasets:`` config (rule datasets_summary).
SUMMARY_DIR = "results/summary"
#: One clip's tracking statistics (the track rules' ``stats``).
CLIP_STATS = "results/{dataset}/clips/{clip}/tracks.json"
#: One test clip's metrics and their metadata (the evaluate rules' ``json``).
CLIP_METRICS = "results/{dataset}/test/{clip}/metrics.json"
#: One grid point of the sweep (the sweep rules, a batch of points per job); its files are not
#: listed one by one.
SWEEP_POINT = "results/{dataset}/sweep/{features}/nd~{nd}/ns~{ns}/u~{u}/metrics.json"
#: The Snakemake report, which ``make demo`` and ``make report`` write (the Makefile).
REPORT = "results/report.html"
#: The kinds of file a person opens, listed one by one.
SHOWN = frozenset({".png", ".svg", ".mp4", ".tsv", ".html"})


def under_dataset(pattern: str, **wildcards: str) -> str:
    """``pattern`` (one of the above) relative to its dataset's folder, ``wildcards`` filled."""
    prefix = DATASET_DIR + "/"
    if not pattern.startswith(prefix):
        raise ValueError(f"{pattern!r} is not under {DATASET_DIR}/")
    return pattern[len(prefix) :].format(**wildcards)


def matches_folder(pattern: str, path: PathLike) -> bool:
    """True when ``path`` lies in a folder of ``pattern`` (its file name dropped), each
    ``{wildcard}`` matching one path component."""
    folder = pattern.rpartition("/")[0]
    parts = re.split(r"(\{\w+\})", folder)
    regex = "".join("[^/]+" if re.fullmatch(r"\{\w+\}", p) else re.escape(p) for p in parts)
    return re.match(regex + "/", Path(path).as_posix()) is not None


def list_outputs(config_path: PathLike) -> list[str]:
    """Lines naming what the workflow wrote for ``config_path`` (printed by ``make demo``)."""
    from facedyn.config import read_config

    cfg = read_config(config_path)
    names = [d["name"] for d in cfg["datasets"]] or [cfg["dataset"]]
    folders = [Path(DATASET_DIR.format(dataset=n)) for n in names]
    if cfg["datasets"]:
        folders.append(Path(SUMMARY_DIR))
    lines = []
    for folder in folders:
        files = sorted(p for p in folder.rglob("*") if p.is_file()) if folder.is_dir() else []
        lines.append(f"{folder}/: {len(files)} files")
        lines += [
            f"  {p}" for p in files if p.suffix in SHOWN and not matches_folder(SWEEP_POINT, p)
        ]
    for folder in folders:
        lines += _tracking_note(folder)
    report = Path(REPORT)
    if report.is_file():
        lines.append(f"report: {report}  (open it in a browser)")
    return lines


def _tracking_note(folder: Path) -> list[str]:
    """Which landmark backend tracked the clips under ``folder``, and the frames left
    untracked (no trustworthy face): said where a user looks, after ``make demo``."""
    found = sorted(folder.glob(under_dataset(CLIP_STATS, clip="*")))
    stats = [json.loads(p.read_text()) for p in found]
    if not stats:
        return []
    engines = sorted({str(s.get("landmarks")) for s in stats if s.get("landmarks")})
    untrusted: dict[str, int] = {}
    for s in stats:
        for k, v in (s.get("untrusted_frames") or {}).items():
            untrusted[k] = untrusted.get(k, 0) + int(v)
    untracked = sum(int(s.get("untracked_frames", 0)) for s in stats)
    frames = sum(int(s.get("n_frames", 0)) for s in stats)
    lines = []
    if engines:
        lines.append(f"{folder}: facial landmarks by {', '.join(engines)} ({len(stats)} clips)")
    else:
        lines.append(
            f"WARNING {folder}: no facial-landmark detector ran; the tracker used the Haar face "
            f"box, whose lip opening follows the lips far less closely (README, 'Facial "
            f"landmarks'): run `make install` again, which installs one for this Python."
        )
    if untracked:
        why = ", ".join(f"{v} {k}" for k, v in untrusted.items() if v) or "no face found"
        lines.append(f"{folder}: {untracked} of {frames} frames untracked ({why})")
    return lines


# ------------------------------------------------------------------------- fit / synthesize
