# Config validation, the clip table, input functions and wildcard constraints (no rules here).
# Nothing here imports facedyn: the workflow parses with Snakemake alone (so it works as a
# Snakemake `module` and with --sdm conda); the rules call the package in their jobs.
import shlex
import sys
from pathlib import Path

import pandas as pd
from snakemake.exceptions import WorkflowError
from snakemake.utils import validate

# The package, through the interpreter Snakemake runs under (no PATH set-up needed).
FACEDYN = f"{shlex.quote(sys.executable)} -m facedyn"


def validated(data, schema, where):
    """Validate (defaults filled in place); an unknown or bad key is named as a.b.c."""
    try:
        validate(data, schema, set_default=True)
    except WorkflowError as exc:
        err = exc.__context__  # the jsonschema ValidationError snakemake caught
        if not hasattr(err, "absolute_path"):
            raise
        key = ".".join(str(p) for p in err.absolute_path)
        if err.validator == "additionalProperties":
            known = err.schema.get("properties", {})
            extra = [f"{key}.{k}" if key else k for k in err.instance if k not in known]
            raise WorkflowError(
                f"{where}: unknown key {', '.join(extra)}; allowed here: "
                f"{', '.join(sorted(known))} (config/README.md lists every key)."
            ) from None
        raise WorkflowError(f"{where}: key '{key or '(top level)'}': {err.message}.") from None


validated(config, "../schemas/config.schema.yaml", "config")


def read_clips(path, root):
    """The clip table (TSV) indexed by clip id; relative paths resolved against ``root``."""
    if not Path(path).is_file():
        raise WorkflowError(f"clip table {path} not found: set 'clips:' in the config.")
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
    for line, row in enumerate(table.to_dict(orient="records"), start=2):
        given = {k: v for k, v in row.items() if v != "" or k in ("clip", "video")}
        validated(given, "../schemas/clips.schema.yaml", f"clip table {path}, line {line}")
    for col in ("audio", "role", "truth"):
        if col not in table.columns:
            table[col] = ""
    if root is not None:
        for col in ("video", "audio", "truth"):
            table[col] = [
                str(Path(root) / v) if v and not Path(v).is_absolute() else v for v in table[col]
            ]
    return table.set_index("clip", drop=False)


CLIPS = read_clips(config["clips"], config["clips_root"])
DATASET = config["dataset"]
REFERENCE_CLIP = CLIPS.index[0]
SPLIT = config["split"]

if SPLIT["kind"] == "half":
    TRAIN_CLIPS = list(CLIPS.index)
    TEST_CLIPS = list(CLIPS.index)
else:
    roles = CLIPS["role"]
    TRAIN_CLIPS = list(CLIPS.index[roles == "train"])
    TEST_CLIPS = list(CLIPS.index[roles == "test"])
    if not TRAIN_CLIPS or not TEST_CLIPS:
        raise WorkflowError(
            f"{config['clips']}: split kind 'clips' needs a role column naming train and test clips"
        )
    if TRAIN_CLIPS[0] != REFERENCE_CLIP:
        raise WorkflowError(f"{config['clips']}: the first row (the reference clip) must train")

SWEEP = config["sweep"]
SWEEP_POINTS = [
    (nd, ns, u) for nd in SWEEP["n_det"] for ns in SWEEP["n_stoch"] for u in SWEEP["u_dim"]
]


wildcard_constraints:
    clip="|".join(CLIPS.index),
    dataset=DATASET,
    nd=r"\d+",
    ns=r"\d+",
    u=r"\d+",


def sound_of(clip):
    """The separate sound file when the table names one, else the video's own sound track."""
    row = CLIPS.loc[clip]
    return row["audio"] if row["audio"] else row["video"]


def clip_video(wildcards):
    return CLIPS.loc[wildcards.clip, "video"]


def clip_sound(wildcards):
    return sound_of(wildcards.clip)


def reference_tracks(wildcards):
    """Clips after the first share the first clip's point set (registration across clips)."""
    if wildcards.clip == REFERENCE_CLIP:
        return []
    return f"results/{REFERENCE_CLIP}/tracks.npz"


def clip_truth(wildcards):
    return CLIPS.loc[wildcards.clip, "truth"] or []


def train_inputs(wildcards):
    return {
        "tracks": [f"results/{c}/tracks.npz" for c in TRAIN_CLIPS],
        "sounds": [sound_of(c) for c in TRAIN_CLIPS],
        "videos": [CLIPS.loc[c, "video"] for c in TRAIN_CLIPS],
    }


def per_test(pattern):
    return expand(pattern, dataset=DATASET, clip=TEST_CLIPS)


def all_outputs():
    outs = [
        *expand("results/{clip}/figures/tracked_points.png", clip=CLIPS.index),
        *expand("results/{dataset}/figures/speech/{clip}.png", dataset=DATASET, clip=CLIPS.index),
        f"results/{DATASET}/tables/model.html",
        f"results/{DATASET}/tables/tracks.html",
        f"results/{DATASET}/figures/innovations.png",
        f"results/{DATASET}/metrics.tsv",
        f"results/{DATASET}/claims.tsv",
        f"results/{DATASET}/figures/pit.png",
        f"results/{DATASET}/figures/spectra.png",
        f"results/{DATASET}/figures/scores.png",
        *per_test("results/{dataset}/test/{clip}/side_by_side.mp4"),
        *per_test("results/{dataset}/test/{clip}/figures/filmstrip.png"),
        *per_test("results/{dataset}/test/{clip}/figures/error_field.png"),
        *per_test("results/{dataset}/test/{clip}/figures/point_error.png"),
        *per_test("results/{dataset}/test/{clip}/figures/metrics.png"),
    ]
    if SWEEP_POINTS:
        outs += [
            f"results/{DATASET}/sweep/summary.tsv",
            f"results/{DATASET}/sweep/heatmap.png",
            f"results/{DATASET}/sweep/chosen.json",
        ]
    return outs
