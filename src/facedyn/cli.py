"""The ``facedyn`` command line: one subcommand per stage of the workflow.

Every subcommand is a thin layer over :mod:`facedyn.pipeline`, the functions the Snakemake rules
call too. The options of a config section (``tracking:``, ``audio:``, ``model:``,
``synthesis:``) are made from the workflow's schema, so every key of the config is an option;
their defaults are the parameter dataclasses' (``TrackingParams``, ``AudioParams``,
``FitParams``, ``SynthesisParams``), which ``tests/test_defaults.py`` checks against the schema.
``--config my.yaml`` reads the same file the workflow takes; an option given on the command
line overrides the file.

Subcommands are registered in :data:`SUBCOMMANDS`: one ``_add_<name>(sub)`` function each, which
adds its parser and sets ``func`` to its ``_run_<name>(args)``. It calls ``sub.add_parser`` first
and imports what its options need only after that: a command line builds the options of the
subcommand it runs alone and registers the others by name and help (:func:`build_parser`), so
that ``facedyn --help`` starts in a fifth of a second and ``facedyn track`` loads no audio,
model or synthesis code.
"""

from __future__ import annotations

import argparse
import dataclasses
import logging
import sys
import traceback
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from facedyn import __version__
from facedyn.errors import EXIT_CODES_HELP, EXIT_OK, exit_code

_log = logging.getLogger("facedyn.cli")
_NULL = object()  # "auto" / "none" given for a nullable option


# ------------------------------------------------------------------ options from the schema
def _scalar(kind: str, nullable: bool) -> Callable[[str], Any]:
    base = {"integer": int, "number": float, "string": str}[kind]

    def parse(text: str) -> Any:
        if nullable and text.lower() in ("auto", "none", "null"):
            return _NULL
        try:
            return base(text)
        except ValueError:
            word = {"integer": "an integer", "number": "a number"}.get(kind, "a string")
            extra = " or 'auto'" if nullable else ""
            raise argparse.ArgumentTypeError(f"{text!r} is not {word}{extra}") from None

    return parse


def _pair(text: str) -> tuple[float, float]:
    try:
        x, y = (float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a point X,Y") from None
    return x, y


def _section_options(
    p: argparse.ArgumentParser, section: str, params_cls: type | None = None
) -> None:
    """One option per key of the config section, typed by the schema, defaults from the class.

    Every option defaults to "not given" (so ``--config`` values stand); its help shows the
    dataclass default that applies when neither the command line nor a config sets it (the
    schema's, which tests/test_params_schema.py holds equal to it, when importing the class
    would cost the parser its start-up time: ``params_cls`` None).
    """
    from facedyn.config import load_schema, schema_path

    props = load_schema(schema_path("config"))["properties"][section]["properties"]
    if params_cls is None:
        defaults = {k: sub.get("default") for k, sub in props.items()}
    else:
        defaults = {f.name: f.default for f in dataclasses.fields(params_cls)}
    group = p.add_argument_group(f"{section} (the config's '{section}:' section)")
    for key, sub in props.items():
        types = sub.get("type", "string")
        types = [types] if isinstance(types, str) else list(types)
        nullable = "null" in types
        kind = next((t for t in types if t != "null"), "string")
        kw: dict[str, Any] = {"dest": f"{section}.{key}", "default": None}
        if "enum" in sub:
            kw["choices"] = [v for v in sub["enum"] if v not in ("", None)]
        elif kind == "boolean":
            kw["action"] = argparse.BooleanOptionalAction
        elif kind == "array":
            nested = sub.get("items", {}).get("type") == "array"
            kw["type"] = _pair if nested else float
            fixed = sub.get("minItems") == sub.get("maxItems") and not nested
            kw["nargs"] = sub["minItems"] if fixed else "+"
            kw["metavar"] = "X,Y" if nested else "V"
        else:
            kw["type"] = _scalar(kind, nullable)
        default = defaults.get(key)
        shown = "auto" if default is None else default
        text = sub.get("description", "").replace("%", "%%")
        kw["help"] = f"{text} (default: {shown})"
        group.add_argument("--" + key.replace("_", "-"), **kw)


def _given(args: argparse.Namespace, section: str) -> dict[str, Any]:
    """The options of ``section`` given on the command line ("auto" -> None)."""
    prefix = f"{section}."
    return {
        k[len(prefix) :]: (None if v is _NULL else v)
        for k, v in vars(args).items()
        if k.startswith(prefix) and v is not None
    }


def _config(args: argparse.Namespace) -> dict[str, Any]:
    """The ``--config`` file, validated with every default filled ({} without one)."""
    if getattr(args, "config", None) is None:
        return {}
    from facedyn.config import read_config

    return read_config(args.config)


def _section(args: argparse.Namespace, section: str) -> dict[str, Any]:
    """Config file section overridden by the options given on the command line."""
    return {**_config(args).get(section, {}), **_given(args, section)}


def _add_config(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--config",
        type=Path,
        metavar="YAML",
        help="a workflow config file (e.g. config/grid.yaml): its sections give the defaults "
        "of the options below; options given here override it",
    )


# ------------------------------------------------------------------------------ subcommands
def _add_demo_clip(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "demo-clip",
        help="write the synthetic demo clip (video, wav, ground truth)",
        description="Write DIR/demo.mp4 (H.264 + AAC), DIR/demo.wav and DIR/truth.npz: a "
        "talking face whose lower-face motion follows a known model of the paper's class.",
    )
    p.add_argument("--out", type=Path, required=True, metavar="DIR", help="output folder")
    _section_options(p, "demo")  # DemoParams' module imports scipy: defaults from the schema
    p.set_defaults(func=_run_demo_clip)


def _run_demo_clip(args: argparse.Namespace) -> None:
    from facedyn._params import from_mapping
    from facedyn.data.demo import DemoParams, make_demo

    demo = from_mapping(DemoParams, _section(args, "demo"), "demo")
    clip = make_demo(args.out, seed=demo.seed, seconds=demo.seconds, progress=True)
    print(f"video: {clip.video}\nwav:   {clip.wav}\ntruth: {clip.truth}")


def _add_track(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "track",
        help="track lower-face points in a video",
        description="Detect Shi-Tomasi points in the lower face and track them with pyramidal "
        "Lucas-Kanade, drift-corrected against the reference frame. With --reference, reuse "
        "the point set of another clip (or model) of the same speaker.",
    )
    p.add_argument("video", type=Path, help="the video to track")
    p.add_argument("--out", type=Path, required=True, help="output tracks.npz")
    p.add_argument("--reference", type=Path, help="tracks.npz (or model) whose points to reuse")
    p.add_argument("--figure", type=Path, help="also write the tracked-points figure (png/svg)")
    _add_config(p)
    from facedyn.tracking.params import TrackingParams

    _section_options(p, "tracking", TrackingParams)
    p.set_defaults(func=_run_track)


def _run_track(args: argparse.Namespace) -> None:
    from facedyn.pipeline.track import track_clip

    tracks = track_clip(
        args.video,
        args.out,
        _section(args, "tracking"),
        reference=args.reference,
        figure=args.figure,
    )
    st = tracks.stats
    print(
        f"{args.out}: {tracks.points.shape[1]} points x {tracks.points.shape[0]} frames "
        f"({st.get('untracked_frames', 0)} untracked); landmarks: {st.get('landmarks')}"
    )
    if st.get("landmarks") is None and st.get("params", {}).get("mask") == "auto":
        print(
            "WARNING: no facial-landmark detector ran; the Haar face box placed the mask, and "
            "the tracked lip opening follows the lips far less closely (README, 'Facial "
            "landmarks'): `make install` installs a detector for this Python.",
            file=sys.stderr,
        )


def _add_audio_features(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "audio-features",
        help="one clip's speech periodograms and a PCA u(t) of its own",
        description="For each video frame, the Hann-windowed periodogram of the audio centred "
        "on the frame (256 coefficients), then a PCA fitted on this clip's first frames. (A "
        "fitted model has its own basis over all training clips; the workflow's report shows "
        "that one.)",
    )
    p.add_argument("media", type=Path, help="sound file or video with a sound track")
    p.add_argument("--out", type=Path, required=True, help="output features .npz")
    p.add_argument("--tracks", type=Path, help="tracks.npz: gives fps, frames and mouth motion")
    p.add_argument("--fps", type=float, help="video frame rate (if no --tracks)")
    p.add_argument("--frames", type=int, help="number of video frames (if no --tracks)")
    from facedyn.evaluate.split import SplitParams

    p.add_argument(
        "--train-fraction",
        type=float,
        default=SplitParams.train_fraction,
        help=f"PCA on the first part (default {SplitParams.train_fraction})",
    )
    p.add_argument("--figure", type=Path, help="also write the spectrogram figure")
    _add_config(p)
    from facedyn.speech.features import AudioParams

    _section_options(p, "audio", AudioParams)
    p.set_defaults(func=_run_audio_features)


def _run_audio_features(args: argparse.Namespace) -> None:
    from facedyn.pipeline.speech import audio_features_clip

    feats = audio_features_clip(
        args.media,
        args.out,
        _section(args, "audio"),
        tracks=args.tracks,
        fps=args.fps,
        n_frames=args.frames,
        train_fraction=args.train_fraction,
        figure=args.figure,
    )
    print(f"{args.out}: u {feats.u.shape}, lead {feats.lead_ms:.1f} ms")


def _add_fit(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "fit",
        help="fit the face model from clips of one speaker",
        description="Track every clip with one shared point set, compute the speech features, "
        "identify the decoupled model (eq. 3) and the dynamic ICA of its innovations, and save "
        "one self-contained model file (everything `facedyn synthesize` needs). With --config, "
        "the clips train as the workflow's training clips do (split.kind half: the first "
        "train_fraction of each; clips: all of each), so the model equals the workflow's.",
    )
    p.add_argument("clips", nargs="+", metavar="CLIP", help="VIDEO (with sound) or VIDEO:SOUND")
    p.add_argument("--out", type=Path, required=True, metavar="MODEL", help="model file (.npz)")
    p.add_argument(
        "--train-fraction",
        type=float,
        help="train on the first part of each clip only (default: the config's split, else "
        "every frame)",
    )
    p.add_argument("--tracks-dir", type=Path, help="also save each clip's tracks here")
    p.add_argument("--summary", type=Path, help="also write the model summary (model.json)")
    p.add_argument(
        "--sweep-chosen",
        type=Path,
        help="fit with the settings a sweep chose (its results/{dataset}/sweep/chosen.json: "
        "features, u_dim, n_det, n_stoch), as the workflow does with model.from_sweep",
    )
    _add_config(p)
    from facedyn.speech.features import AudioParams
    from facedyn.synthesis.synthesizer import FitParams
    from facedyn.tracking.params import TrackingParams

    _section_options(p, "tracking", TrackingParams)
    _section_options(p, "audio", AudioParams)
    _section_options(p, "model", FitParams)
    p.set_defaults(func=_run_fit)


def _run_fit(args: argparse.Namespace) -> None:
    from facedyn.pipeline.fit import fit_clips, model_summary

    split = _config(args).get("split", {"kind": "half", "train_fraction": 1.0})
    if args.train_fraction is not None:
        split = {"kind": "half", "train_fraction": args.train_fraction}
    model = fit_clips(
        args.clips,
        args.out,
        tracking=_section(args, "tracking"),
        audio_params=_section(args, "audio"),
        fit_params=_section(args, "model"),
        split=split,
        tracks_dir=args.tracks_dir,
        summary=args.summary,
        chosen=args.sweep_chosen,
        sweep=_config(args).get("sweep") if args.sweep_chosen else None,
    )
    s = model_summary(model)
    print(
        f"{args.out}: {s['n_points']} points, kw = {s['shape_components']}, "
        f"n_det = {s['n_det']}, n_stoch = {s['n_stoch']}, lead {s['lead_ms']:.0f} ms"
    )


def _add_synthesize(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "synthesize",
        help="synthesize a talking face for new speech",
        description="Drive the model with novel speech: the deterministic response to the "
        "speech plus innovations drawn from the fitted densities; render the textured face "
        "(sample 0) with the speech as sound track.",
    )
    p.add_argument("--model", type=Path, required=True, help="model file from `facedyn fit`")
    p.add_argument("--audio", type=Path, required=True, help="speech (wav/flac/mp3 or a video)")
    p.add_argument("--out", type=Path, help="output video (.mp4)")
    p.add_argument("--mode", choices=["full", "deterministic", "gaussian"], default="full")
    p.add_argument("--trajectories", type=Path, help="also write every sample's points (.npz)")
    _add_config(p)
    from facedyn.synthesis.synthesizer import SynthesisParams

    _section_options(p, "synthesis", SynthesisParams)
    p.set_defaults(func=_run_synthesize)


def _run_synthesize(args: argparse.Namespace) -> None:
    from facedyn.errors import ConfigError
    from facedyn.pipeline._common import as_synthesis_params
    from facedyn.pipeline.synthesize import synthesize_audio

    if args.out is None and args.trajectories is None:
        raise ConfigError("nothing to write: give --out VIDEO.mp4 and/or --trajectories T.npz.")
    sp = as_synthesis_params(_section(args, "synthesis"))
    traj = synthesize_audio(
        args.model,
        args.audio,
        args.out,
        samples=sp.samples,
        seed=sp.seed,
        mode=args.mode,
        trajectories=args.trajectories,
        calibrated=sp.calibrated,
    )
    n, t = traj.points.shape[:2]
    written = ", ".join(str(p) for p in (args.out, args.trajectories) if p)
    print(f"{written}: {n} sample(s) x {t} frames ({args.mode}, seed {sp.seed})")


def _add_figure(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("figure", help="draw a figure of a fitted model")
    p.add_argument("kind", choices=["innovations"], help="innovations: Fig. 1 histograms")
    p.add_argument("--model", type=Path, required=True)
    p.add_argument("--out", type=Path, required=True, help="png or svg")
    p.set_defaults(func=_run_figure)


def _run_figure(args: argparse.Namespace) -> None:
    from facedyn.pipeline.fit import innovations_figure

    innovations_figure(args.model, args.out)
    print(args.out)


def _add_tables(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("tables", help="HTML tables of model.json and tracks.json (the report)")
    p.add_argument("--model", type=Path, required=True, help="model.json")
    p.add_argument("--tracks", type=Path, nargs="+", required=True, help="tracks.json files")
    p.add_argument("--out-model", type=Path, required=True, help="model table (.html)")
    p.add_argument("--out-tracks", type=Path, required=True, help="tracking table (.html)")
    p.set_defaults(func=_run_tables)


def _run_tables(args: argparse.Namespace) -> None:
    from facedyn.pipeline.fit import summary_tables

    summary_tables(args.model, args.tracks, args.out_model, args.out_tracks)
    print(args.out_model, args.out_tracks)


def _add_summarize(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("summarize", help="average metrics tables over test clips")
    p.add_argument("tables", nargs="+", type=Path, help="metrics.tsv files")
    p.add_argument("--out", type=Path, required=True)
    p.set_defaults(func=_run_summarize)


def _run_summarize(args: argparse.Namespace) -> None:
    from facedyn.pipeline.summary import summarize

    summarize(args.tables, args.out)
    print(args.out)


def _add_sweep_summary(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("sweep-summary", help="table and heatmaps of a parameter sweep")
    p.add_argument("points", nargs="+", type=Path, help="metrics.json of every grid point")
    p.add_argument("--model-summary", type=Path, required=True, help="model.json (auto orders)")
    p.add_argument("--out", type=Path, required=True, help="summary .tsv")
    p.add_argument("--heatmap", type=Path, required=True, help="heatmap figure (png/svg)")
    p.set_defaults(func=_run_sweep_summary)


def _run_sweep_summary(args: argparse.Namespace) -> None:
    from facedyn.pipeline.sweep import sweep_summary

    sweep_summary(args.points, args.model_summary, args.out, args.heatmap)
    print(args.out, args.heatmap)


def _add_outputs(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("outputs", help="list what the workflow produced for a config")
    p.add_argument("--config", type=Path, default=Path("config/config.yaml"))
    p.set_defaults(func=_run_outputs)


def _run_outputs(args: argparse.Namespace) -> None:
    from facedyn.pipeline.outputs import list_outputs

    for line in list_outputs(args.config):
        print(line)


def _add_grid(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "grid",
        help="download one GRID speaker (video + alignments) and check every file's SHA-256",
        description="Download SPEAKER.zip (video) and alignments.zip from the GRID corpus "
        "record (doi 10.5281/zenodo.3625687), resuming partial downloads, unpack the speaker's "
        ".mpg and .align files into DEST/SPEAKER/ and check each against the SHA-256 sums kept "
        "in the repository (data/grid/SPEAKER.sha256). A file with a wrong sum stops the "
        "command and is not left in DEST; files the sums do not cover are kept and listed as "
        "unverified.",
    )
    p.add_argument("--speaker", default="s1", help="GRID speaker (default s1)")
    p.add_argument("--dest", type=Path, default=Path("data/grid"), help="default data/grid")
    from facedyn.data.grid import DEFAULT_URL

    p.add_argument(
        "--url", default=DEFAULT_URL, help=f"base URL of the record's files (default {DEFAULT_URL})"
    )
    p.add_argument("--sums", type=Path, help="sums file (default data/grid/SPEAKER.sha256)")
    p.add_argument(
        "--from",
        dest="local",
        type=Path,
        metavar="DIR",
        help="a copy already on disk: check it against the sums and link DEST/SPEAKER to it",
    )
    p.set_defaults(func=_run_grid)


def _run_grid(args: argparse.Namespace) -> None:
    from facedyn.data.grid import fetch_speaker

    report = fetch_speaker(args.speaker, args.dest, url=args.url, sums=args.sums, local=args.local)
    print(report.summary())


def _add_live(subparsers: argparse._SubParsersAction) -> None:
    """``facedyn live``: the engine is :func:`facedyn.synthesis.live.run_live`."""
    p = subparsers.add_parser(
        "live",
        help="a talking face that follows speech as it arrives (Y4M / MP4 / trajectories)",
        description="Drive the model with sound as it arrives: raw PCM on standard input, or a "
        "sound file paced at real time. Every frame is computed from the newest analysis "
        "window, stepped through the model and rendered; the latency of each frame is "
        "measured and summarised on standard error at the end.",
        epilog="examples:\n"
        "  facedyn live --model model.npz --audio speech.wav --y4m | ffplay -\n"
        "  ffmpeg -loglevel error -re -i speech.wav -f s16le -ac 1 -ar 16000 - |\n"
        "      facedyn live --model model.npz --rate 16000 --out face.mp4\n"
        "Display policy: frames are never repeated; with --display drop (default) at most\n"
        "--queue frames wait for standard output (a newer frame pushes the oldest out) and,\n"
        "without --out, a frame already a frame period late is skipped when a newer one is\n"
        "ready. The MP4 and the trajectories always hold every frame.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    from facedyn.synthesis.live import PCM_FORMATS, LiveParams

    d = {f.name: f.default for f in dataclasses.fields(LiveParams)}
    p.add_argument("--model", type=Path, required=True, help="model file from `facedyn fit`")
    src = p.add_argument_group("sound (standard input unless --audio)")
    src.add_argument("--audio", type=Path, help="sound file (or video) instead of stdin")
    src.add_argument(
        "--no-pace", action="store_true", help="with --audio: as fast as possible, not real time"
    )
    src.add_argument(
        "--chunk-ms", type=float, default=10.0, help="with --audio: release size (10 ms)"
    )
    src.add_argument("--rate", type=int, help="stdin: sample rate in Hz (required for stdin)")
    src.add_argument("--channels", type=int, default=1, help="stdin: interleaved channels (1)")
    src.add_argument(
        "--format", choices=sorted(PCM_FORMATS), default="s16le", help="stdin: sample format"
    )
    out = p.add_argument_group("outputs")
    out.add_argument("--y4m", action="store_true", help="YUV4MPEG2 on stdout (| ffplay -)")
    out.add_argument("--out", type=Path, help="MP4 (H.264 + AAC) with the sound")
    out.add_argument("--trajectories", type=Path, help="points, y, u (.npz)")
    out.add_argument("--latency-json", type=Path, help="latency summary and per-second rows")
    p.add_argument("--mode", choices=["full", "deterministic", "gaussian"], default=d["mode"])
    p.add_argument("--seed", type=int, default=d["seed"])
    p.add_argument("--display", choices=["drop", "wait"], default=d["display"])
    p.add_argument("--queue", type=int, default=d["queue"], help="frames waiting for stdout (2)")
    p.add_argument("--crf", type=int, default=d["crf"], help="MP4: x264 CRF (18)")
    p.add_argument("--preset", default=d["preset"], help="MP4: x264 preset (veryfast)")
    p.set_defaults(func=_run_live)


def _live_source(args: argparse.Namespace):
    from facedyn.errors import ConfigError
    from facedyn.synthesis.live import FileSource, PcmSource, check_pcm_args

    if args.audio is not None:
        if args.rate is not None or args.channels != 1 or args.format != "s16le":
            raise ConfigError(
                "--rate, --channels and --format describe raw PCM on standard input; a sound "
                f"file ({args.audio}) carries its own: drop them or drop --audio."
            )
        return FileSource(args.audio, paced=not args.no_pace, chunk_ms=args.chunk_ms)
    if args.no_pace:
        raise ConfigError("--no-pace applies to --audio FILE; standard input arrives as sent.")
    if args.rate is None:
        raise ConfigError(
            "give --rate (the sample rate of the raw PCM on standard input), or --audio FILE."
        )
    check_pcm_args(args.rate, args.channels, args.format)  # before touching stdin
    if sys.stdin is None or sys.stdin.isatty():
        raise ConfigError(
            "standard input is a terminal: pipe raw PCM into it (e.g. `ffmpeg -i speech.wav -f "
            "s16le -ac 1 -ar 16000 - | facedyn live --rate 16000 ...`) or give --audio FILE."
        )
    return PcmSource(sys.stdin.fileno(), args.rate, args.channels, args.format)


def _run_live(args: argparse.Namespace) -> int:
    """Run ``facedyn live`` from parsed arguments; return the exit status.

    0: the stream ended or its consumer closed the pipe (outputs finalised); 2: a usage error,
    3: a data error (message on stderr, every output removed, see ``facedyn --help``); 130:
    interrupted (outputs finalised).
    """
    from facedyn.errors import ConfigError, FacedynError
    from facedyn.synthesis.live import LiveParams, run_live

    try:
        if args.y4m and sys.stdout.isatty():
            raise ConfigError(
                "--y4m writes video to standard output, which is a terminal: pipe it into a "
                "player (`... --y4m | ffplay -`) or drop --y4m."
            )
        params = LiveParams(
            mode=args.mode,
            seed=args.seed,
            display=args.display,
            queue=args.queue,
            crf=args.crf,
            preset=args.preset,
        )
        if not (args.y4m or args.out or args.trajectories):
            raise ConfigError(
                "nothing to write: give --y4m (pipe it into `ffplay -`), --out VIDEO.mp4 "
                "and/or --trajectories T.npz."
            )
        from facedyn.synthesis.synthesizer import load_face_model

        model = load_face_model(args.model)
        source = _live_source(args)
        summary = run_live(
            model,
            source,
            params,
            y4m=sys.stdout.buffer if args.y4m else None,
            out=args.out,
            trajectories=args.trajectories,
            latency_json=args.latency_json,
            model_path=str(args.model),
        )
    except FacedynError as exc:
        print(f"facedyn live: error: {exc}", file=sys.stderr)
        return exit_code(exc)
    except KeyboardInterrupt:
        print("facedyn live: interrupted; the outputs of this run were removed", file=sys.stderr)
        return 130
    for line in summary.lines():
        print(f"facedyn live: {line}", file=sys.stderr)
    written = [str(p) for p in (args.out, args.trajectories, args.latency_json) if p]
    if written:
        print(f"facedyn live: wrote {', '.join(written)}", file=sys.stderr)
    if summary.stopped == "consumer closed the pipe":
        print(
            f"facedyn live: the consumer of standard output closed the pipe after "
            f"{summary.displayed} frames; stopped cleanly (outputs hold {summary.frames} frames).",
            file=sys.stderr,
        )
    return 130 if summary.stopped == "interrupted" else 0


SUBCOMMANDS: tuple[Callable[[argparse._SubParsersAction], None], ...] = (
    _add_demo_clip,
    _add_track,
    _add_audio_features,
    _add_fit,
    _add_synthesize,
    _add_figure,
    _add_tables,
    _add_summarize,
    _add_sweep_summary,
    _add_outputs,
    _add_grid,
    _add_live,
)


class _Summarised(Exception):
    """Raised by :class:`_SummaryOnly` once a subcommand has registered its name."""


class _SummaryOnly:
    """The subparsers seen by an ``_add_<name>`` whose options are not needed: its
    ``add_parser`` registers the subcommand's name and help and then stops the function
    (``_Summarised``), before the options and the imports they need (each ``_add_<name>``
    calls ``add_parser`` before it imports anything)."""

    def __init__(self, sub: argparse._SubParsersAction) -> None:
        self._sub = sub
        self.name = ""

    def add_parser(self, name: str, **kw: Any) -> argparse.ArgumentParser:
        self._sub.add_parser(name, help=kw.get("help"))
        self.name = name
        raise _Summarised


def _summarise(add: Callable[[argparse._SubParsersAction], None], sub) -> str:
    """Register the subcommand of ``add`` on ``sub`` by name and help only; its name."""
    proxy = _SummaryOnly(sub)
    try:
        add(proxy)  # type: ignore[arg-type]
    except _Summarised:
        pass
    return proxy.name


def _command(argv: Sequence[str]) -> str:
    """The subcommand ``argv`` names: its first word that is not an option (the options
    before it, -v, -q, --version and --help, take no value); "" when there is none."""
    return next((a for a in argv if not a.startswith("-")), "")


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The ``facedyn`` parser with every subcommand.

    Parameters
    ----------
    command : str or None
        None: every subcommand with all its options. A name (or "", none): only that
        subcommand gets its options; the others are registered by name and help alone, so
        that ``facedyn --help`` and ``facedyn track`` import neither the audio, the model nor
        the synthesis code (the start-up a command pays before it starts).
    """
    parser = argparse.ArgumentParser(
        prog="facedyn",
        description="Speech-driven facial motion: tracking, decoupled subspace identification, "
        "dynamic ICA, synthesis and rendering (Saisan et al., ECCV 2004).",
        epilog=EXIT_CODES_HELP,
    )
    parser.add_argument("--version", action="version", version=f"facedyn {__version__}")
    parser.add_argument(
        "-v", "--verbose", action="count", default=0, help="more messages (debug level)"
    )
    parser.add_argument(
        "-q", "--quiet", action="store_true", help="warnings and errors only, no progress bars"
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for add in SUBCOMMANDS:
        if command is None:
            add(sub)
            continue
        names = argparse.ArgumentParser(add_help=False).add_subparsers()
        if _summarise(add, names) == command:
            add(sub)
        else:
            _summarise(add, sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``facedyn`` console script; returns the exit status (see --help)."""
    from facedyn._progress import configure_logging

    argv = sys.argv[1:] if argv is None else list(argv)
    args = build_parser(_command(argv)).parse_args(argv)
    configure_logging(-1 if args.quiet else args.verbose)
    if args.command == "live":
        return args.func(args)
    try:
        args.func(args)
    except KeyboardInterrupt as exc:
        print(f"facedyn {args.command}: interrupted", file=sys.stderr)
        return exit_code(exc)
    except Exception as exc:
        code = exit_code(exc)
        if code == 1:  # not a facedyn error: a bug, show where
            traceback.print_exc(file=sys.stderr)
            print(
                f"facedyn {args.command}: internal error ({type(exc).__name__}); please report "
                "it with the traceback above.",
                file=sys.stderr,
            )
        else:
            print(f"facedyn {args.command}: error: {exc}", file=sys.stderr)
        return code
    return EXIT_OK


if __name__ == "__main__":
    sys.exit(main())
