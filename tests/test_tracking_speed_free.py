"""What the tracker's speed work must not change, checked without a clock (speed is measured in
bench/tracking.py): the fast garbage check decides as its definition does, the landmark
engines' native log lines never reach stderr while facedyn's own lines and errors do, and the
command line imports only what the command it runs needs."""

from __future__ import annotations

import math
import os
import re
import subprocess
import sys

import cv2
import numpy as np
import pytest

from facedyn.tracking import landmarks as fl
from facedyn.tracking.tracker import (
    _BLOCKY_MAX,
    _GREY_CHROMA,
    _GREY_MAX,
    _GREY_STD,
    _GREY_TOL,
    _MB,
    _region_garbage,
)


# ------------------------------------------------------------------ the garbage check
def _region_garbage_reference(image, box, margin=0.1) -> bool:
    """The garbage check as defined (tracking._GREY_MAX ... _BLOCKY_MAX), in plain float64."""
    mb = _MB
    h, w = image.shape[:2]
    x, y, bw, bh = box
    x0 = max(0, int((x - margin * bw) // mb) * mb)
    y0 = max(0, int((y - margin * bh) // mb) * mb)
    x1 = min(w // mb * mb, math.ceil((x + (1 + margin) * bw) / mb) * mb)
    y1 = min(h // mb * mb, math.ceil((y + (1 + margin) * bh) / mb) * mb)
    if x1 - x0 < 2 * mb or y1 - y0 < 2 * mb:
        return False
    crop = np.ascontiguousarray(image[y0:y1, x0:x1])
    rows, cols = (y1 - y0) // mb, (x1 - x0) // mb
    if crop.ndim == 3:
        yuv = cv2.cvtColor(crop, cv2.COLOR_RGB2YUV).astype(np.float64)
        luma = yuv[:, :, 0]
        chroma = np.abs(yuv[:, :, 1:] - 128).reshape(rows, mb, cols, mb, 2).mean(axis=(1, 3))
        neutral = (chroma < _GREY_CHROMA).all(axis=2)
    else:
        luma = crop.astype(np.float64)
        neutral = np.ones((rows, cols), bool)
    blocks = luma.reshape(rows, mb, cols, mb)
    tol, flat = (_GREY_TOL, _GREY_STD) if not neutral.all() else (2.0, 0.5)
    fill = (
        neutral & (np.abs(blocks.mean(axis=(1, 3)) - 128) < tol) & (blocks.std(axis=(1, 3)) < flat)
    )
    if fill.sum() >= 2 and fill.mean() > _GREY_MAX:
        return True
    dx, dy = np.abs(np.diff(luma, axis=1)), np.abs(np.diff(luma, axis=0))
    step = 0.5 * (dx.mean() + dy.mean())
    edge = 0.5 * (dx[:, mb - 1 :: mb].mean() + dy[mb - 1 :: mb, :].mean())
    return bool(step > 0.5 and edge > _BLOCKY_MAX * step)


def _pictures(rng) -> list[np.ndarray]:
    """Clean textures (colour and grey), grey fill, pasted blocks and flat pictures."""
    tex = cv2.GaussianBlur(rng.random((240, 320, 3)).astype(np.float32) * 255, (0, 0), 3)
    tex = cv2.normalize(tex, None, 20, 235, cv2.NORM_MINMAX).astype(np.uint8)
    grey = np.repeat(cv2.cvtColor(tex, cv2.COLOR_RGB2GRAY)[:, :, None], 3, axis=2)
    out = [tex, grey, np.full_like(tex, 128), np.zeros_like(tex)]
    for base in (tex, grey):
        for fraction in (0.02, 0.06, 0.3):  # decoder grey fill in some macroblocks
            f = base.copy()
            for _ in range(int(fraction * 300)):
                by, bx = rng.integers(0, 15), rng.integers(0, 20)
                f[16 * by : 16 * by + 16, 16 * bx : 16 * bx + 16] = 128 + rng.integers(-1, 2)
            out.append(f)
        f = base.copy()  # blocks pasted from elsewhere
        for _ in range(60):
            by, bx, sy, sx = rng.integers(0, 15, 2).tolist() + rng.integers(0, 15, 2).tolist()
            f[16 * by : 16 * by + 16, 16 * bx : 16 * bx + 16] = np.roll(base, (37, 53), (0, 1))[
                16 * sy : 16 * sy + 16, 16 * sx : 16 * sx + 16
            ]
        out.append(f)
    return out


def test_fast_garbage_check_decides_as_its_definition(rng):
    pictures = _pictures(rng)
    seen = set()
    for img in pictures + [p[:, :, 0].copy() for p in pictures]:
        for _ in range(25):
            bw, bh = rng.uniform(20, 300), rng.uniform(20, 220)
            box = (rng.uniform(-30, 320 - bw / 2), rng.uniform(-30, 240 - bh / 2), bw, bh)
            want = _region_garbage_reference(img, box)
            assert _region_garbage(img, box) == want, box
            seen.add(want)
    assert seen == {True, False}  # both answers were exercised


# ------------------------------------------------------------- the engines' log lines
#: What the landmark engines' native libraries print (TensorFlow Lite, absl), written out here
#: independently of facedyn.tracking.landmarks.
ENGINE_LOG = re.compile(
    r"^(INFO: Created TensorFlow Lite|WARNING: All log messages before absl::InitializeLog"
    r"|[IW]\d{4} \d\d:\d\d:[\d.]+ +\d+ \S+:\d+\])",
    re.M,
)


def test_native_log_filter_drops_engine_lines_only(capfd):
    lines = [
        b"INFO: Created TensorFlow Lite XNNPACK delegate for CPU.\n",
        b"WARNING: All log messages before absl::InitializeLog() is called are written to STDERR\n",
        b"W0000 00:00:1798049417.194319    5496 inference_feedback_manager.cc:114] Feedback "
        b"manager requires a model with a single signature inference.\n",
        b"I0000 00:00:1798049417.2 77 gl_context.cc:357] GL version: 3.2\n",
        b"E0000 00:00:1798049417.3 77 calculator_graph.cc:887] a real error\n",
        b"something else a library says\n",
    ]
    with pytest.raises(ValueError, match="inside"):
        with fl._native_log_filtered():
            for line in lines:
                os.write(2, line)
            print("facedyn's own line", file=sys.stderr)
            raise ValueError("an exception inside")
    os.write(2, b"after the filter\n")
    err = capfd.readouterr().err
    assert not ENGINE_LOG.search(err), err
    for kept in ("a real error", "something else a library says", "facedyn's own line"):
        assert kept in err
    assert err.index("facedyn's own line") < err.index("after the filter")


def _engines() -> list:
    out = []
    for name in fl.ENGINES:
        ok = fl.engine_name(fl.LandmarkParams(engine=name)) == name
        out.append(pytest.param(name, marks=[] if ok else pytest.mark.skip(f"{name}: absent")))
    return out


@pytest.fixture(scope="module")
def one_second_clip(tmp_path_factory):
    from facedyn.data import demo

    return demo.make_demo(tmp_path_factory.mktemp("clip"), seed=0, seconds=1.0).video


@pytest.mark.slow
@pytest.mark.parametrize("engine", _engines())
def test_track_command_shows_no_engine_log_lines(engine, one_second_clip, tmp_path):
    env = {**os.environ, fl.ENGINE_ENV: engine, "OMP_NUM_THREADS": "1"}
    cmd = [sys.executable, "-m", "facedyn", "track", str(one_second_clip)]
    r = subprocess.run(
        [*cmd, "--out", str(tmp_path / "t.npz")],
        capture_output=True,
        text=True,
        env=env,
        timeout=600,
    )
    assert r.returncode == 0, r.stderr
    assert f"landmarks: {engine}" in r.stdout  # the engine did run
    assert not ENGINE_LOG.search(r.stderr), r.stderr
    assert re.search(r"^track demo\.mp4: 60/60 frame", r.stderr, re.M), r.stderr  # facedyn's
    # an error of facedyn's still reaches stderr
    r = subprocess.run(
        [*cmd, "--out", str(tmp_path / "t2.npz"), "--min-points", "300"],
        capture_output=True,
        text=True,
        env=env,
        timeout=600,
    )
    assert r.returncode != 0
    assert "facedyn track: error:" in r.stderr and not ENGINE_LOG.search(r.stderr), r.stderr


# ------------------------------------------------------------------ start-up imports
HEAVY = ("matplotlib", "sklearn", "pandas", "mediapipe", "scipy.signal", "scipy.stats", "av")


def _imported_after(code: str) -> set[str]:
    probe = f"import sys\n{code}\nprint(' '.join(sorted(sys.modules)))"
    out = subprocess.run(
        [sys.executable, "-c", probe], capture_output=True, text=True, check=True, timeout=300
    ).stdout.split()
    return {m for m in out for h in HEAVY if m == h or m.startswith(h + ".")}


@pytest.mark.parametrize(
    "command, allowed",
    # a command with config sections reads the schema through facedyn.config, which imports
    # pandas (for the clip table) as it loads
    [("", ()), ("demo-clip", ()), ("grid", ()), ("track", ("pandas",))],
)
def test_parser_of_one_command_imports_nothing_heavy(command, allowed):
    code = f"from facedyn.cli import build_parser; build_parser({command!r})"
    heavy = {m for m in _imported_after(code) if m.split(".")[0] not in allowed}
    assert not heavy, f"`facedyn {command} --help` imports {sorted(heavy)}"


def test_every_command_still_has_its_options():
    from facedyn.cli import build_parser

    full = build_parser()._subparsers._group_actions[0].choices
    for name, sub in full.items():
        one = build_parser(name)._subparsers._group_actions[0].choices
        assert list(one) == list(full)
        assert [a.dest for a in one[name]._actions] == [a.dest for a in sub._actions], name
