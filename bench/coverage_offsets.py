"""How much of the full model's under-coverage on a multi-clip dataset is the per-clip offset.

Reads a workflow run's test clips (``results/{dataset}/test/{clip}/synth.npz``: the
``synthesis.samples`` motions of the ``full`` mode, and ``evaluation.npz``: the tracked truth)
and measures how often the truth falls inside the range of the samples, per point coordinate
and frame. For ``n`` exchangeable samples a calibrated sampler puts the truth inside their range
with probability ``(n - 1) / (n + 1)``. Then the same after removing each trajectory's own time
mean (the truth's and every sample's): what is left when a test clip's unknown offset, which
the model fits per training clip but cannot know for a new one, is taken out.

    .venv/bin/python bench/coverage_offsets.py --dataset grid_s1
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from facedyn.evaluate.scores import interval_coverage


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dataset", required=True)
    ap.add_argument("--results", type=Path, default=Path("results"))
    args = ap.parse_args()
    raw, centred, n = [], [], None
    for clip in sorted((args.results / args.dataset / "test").iterdir()):
        if not (clip / "synth.npz").is_file():
            continue
        samples = np.load(clip / "synth.npz")["points"]  # (n, T, l, 2)
        truth = np.load(clip / "evaluation.npz")["synth_truth"]  # (T, l, 2)
        t = min(truth.shape[0], samples.shape[1])
        samples, truth = samples[:, :t], truth[:t]
        n = samples.shape[0]
        level = (n - 1) / (n + 1)  # the central interval that is the samples' [min, max]
        scored = np.isfinite(truth).all(axis=-1)  # tracked points outside segments are NaN
        raw.append(interval_coverage(truth, samples, level, scored))
        centred.append(
            interval_coverage(
                truth - np.nanmean(truth, axis=0, keepdims=True),
                samples - samples.mean(axis=1, keepdims=True),
                level,
                scored,
            )
        )
    if not raw:
        raise SystemExit(f"no test clips with synth.npz under {args.results / args.dataset}")
    print(f"{args.dataset}: {len(raw)} test clips, {n} samples each")
    print(f"calibrated coverage of the {n}-sample range: {(n - 1) / (n + 1):.3f}")
    print(f"raw: median {np.median(raw):.3f} (clips {min(raw):.3f}-{max(raw):.3f})")
    print(
        f"each trajectory minus its own time mean: median {np.median(centred):.3f} "
        f"(clips {min(centred):.3f}-{max(centred):.3f})"
    )


if __name__ == "__main__":
    main()
