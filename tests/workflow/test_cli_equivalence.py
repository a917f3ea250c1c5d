"""The command line and the workflow give the same model from the same clips and config:
`facedyn fit --config CONFIG CLIPS` against the workflow's results/{dataset}/model.npz (every
array equal, the JSON header equal but for wall-clock timings). Here on the session's tiny run;
on GRID in tests/workflow/test_readme.py, against the README's own GRID run (config/grid.yaml
on three of its clips)."""

from __future__ import annotations

import ast
import shutil
from pathlib import Path

import yaml
from conftest import cli_fit, compare_file, workflow_rules

from facedyn.config import read_config

REPO = Path(__file__).resolve().parents[2]


def test_cli_fit_equals_the_workflow_model_on_the_demo_clip(reference_run):
    work, config = reference_run
    model = cli_fit(work, config, ["data/demo/demo.mp4:data/demo/demo.wav"], "cli_model.npz")
    assert compare_file(work / "results/tiny/model.npz", model) is None


def test_a_given_config_is_read_alone_as_the_command_line_reads_it(tmp_path):
    """``snakemake --configfile my.yaml`` in a folder holding config/config.yaml (as the
    repository's does) gives each key my.yaml leaves out the schema's default, as
    ``facedyn fit --config my.yaml`` does: none of the demo's settings leak in (its
    ``tracking.stabilize: none``, ``jobs.sweep_points: 6``). The config is the two-key
    my.yaml of the README's "Your own clips"."""
    demo = yaml.safe_load((REPO / "config/config.yaml").read_text())
    assert demo["tracking"]["stabilize"] == "none" and demo["jobs"]["sweep_points"] == 6
    (tmp_path / "config").mkdir()
    shutil.copy(REPO / "config/config.yaml", tmp_path / "config/config.yaml")
    (tmp_path / "clips.tsv").write_text(
        "clip\tvideo\taudio\ndemo\tdata/demo/demo.mp4\tdata/demo/demo.wav\n"
    )
    my = tmp_path / "my.yaml"
    my.write_text("dataset: me\nclips: clips.tsv\n")
    want = read_config(my)
    assert want["tracking"]["stabilize"] == "similarity" and want["jobs"]["sweep_points"] == 1
    rules = workflow_rules(tmp_path, my)
    assert ast.literal_eval(rules["track_me_0"]["params"]["tracking"]) == want["tracking"]
    # the sweep is off by default: no sweep job; the demo's grid would have made two
    assert not any(name.startswith("sweep_me_") for name in rules), sorted(rules)
