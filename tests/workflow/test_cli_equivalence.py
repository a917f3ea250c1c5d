"""The command line and the workflow give the same model from the same clips and config:
`facedyn fit --config CONFIG CLIPS` against the workflow's results/{dataset}/model.npz (every
array equal, the JSON header equal but for wall-clock timings)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from conftest import compare_file, run_snakemake

REPO = Path(__file__).resolve().parents[2]


def _cli_fit(work: Path, config: Path, clips: list[str], out: str) -> Path:
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "facedyn",
            "-q",
            "fit",
            "--config",
            str(config),
            *clips,
            "--out",
            out,
        ],
        cwd=work,
        capture_output=True,
        text=True,
        timeout=900,
    )
    assert proc.returncode == 0, proc.stderr
    return work / out


def test_cli_fit_equals_the_workflow_model_on_the_demo_clip(reference_run):
    work, config = reference_run
    model = _cli_fit(work, config, ["data/demo/demo.mp4:data/demo/demo.wav"], "cli_model.npz")
    assert compare_file(work / "results/tiny/model.npz", model) is None


@pytest.mark.data
@pytest.mark.slow
def test_cli_fit_equals_the_workflow_model_on_grid(grid_dir, tmp_path):
    """config/grid.yaml on three of its clips (two train, one tests), as the workflow runs it."""
    cfg = yaml.safe_load((REPO / "config/grid.yaml").read_text())
    rows = (REPO / "config/grid_clips.tsv").read_text().splitlines()
    train = [r for r in rows[1:] if r.endswith("\ttrain")][:2]
    test = [r for r in rows[1:] if r.endswith("\ttest")][:1]
    (tmp_path / "clips.tsv").write_text("\n".join([rows[0], *train, *test]) + "\n")
    cfg.update(dataset="grid_tiny", clips=str(tmp_path / "clips.tsv"), clips_root=str(grid_dir))
    cfg["sweep"] = {"n_det": [], "n_stoch": [], "u_dim": []}
    # 150 training frames: a few shape coordinates, or no order fits (the plumbing is tested)
    cfg["model"]["shape_components"] = 3
    config = tmp_path / "grid_tiny.yaml"
    config.write_text(yaml.safe_dump(cfg))
    out = run_snakemake(tmp_path, config, "results/grid_tiny/model.npz")
    assert out.returncode == 0, out.stderr[-4000:]
    clips = [str(grid_dir / r.split("\t")[1]) for r in train]
    model = _cli_fit(tmp_path, config, clips, "cli_model.npz")
    assert compare_file(tmp_path / "results/grid_tiny/model.npz", model) is None
