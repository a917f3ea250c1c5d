"""The console script: --version, --help of every subcommand, errors without tracebacks."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import warnings
from pathlib import Path

import pytest

import facedyn
from facedyn import __version__
from facedyn.cli import build_parser, main
from facedyn.errors import FacedynConvergenceWarning

COMMANDS = sorted(build_parser()._subparsers._group_actions[0].choices)


def test_version(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0
    assert __version__ in capsys.readouterr().out


@pytest.mark.parametrize("command", COMMANDS)
def test_every_subcommand_has_help(command, capsys):
    with pytest.raises(SystemExit) as exc:
        main([command, "--help"])
    assert exc.value.code == 0
    assert "usage: facedyn " + command in capsys.readouterr().out


def _console_script() -> str:
    """The ``facedyn`` entry point installed beside this interpreter (``[project.scripts]``)."""
    script = shutil.which("facedyn", path=str(Path(sys.executable).parent))
    assert script is not None, (
        f"no facedyn console script in {Path(sys.executable).parent}: install the package "
        "(make install, or pip install -e .) into the environment that runs the tests"
    )
    return script


#: The two ways to start the command line: the console script, and ``python -m facedyn``
#: (the workflow's shell rules).
LAUNCHERS = {
    "console-script": lambda: [_console_script()],
    "-m": lambda: [sys.executable, "-m", "facedyn"],
}


def _run(launcher: str, *args: str, cwd: Path) -> subprocess.CompletedProcess:
    """Run ``facedyn *args`` in a fresh process on the facedyn under test (its ``src`` first
    on PYTHONPATH, so that the installed script imports this tree, not another checkout)."""
    src = str(Path(facedyn.__file__).resolve().parents[1])
    path = [src, *filter(None, os.environ.get("PYTHONPATH", "").split(os.pathsep))]
    env = os.environ | {"PYTHONPATH": os.pathsep.join(path)}
    return subprocess.run(
        [*LAUNCHERS[launcher](), *args], capture_output=True, text=True, cwd=cwd, env=env
    )


def test_console_script_lists_every_sub_command_and_refuses_a_bad_option(tmp_path):
    out = _run("console-script", "--help", cwd=tmp_path)
    assert out.returncode == 0 and out.stdout.startswith("usage: facedyn ")
    listed = re.findall(r"^ {4}(\S+)", out.stdout, flags=re.M)  # the COMMAND list
    assert listed == list(build_parser()._subparsers._group_actions[0].choices)
    # a bad option after a real sub-command: usage error 2 naming the option, no traceback
    table = tmp_path / "m.tsv"
    table.write_text("method\trmse_px\nfull\t1.0\n")
    out = _run(
        "console-script", "summarize", str(table), "--out", "s.tsv", "--no-such-opt", cwd=tmp_path
    )
    assert (out.returncode, out.stdout) == (2, "")
    assert out.stderr.startswith("usage: facedyn ")
    assert out.stderr.endswith("error: unrecognized arguments: --no-such-opt\n")
    assert not (tmp_path / "s.tsv").exists()


@pytest.mark.parametrize("launcher", LAUNCHERS)
def test_console_script_runs_sub_commands_and_passes_their_exit_status(launcher, tmp_path):
    out = _run(launcher, "--version", cwd=tmp_path)
    assert (out.returncode, out.stdout, out.stderr) == (0, f"facedyn {__version__}\n", "")
    table = tmp_path / "m.tsv"
    table.write_text("method\trmse_px\nfull\t1.0\ndeterministic\t2.0\n")
    out = _run(launcher, "-q", "summarize", str(table), "--out", "s.tsv", cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    import pandas as pd

    row = pd.read_csv(tmp_path / "s.tsv", sep="\t").set_index("method").loc["deterministic"]
    assert (row["metric"], row["value"], row["diff"]) == ("rmse_px", 2.0, 1.0)  # against full
    # a data error: exit status 3 through the script, the file named, no traceback
    missing = tmp_path / "nope.mp4"
    out = _run(launcher, "track", str(missing), "--out", "t.npz", cwd=tmp_path)
    assert out.returncode == 3 and str(missing) in out.stderr
    assert "Traceback" not in out.stderr and not (tmp_path / "t.npz").exists()


def test_data_error_exits_3_with_message_and_no_traceback(tmp_path, capsys):
    missing = tmp_path / "nope.mp4"
    code = main(["track", str(missing), "--out", str(tmp_path / "t.npz")])
    err = capsys.readouterr().err
    assert code == 3
    assert str(missing) in err and "Traceback" not in err
    assert not (tmp_path / "t.npz").exists()


@pytest.fixture(scope="module")
def fitted_demo(tmp_path_factory):
    """A 3 s demo clip fitted from the command line (tracking, features, identification)."""
    from facedyn.data.demo import make_demo

    work = tmp_path_factory.mktemp("cli")
    clip = make_demo(work / "demo", seed=3, seconds=3)
    model = work / "model.npz"
    with warnings.catch_warnings():
        # 90 training frames: FastICA may stop at max_iter (it warns, and records it); these
        # tests are about the command line, not the separation
        warnings.simplefilter("ignore", FacedynConvergenceWarning)
        code = _fit(main, clip, model)
    assert code == 0 and model.is_file()
    return work, clip, model


def _fit(main, clip, model) -> int:
    return main(
        [
            "fit",
            f"{clip.video}:{clip.wav}",
            "--out",
            str(model),
            "--max-points",
            "60",
            "--min-points",
            "20",
            "--horizon",
            "5",
        ]
    )


def test_synthesize_writes_mp4_whose_duration_matches_the_audio(fitted_demo, capsys):
    from facedyn.io.media import probe_video, read_audio

    work, clip, model = fitted_demo
    out, traj = work / "talk.mp4", work / "talk.npz"
    code = main(
        [
            "synthesize",
            "--model",
            str(model),
            "--audio",
            str(clip.wav),
            "--out",
            str(out),
            "--samples",
            "2",
            "--trajectories",
            str(traj),
        ]
    )
    assert code == 0, capsys.readouterr().err
    info, audio = probe_video(out), read_audio(out)
    wav = read_audio(clip.wav)
    assert abs(info.duration - wav.duration) <= 1.0 / info.fps
    assert abs(audio.duration - wav.duration) <= 1.0 / info.fps
    import numpy as np

    with np.load(traj) as z:
        assert z["points"].shape[0] == 2 and z["points"].shape[1] == info.n_frames
        assert str(z["mode"]) == "full"


def test_track_with_a_model_as_reference_reuses_its_points(fitted_demo):
    import numpy as np

    from facedyn.synthesis.synthesizer import load_face_model
    from facedyn.tracking.params import load_tracks

    work, clip, model = fitted_demo
    out = work / "again.tracks.npz"
    assert main(["track", str(clip.video), "--reference", str(model), "--out", str(out)]) == 0
    tracks, m = load_tracks(out), load_face_model(model)
    assert set(tracks.point_ids) <= set(m.point_ids)
    assert len(tracks.point_ids) >= 0.8 * m.n_points
    # the same physical points: the first frame lands on the model's reference positions
    where = {int(i): k for k, i in enumerate(m.point_ids)}
    ref = m.reference_points[[where[int(i)] for i in tracks.point_ids]]
    assert np.median(np.linalg.norm(tracks.points[0] - ref, axis=1)) < 0.3


def test_synthesize_without_output_is_an_error(fitted_demo, capsys):
    _, clip, model = fitted_demo
    assert main(["synthesize", "--model", str(model), "--audio", str(clip.wav)]) == 2
    assert "--out" in capsys.readouterr().err


def test_exit_codes_are_distinct_and_documented(tmp_path, capsys, monkeypatch):
    """Usage 2 (argparse and bad options/config), data 3, internal 1; all listed in --help."""
    with pytest.raises(SystemExit) as exc:
        main(["track"])  # argparse: missing arguments
    assert exc.value.code == 2
    bad = tmp_path / "bad.yaml"
    bad.write_text("tracking:\n  max_pionts: 3\n")
    assert main(["track", "v.mp4", "--out", "t.npz", "--config", str(bad)]) == 2
    assert "tracking.max_pionts" in capsys.readouterr().err
    import facedyn.pipeline.track

    def boom(*a, **k):
        raise RuntimeError("a bug")

    monkeypatch.setattr(facedyn.pipeline.track, "track_clip", boom)
    assert main(["track", "v.mp4", "--out", "t.npz"]) == 1
    err = capsys.readouterr().err
    assert "Traceback" in err and "internal error" in err
    with pytest.raises(SystemExit):
        main(["--help"])
    out = capsys.readouterr().out
    for words in ("0 success", "1 internal error", "2 usage error", "3 data error"):
        assert words in out


@pytest.mark.parametrize(("flags", "level"), [(["-q"], "WARNING"), ([], "INFO"), (["-v"], "DEBUG")])
def test_quiet_and_verbose_set_the_log_level(tmp_path, flags, level):
    import logging

    table = tmp_path / "m.tsv"
    table.write_text("method\trmse_px\nfull\t1.0\n")
    assert main([*flags, "summarize", str(table), "--out", str(tmp_path / "s.tsv")]) == 0
    assert logging.getLevelName(logging.getLogger("facedyn").level) == level


def test_outputs_say_which_landmark_backend_ran_and_what_was_untracked(tmp_path):
    import json

    from facedyn.pipeline.outputs import _tracking_note

    clip = tmp_path / "clips" / "a"
    clip.mkdir(parents=True)
    stats = {"landmarks": None, "n_frames": 100, "untracked_frames": 12}
    stats["untrusted_frames"] = {"blank": 0, "garbage": 9, "frozen": 0}
    (clip / "tracks.json").write_text(json.dumps(stats))
    lines = _tracking_note(tmp_path)
    assert lines[0].startswith("WARNING") and "Haar face box" in lines[0]
    assert "12 of 100 frames untracked (9 garbage)" in lines[1]
    stats.update(landmarks="litert-face-mesh", untracked_frames=0)
    (clip / "tracks.json").write_text(json.dumps(stats))
    assert _tracking_note(tmp_path) == [
        f"{tmp_path}: facial landmarks by litert-face-mesh (1 clips)"
    ]
