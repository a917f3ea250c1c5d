"""Long inputs: time and peak memory of tracking, fit, synthesis and rendering vs clip length.

Usage: .venv/bin/python bench/long_inputs.py [--minutes 1 3 10] [--cache DIR] [--out MD]
       [--no-render]

For each length, the demo clip (facedyn.data.demo.make_demo, seed 0, 640x480, 60 fps) is generated
into ``--cache`` (kept between runs), then every stage runs in its own child process under
``/usr/bin/time -v`` so that the peak resident set size (max RSS) is that stage's alone:

1. ``generate``: make_demo(seconds=60 * minutes).
2. ``track``: ``facedyn track`` (probe + decode + Lucas-Kanade; progress lines on stderr).
3. ``fit``: facedyn.pipeline.fit.fit_dataset on the first half of the clip (the paper's split),
   with textures (JPEG training frames for the renderer).
4. ``synthesize``: ``facedyn synthesize --trajectories`` for the whole clip's speech (5 samples).
5. ``render``: ``facedyn synthesize --out`` (one sample rendered to H.264 + AAC).

Memory should grow linearly with the length: the script prints, per stage, the peak-RSS
increment per minute between consecutive lengths (equal increments = linear) and the ratio
peak(longest) / peak(shortest). Times are wall-clock on a shared machine (other jobs may run),
so they are indicative. The progress lines each stage printed are counted.
"""

from __future__ import annotations

import argparse
import itertools
import re
import shlex
import subprocess
import sys
import time
from pathlib import Path

from facedyn._atomic import atomic_path

REPO = Path(__file__).resolve().parents[1]
PY = sys.executable


def run_measured(cmd: list[str], log: Path) -> dict[str, float]:
    """Run ``cmd`` under /usr/bin/time -v; return wall seconds, peak RSS (MiB), progress lines."""
    t0 = time.perf_counter()
    with open(log, "w") as fh:
        proc = subprocess.run(["/usr/bin/time", "-v", *cmd], stdout=fh, stderr=subprocess.STDOUT)
    wall = time.perf_counter() - t0
    text = log.read_text(errors="replace")
    if proc.returncode != 0:
        raise SystemExit(f"failed ({proc.returncode}): {shlex.join(cmd)}\n{text[-3000:]}")
    m = re.search(r"Maximum resident set size \(kbytes\): (\d+)", text)
    rss = int(m.group(1)) / 1024 if m else float("nan")
    progress = sum(
        1
        for line in text.splitlines()
        if line.startswith(("[facedyn track]", "facedyn fit:", "rendered ", "facedyn synth"))
        or re.match(r"^\s*\d+%", line)
    )
    return {"seconds": wall, "rss_mib": rss, "progress_lines": progress}


def measure(minutes: float, cache: Path, render: bool) -> dict[str, dict[str, float]]:
    folder = cache / f"{minutes:g}min"
    folder.mkdir(parents=True, exist_ok=True)
    video, wav = folder / "demo.mp4", folder / "demo.wav"
    res: dict[str, dict[str, float]] = {}
    if not video.is_file():
        code = (
            "from facedyn.data.demo import make_demo; "
            f"make_demo({str(folder)!r}, seed=0, seconds={60 * minutes}, progress=True)"
        )
        res["generate"] = run_measured([PY, "-c", code], folder / "generate.log")
        print(f"  generate {res['generate']}", flush=True)
    tracks = folder / "tracks.npz"
    cli = [PY, "-m", "facedyn"]
    res["track"] = run_measured(
        [*cli, "track", str(video), "--out", str(tracks)], folder / "track.log"
    )
    print(f"  track    {res['track']}", flush=True)
    model = folder / "model.npz"
    code = (
        "from facedyn.pipeline.fit import fit_dataset; "
        f"fit_dataset([{str(tracks)!r}], [{str(wav)!r}], [{str(video)!r}], {str(model)!r}, "
        "split={'kind': 'half', 'train_fraction': 0.5}, audio_params={'lead_ms': 0.0})"
    )
    res["fit"] = run_measured([PY, "-c", code], folder / "fit.log")
    print(f"  fit      {res['fit']}", flush=True)
    base = [*cli, "synthesize", "--model", str(model), "--audio", str(wav)]
    res["synthesize"] = run_measured(
        [*base, "--samples", "5", "--trajectories", str(folder / "synth.npz")],
        folder / "synthesize.log",
    )
    print(f"  synth    {res['synthesize']}", flush=True)
    if render:
        res["render"] = run_measured(
            [*base, "--out", str(folder / "synth.mp4")], folder / "render.log"
        )
        print(f"  render   {res['render']}", flush=True)
    return res


def table(results: dict[float, dict[str, dict[str, float]]]) -> str:
    sizes = sorted(results)
    stages = [
        s
        for s in ("generate", "track", "fit", "synthesize", "render")
        if any(s in results[m] for m in sizes)
    ]
    head = "| stage | " + " | ".join(f"{m:g} min ({round(m * 3600)} fr)" for m in sizes)
    lines = [head + " | MiB/min between lengths | peak ratio |", "|" + "---|" * (len(sizes) + 3)]
    for s in stages:
        cells, rss = [], []
        for m in sizes:
            r = results[m].get(s)
            if r is None:
                cells.append("(cached)")
                rss.append(None)
            else:
                cells.append(f"{r['seconds']:.0f} s, {r['rss_mib']:.0f} MiB")
                rss.append((m, r["rss_mib"]))
        pts = [p for p in rss if p is not None]
        slopes = [f"{(b[1] - a[1]) / (b[0] - a[0]):.1f}" for a, b in itertools.pairwise(pts)]
        ratio = f"{pts[-1][1] / pts[0][1]:.2f}" if len(pts) > 1 else "-"
        lines.append(f"| {s} | " + " | ".join(cells) + f" | {', '.join(slopes)} | {ratio} |")
    prog = {s: [results[m][s]["progress_lines"] for m in sizes if s in results[m]] for s in stages}
    lines.append("")
    lines.append(
        "Progress lines printed per stage (per length): "
        + "; ".join(f"{s} {v}" for s, v in prog.items())
    )
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, nargs="+", default=[1, 3, 10])
    ap.add_argument("--cache", type=Path, default=Path("/tmp/facedyn_long_inputs"))
    ap.add_argument("--out", type=Path, default=REPO / "bench/results/long_inputs.md")
    ap.add_argument("--no-render", action="store_true")
    args = ap.parse_args()
    results = {}
    for m in args.minutes:
        print(f"{m:g} min:", flush=True)
        results[m] = measure(m, args.cache, not args.no_render)
    text = table(results)
    print(text)
    cmd = "python bench/long_inputs.py " + " ".join(sys.argv[1:])
    args.out.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(args.out) as tmp:
        tmp.write_text(
            "# Long inputs: time and peak memory per stage\n\n"
            f"Command: `{cmd.strip()}` (each stage a child process under `/usr/bin/time -v`; "
            "640x480, 60 fps demo clip; wall times on a shared 2-core machine).\n\n" + text + "\n"
        )


if __name__ == "__main__":
    main()
