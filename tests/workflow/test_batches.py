"""The per-clip stages run as batch jobs (config ``jobs:``): the reference clip alone, then
the other clips in batches that reuse its point set; the test clips' chain in batches. Dry
runs on a clip table of empty files (nothing is read before a job runs)."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
import yaml
from conftest import REPO, job_counts, run_snakemake, workflow_rules

CLIPS = ["c0", "c1", "c2", "c3", "c4", "c5", "c6"]  # c0 the reference; c5, c6 test
TEST = {"c5", "c6"}


def _config(
    work: Path, jobs: dict | None = None, rows: list[str] | None = None, sweep: dict | None = None
) -> Path:
    work.mkdir(parents=True, exist_ok=True)
    for c in CLIPS:
        (work / f"{c}.mp4").write_bytes(b"")
    table = rows or [f"{c}\t{work / c}.mp4\t{'test' if c in TEST else 'train'}" for c in CLIPS]
    (work / "clips.tsv").write_text("clip\tvideo\trole\n" + "\n".join(table) + "\n")
    cfg = yaml.safe_load((REPO / "config" / "config.yaml").read_text())
    cfg.update(dataset="spk", clips=str(work / "clips.tsv"), split={"kind": "clips"})
    cfg["sweep"] = sweep or {"n_det": [], "n_stoch": [], "u_dim": []}
    if jobs is not None:
        cfg["jobs"] = jobs
    path = work / "batches.yaml"
    path.write_text(yaml.safe_dump(cfg))
    return path


def test_clips_are_tracked_and_tested_in_batches(tmp_path):
    config = _config(tmp_path, {"track_clips": 2, "test_clips": 1})
    plan = job_counts(run_snakemake(tmp_path, config, "--dry-run", "--quiet", "rules"))
    # the reference alone, then the 6 others two by two
    assert sorted(k for k in plan if k.startswith("track_")) == [f"track_spk_{b}" for b in range(4)]
    for stage in ("synthesize", "render", "evaluate", "error_figures", "speech_figure"):
        assert sorted(k for k in plan if k.startswith(f"{stage}_")) == [
            f"{stage}_spk_0",
            f"{stage}_spk_1",
        ], plan
    assert plan["train_list"] == plan["fit"] == plan["baselines"] == 1
    assert plan["total"] == 4 + 5 * 2 + 8  # + the list, fit, baselines, 4 summaries, all


@pytest.mark.parametrize(
    ("size", "jobs"),
    [(1, [[1], [2], [4], [1], [2], [4]]), (2, [[1, 2], [4], [1, 2], [4]]), (6, [[1, 2, 4]] * 2)],
)
def test_sweep_points_are_batched_within_a_feature_set_and_u_dim(tmp_path, size, jobs):
    """jobs.sweep_points points per job, never mixing speech feature sets or u_dim: 3 n_det
    x 2 u_dim points give 6 jobs of one point (the default), 4 jobs or 2 (6 a job)."""
    grid = {"n_det": [1, 2, 4], "n_stoch": [1], "u_dim": [2, 4]}
    config = _config(tmp_path, {"sweep_points": size}, sweep=grid)
    rules = workflow_rules(tmp_path, config)
    sweep = sorted(
        (k for k in rules if re.fullmatch(r"sweep_spk_\d+", k)), key=lambda k: int(k[10:])
    )
    got = []
    for name in sweep:
        outs = rules[name]["output"]
        u = {re.search(r"/u~(\d+)/", o).group(1) for o in outs}
        assert len(u) == 1, (name, outs)  # one u_dim a job
        got.append([int(re.search(r"/nd~(\d+)/", o).group(1)) for o in outs])
    assert got == jobs, got


def test_one_clip_plans_the_reference_and_its_own_batch(tmp_path):
    config = _config(tmp_path, {"track_clips": 2, "test_clips": 1})
    target = "results/spk/clips/c3/tracks.npz"
    out = run_snakemake(tmp_path, config, "--dry-run", target)
    plan = job_counts(
        run_snakemake(tmp_path, config, "--dry-run", "--quiet", "rules", "--", target)
    )
    assert plan == {"track_spk_0": 1, "track_spk_2": 1, "total": 2}, plan
    text = out.stdout + out.stderr
    # batch 2 (c3, c4) reads the reference's tracks and writes both clips' files
    assert "results/spk/clips/c0/tracks.npz" in text
    assert "results/spk/clips/c4/tracks.json" in text


def test_default_batches_on_the_demo_config(tmp_path):
    plan = job_counts(run_snakemake(tmp_path, _config(tmp_path), "--dry-run", "--quiet", "rules"))
    assert [k for k in plan if k.startswith("track_")] == ["track_spk_0", "track_spk_1"]
    assert [k for k in plan if k.startswith("evaluate_")] == ["evaluate_spk_0"]


@pytest.mark.parametrize("size", [0, "many"])
def test_bad_batch_size_is_named(tmp_path, size):
    out = run_snakemake(
        tmp_path, _config(tmp_path, {"track_clips": size}), "--dry-run", "--quiet", "rules"
    )
    assert out.returncode != 0
    assert "key 'jobs.track_clips'" in out.stdout + out.stderr


def test_every_bad_row_of_the_clip_table_is_named_at_once(tmp_path):
    rows = [
        f"c0\t{tmp_path}/c0.mp4\ttrain",
        f"c 1\t{tmp_path}/c1.mp4\ttrain",  # a space: not a clip id
        f"c2\t{tmp_path}/c2.mp4\ttest",
        f"c3\t{tmp_path}/c3.mp4\tvalidation",  # not a role
    ]
    out = run_snakemake(tmp_path, _config(tmp_path, rows=rows), "--dry-run", "--quiet", "rules")
    text = out.stdout + out.stderr
    assert out.returncode != 0
    assert re.search(r"line 3: key 'clip'", text), text[-3000:]
    assert re.search(r"line 5: key 'role'", text), text[-3000:]
    assert not (tmp_path / "results").exists()


def _two_datasets(work: Path) -> Path:
    """The batch config with ``datasets:`` spk and spk_x (a name that starts with the other's)."""
    config = _config(work, {"track_clips": 2, "test_clips": 1})
    cfg = yaml.safe_load(config.read_text())
    cfg["datasets"] = [{"name": n, "clips": cfg["clips"]} for n in ("spk", "spk_x")]
    config.write_text(yaml.safe_dump(cfg))
    return config


def _batch_rules(work: Path, config: Path, *jobs: str) -> set[str]:
    """The batch rules (track_..., evaluate_...) the workflow defines when run for ``jobs``."""
    extra = ("--target-jobs", *jobs) if jobs else ()
    out = run_snakemake(work, config, "--list-rules", *extra)
    assert out.returncode == 0, (out.stdout + out.stderr)[-3000:]
    names = set(out.stdout.split())
    stages = ("track", "speech_figure", "synthesize", "render", "evaluate", "error_figures")
    return {n for n in names if re.fullmatch(rf"(?:{'|'.join(stages)})_\w+_\d+", n)}


def test_a_cluster_job_defines_its_own_datasets_batch_rules_only(tmp_path):
    """A cluster job's Snakemake runs given jobs (--target-jobs); it defines the batch rules of
    their dataset only (by the batch rule's name or the dataset wildcard), and every dataset's
    for a job that is not one dataset's. The job is planned as in the whole workflow."""
    config = _two_datasets(tmp_path)
    every = _batch_rules(tmp_path, config)
    own = {"spk": {r for r in every if re.fullmatch(r"[a-z_]+_spk_\d+", r)}}
    own["spk_x"] = every - own["spk"]
    assert len(own["spk"]) == len(own["spk_x"]) == 4 + 5 * 2, every
    assert _batch_rules(tmp_path, config, "track_spk_x_1:") == own["spk_x"]
    assert _batch_rules(tmp_path, config, "error_figures_spk_0:") == own["spk"]
    assert _batch_rules(tmp_path, config, "fit:dataset=spk_x") == own["spk_x"]
    assert _batch_rules(tmp_path, config, "fit:dataset=spk", "evaluate_spk_x_1:") == every
    assert _batch_rules(tmp_path, config, "datasets_summary:") == every
    assert _batch_rules(tmp_path, config, "all:") == every
    job = ("--allowed-rules", "track_spk_x_0", "--force", "--target-jobs", "track_spk_x_0:")
    plan = job_counts(run_snakemake(tmp_path, config, "--dry-run", "--quiet", "rules", *job))
    assert plan == {"track_spk_x_0": 1, "total": 1}, plan


@pytest.mark.parametrize("split", [None, {"kind": "half"}, {"kind": "clips"}])
def test_a_role_column_is_not_ignored_by_the_default_split(tmp_path, split):
    """A table whose role column names test clips, with split.kind left to its default
    (half, which ignores roles), stops before any job and names both fixes; a split the config
    chose runs as chosen."""
    config = _config(tmp_path)
    cfg = yaml.safe_load(config.read_text())
    cfg.pop("split")
    if split is not None:
        cfg["split"] = split
    config.write_text(yaml.safe_dump(cfg))
    out = run_snakemake(tmp_path, config, "--dry-run")
    text = out.stdout + out.stderr
    if split is None:
        assert out.returncode != 0
        assert f"clip table {tmp_path / 'clips.tsv'} has a role column naming test clips" in text
        assert "split: {kind: clips}" in text and "split: {kind: half}" in text, text[-2000:]
        assert "Job stats" not in text
    else:
        assert out.returncode == 0, text[-3000:]
        tested = set(re.findall(r"results/spk/test/(\w+)/synth\.npz", text))
        assert tested == (set(CLIPS) if split["kind"] == "half" else TEST), tested


def _sbatch_units(text: str) -> list[frozenset[str]]:
    """The jobs of a dry run's printout under a cluster executor, as the units it submits:
    each group job's rules together ("Group job NAME (jobs in lexicogr. order):", its jobs
    indented below it), every other job (``rule NAME:`` at the line's start) alone, but the
    localrules, which run where Snakemake runs."""
    from slurm_harness import local_rules

    units: list[set[str]] = []
    in_group = False
    for line in text.splitlines():
        if re.search(r"\] Group job \w+ \(jobs in lexicogr\. order\):$", line):
            units.append(set())
            in_group = True
        elif m := re.fullmatch(r"( *)rule (\w+):", line):
            if m.group(1) and in_group:
                units[-1].add(m.group(2))
            else:
                in_group = False
                units.append({m.group(2)})
    return [frozenset(u) for u in units if not u <= local_rules()]


def test_a_test_batchs_chain_is_two_group_jobs_under_the_slurm_profile(tmp_path):
    """Under profiles/slurm each test batch's synthesis with its videos, and its evaluation
    with its error figures, are one sbatch job each (BATCH_GROUPS), per batch and never
    across batches; the fit with the baselines one more (the profile's groups); and
    slurm_harness.sbatch_jobs, which the SLURM test and bench/parse_time.py count by, counts
    what the plan submits."""
    from slurm_harness import sbatch_jobs

    config = _config(tmp_path, {"track_clips": 2, "test_clips": 1})
    profile = ("--profile", str(REPO / "profiles" / "slurm"), "--slurm-no-account")
    resources = ("--default-resources", "slurm_partition=debug")
    out = run_snakemake(tmp_path, config, "--dry-run", *profile, *resources)
    counts = job_counts(out)
    units = _sbatch_units(out.stdout + out.stderr)
    groups = {u for u in units if len(u) > 1}
    assert groups == {frozenset({f"synthesize_spk_{b}", f"render_spk_{b}"}) for b in (0, 1)} | {
        frozenset({f"evaluate_spk_{b}", f"error_figures_spk_{b}"}) for b in (0, 1)
    } | {frozenset({"fit", "baselines"})}, groups
    # 4 tracking batches, 2 speech figures, the 4 groups of the test batches, the fit's group
    assert len(units) == sbatch_jobs(counts) == 4 + 2 + 4 + 1, (units, counts)
