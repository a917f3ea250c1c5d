"""90 % interval coverage of the full model's samples, calibrated starts on and off.

On the synthetic demo clip (``facedyn.data.demo.make_demo``; its ``truth.npz`` vertices serve as
perfect tracks, so this measures the sampler, not the tracker). The first half is cut into
``--pieces`` training clips, the second half into as many test clips; each test clip is
synthesized from its speech alone (``--samples`` full-mode samples) and scored on its
moving (non-border) vertices with :func:`facedyn.evaluate.scores.interval_coverage`. Two cases:

- ``same offset``: every piece is the same recording, so clips share one offset (the
  calibrated start must not widen the intervals where there is nothing to add);
- ``clip offsets``: each piece gets its own constant offset along the demo's displacement
  basis (a registration residual, ``--offset-sd`` times the motion's SD per coordinate),
  which the model cannot know for a test clip.

    .venv/bin/python bench/coverage_calibrated.py --out /tmp/demo
"""

from __future__ import annotations

import argparse
import itertools
from pathlib import Path

import numpy as np

from facedyn.data.demo import make_demo
from facedyn.evaluate.scores import interval_coverage
from facedyn.io.media import Audio, read_audio
from facedyn.speech.features import AudioParams
from facedyn.synthesis.synthesizer import FitParams, Synthesizer, TrainingClip, fit_face_model
from facedyn.tracking.params import Tracks


def _tracks(points: np.ndarray, fps: float) -> Tracks:
    l = points.shape[1]
    return Tracks(
        points=points.astype(np.float32),
        fps=fps,
        frame_size=(640, 480),
        reference_frame=np.zeros((480, 640, 3), np.uint8),
        reference_points=points[0].astype(np.float64),
        point_ids=np.arange(l),
        fb_error=np.zeros(l, np.float32),
        mask_polygon=np.zeros((0, 2)),
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, required=True, help="folder for the demo clip")
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--pieces", type=int, default=6)
    ap.add_argument("--samples", type=int, default=20)
    ap.add_argument("--offset-sd", type=float, default=0.7)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    if not (args.out / "truth.npz").is_file():
        make_demo(args.out, seed=args.seed, seconds=args.seconds)
    truth = np.load(args.out / "truth.npz")
    fps = float(truth["fps"])
    audio = read_audio(args.out / "demo.wav")
    vertices, basis, moving = truth["vertices"], truth["basis"], ~truth["border"]
    T = vertices.shape[0]
    edges = np.linspace(0, T, 2 * args.pieces + 1).round().astype(int)
    ranges = list(itertools.pairwise(edges))
    rng = np.random.default_rng(args.seed + 1)
    coef_sd = truth["y"].std(axis=0)
    level = 0.9
    print(
        f"demo clip {T / fps:.0f} s, {args.pieces} training / {args.pieces} test clips, "
        f"{args.samples} samples, level {level}"
    )
    for case in ("same offset", "clip offsets"):
        pts = vertices.copy()
        if case == "clip offsets":
            for a, b in ranges:
                c = args.offset_sd * coef_sd * rng.standard_normal(coef_sd.size)
                pts[a:b] += np.einsum("p,pkd->kd", c, basis)
        tracks = _tracks(pts, fps)
        clips = [TrainingClip(tracks, audio, (int(a), int(b))) for a, b in ranges[: args.pieces]]
        model = fit_face_model(clips, AudioParams(lead_ms=0.0), FitParams(textures=False))
        inn = model.metadata["innovations"]
        for calibrated in (False, True):
            cov = []
            for a, b in ranges[args.pieces :]:
                x = audio.samples[int(a / fps * audio.rate) : int(b / fps * audio.rate)]
                synth = Synthesizer(model, "full", seed=args.seed, calibrated=calibrated)
                tr = synth.synthesize(Audio(x, audio.rate), args.samples, n_frames=int(b - a))
                n = min(tr.points.shape[1], b - a)
                mask = np.broadcast_to(moving[None], (n, moving.size))
                cov.append(interval_coverage(pts[a : a + n], tr.points[:, :n], level, mask))
            st = synth.start_
            extra = ""
            if st is not None:
                extra = (
                    f"; offset cov trace {np.trace(st.offset_cov):.3g} "
                    f"(fitted {np.trace(st.offset_cov_raw):.3g}, noise "
                    f"{np.trace(st.offset_noise_cov):.3g})"
                )
            print(
                f"{case:13s} calibrated={calibrated!s:5s}: coverage median "
                f"{np.median(cov):.3f} (clips {min(cov):.3f}-{max(cov):.3f}){extra}"
            )
        print(f"{'':13s} innovations: {inn}")


if __name__ == "__main__":
    main()
