# Config validation, the clip table, the per-clip file patterns, input functions, wildcard
# constraints and the hash of the package code each rule runs (no rules here).
# Nothing here imports facedyn: the workflow parses with Snakemake alone (so it works as a
# Snakemake `module` and with --sdm conda); the rules call the package in their jobs, each
# through its adapter in workflow/scripts/.
import copy
import importlib.util
import re
import sys
from pathlib import Path
from types import SimpleNamespace

import jsonschema
import pandas as pd
import yaml
from snakemake.exceptions import WorkflowError
from snakemake.logging import logger

# workflow/rules/ as a source (a local folder, or remote when used as a Snakemake module)
RULES_DIR = workflow.current_basedir
_VALIDATORS = {}


def _defaults_filled(cls):
    """``cls`` that also writes each property's schema default into the data it checks."""
    check = cls.VALIDATORS["properties"]

    def properties(validator, props, instance, schema):
        if isinstance(instance, dict):
            for key, sub in props.items():
                if "default" in sub:
                    instance.setdefault(key, copy.deepcopy(sub["default"]))
        yield from check(validator, props, instance, schema)

    return jsonschema.validators.extend(cls, {"properties": properties})


def validator(name):
    """The validator of ``workflow/schemas/{name}``, read and built once per parse."""
    if name not in _VALIDATORS:
        with workflow.sourcecache.open(RULES_DIR.join(f"../schemas/{name}")) as fh:
            # libyaml where PyYAML has it: about ten times faster (README "Speed")
            schema = yaml.load(fh, Loader=getattr(yaml, "CSafeLoader", yaml.SafeLoader))
        _VALIDATORS[name] = _defaults_filled(jsonschema.Draft202012Validator)(schema)
    return _VALIDATORS[name]


def schema_error(err, where):
    """One message for a failed check: the key as a.b.c, the unknown keys by name."""
    key = ".".join(str(p) for p in err.absolute_path)
    if err.validator == "additionalProperties":
        known = err.schema.get("properties", {})
        extra = [f"{key}.{k}" if key else k for k in err.instance if k not in known]
        return (
            f"{where}: unknown key {', '.join(extra)}; allowed here: "
            f"{', '.join(sorted(known))} (config/README.md lists every key)."
        )
    return f"{where}: key '{key or '(top level)'}': {err.message}."


def validated(data, schema, where):
    """Validate (defaults filled in place); an unknown or bad key is named as a.b.c."""
    err = jsonschema.exceptions.best_match(validator(schema).iter_errors(data))
    if err is not None:
        raise WorkflowError(schema_error(err, where))


def read_clips(path, root, where="config"):
    """The clip table (TSV) indexed by clip id; relative paths resolved against ``root``.
    Checked as one table: every bad row is named in one message."""
    if not Path(path).is_file():
        raise WorkflowError(
            f"{where}: clip table {path} not found: write it (tab-separated, columns clip, "
            "video[, audio, role, truth]) or set 'clips:' to an existing table."
        )
    table = pd.read_csv(path, sep="\t", dtype=str, keep_default_na=False, comment="#")
    missing = [c for c in ("clip", "video") if c not in table.columns]
    if missing or table.empty:
        raise WorkflowError(
            f"clip table {path} (the config's clips:): missing column(s) "
            f"{', '.join(missing) or '(none: no rows)'}; it must be tab-separated with a header "
            "naming at least clip and video, one row a clip."
        )
    duplicated = sorted(set(table["clip"][table["clip"].duplicated()]))
    if duplicated:
        raise WorkflowError(
            f"clip table {path} (the config's clips:): duplicate clip id(s) {', '.join(duplicated)}."
        )
    rows = validator("clips.schema.yaml")
    bad = []
    for line, row in enumerate(table.to_dict(orient="records"), start=2):
        given = {k: v for k, v in row.items() if v != "" or k in ("clip", "video")}
        err = jsonschema.exceptions.best_match(rows.iter_errors(given))
        if err is not None:
            bad.append(schema_error(err, f"clip table {path}, line {line}"))
    if bad:
        more = f" (and {len(bad) - 5} more rows)" if len(bad) > 5 else ""
        raise WorkflowError(" ".join(bad[:5]) + more)
    for col in ("audio", "role", "truth"):
        if col not in table.columns:
            table[col] = ""
    if root is not None:
        for col in ("video", "audio", "truth"):
            table[col] = [
                str(Path(root) / v) if v and not Path(v).is_absolute() else v for v in table[col]
            ]
    return table.set_index("clip", drop=False)


# The config files Snakemake read (each --configfile in order, or config/config.yaml alone),
# named in every message about the config.
CONFIG_WHERE = "config (" + (", ".join(map(str, workflow.configfiles)) or "no file") + ")"
#: Whether the config itself chose split.kind (before the schema fills in the default).
SPLIT_KIND_GIVEN = "kind" in (config.get("split") or {})
validated(config, "config.schema.yaml", CONFIG_WHERE)

#: Sections a dataset of ``datasets:`` may override (the rest is shared by the whole run).
DATASET_SECTIONS = ("split", "tracking", "audio", "model", "synthesis", "evaluate", "sweep")
#: Output folders under results/ that are not datasets.
RESERVED_NAMES = ("summary",)


def merged(base, over):
    """``base`` with the keys of ``over`` laid over it, nested sections key by key."""
    out = copy.deepcopy(base)
    for key, value in over.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = merged(out[key], value)
        else:
            out[key] = copy.deepcopy(value)
    return out


def dataset_config(entry, where):
    """The whole config as one dataset sees it: the shared sections with its overrides."""
    own = {k: v for k, v in config.items() if k != "datasets"}
    own.update(dataset=entry["name"], clips=entry["clips"], clips_root=entry.get("clips_root"))
    own = merged(own, {k: entry[k] for k in DATASET_SECTIONS if entry.get(k)})
    validated(own, "config.schema.yaml", where)
    return own


def load_dataset(cfg, where, kind_given=True):
    """Clip table, tracking reference, train/test clips and sweep grid of one dataset.

    ``kind_given``: whether the config chose ``split.kind`` (False: the default, ``half``)."""
    clips = read_clips(cfg["clips"], cfg["clips_root"], where)
    reference = clips.index[0]
    split = cfg["split"]
    if split["kind"] == "half":
        if not kind_given and (clips["role"] == "test").any():
            # the table says which clips test, and the default split would ignore it
            raise WorkflowError(
                f"{where}: clip table {cfg['clips']} has a role column naming test clips, but "
                "split.kind is not set, and its default (half: the first half of every clip "
                "trains, the second half tests) ignores roles: set split: {kind: clips} to "
                "train and test on the clips as the table says, or split: {kind: half} to "
                "split every clip in halves."
            )
        train, test = list(clips.index), list(clips.index)
    else:
        roles = clips["role"]
        train = list(clips.index[roles == "train"])
        test = list(clips.index[roles == "test"])
        if not train or not test:
            raise WorkflowError(
                f"{where}: clip table {cfg['clips']}: split kind 'clips' needs a role column "
                "naming train and test clips (or set split.kind: half)."
            )
        if train[0] != reference:
            raise WorkflowError(
                f"{where}: clip table {cfg['clips']}: the first row (the reference clip of the "
                "shared point set) must have role train; move a training clip to the top."
            )
    sweep = cfg["sweep"]
    if cfg["model"]["from_sweep"] and not all(sweep[k] for k in ("n_det", "n_stoch", "u_dim")):
        raise WorkflowError(
            f"{where}: model.from_sweep is true but the sweep grid is empty (sweep.n_det, "
            "sweep.n_stoch and sweep.u_dim each need at least one value); give a grid or set "
            "model.from_sweep: false."
        )
    points = [
        (nd, ns, u) for nd in sweep["n_det"] for ns in sweep["n_stoch"] for u in sweep["u_dim"]
    ]
    features = sweep["features"] or [cfg["audio"]["features"]]
    # an order of None is the automatic (cross-validated) one: "auto" in the path
    grid = [
        (f, "auto" if nd is None else nd, "auto" if ns is None else ns, u)
        for f in features
        for (nd, ns, u) in points
    ]
    others = [c for c in clips.index if c != reference]
    test_set = set(test)
    jobs = config["jobs"]
    return SimpleNamespace(
        name=cfg["dataset"],
        # the reference alone first (the other clips reuse its point set), then batches
        track_batches=[[reference], *batched(others, jobs["track_clips"])],
        test_batches=batched(test, jobs["test_clips"]),
        config=cfg,
        clips=clips,
        reference=reference,
        train=train,
        test=test,
        # the clips whose tracked points are drawn: where a person looks (the reference,
        # which every clip's points are registered to, and the test clips)
        shown=[c for c in clips.index if c == reference or c in test_set],
        # each clip's files by id (plain dicts: the rules look them up for every clip of
        # every batch, which pandas' .loc made a second of a 34-speaker parse)
        video=dict(zip(clips.index, clips["video"])),
        sound={c: a or v for c, v, a in zip(clips.index, clips["video"], clips["audio"])},
        truth=dict(zip(clips.index, clips["truth"])),
        split=split,
        sweep_grid=grid,
        # the sweep's jobs: batches of jobs.sweep_points grid points of one speech feature
        # set and input dimension each, in the grid's order
        sweep_batches=[
            batch
            for f, u in dict.fromkeys((pt[0], pt[3]) for pt in grid)
            for batch in batched(
                [pt for pt in grid if pt[0] == f and pt[3] == u], jobs["sweep_points"]
            )
        ],
    )


def batched(items, size):
    """``items`` in consecutive lists of at most ``size``: the clips of one job each."""
    items = list(items)
    return [items[i : i + size] for i in range(0, len(items), size)]


#: The stages whose rules are one per batch of clips, each named by batch_rule.
BATCH_STAGES = (
    "track",
    "speech_figure",
    "synthesize",
    "render",
    "evaluate",
    "error_figures",
    "sweep",
)


#: Under a cluster executor (profiles/slurm) a test batch's synthesis and its side-by-side
#: videos are one job, and its evaluation and error figures another: the second of each pair
#: reads the first's outputs, so on its own it would only wait for them, then for its own turn
#: in the queue and its own start-up. One group job per batch (Snakemake groups the connected
#: jobs of one group name; a local run ignores groups). The fit and the baselines are grouped
#: by the profile (its groups:), their rules having no batches.
BATCH_GROUPS = {
    "synthesize": "synthesis",
    "render": "synthesis",
    "evaluate": "evaluation",
    "error_figures": "evaluation",
}


def batch_rule(stage, d, b):
    """The name of the rule of ``stage`` doing batch ``b`` of dataset ``d`` (one rule per
    batch: Snakemake rules name their outputs, and a batch's outputs are its clips' files).
    ``stage`` is one of BATCH_STAGES, by which batch_rule_datasets finds a job's dataset."""
    if stage not in BATCH_STAGES:
        raise WorkflowError(f"batch_rule: stage {stage!r} is not in BATCH_STAGES {BATCH_STAGES}.")
    return f"{stage}_{d.rule_stem}_{b}"


def load_datasets():
    """Every dataset of the run by name: the ``datasets:`` list, else the one top-level dataset."""
    if config["datasets"]:
        entries = [
            (entry, f"{CONFIG_WHERE}, datasets[{i}] ({entry['name']})")
            for i, entry in enumerate(config["datasets"])
        ]
    else:
        entries = [
            (
                {
                    "name": config["dataset"],
                    "clips": config["clips"],
                    "clips_root": config["clips_root"],
                },
                CONFIG_WHERE,
            )
        ]
    out = {}
    for entry, where in entries:
        name = entry["name"]
        if name in RESERVED_NAMES:
            raise WorkflowError(
                f"{where}: the dataset name {name!r} is reserved (results/{name}/ holds the "
                "summary across datasets); choose another name."
            )
        if name in out:
            raise WorkflowError(
                f"{where}: dataset name {name!r} repeats; each dataset of 'datasets:' needs its "
                "own name (it is the results/{name}/ folder)."
            )
        given = SPLIT_KIND_GIVEN or "kind" in (entry.get("split") or {})
        out[name] = load_dataset(dataset_config(entry, where), where, given)
        out[name].rule_stem = re.sub(r"[^A-Za-z0-9_]", "_", name)
    stems = [d.rule_stem for d in out.values()]
    if len(set(stems)) < len(stems):
        raise WorkflowError(
            f"{CONFIG_WHERE}: dataset names {', '.join(out)} differ only in '.' or '-', "
            "which rule names cannot hold; rename one."
        )
    return out


DATASETS = load_datasets()
#: True when the config lists ``datasets:`` (then results/summary/ compares them).
MULTI = bool(config["datasets"])


def target_jobs(argv):
    """The jobs of ``--target-jobs`` on a Snakemake command line ``argv``, as (rule,
    {wildcard: value}); none without it. Snakemake starts each cluster job's Snakemake with
    the job's own (``rule:wildcard=value,...``); the workflow reads them while it is parsed,
    before Snakemake hands its own copy to the workflow."""
    entries, i = [], 0
    while i < len(argv):
        arg = argv[i]
        if arg.startswith("--target-jobs="):
            entries.append(arg.split("=", 1)[1])
        elif arg == "--target-jobs":
            while i + 1 < len(argv) and not argv[i + 1].startswith("-"):
                entries.append(argv[i + 1])
                i += 1
        i += 1
    jobs = []
    for entry in entries:
        name, _, wildcards = entry.partition(":")
        pairs = (kv.split("=", 1) for kv in wildcards.split(",") if "=" in kv)
        jobs.append((name, {k: v.strip("'\"") for k, v in pairs}))
    return jobs


def batch_rule_datasets(jobs):
    """The datasets whose batch rules this Snakemake process defines: every dataset, except
    when it runs given ``jobs`` (target_jobs: a cluster job, where Snakemake parses the
    workflow again for its one job, twice, in the batch script and in the job step). Those
    jobs need only their own rules, so the batch rules of the other datasets, most of a
    many-speaker parse, are left out there. A job of a batch rule, or of a rule with a
    ``{dataset}`` wildcard, names its dataset; any other job (``all``, the summary across
    datasets, the demo clip) gets every dataset's."""
    if not jobs:
        return list(DATASETS.values())
    stages = "|".join(BATCH_STAGES)
    chosen = {}
    for job_rule, wildcards in jobs:
        name = wildcards.get("dataset")
        if name not in DATASETS:
            name = next(
                (
                    d.name
                    for d in DATASETS.values()
                    if re.fullmatch(rf"(?:{stages})_{re.escape(d.rule_stem)}_\d+", job_rule)
                ),
                None,
            )
        if name is None:
            return list(DATASETS.values())
        chosen[name] = DATASETS[name]
    return list(chosen.values())


BATCH_DATASETS = batch_rule_datasets(target_jobs(sys.argv))


# Each wildcard constrained once, by pattern (the schemas' patterns for names). A dataset is
# never a reserved name: otherwise results/summary/metrics.tsv also matches the per-dataset
# metrics_summary, whose input functions fail on it, and Snakemake prints that failure in every
# run that asks for the summary across datasets.
wildcard_constraints:
    dataset=r"(?!(?:" + "|".join(map(re.escape, RESERVED_NAMES)) + r")/)[A-Za-z0-9][A-Za-z0-9_.-]*",
    clip=r"[A-Za-z0-9][A-Za-z0-9_.-]*",
    features=r"periodogram|logmel|mfcc",
    nd=r"\d+|auto",
    ns=r"\d+|auto",
    u=r"\d+",


# Rules of a few seconds that read and write small files: on the head node under SLURM.
localrules:
    all,
    train_list,
    summary_tables,
    innovations_figure,
    metrics_summary,
    evaluation_figures,
    sweep_summary,
    datasets_summary,


def ds(wildcards):
    """The dataset of a job."""
    return DATASETS[wildcards.dataset]


def setting(section, key=None):
    """A params function: the job's dataset's ``section`` (or its ``key``) of the config, with
    the dataset's overrides."""
    if key is None:
        return lambda wildcards: DATASETS[wildcards.dataset].config[section]
    return lambda wildcards: DATASETS[wildcards.dataset].config[section][key]


def section_without(d, section, *keys):
    """Dataset ``d``'s ``section`` of the config less ``keys`` (keys a rule's job does not
    read, so that changing them does not rerun it)."""
    return {k: v for k, v in d.config[section].items() if k not in keys}


def setting_without(section, *keys):
    """A params function: :func:`section_without` of the job's dataset."""
    return lambda wildcards: section_without(DATASETS[wildcards.dataset], section, *keys)


def dataset_file(pattern, dataset):
    """The file ``pattern`` (an output of the rules of one dataset, as
    rules.<name>.output.<key>) of ``dataset``, without the output's flags (report)."""
    return str(pattern).format(dataset=dataset)


def from_sweep(wildcards):
    """True when the dataset's final model takes its settings from the sweep's choice."""
    return bool(ds(wildcards).config["model"]["from_sweep"])


def sweep_choice(wildcards):
    """The fit's input from the sweep: its chosen.json with ``model.from_sweep``, else none."""
    if not from_sweep(wildcards):
        return {}
    return {"chosen": dataset_file(rules.sweep_summary.output.chosen, wildcards.dataset)}


def sweep_grid_for_fit(wildcards):
    """The sweep grid the fit checks chosen.json against (None without ``from_sweep``, so
    that a changed grid does not refit a model that does not use it)."""
    return ds(wildcards).config["sweep"] if from_sweep(wildcards) else None


def sweep_criteria(wildcards):
    """What the sweep's summary chooses the deterministic and the stochastic settings on."""
    sweep = ds(wildcards).config["sweep"]
    return {k: sweep[k] for k in ("criterion_deterministic", "criterion_stochastic")}


def main_model_summary(wildcards):
    """The main model's model.json for the sweep's summary, whose automatic orders it reports;
    none with ``model.from_sweep`` (that model is fitted from the summary's choice)."""
    if from_sweep(wildcards):
        return {}
    return {"model": dataset_file(rules.fit.output.summary, wildcards.dataset)}


#: The files of one clip of a dataset, by pattern. The rules that write them do a batch of
#: clips per job (one rule per batch, in tracking.smk, identify.smk for the speech figures,
#: synthesize.smk, render.smk and evaluate.smk), so that their outputs are these patterns
#: filled in for the batch's clips (clip_files), and the rules that read them fill in the
#: same patterns. Each is written here once. The rules of one dataset (fit, the summaries,
#: the sweep) have wildcard patterns, which their readers take as rules.<name>.output.<key>.
CLIP_FILES = {
    # tracking.smk, every clip
    "tracks": "results/{dataset}/clips/{clip}/tracks.npz",
    "tracks_stats": "results/{dataset}/clips/{clip}/tracks.json",
    "tracked_points": "results/{dataset}/clips/{clip}/figures/tracked_points.png",
    # the test clips: identify.smk (speech figures), synthesize.smk, render.smk, evaluate.smk
    "speech_figure": "results/{dataset}/figures/speech/{clip}.png",
    "synth": "results/{dataset}/test/{clip}/synth.npz",
    "side_by_side": "results/{dataset}/test/{clip}/side_by_side.mp4",
    "filmstrip": "results/{dataset}/test/{clip}/figures/filmstrip.png",
    "metrics_tsv": "results/{dataset}/test/{clip}/metrics.tsv",
    "metrics_json": "results/{dataset}/test/{clip}/metrics.json",
    "evaluation": "results/{dataset}/test/{clip}/evaluation.npz",
    "units": "results/{dataset}/test/{clip}/units.tsv",
    "observed": "results/{dataset}/test/{clip}/observed.tsv",
    "error_field": "results/{dataset}/test/{clip}/figures/error_field.png",
    "point_error": "results/{dataset}/test/{clip}/figures/point_error.png",
    "metrics_figure": "results/{dataset}/test/{clip}/figures/metrics.png",
}


def clip_files(key, d, clips):
    """The ``key`` file of CLIP_FILES of each of ``clips`` of dataset ``d``, in their order."""
    return [CLIP_FILES[key].format(dataset=d.name, clip=c) for c in clips]


def clip_file(key, d, clip):
    """The ``key`` file of CLIP_FILES of one clip of dataset ``d``."""
    return CLIP_FILES[key].format(dataset=d.name, clip=clip)


def sound_of(dataset, clip):
    """The separate sound file when the table names one, else the video's own sound track."""
    return DATASETS[dataset].sound[clip]


def separate_sounds(d, clips):
    """The sound files of ``clips`` that are not their videos: the inputs of a rule that lists
    the videos already (a clip without its own sound file is read from its video, which a
    dry run then resolves once, not twice). The rule passes every clip's sound as params."""
    return [d.sound[c] for c in clips if d.sound[c] != d.video[c]]


def train_inputs(wildcards):
    """The training clips' tracks, sounds and videos: the inputs of rule train_list, whose
    list the fit, the baselines, the sweep points and the evaluation read."""
    d = ds(wildcards)
    return {
        "tracks": clip_files("tracks", d, d.train),
        "sounds": separate_sounds(d, d.train),
        "videos": [d.video[c] for c in d.train],
    }


def dataset_tracks_stats(wildcards):
    d = ds(wildcards)
    return clip_files("tracks_stats", d, d.clips.index)


def per_test(key):
    """An input function: the ``key`` file of CLIP_FILES of every test clip of the dataset."""
    return lambda wildcards: clip_files(key, ds(wildcards), ds(wildcards).test)


#: The metrics of one grid point of the sweep (sweep.smk: one job per batch of points).
SWEEP_POINT = "results/{dataset}/sweep/{features}/nd~{nd}/ns~{ns}/u~{u}/metrics.json"


def sweep_point_files(d, points):
    """The metrics file of each grid point (features, nd, ns, u) of dataset ``d``."""
    return [
        SWEEP_POINT.format(dataset=d.name, features=f, nd=nd, ns=ns, u=u)
        for f, nd, ns, u in points
    ]


def sweep_points(wildcards):
    """Every grid point's metrics file of the job's dataset (the sweep summary's input)."""
    return sweep_point_files(ds(wildcards), ds(wildcards).sweep_grid)


def dataset_outputs(d):
    """The figures, tables and videos of dataset ``d`` that the target ``all`` asks for
    (the rest is made on the way)."""

    def of(*outputs):
        return [dataset_file(out, d.name) for out in outputs]

    outs = [
        *clip_files("tracked_points", d, d.shown),
        *clip_files("speech_figure", d, d.test),
        *of(
            rules.summary_tables.output.model,
            rules.summary_tables.output.tracks,
            rules.innovations_figure.output.figure,
            rules.metrics_summary.output.tsv,
            rules.metrics_summary.output.claims,
            rules.evaluation_figures.output.pit,
            rules.evaluation_figures.output.spectra,
            rules.evaluation_figures.output.scores,
        ),
        *clip_files("side_by_side", d, d.test),
        *clip_files("filmstrip", d, d.test),
        *clip_files("error_field", d, d.test),
        *clip_files("point_error", d, d.test),
        *clip_files("metrics_figure", d, d.test),
    ]
    if d.sweep_grid:
        outs += of(
            rules.sweep_summary.output.tsv,
            rules.sweep_summary.output.heatmap,
            rules.sweep_summary.output.chosen,
        )
    return outs


def all_outputs():
    """Every dataset's outputs, and with ``datasets:`` the summary across them."""
    outs = [o for d in DATASETS.values() for o in dataset_outputs(d)]
    return outs + ([str(o) for o in rules.datasets_summary.output] if MULTI else [])


# ----------------------------------------------------------- the package code a job runs
# Every rule calling facedyn has the param code=package_code("<its adapter>.py"), so that a
# changed module reruns the jobs that can import it (package_code.smk says how).
include: "package_code.smk"


_PACKAGE = {}  # read_package of the package the jobs import, once per parse
_CODE = {}  # package_code's string, by adapter


def package_dir():
    """The facedyn folder the jobs import: the one Snakemake's interpreter finds (installed,
    editable or on PYTHONPATH; found, not imported), else the src/facedyn of the repository
    that holds the workflow (the one the rules' conda environment installs), else None."""
    try:
        spec = importlib.util.find_spec("facedyn")
    except (ImportError, ValueError):
        spec = None
    if spec is not None and spec.submodule_search_locations:
        return Path(next(iter(spec.submodule_search_locations)))
    if RULES_DIR.is_local:
        local = Path(RULES_DIR.get_path_or_uri(secret_free=True)).parents[1] / "src" / "facedyn"
        if (local / "__init__.py").is_file():
            return local
    return None


def package_sources():
    """read_package of the package the jobs import, once per parse; None without one."""
    if "sources" not in _PACKAGE:
        root = package_dir()
        if root is None:
            logger.warning(
                "facedyn: the package was found neither by this Python nor beside the "
                "workflow (src/facedyn); a change in it will not rerun the jobs that run it."
            )
        _PACKAGE["sources"] = None if root is None else read_package(root)
    return _PACKAGE["sources"]


def package_code(script):
    """A params function: code_hash of the adapter workflow/scripts/``script``, worked out
    once per parse, when the first job of one of its rules is planned."""

    def code(wildcards):
        if script not in _CODE:
            with workflow.sourcecache.open(RULES_DIR.join(f"../scripts/{script}")) as fh:
                _CODE[script] = code_hash(script, fh.read(), package_sources())
        return _CODE[script]

    return code
