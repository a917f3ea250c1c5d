"""bench/eval_tables.py makes the README's demo table from a run's results: its rows, columns
and cells from metrics.tsv, its sample counts from the test clips' metrics.json, and where it
sits in README.md (tests/workflow/test_readme.py compares it with a fresh clone's make demo)."""

from __future__ import annotations

import importlib.util
import json
import re
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import REPO

from facedyn.pipeline import outputs as layout

SCRIPT = REPO / "bench" / "eval_tables.py"
COLUMNS = ["method", "metric", "value", "value_low", "value_high", "reading"]


@pytest.fixture(scope="module")
def tables():
    spec = importlib.util.spec_from_file_location("eval_tables", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _results(root: Path, samples: int = 7, clips=("a", "b")) -> Path:
    """results/ of a run of dataset ``demo``: a metrics.tsv of every README row and metric
    (value 1 + row/10 + column/100, interval +-0.5, full's reading empty), a method the
    README leaves out, one metric undefined, and each test clip's metrics.json."""
    d = root / layout.DATASET_DIR.format(dataset="demo")
    d.mkdir(parents=True)
    lines = ["\t".join(COLUMNS)]
    methods = ["truth", "lagged_ridge_sampled", *(m for m, _ in _ROWS)]
    for i, method in enumerate(methods):
        for j, metric in enumerate(_METRICS):
            value = 1 + i / 10 + j / 100
            reading = "" if method == "full" else ("tie", "reference better")[i % 2]
            if method == "mean_shape" and metric == "lsd_velocity_db":
                value = float("nan")
            lines.append(f"{method}\t{metric}\t{value}\t{value - 0.5}\t{value + 0.5}\t{reading}")
    (d / "metrics.tsv").write_text("\n".join(lines) + "\n")
    for clip in clips:
        path = root / layout.CLIP_METRICS.format(dataset="demo", clip=clip)
        path.parent.mkdir(parents=True)
        path.write_text(json.dumps({"meta": {"samples": samples}, "table": []}))
    return d


_ROWS = [("mean_shape", ""), ("nearest_neighbour", ""), ("lagged_ridge", ""), ("arx", "")]
_ROWS += [("arx_sampled", ""), ("deterministic", ""), ("gaussian", ""), ("full", "")]
_METRICS = ["rmse_px", "energy_score", "coverage_90", "aperture_corr", "lsd_velocity_db"]
_METRICS += ["kurtosis_gap", "variogram_score"]


def test_readme_table_rows_columns_cells_and_samples(tables, tmp_path):
    lines = tables.readme_table(_results(tmp_path)).splitlines()
    assert lines[0] == (
        "| method | samples | RMSE (px) | energy score | 90 % coverage | aperture corr. "
        "| LSD velocity (dB) | kurtosis gap |"
    )
    assert lines[1] == "|---|---|---|---|---|---|---|---|"
    names = [line.split(" | ")[0][2:] for line in lines[2:]]
    assert names == [name for _, name in tables.README_ROWS]
    assert [line.split(" | ")[1] for line in lines[2:]] == ["1", "1", "1", "1", "7", "1", "7", "7"]
    # mean_shape is the README's first row and the file's third method (row 2: a tie)
    assert lines[2].split(" | ")[2:] == [
        "1.2 [0.7, 1.7] =",
        "1.21 [0.71, 1.71] =",
        "1.22 [0.72, 1.72] =",
        "1.23 [0.73, 1.73] =",
        "undefined",
        "1.25 [0.75, 1.75] = |",
    ]
    assert lines[3].split(" | ")[2] == "1.3 [0.8, 1.8] ▲"  # nearest_neighbour: full better
    assert lines[-1].split(" | ")[2] == "1.9 [1.4, 2.4]"  # full: no mark against itself


def test_sample_counts_must_agree_over_the_test_clips(tables, tmp_path):
    d = _results(tmp_path, clips=("a",))
    other = tmp_path / layout.CLIP_METRICS.format(dataset="demo", clip="b")
    other.parent.mkdir(parents=True)
    other.write_text(json.dumps({"meta": {"samples": 3}}))
    with pytest.raises(SystemExit, match=r"\[3, 7\] sample counts"):
        tables.samples_drawn(d)


def test_the_readme_table_is_found_where_the_readme_has_it(tables):
    text = (REPO / "README.md").read_text()
    start, end = tables.readme_span(text)
    table = text[start:end].splitlines()
    assert table[0].startswith(tables.README_HEADER)
    assert len(table) == 2 + len(tables.README_ROWS)
    assert all(line.startswith("|") for line in table)
    assert text.rfind("\n### ", 0, start) + 1 == text.rfind(tables.README_SECTION, 0, start)
    assert not text[end:].startswith("|")


def test_machine_line_is_written_once_after_the_table(tables, tmp_path):
    root = _results(tmp_path)
    text = "# x\n\n" + tables.README_SECTION + "\n\nIntro.\n\n| method | samples |\n\n(Mean.)\n"
    once = tables.update_readme(text, root)
    twice = tables.update_readme(once, root)
    assert once == twice and once.count("Made on: ") == 1
    _, b, made_on = tables.readme_machine(once)
    assert made_on == tables.machine() and once[b:] == "\n(Mean.)\n"
    other = once.replace(made_on, "Other CPU (x family 1 model 2), AVX2")
    assert tables.readme_machine(other)[2].startswith("Other CPU")
    assert tables.update_readme(other, root) == once
    assert re.search(r"family \S+ model \S+\), (AVX-512|AVX2|no AVX2)$", made_on) or not (
        Path("/proc/cpuinfo").is_file()
    )


def test_each_machine_has_its_table_and_update_replaces_only_this_machines(
    tables, tmp_path, monkeypatch
):
    root = _results(tmp_path)
    line = tables.MACHINE_LINE.format
    text = (
        "# x\n\n"
        + tables.README_SECTION
        + "\n\n| method | samples |\n| old A |\n\n"
        + line("CPU A")
        + "\n\nProse.\n\n| method | samples |\n| old B |\n\n"
        + line("CPU B")
        + "\n\n### Next\n\n| method | samples |\n"
    )
    found = tables.readme_tables(text)
    assert [m for _, _, m in found] == ["CPU A", "CPU B"]  # not the table after the section
    assert text[slice(*tables.readme_span(text, "CPU B"))] == "| method | samples |\n| old B |\n"
    assert tables.readme_span(text, "CPU C") == tables.readme_span(text) == found[0][:2]
    monkeypatch.setattr(tables, "machine", lambda: "CPU B")
    b = tables.update_readme(text, root)
    assert "| old A |" in b and "| old B |" not in b and b.count("Made on: ") == 2
    assert b[slice(*tables.readme_span(b, "CPU B"))] == tables.readme_table(root) + "\n"
    monkeypatch.setattr(tables, "machine", lambda: "CPU C")  # a new machine: the first table
    c = tables.update_readme(text, root)
    assert [m for _, _, m in tables.readme_tables(c)] == ["CPU C", "CPU B"]
    assert "| old A |" not in c and "| old B |" in c


def test_update_readme_writes_the_table_and_nothing_else(tables, tmp_path):
    _results(tmp_path)
    readme = tmp_path / "README.md"
    before = (REPO / "README.md").read_text()
    readme.write_text(before)
    cmd = [sys.executable, str(SCRIPT), "--dataset", "demo", "--results", str(tmp_path / "results")]
    printed = subprocess.run([*cmd, "--readme"], capture_output=True, text=True, check=True)
    subprocess.run([*cmd, "--update-readme", str(readme)], capture_output=True, check=True)
    after = readme.read_text()
    here = tables.machine()  # this machine's table where the README has one, else the first
    start, end = tables.readme_span(after, here)
    assert after[start:end] == printed.stdout
    old_start, old_end = tables.readme_span(before, here)
    a, b, made_on = tables.readme_machine(after, here)
    old_a, old_b, _ = tables.readme_machine(before, here)
    assert made_on == here and a == end + 1  # the machine line after a blank line
    assert after[:start] == before[:old_start] and after[end:a] == before[old_end:old_a]
    assert after[b:] == before[old_b:]  # the line replaced, nothing else
    again = subprocess.run([*cmd, "--update-readme", str(readme)], capture_output=True, text=True)
    assert "the demo table unchanged" in again.stdout and readme.read_text() == after


def _sweep(root: Path) -> Path:
    """results/demo/sweep/ of three points at automatic orders: periodogram u_dim 4 (the best
    validation RMSE and energy, chosen), mfcc u_dim 4 (the best validation aperture
    correlation) and logmel u_dim 16, which could not be fitted."""
    d = root / "demo" / "sweep"
    d.mkdir(parents=True)
    cols = ["features", "u_dim", "n_det", "n_det_fitted", "n_stoch", "n_stoch_fitted", "error"]
    for score in ("deterministic_rmse_px", "full_energy_score", "deterministic_aperture_corr"):
        cols += [f"val_{score}", f"test_{score}"]
    rows = [
        ["periodogram", 4, "nan", 3, "nan", 7, "nan", 2.0, 2.5, 20.0, 21.0, 0.5, 0.55],
        ["mfcc", 4, "nan", 2, "nan", 9, "nan", 2.1, 2.2, 20.5, 20.25, 0.7, 0.65],
        ["logmel", 16, "nan", "nan", "nan", "nan", "too few frames", *["nan"] * 6],
    ]
    (d / "summary.tsv").write_text("\n".join("\t".join(map(str, r)) for r in [cols, *rows]) + "\n")
    chosen = {"features": "periodogram", "u_dim": 4, "n_det": None, "n_stoch": None}
    (d / "chosen.json").write_text(json.dumps({"chosen": chosen}))
    return root


def test_sweep_table_marks_the_chosen_point_the_best_values_and_the_failed_point(tables, tmp_path):
    lines = tables.sweep_table(_sweep(tmp_path) / "demo").splitlines()
    assert lines[0].startswith("| features | u_dim | n_det | n_stoch | deterministic RMSE")
    assert len(lines) == 5
    assert lines[2] == (
        "| **periodogram** | **4** | **3 (auto)** | **7 (auto)** | **2 * / 2.5** "
        "| **20 * / 21** | **0.5 / 0.55** |"
    )
    assert lines[3] == (
        "| mfcc | 4 | 2 (auto) | 9 (auto) | 2.1 / 2.2 | 20.5 / 20.25 | 0.7 * / 0.65 |"
    )
    assert lines[4] == "| logmel | 16 | auto | auto | not fitted: too few frames |  |  |"


def test_sweep_table_shows_the_sample_width_where_the_sweep_recorded_it(tables, tmp_path):
    """A summary with the stochastic variance ratio gets its column (blank for the point that
    could not be fitted); the older summary above has none."""
    root = _sweep(tmp_path)
    summary = root / "demo" / "sweep" / "summary.tsv"
    lines = summary.read_text().splitlines()
    ratios = ["stochastic_variance_ratio", "1.04", "19.7", "nan"]
    summary.write_text("\n".join(f"{a}\t{b}" for a, b in zip(lines, ratios, strict=True)) + "\n")
    out = tables.sweep_table(root / "demo").splitlines()
    assert out[0].endswith("| stationary / data variance |")
    assert out[2].endswith("| **0.5 / 0.55** | **1.04** |")
    assert out[3].endswith("| 0.7 * / 0.65 | 19.7 |")
    assert out[4] == "| logmel | 16 | auto | auto | not fitted: too few frames |  |  |  |"


def test_sweep_choice_lines_when_no_point_of_a_feature_set_was_fitted(tables):
    """HDTF's sweep fits no point (80 validation-training frames): chosen.json has no choice
    and no best point per feature set, and the lines say so instead of failing."""
    crit = {"column": "val_deterministic_rmse_px", "criterion": "deterministic_rmse_px"}
    c = {
        "chosen": None,
        "deterministic": crit,
        "stochastic": dict(crit, column="val_full_energy_score"),
        "errors": {"too few frames": 6},
        "failed_points": 6,
        "best_per_features": {"logmel": None, "periodogram": None},
    }
    assert tables.sweep_choice_lines(c) == [
        "Sweep: no point could be fitted (6x too few frames).",
        "- 6 point(s) could not be fitted",
        "- best logmel: no point could be fitted",
        "- best periodogram: no point could be fitted",
    ]


def test_sweep_table_from_the_command_line(tmp_path):
    proc = subprocess.run(
        [
            sys.executable,
            str(SCRIPT),
            "--dataset",
            "demo",
            "--results",
            str(_sweep(tmp_path)),
            "--sweep",
        ],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.count("\n") == 5 and "**periodogram**" in proc.stdout
