"""The workflow's folder layout, as the command line lists it (``facedyn outputs``)."""

from __future__ import annotations

import json
from pathlib import Path

from facedyn.pipeline._common import PathLike


def list_outputs(config_path: PathLike) -> list[str]:
    """Lines naming what the workflow wrote for ``config_path`` (printed by ``make demo``)."""
    from facedyn.config import read_config

    cfg = read_config(config_path)
    # every output of a dataset, its clips' tracks too, is under results/{dataset}/
    names = [d["name"] for d in cfg["datasets"]] or [cfg["dataset"]]
    folders = [Path("results") / n for n in names]
    if cfg["datasets"]:
        folders.append(Path("results") / "summary")
    shown = {".png", ".svg", ".mp4", ".tsv", ".html"}
    lines = []
    for folder in folders:
        files = sorted(p for p in folder.rglob("*") if p.is_file()) if folder.is_dir() else []
        lines.append(f"{folder}/: {len(files)} files")
        lines += [f"  {p}" for p in files if p.suffix in shown and "sweep/nd~" not in str(p)]
    for folder in folders:
        lines += _tracking_note(folder)
    report = Path("results/report.html")
    if report.is_file():
        lines.append(f"report: {report}  (open it in a browser)")
    return lines


def _tracking_note(folder: Path) -> list[str]:
    """Which landmark backend tracked the clips under ``folder``, and the frames left
    untracked (no trustworthy face): said where a user looks, after ``make demo``."""
    stats = [json.loads(p.read_text()) for p in sorted(folder.glob("clips/*/tracks.json"))]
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
def parse_clip(spec: str) -> tuple[Path, Path]:
    """``VIDEO`` or ``VIDEO:SOUND`` -> (video, sound); the sound defaults to the video's track."""
    p = Path(spec)
    if p.exists() or ":" not in spec:
        return p, p
    video, _, sound = spec.rpartition(":")
    return Path(video), Path(sound)
