"""Whether the side-by-side video of one test clip comes out as the same bytes run after run:
rendered ``--repeat`` times in one process as the workflow renders it (without x264's AVX-512
code on a CPU that has it) and as before (x264's own choice), the distinct files counted.

    .venv/bin/python bench/video_bytes.py --work WORK --dataset D --clip C --video V [--repeat 10]

``WORK`` is a finished workflow folder (its ``results/D/model.npz`` and the clip's
``synth.npz`` and ``tracks.npz``), ``V`` the clip's video (its sound is read from it). Prints
one line per variant: the distinct MD5 prefixes and how many runs gave each.
"""

from __future__ import annotations

import argparse
import collections
import hashlib
import tempfile
from pathlib import Path

import facedyn.io.media as media
from facedyn.pipeline.render import render_test


def _runs(work: Path, dataset: str, clip: str, video: Path, repeat: int) -> collections.Counter:
    res = work / "results" / dataset
    got: collections.Counter = collections.Counter()
    with tempfile.TemporaryDirectory() as tmp:
        for _ in range(repeat):
            out = Path(tmp) / "side_by_side.mp4"
            render_test(
                res / "model.npz",
                res / "test" / clip / "synth.npz",
                res / "clips" / clip / "tracks.npz",
                video,
                video,
                out,
                Path(tmp) / "filmstrip.png",
                split={"kind": "clips"},
            )
            got[hashlib.md5(out.read_bytes()).hexdigest()[:8]] += 1
    return got


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--work", type=Path, required=True)
    ap.add_argument("--dataset", required=True)
    ap.add_argument("--clip", required=True)
    ap.add_argument("--video", type=Path, required=True)
    ap.add_argument("--repeat", type=int, default=10)
    a = ap.parse_args()
    print(f"CPU with AVX-512: {media._cpu_has_avx512()}")
    now = _runs(a.work, a.dataset, a.clip, a.video, a.repeat)
    print(f"as the workflow renders (no AVX-512 in x264): {dict(now)}")
    has = media._cpu_has_avx512
    media._cpu_has_avx512 = lambda: False  # avx512=False then changes nothing: x264 detects
    try:
        before = _runs(a.work, a.dataset, a.clip, a.video, a.repeat)
    finally:
        media._cpu_has_avx512 = has
    print(f"x264's own choice (before): {dict(before)}")


if __name__ == "__main__":
    main()
