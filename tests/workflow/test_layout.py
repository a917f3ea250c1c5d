"""The workflow says each thing once: the command line's layout (facedyn.pipeline.outputs) is
the rules' outputs, wildcards are constrained in common.smk alone, and every rule calls the
package the same way, through a script adapter whose params carry the code it runs."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
from conftest import REPO, workflow_rules, write_tiny_config

from facedyn.pipeline import outputs as layout

RULES = REPO / "workflow" / "rules"
SCRIPTS = REPO / "workflow" / "scripts"


@pytest.fixture(scope="module")
def rules(tmp_path_factory) -> dict[str, dict]:
    work = tmp_path_factory.mktemp("layout")
    return workflow_rules(work, write_tiny_config(work))


def test_every_output_of_a_dataset_is_in_its_folder(rules):
    """`facedyn outputs` counts the files under results/{dataset}/ and results/summary/."""
    folders = [layout.DATASET_DIR.format(dataset=name) for name in ("{dataset}", "tiny")]
    for name, rule in rules.items():
        for out in rule["output"]:
            if name == "demo_clip":
                assert out.startswith("data/demo/"), out
            elif name == "datasets_summary":
                assert out.startswith(layout.SUMMARY_DIR + "/"), out
            else:
                assert out.startswith(tuple(f + "/" for f in folders)), (name, out)


def test_the_listing_patterns_are_the_rules_outputs(rules):
    # the sweep's job holds both grid points of the tiny config (n_det 1 and 2)
    points = [
        layout.SWEEP_POINT.format(dataset="tiny", features="periodogram", nd=nd, ns=1, u=2)
        for nd in (1, 2)
    ]
    assert rules["sweep_tiny_0"]["output"] == points
    assert not [name for name in rules if name.startswith("sweep_tiny_") and name[-1] != "0"]
    assert f'SWEEP_POINT = "{layout.SWEEP_POINT}"' in (RULES / "common.smk").read_text()
    stats = layout.CLIP_STATS.format(dataset="tiny", clip="demo")
    assert stats in rules["track_tiny_0"]["output"]
    metrics = layout.CLIP_METRICS.format(dataset="tiny", clip="demo")
    assert metrics in rules["evaluate_tiny_0"]["output"]
    # the summary folder is the dataset name common.smk reserves for it
    assert layout.SUMMARY_DIR == layout.DATASET_DIR.format(dataset="summary")
    assert re.search(r'RESERVED_NAMES = \("summary",\)', (RULES / "common.smk").read_text())
    # make demo and make report write the report where the listing looks for it
    makefile = (REPO / "Makefile").read_text()
    assert re.findall(r"--report (\S+)", makefile) == [layout.REPORT, layout.REPORT]


def test_wildcards_are_constrained_once_in_common_smk():
    for smk in sorted(RULES.glob("*.smk")):
        text = smk.read_text()
        assert text.count("wildcard_constraints") == (smk.name == "common.smk"), smk.name
        # no pattern of a rule constrains its own wildcard ("{clip,[a-z]+}")
        assert not re.search(r"\{\w+,[^}]*\}", text), smk.name


def test_every_rule_calls_the_package_through_an_adapter_with_its_code(rules):
    for name, rule in rules.items():
        if name == "all":
            continue
        assert rule["shell"] is None, f"rule {name} has a shell command"
        script = Path(rule["script"] or "")
        assert script.parent == Path("../scripts"), f"rule {name} has no script adapter"
        adapter = SCRIPTS / script.name
        text = adapter.read_text()
        assert len(text.splitlines()) <= 30, adapter
        assert re.search(r"run_logged\(\s*sm\.log\[0\],", text), adapter
        # params: code=package_code(<this adapter>), which hashes the modules it imports
        code = rule["params"].get("code", "")
        assert re.fullmatch(rf"{script.name} and \d+ facedyn modules: [0-9a-f]{{16}}", code), (
            name,
            code,
        )
        assert int(code.split(" and ")[1].split()[0]) > 1, code


def test_listing_names_what_a_person_opens(tmp_path, monkeypatch):
    config = write_tiny_config(tmp_path)
    monkeypatch.chdir(tmp_path)
    d = Path(layout.DATASET_DIR.format(dataset="tiny"))
    point = Path(layout.SWEEP_POINT.format(dataset="tiny", features="mfcc", nd=1, ns="auto", u=2))
    files = {
        d / "metrics.tsv": "x",
        d / "model.npz": "x",
        d / "sweep" / "heatmap.png": "x",
        point: "{}",
        point.with_name("extra.png"): "x",  # inside a grid point: counted, not listed
        Path(layout.CLIP_STATS.format(dataset="tiny", clip="demo")): (
            '{"landmarks": "face-mesh", "n_frames": 10, "untracked_frames": 0}'
        ),
        Path(layout.REPORT): "x",
    }
    for path, text in files.items():
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
    assert layout.list_outputs(config) == [
        f"{d}/: 6 files",
        f"  {d / 'metrics.tsv'}",
        f"  {d / 'sweep' / 'heatmap.png'}",
        f"{d}: facial landmarks by face-mesh (1 clips)",
        f"report: {layout.REPORT}  (open it in a browser)",
    ]


def test_matches_folder_takes_one_path_component_per_wildcard():
    pattern = layout.SWEEP_POINT
    assert layout.matches_folder(pattern, "results/a/sweep/mfcc/nd~1/ns~2/u~3/metrics.json")
    assert layout.matches_folder(pattern, "results/a/sweep/mfcc/nd~1/ns~2/u~3/x/y.png")
    assert not layout.matches_folder(pattern, "results/a/sweep/heatmap.png")
    assert not layout.matches_folder(pattern, "results/a/b/sweep/mfcc/nd~1/ns~2/u~3/m.json")
    assert layout.under_dataset(layout.CLIP_STATS, clip="*") == "clips/*/tracks.json"
    with pytest.raises(ValueError, match="not under results/"):
        layout.under_dataset(layout.REPORT)
