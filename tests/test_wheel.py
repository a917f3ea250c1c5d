"""An installed facedyn validates a config outside any checkout: the schemas are package data.

The wheel is built from a copy of the sources (so the checkout gets no build/ or egg-info),
installed into a folder of its own, and run from a temporary folder outside the repository
with only that folder on the path: ``facedyn fit --config some.yaml`` names a misspelled key
and fits with a good config.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest
import yaml

REPO = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.slow


def _run(args: list[str], cwd: Path, target: Path, timeout: int = 900):
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    env["PYTHONPATH"] = str(target)
    return subprocess.run(
        [sys.executable, *args], cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout
    )


@pytest.fixture(scope="module")
def installed(tmp_path_factory) -> Path:
    """facedyn's wheel, built from a copy of the sources and installed with --target."""
    tmp = tmp_path_factory.mktemp("wheel")
    src = tmp / "src"
    shutil.copytree(
        REPO / "src", src / "src", ignore=shutil.ignore_patterns("__pycache__", "*.egg-info")
    )
    for name in ("pyproject.toml", "README.md"):
        shutil.copy2(REPO / name, src / name)
    dist, target = tmp / "dist", tmp / "target"
    pip = [sys.executable, "-m", "pip"]
    build = subprocess.run(
        [*pip, "wheel", "--no-deps", "--no-build-isolation", str(src), "-w", str(dist)],
        capture_output=True,
        text=True,
        timeout=900,
    )
    assert build.returncode == 0, build.stderr[-3000:]
    (wheel,) = dist.glob("facedyn-*.whl")
    names = zipfile.ZipFile(wheel).namelist()
    assert "facedyn/schemas/config.schema.yaml" in names
    assert "facedyn/schemas/clips.schema.yaml" in names
    install = subprocess.run(
        [*pip, "install", "--no-deps", "--target", str(target), str(wheel)],
        capture_output=True,
        text=True,
        timeout=900,
    )
    assert install.returncode == 0, install.stderr[-3000:]
    return target


@pytest.fixture(scope="module")
def outside(tmp_path_factory) -> tuple[Path, str]:
    """A folder outside the repository with a 3 s demo clip (``VIDEO:WAV``) in it."""
    from facedyn.data.demo import make_demo

    work = tmp_path_factory.mktemp("outside")
    assert REPO not in work.resolve().parents
    clip = make_demo(work / "demo", seed=3, seconds=3)
    return work, f"{clip.video}:{clip.wav}"


def test_facedyn_is_imported_from_the_installed_wheel(installed, outside):
    work, _ = outside
    out = _run(
        ["-c", "import facedyn, facedyn.config as c; print(facedyn.__file__)"], work, installed
    )
    assert out.returncode == 0, out.stderr
    assert Path(out.stdout.strip()).resolve().is_relative_to(installed.resolve())


def test_installed_fit_names_a_misspelled_config_key(installed, outside):
    work, clip = outside
    (work / "bad.yaml").write_text(yaml.safe_dump({"tracking": {"max_point": 60}}))
    out = _run(
        ["-m", "facedyn", "fit", clip, "--out", "bad.npz", "--config", "bad.yaml"], work, installed
    )
    assert out.returncode == 2, out.stderr
    assert "unknown key 'tracking.max_point'" in out.stderr and "max_points" in out.stderr
    assert "Traceback" not in out.stderr
    assert not (work / "bad.npz").exists()


def test_installed_fit_validates_and_runs_with_a_config(installed, outside):
    work, clip = outside
    config = {
        "tracking": {"max_points": 60, "min_points": 20, "stabilize": "none"},
        "model": {"horizon": 5},
        "split": {"kind": "half", "train_fraction": 0.5},
    }
    (work / "some.yaml").write_text(yaml.safe_dump(config))
    args = ["-m", "facedyn", "-q", "fit", clip, "--out", "m.npz", "--config", "some.yaml"]
    out = _run([*args, "--summary", "m.json"], work, installed)
    assert out.returncode == 0, out.stderr[-3000:]
    assert (work / "m.npz").stat().st_size > 0
    summary = json.loads((work / "m.json").read_text())
    # the config's keys took effect: its point count, horizon and split (the first half of
    # the 180 frames trains)
    assert 20 <= summary["n_points"] <= 60
    assert summary["horizon"] == 5
    assert summary["n_train_frames"] == 90
