"""Bad input through the command line: exit status 3 (a data error), a named error, a message
that says which file, what is wrong and what to do, and nothing half-written left behind. Inputs the
package should take (4K frames, gray and RGBA video, paths with spaces and non-ASCII) must work.

Every bad input is built in a temporary folder from a 2 s demo clip (made once per session).
"""

from __future__ import annotations

import json
import logging
import re
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import av
import cv2
import numpy as np
import pytest
import soundfile as sf
import yaml

from facedyn import errors
from facedyn.cli import build_parser, main
from facedyn.config import load_clips, validate_config
from facedyn.data.demo import make_demo
from facedyn.errors import EXIT_DATA, EXIT_USAGE
from facedyn.io.media import Audio, read_audio, read_video, write_video
from facedyn.tracking.params import load_tracks

REPO = Path(__file__).resolve().parents[1]
SCHEMAS = REPO / "workflow" / "schemas"
SNAKEMAKE = Path(sys.executable).with_name("snakemake")


# ------------------------------------------------------------------------------ fixtures
@pytest.fixture(scope="session")
def demo(tmp_path_factory):
    """The 2 s demo clip (640x480, 60 fps, 120 frames) with its frames and audio in memory."""
    clip = make_demo(tmp_path_factory.mktemp("demo"), seed=0, seconds=2)
    frames, info = read_video(clip.video)
    return clip, frames, info, read_audio(clip.wav)


@pytest.fixture(scope="session")
def unicode_fit(demo, tmp_path_factory):
    """track + fit of the demo clip copied to a path with spaces and non-ASCII characters."""
    clip = demo[0]
    folder = tmp_path_factory.mktemp("unicode") / "my clips"
    folder.mkdir()
    video, sound = folder / "démo ü.mp4", folder / "démo ü.wav"
    shutil.copy(clip.video, video)
    shutil.copy(clip.wav, sound)
    tracks, model = folder / "tracks ü.npz", folder / "modèle 1.npz"
    assert main(["track", str(video), "--out", str(tracks)]) == 0
    code = main(["fit", f"{video}:{sound}", "--out", str(model), "--lead-ms", "0"])
    assert code == 0
    return folder, video, sound, tracks, model


def cli_fails(argv, error: type[Exception], *words: str, out: Path | None = None) -> str:
    """Run ``facedyn ARGV`` in-process twice: once to catch the named error type, once through
    ``main`` for the exit status; check the message words and that ``out`` was not written."""
    argv = [str(a) for a in argv]
    args = build_parser().parse_args(argv)
    with pytest.raises(error) as exc:
        args.func(args)
    assert isinstance(exc.value, errors.FacedynError)
    message = str(exc.value)
    for w in words:
        assert w in message, (w, message)
    if out is not None:
        assert not out.exists(), f"{out} was written although the command failed"
        assert not list(out.parent.glob(".*.tmp*")), "a temporary file was left behind"
    return message


def exits_data_error(argv, capsys, *words: str) -> str:
    code = main([str(a) for a in argv])
    err = capsys.readouterr().err
    assert code == EXIT_DATA, err
    assert "Traceback" not in err, err
    assert "error:" in err
    for w in words:
        assert w in err, (w, err)
    return err


def _write_raw(path: Path, frames: np.ndarray, codec: str, pix_fmt: str, src_fmt: str) -> None:
    """A video stored in ``pix_fmt`` (write_video always writes yuv420p)."""
    with av.open(str(path), "w") as c:
        s = c.add_stream(codec, rate=60)
        s.width, s.height, s.pix_fmt = frames.shape[2], frames.shape[1], pix_fmt
        for f in frames:
            for p in s.encode(av.VideoFrame.from_ndarray(f, format=src_fmt)):
                c.mux(p)
        for p in s.encode():
            c.mux(p)


# ------------------------------------------------------------------------- bad media files
def test_truncated_video(demo, tmp_path, capsys):
    data = demo[0].video.read_bytes()
    bad = tmp_path / "cut.mp4"
    bad.write_bytes(data[: len(data) // 2])
    out = tmp_path / "tracks.npz"
    argv = ["track", bad, "--out", out]
    cli_fails(argv, errors.NotAMediaFileError, str(bad), "truncated", "re-encode", out=out)
    exits_data_error(argv, capsys, str(bad))


def test_random_bytes_named_mp4(tmp_path, rng, capsys):
    bad = tmp_path / "noise.mp4"
    bad.write_bytes(rng.bytes(50_000))
    out = tmp_path / "tracks.npz"
    argv = ["track", bad, "--out", out]
    cli_fails(argv, errors.NotAMediaFileError, str(bad), "not a readable media file", out=out)
    exits_data_error(argv, capsys, str(bad))


def test_empty_file(tmp_path, capsys):
    bad = tmp_path / "empty.mp4"
    bad.write_bytes(b"")
    out = tmp_path / "tracks.npz"
    argv = ["track", bad, "--out", out]
    cli_fails(argv, errors.NotAMediaFileError, str(bad), "empty file (0 bytes)", out=out)
    exits_data_error(argv, capsys, str(bad))


def test_directory_given_as_file(tmp_path, capsys):
    bad = tmp_path / "clip.mp4"
    bad.mkdir()
    out = tmp_path / "tracks.npz"
    argv = ["track", bad, "--out", out]
    cli_fails(argv, errors.MediaNotFoundError, str(bad), "is a directory", out=out)
    exits_data_error(argv, capsys, str(bad))


def test_path_that_does_not_exist(tmp_path, capsys):
    bad = tmp_path / "nope" / "clip.mp4"
    out = tmp_path / "tracks.npz"
    argv = ["track", bad, "--out", out]
    cli_fails(argv, errors.MediaNotFoundError, str(bad), "does not exist", out=out)
    exits_data_error(argv, capsys, str(bad))


def test_video_without_audio_and_no_wav(demo, tmp_path, capsys):
    _, frames, info, _ = demo
    silent = tmp_path / "mute.mp4"
    write_video(silent, frames[:30], info.fps, preset="ultrafast")
    out = tmp_path / "model.npz"
    argv = ["fit", silent, "--out", out, "--no-textures"]
    cli_fails(
        argv, errors.NoAudioStreamError, str(silent), "no audio stream", "VIDEO:SOUND", out=out
    )
    exits_data_error(argv, capsys, str(silent))


def test_wav_with_nan_samples(demo, tmp_path, capsys):
    audio = demo[3]
    x = audio.samples.copy()
    x[4410:4420] = np.nan
    bad = tmp_path / "nan.wav"
    sf.write(bad, x, audio.rate, subtype="FLOAT")
    out = tmp_path / "features.npz"
    argv = ["audio-features", bad, "--out", out, "--fps", "60", "--frames", "120", "--lead-ms", "0"]
    msg = cli_fails(
        argv, errors.InvalidSamplesError, str(bad), "NaN or Inf", "sample 4410", out=out
    )
    assert "10 of" in msg
    exits_data_error(argv, capsys, str(bad))


def test_wav_with_inf_is_not_silently_clipped(demo, tmp_path):
    audio = demo[3]
    x = audio.samples.copy()
    x[100] = np.inf
    bad = tmp_path / "inf.wav"
    sf.write(bad, x, audio.rate, subtype="FLOAT")
    with pytest.raises(errors.InvalidSamplesError, match="sample 100"):
        read_audio(bad)


def test_all_zero_wav(demo, tmp_path, capsys):
    clip, _, _, audio = demo
    zeros = tmp_path / "zeros.wav"
    sf.write(zeros, np.zeros_like(audio.samples), audio.rate)
    out = tmp_path / "model.npz"
    argv = ["fit", f"{clip.video}:{zeros}", "--out", out, "--no-textures", "--lead-ms", "0"]
    cli_fails(
        argv, errors.AudioFeatureError, str(clip.video), "silent", "right sound file", out=out
    )
    exits_data_error(argv, capsys, "silent")
    # the automatic lead needs sound too: the message names the CLI option
    tracks = tmp_path / "tracks.npz"
    assert main(["track", str(clip.video), "--out", str(tracks)]) == 0
    feats = tmp_path / "features.npz"
    argv = ["audio-features", zeros, "--out", feats, "--tracks", tracks, "--lead-ms", "auto"]
    cli_fails(argv, errors.AudioFeatureError, "silent", "--lead-ms", out=feats)


def test_audio_shorter_than_video(demo, tmp_path, capsys):
    clip, _, _, audio = demo
    short = tmp_path / "short.wav"
    sf.write(short, audio.samples[: audio.rate // 2], audio.rate)
    out = tmp_path / "features.npz"
    argv = [
        "audio-features",
        short,
        "--out",
        out,
        "--fps",
        "60",
        "--frames",
        "120",
        "--lead-ms",
        "0",
    ]
    cli_fails(argv, errors.AudioTooShortError, "0.500 s", "2.000 s", "n_frames <= 31", out=out)
    exits_data_error(argv, capsys, "shorter")
    model = tmp_path / "model.npz"
    argv = ["fit", f"{clip.video}:{short}", "--out", model, "--no-textures", "--lead-ms", "0"]
    cli_fails(argv, errors.AudioTooShortError, "shorter by 1.500 s", out=model)


def test_sound_a_few_frames_short_trains_on_the_frames_it_covers(demo, tmp_path, logged):
    """A recording whose sound stops 0.1 s before its picture is fitted on the frames the
    sound covers (115 of its 120 at 60 fps: the features pad one frame period), and the fit
    says how many it left out."""
    clip, _, _, audio = demo
    short = tmp_path / "short.wav"
    sf.write(short, audio.samples[: round(1.9 * audio.rate)], audio.rate)
    model = tmp_path / "model.npz"
    argv = ["fit", f"{clip.video}:{short}", "--out", model, "--no-textures", "--lead-ms", "0"]
    with logged("facedyn", logging.WARNING) as messages:
        args = build_parser().parse_args([str(a) for a in argv])
        args.func(args)
    said = [m for m in messages if "have no sound" in m]
    assert said == [
        f"facedyn fit: {short}: 1.900 s of sound under 2.000 s of picture: its last 5 "
        "training frames have no sound and are left out"
    ], messages
    from facedyn.synthesis.synthesizer import load_face_model

    assert load_face_model(model).metadata["train_frames"] == [[0, 115]]  # of 120


def test_clips_at_different_frame_rates_stop_before_tracking(demo, tmp_path, capsys):
    clip, frames, info, audio = demo
    half = tmp_path / "at30.mp4"
    write_video(half, frames[::2], info.fps / 2, audio=audio)
    model = tmp_path / "model.npz"
    argv = ["fit", clip.video, half, "--out", model, "--no-textures", "--lead-ms", "0"]
    cli_fails(argv, errors.FacedynError, f"{clip.video}: 60 fps", f"{half}: 30 fps", out=model)
    err = exits_data_error(argv, capsys, "one model has one frame rate")
    assert "track " not in err  # nothing was tracked


def test_clip_with_5_frames(demo, tmp_path, capsys):
    _, frames, info, audio = demo
    five = tmp_path / "five.mp4"
    write_video(five, frames[:5], info.fps, audio=Audio(audio.samples[:3675], audio.rate))
    tracks = tmp_path / "tracks.npz"
    assert main(["track", str(five), "--out", str(tracks)]) == 0  # tracking 5 frames is fine
    assert load_tracks(tracks).points.shape[0] == 5
    out = tmp_path / "model.npz"
    argv = ["fit", five, "--out", out, "--no-textures", "--lead-ms", "0"]
    cli_fails(argv, errors.InsufficientDataError, "5 samples", "needs at least T =", out=out)
    exits_data_error(argv, capsys, "give more data")
    # an automatic look-ahead: too few frames to cross-validate any, so the same error
    argv = ["fit", five, "--out", out, "--no-textures", "--lead-ms", "auto"]
    cli_fails(argv, errors.InsufficientDataError, "5 samples", "needs at least T =", out=out)


def test_clip_without_a_face(demo, tmp_path, capsys):
    _, frames, info, _ = demo
    blank = tmp_path / "wall.mp4"
    write_video(blank, np.full_like(frames[:20], 128), info.fps, preset="ultrafast")
    out = tmp_path / "tracks.npz"
    argv = ["track", blank, "--out", out]
    cli_fails(argv, errors.NoFaceFoundError, "no face was found", "mask: polygon", out=out)
    exits_data_error(argv, capsys, "no face was found")


def test_cut_to_black_halfway_ends_the_segment(demo, tmp_path):
    """The face is lost at frame 30: the tracks end their segment there (NaN after), and the
    clip is still usable up to the cut."""
    _, frames, info, _ = demo
    cut = frames[:60].copy()
    cut[30:] = 0
    video = tmp_path / "cut.mp4"
    write_video(video, cut, info.fps, preset="ultrafast")
    out = tmp_path / "tracks.npz"
    assert main(["track", str(video), "--out", str(out)]) == 0
    tr = load_tracks(out)
    np.testing.assert_array_equal(tr.segments, [[0, 30]])
    assert np.isnan(tr.points[30:]).all() and np.isfinite(tr.points[:30]).all()
    stats = json.loads(out.with_suffix(".json").read_text())
    assert stats["segments"] == [[0, 30]] and stats["events"][-1]["event"] == "blank"
    assert stats["untrusted_frames"]["blank"] == 30 and stats["untracked_frames"] == 30


def test_all_black_clip_says_nothing_usable_remains(demo, tmp_path, capsys):
    _, frames, info, _ = demo
    video = tmp_path / "black.mp4"
    write_video(video, np.zeros_like(frames[:20]), info.fps, preset="ultrafast")
    out = tmp_path / "tracks.npz"
    argv = ["track", video, "--out", out, "--figure", tmp_path / "fig.png"]
    cli_fails(argv, errors.NoFaceFoundError, str(video), "no face was found", out=out)
    assert not (tmp_path / "fig.png").exists() and not out.with_suffix(".json").exists()
    exits_data_error(argv, capsys, "no face was found")


# ------------------------------------------------------------------- inputs that must work
def test_4k_frames_are_tracked(demo, tmp_path):
    _, frames, info, _ = demo
    big = np.stack(
        [cv2.resize(f, (3840, 2160), interpolation=cv2.INTER_LINEAR) for f in frames[:3]]
    )
    video = tmp_path / "uhd.mp4"
    write_video(video, big, info.fps, preset="ultrafast")
    out = tmp_path / "tracks.npz"
    assert main(["track", str(video), "--out", str(out)]) == 0
    tr = load_tracks(out)
    assert tr.frame_size == (3840, 2160)
    assert tr.points.shape[0] == 3 and tr.points.shape[1] >= 50
    pts = tr.points.reshape(-1, 2)
    assert pts[:, 0].min() >= 0 and pts[:, 0].max() < 3840
    assert pts[:, 1].min() >= 0 and pts[:, 1].max() < 2160
    # the face is in the lower-face box scaled by 6 (2160 / 480 = 4.5 vertically, 6 across)
    assert np.median(pts[:, 1]) > 2160 * 0.4


@pytest.mark.parametrize(
    ("name", "codec", "pix_fmt"), [("gray.mkv", "ffv1", "gray"), ("rgba.mov", "png", "rgba")]
)
def test_gray_and_rgba_videos_are_tracked(demo, tmp_path, name, codec, pix_fmt):
    _, frames, _, _ = demo
    src = frames[:20]
    if pix_fmt == "gray":
        data = np.stack([cv2.cvtColor(f, cv2.COLOR_RGB2GRAY) for f in src])
    else:
        data = np.concatenate([src, np.full((*src.shape[:3], 1), 200, np.uint8)], axis=3)
    video = tmp_path / name
    _write_raw(video, data, codec, pix_fmt, pix_fmt)
    with av.open(str(video)) as c:
        assert c.streams.video[0].codec_context.pix_fmt == pix_fmt
    got, _ = read_video(video)
    assert got.shape == (20, 480, 640, 3) and got.dtype == np.uint8
    rgb = tmp_path / "rgb.npz"
    write_video(tmp_path / "rgb.mp4", src, 60, crf=0, preset="ultrafast")
    assert main(["track", str(tmp_path / "rgb.mp4"), "--out", str(rgb)]) == 0
    out = tmp_path / "tracks.npz"  # the same point set, carried into the other pixel format
    assert main(["track", str(video), "--out", str(out), "--reference", str(rgb)]) == 0
    a, b = load_tracks(out), load_tracks(rgb)
    common = np.intersect1d(a.point_ids, b.point_ids)
    assert common.size >= 0.9 * b.points.shape[1] >= 45
    ia = np.searchsorted(a.point_ids, common)
    ib = np.searchsorted(b.point_ids, common)
    err = np.linalg.norm(a.points[:, ia] - b.points[:, ib], axis=2)
    assert np.median(err) < 0.5  # same face, same motion whatever the stored pixel format


def test_path_with_spaces_and_non_ascii(unicode_fit, tmp_path):
    folder, _, sound, tracks, model = unicode_fit
    assert load_tracks(tracks).points.shape[0] == 120
    out = folder / "synthèse ü.mp4"
    traj = folder / "trajectoires ü.npz"
    argv = ["synthesize", "--model", model, "--audio", sound, "--out", out, "--trajectories", traj]
    assert main([str(a) for a in argv]) == 0
    assert out.stat().st_size > 0
    frames, info = read_video(out)
    assert info.n_frames == 120 and frames.shape[1:] == (480, 640, 3)
    with np.load(traj) as z:
        assert z["points"].shape[:2] == (1, 120)


# ---------------------------------------------------------------------------- model files
def test_model_file_truncated(unicode_fit, demo, tmp_path, capsys):
    model = unicode_fit[4]
    data = model.read_bytes()
    bad = tmp_path / "model.npz"
    bad.write_bytes(data[: len(data) * 2 // 3])
    out = tmp_path / "synth.npz"
    argv = ["synthesize", "--model", bad, "--audio", demo[0].wav, "--trajectories", out]
    cli_fails(argv, errors.CorruptModelError, str(bad), "re-run the step", out=out)
    exits_data_error(argv, capsys, str(bad))


def test_model_file_from_a_newer_format_version(unicode_fit, demo, tmp_path, capsys):
    model = unicode_fit[4]
    with np.load(model) as z:
        entries = {k: z[k] for k in z.files}
    header = json.loads(entries["__header__"].tobytes())
    header["format_version"] += 1
    entries["__header__"] = np.frombuffer(json.dumps(header).encode(), np.uint8)
    bad = tmp_path / "future.npz"
    np.savez(bad, **entries)
    out = tmp_path / "synth.npz"
    argv = ["synthesize", "--model", bad, "--audio", demo[0].wav, "--trajectories", out]
    v = header["format_version"]
    cli_fails(argv, errors.ModelVersionError, str(bad), f"format_version {v}", "upgrade", out=out)
    exits_data_error(argv, capsys, "upgrade facedyn")


@pytest.mark.parametrize("kind", ["tracks", "wav", "zip"])
def test_model_path_that_is_not_a_model(unicode_fit, demo, tmp_path, capsys, kind):
    if kind == "tracks":  # an .npz, but not a model
        bad = unicode_fit[3]
        words = ("not a facedyn model",)
    elif kind == "wav":
        bad = demo[0].wav
        words = ("not a readable .npz model",)
    else:
        bad = tmp_path / "other.npz"
        with zipfile.ZipFile(bad, "w") as z:
            z.writestr("readme.txt", "hello")
        words = ("not a facedyn model",)
    out = tmp_path / "synth.npz"
    argv = ["synthesize", "--model", bad, "--audio", demo[0].wav, "--trajectories", out]
    cli_fails(argv, errors.CorruptModelError, str(bad), *words, out=out)
    exits_data_error(argv, capsys, str(bad))


def test_model_path_missing(demo, tmp_path, capsys):
    bad = tmp_path / "no model.npz"
    out = tmp_path / "synth.npz"
    argv = ["synthesize", "--model", bad, "--audio", demo[0].wav, "--trajectories", out]
    cli_fails(argv, errors.ModelNotFoundError, str(bad), "does not exist", out=out)
    exits_data_error(argv, capsys, str(bad))


# ------------------------------------------------------------------------- config, clip table
def _config() -> dict:
    return yaml.safe_load((REPO / "config" / "config.yaml").read_text())


def test_config_misspelled_key():
    cfg = _config()
    cfg["model"]["n_dett"] = 2
    with pytest.raises(errors.ConfigError, match=r"unknown key 'model\.n_dett'.*n_det"):
        validate_config(cfg, SCHEMAS / "config.schema.yaml", where="my.yaml")


@pytest.mark.parametrize(("key", "value"), [("n_det", -1), ("n_stoch", -3), ("n_det", 2.5)])
def test_config_bad_order(key, value):
    cfg = _config()
    cfg["model"][key] = value
    with pytest.raises(errors.ConfigError) as exc:
        validate_config(cfg, SCHEMAS / "config.schema.yaml", where="my.yaml")
    assert f"'model.{key}'" in str(exc.value) and "my.yaml" in str(exc.value)


@pytest.mark.filterwarnings(
    "ignore::facedyn.identify.sysid.StabilizationWarning"
)  # at the largest order
def test_orders_too_large_for_the_data_name_the_largest_that_fits(demo, tmp_path, capsys):
    clip = demo[0]
    out = tmp_path / "model.npz"
    argv = ["fit", clip.video, "--out", out, "--no-textures", "--lead-ms", "0"]
    argv += ["--n-det", "40", "--n-stoch", "40"]
    msg = cli_fails(argv, errors.IdentificationError, "n_det=40", out=out)
    largest = int(re.search(r"n_det <= (\d+)", msg).group(1))
    exits_data_error(argv, capsys, f"n_det <= {largest}")
    # the largest named order does fit
    ok = tmp_path / "ok.npz"
    argv = ["fit", clip.video, "--out", ok, "--no-textures", "--lead-ms", "0"]
    assert main([str(a) for a in [*argv, "--n-det", largest, "--n-stoch", "1"]]) == 0


def test_negative_order_on_the_command_line(demo, tmp_path, capsys):
    """A bound of the config is FitParams' bound: the command line stops on it before any
    tracking, as a usage error (exit 2), as a config file's -1 does."""
    out = tmp_path / "model.npz"
    argv = ["fit", demo[0].video, "--out", out, "--no-textures", "--lead-ms", "0", "--n-det", "-1"]
    cli_fails(argv, errors.ConfigError, "model.n_det=-1", "[0, 40]", out=out)
    assert main([str(a) for a in argv]) == EXIT_USAGE
    assert "model.n_det=-1" in capsys.readouterr().err


def test_clip_table_missing_column(tmp_path):
    table = tmp_path / "clips.tsv"
    table.write_text("clip\taudio\ndemo\tdemo.wav\n")
    with pytest.raises(errors.ConfigError, match=r"missing column\(s\) video") as exc:
        load_clips(table, SCHEMAS / "clips.schema.yaml")
    assert str(table) in str(exc.value)


def test_clip_table_duplicate_id(tmp_path):
    table = tmp_path / "clips.tsv"
    table.write_text("clip\tvideo\na\ta.mp4\nb\tb.mp4\na\tc.mp4\n")
    with pytest.raises(errors.ConfigError, match="duplicate clip id"):
        load_clips(table, SCHEMAS / "clips.schema.yaml")


def _dry_run(work: Path, cfg: dict, table: str) -> subprocess.CompletedProcess:
    (work / "clips.tsv").write_text(table)
    cfg = dict(cfg, clips=str(work / "clips.tsv"))
    (work / "c.yaml").write_text(yaml.safe_dump(cfg))
    return subprocess.run(
        [
            *(str(SNAKEMAKE), "-s", str(REPO / "Snakefile"), "--directory", str(work)),
            *("--configfile", str(work / "c.yaml"), "--cores", "1", "--dry-run"),
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )


GOOD_TABLE = "clip\tvideo\taudio\ndemo\tdata/demo/demo.mp4\tdata/demo/demo.wav\n"


@pytest.mark.parametrize(
    ("change", "table", "words"),
    [
        ("negative", GOOD_TABLE, ["model.n_det"]),
        (None, "clip\taudio\ndemo\tx.wav\n", ["missing column(s) video"]),
        (None, GOOD_TABLE + "demo\tdata/other.mp4\t\n", ["duplicate clip id(s) demo"]),
    ],
    ids=["negative-order", "missing-column", "duplicate-id"],
)
def test_snakemake_dry_run_stops_with_the_message(tmp_path, change, table, words):
    if not SNAKEMAKE.exists():
        pytest.skip("snakemake is not installed in this environment")
    cfg = _config()
    if change == "negative":
        cfg["model"]["n_det"] = -2
    out = _dry_run(tmp_path, cfg, table)
    text = out.stdout + out.stderr
    assert out.returncode != 0
    for w in words:
        assert w in text, text[-2000:]
    assert "ConfigError" in text or "config" in text
    assert not (tmp_path / "results").exists() and not (tmp_path / "data").exists()


def test_a_large_face_is_tracked_at_a_working_scale_and_returned_at_full_size(demo):
    """A close-up (the demo face 2.5 times larger, ~550 px) is tracked in frames scaled down to
    a ~360 px face; its tracks come back in full-frame px and follow the same points as the
    tracks of the original-size clip."""
    from facedyn.tracking.tracker import track

    _, frames, _info, _ = demo
    small = track(list(frames[:40]))
    k = 2.5
    big = [cv2.resize(f, None, fx=k, fy=k, interpolation=cv2.INTER_CUBIC) for f in frames[:40]]
    large = track(big, reference=None)
    assert small.stats["work_scale"] == 1.0
    assert 0.5 < large.stats["work_scale"] < 0.8  # a ~360 px face
    assert large.frame_size == (int(frames.shape[2] * k), int(frames.shape[1] * k))
    assert large.reference_frame.shape == big[0].shape
    # the same texture points: every large-clip point sits on the original clip's trajectory
    # of its nearest reference point, scaled by k
    ref_s, ref_l = small.reference_points * k, large.reference_points
    d = np.linalg.norm(ref_l[:, None] - ref_s[None], axis=2)
    near = d.argmin(axis=1)
    close = d[np.arange(len(near)), near] < 3.0 * k  # within 3 px of the original size
    assert close.mean() > 0.5
    raw_s, raw_l = small.raw_points() * k, large.raw_points()
    motion_s = raw_s[:, near[close]] - raw_s[:1, near[close]]
    motion_l = raw_l[:, close] - raw_l[:1, close]
    err = np.linalg.norm(motion_l - motion_s, axis=2)
    assert np.nanmedian(err) < 0.5 * k
    # and another clip of the close-up registers to it (the reference in full-frame px)
    again = track(big[20:], reference=large)
    assert again.stats["work_scale"] == pytest.approx(large.stats["work_scale"], rel=0.02)
    assert np.isfinite(again.points).all() and again.valid.mean() > 0.9
