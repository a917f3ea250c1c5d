"""README tables from a workflow run: every method against the paper's model, the claims.

Reads ``results/{dataset}/metrics.tsv`` (the paired-bootstrap comparisons),
``results/{dataset}/claims.tsv``, ``results/{dataset}/baselines.json``, ``model.json``, the
test clips' ``metrics.json`` (the samples drawn) and, when the sweep ran,
``sweep/chosen.json``, and prints Markdown.

    .venv/bin/python bench/eval_tables.py --dataset grid_s1

The demo table of README.md (section "The demo clip (`make demo`)", checked against a fresh
clone's ``make demo`` by tests/workflow/test_readme.py) is ``--readme``; after ``make demo``,

    .venv/bin/python bench/eval_tables.py --dataset demo_half --update-readme README.md

writes it into the README, with the line naming the machine it was made on
(:func:`machine`): the demo's numbers move with the CPU's floating-point kernels.

``--sweep`` prints every point of the dataset's sweep (``sweep/summary.tsv``) with its
validation and test scores, the chosen one marked (``sweep/chosen.json``): the README's sweep
table, after a run with ``config/sweep_features.yaml`` added.
"""

from __future__ import annotations

import argparse
import json
import math
import platform
import re
from pathlib import Path

import pandas as pd

from facedyn.pipeline.outputs import CLIP_METRICS, DATASET_DIR, under_dataset

#: Table columns: (metric, header); every cell is "value [95 % interval]".
COLUMNS = (
    ("rmse_px", "RMSE (px)"),
    ("rmse_motion_px", "RMSE motion (px)"),
    ("energy_score", "energy score"),
    ("energy_score_motion", "energy score motion"),
    ("variogram_score", "variogram score"),
    ("coverage_90", "90 % coverage"),
    ("aperture_corr", "aperture corr."),
    ("aperture_corr_landmarks", "aperture corr. (landmarks)"),
    ("lsd_aperture_db", "LSD aperture (dB)"),
    ("lsd_velocity_db", "LSD velocity (dB)"),
    ("w1_velocity_px", "W1 velocity (px/frame)"),
    ("kurtosis_gap", "kurtosis gap"),
)
ROWS = (
    "mean_shape",
    "mean_shape_sampled",
    "nearest_neighbour",
    "nearest_neighbour_sampled",
    "lagged_ridge",
    "lagged_ridge_sampled",
    "arx",
    "arx_sampled",
    "n4sid_sippy",
    "n4sid_sippy_sampled",
    "deterministic",
    "gaussian",
    "full",
)


#: The README's demo table: its columns and its rows, with the names it gives them.
README_COLUMNS = (
    "rmse_px",
    "energy_score",
    "coverage_90",
    "aperture_corr",
    "lsd_velocity_db",
    "kurtosis_gap",
)
README_ROWS = (
    ("mean_shape", "mean shape"),
    ("nearest_neighbour", "nearest neighbour"),
    ("lagged_ridge", "lagged ridge"),
    ("arx", "ARX"),
    ("arx_sampled", "ARX, sampled"),
    ("deterministic", "**decoupled, deterministic part E[y\\|u]**"),
    ("gaussian", "decoupled, Gaussian innovations"),
    ("full", "**decoupled, full (the paper)**"),
)
#: The README section that holds the demo table (its first table of methods).
README_SECTION = "### The demo clip (`make demo`)"
#: How that table starts.
README_HEADER = "| method | samples |"


def _f(v: float) -> str:
    if v is None or not math.isfinite(v):
        return "n/a"
    return f"{v:.3g}" if abs(v) < 100 else f"{v:.0f}"


def cell(r: pd.Series) -> str:
    if not math.isfinite(r["value"]):
        return "undefined"
    text = f"{_f(r['value'])}"
    if math.isfinite(r["value_low"]):
        text += f" [{_f(r['value_low'])}, {_f(r['value_high'])}]"
    if r["method"] != "full" and isinstance(r["reading"], str) and r["reading"]:
        mark = {"reference better": "▲", "reference worse": "▼", "tie": "="}[r["reading"]]
        text += f" {mark}"
    return text


def samples_drawn(root: Path) -> int:
    """The motions each sampled method drew per test clip (``meta.samples`` of the test
    clips' metrics.json: the config's ``evaluate.samples``)."""
    files = sorted(root.glob(under_dataset(CLIP_METRICS, clip="*")))
    drawn = {json.loads(p.read_text())["meta"]["samples"] for p in files}
    if len(drawn) != 1:
        raise SystemExit(
            f"{root}: the test clips' metrics.json give {sorted(drawn) or 'no'} sample counts; "
            "run the workflow to the end (one config) first."
        )
    return drawn.pop()


def method_table(
    t: pd.DataFrame, rows: list[tuple[str, str]], columns: list[str], samples: int
) -> list[str]:
    """Markdown lines: one row per (method, name) of ``rows`` that ``t`` holds, one column
    per metric of ``columns`` ("value [95 % interval] mark")."""
    headers = dict(COLUMNS)
    lines = [
        "| method | samples | " + " | ".join(headers[c] for c in columns) + " |",
        "|---|---|" + "---|" * len(columns),
    ]
    for method, name in rows:
        sub = t[t["method"] == method].set_index("metric")
        if sub.empty:
            continue
        n = samples if method in ("full", "gaussian") or method.endswith("_sampled") else 1
        lines.append(f"| {name} | {n} | " + " | ".join(cell(sub.loc[c]) for c in columns) + " |")
    return lines


def readme_table(root: Path) -> str:
    """The README's demo table from the run in ``root`` (results/{dataset})."""
    t = pd.read_csv(root / "metrics.tsv", sep="\t")
    return "\n".join(method_table(t, list(README_ROWS), list(README_COLUMNS), samples_drawn(root)))


#: The README line after the demo table that names the machine it was made on.
MACHINE_LINE = "Made on: `{}` (the numbers move with the CPU; see below)."
_MACHINE_RE = re.compile(r"^Made on: `(.+)` \(the numbers move with the CPU; see below\)\.\n", re.M)


def machine() -> str:
    """The CPU that made a run's numbers: vendor, family and model (which choose OpenBLAS's
    and the landmark model's kernels) and the widest vector instructions, from /proc/cpuinfo;
    elsewhere the platform's processor name."""
    cpuinfo = Path("/proc/cpuinfo")
    if not cpuinfo.is_file():
        return f"{platform.machine()} {platform.processor()}".strip()
    first = cpuinfo.read_text().split("\n\n")[0]
    field = dict(
        (k.strip(), v.strip()) for k, _, v in (ln.partition(":") for ln in first.splitlines())
    )
    flags = set(field.get("flags", "").split())
    vector = "AVX-512" if "avx512f" in flags else "AVX2" if "avx2" in flags else "no AVX2"
    return (
        f"{field.get('model name', 'unknown CPU')} ({field.get('vendor_id', '?')} family "
        f"{field.get('cpu family', '?')} model {field.get('model', '?')}), {vector}"
    )


def _machine_line(text: str, end: int) -> re.Match | None:
    """The "Made on" line after the table that ends at ``end`` (after one blank line)."""
    return _MACHINE_RE.match(text, end + 1) if text.startswith("\n", end) else None


def readme_tables(text: str) -> list[tuple[int, int, str | None]]:
    """Every demo table in the README's ``text``: its start and end offsets (the end after its
    last line's newline) and the machine its "Made on" line names (after one blank line;
    ``None`` without one). The first is the one the README discusses; the others are the
    same table from other machines, under "The demo depends on the machine"."""
    section = text.find(README_SECTION + "\n")
    if section < 0:
        raise SystemExit(f"README: no section {README_SECTION!r}")
    body = section + len(README_SECTION)
    following = re.compile(r"^#{1,6} ", re.M).search(text, body)
    stop = following.start() if following else len(text)
    found: list[tuple[int, int, str | None]] = []
    pos = body
    while (start := text.find("\n" + README_HEADER, pos, stop)) >= 0:
        start += 1
        end = start
        while text.startswith("|", end):
            end = text.find("\n", end) + 1 or len(text)
        line = _machine_line(text, end)
        found.append((start, end, line.group(1) if line else None))
        pos = end
    if not found:
        raise SystemExit(f"README: no table starting {README_HEADER!r} under {README_SECTION!r}")
    return found


def readme_span(text: str, made_on: str | None = None) -> tuple[int, int]:
    """Where the demo table made on the machine ``made_on`` is in the README's ``text``; the
    first table when ``made_on`` is None or no table names it."""
    tables = readme_tables(text)
    mine = [(s, e) for s, e, m in tables if made_on is not None and m == made_on]
    return mine[0] if mine else tables[0][:2]


def readme_machine(text: str, made_on: str | None = None) -> tuple[int, int, str | None]:
    """Where the machine line of that table is and the machine it names; ``(end, end, None)``
    after the table when there is none."""
    _, end = readme_span(text, made_on)
    found = _machine_line(text, end)
    if found is None:
        return end, end, None
    return found.start(), found.end(), found.group(1)


def update_readme(text: str, root: Path) -> str:
    """``text`` with the demo table of the run in ``root`` and this machine's line, in place of
    this machine's table where the README has one, else of the first table."""
    here = machine()
    start, end = readme_span(text, here)
    text = text[:start] + readme_table(root) + "\n" + text[end:]
    a, b, name = readme_machine(text, here)
    line = MACHINE_LINE.format(here) + "\n"
    return text[:a] + (line if name is not None else "\n" + line) + text[b:]


#: The sweep table's score columns: (summary.tsv column without val_/test_, header).
SWEEP_SCORES = (
    ("deterministic_rmse_px", "deterministic RMSE (px)"),
    ("full_energy_score", "full energy score"),
    ("deterministic_aperture_corr", "deterministic aperture corr."),
)


def _g4(v: float) -> str:
    """Four significant digits (the sweep's points differ by a fraction of a per cent)."""
    return "n/a" if v is None or not math.isfinite(v) else f"{v:.4g}"


def sweep_table(root: Path) -> str:
    """Every point of ``root/sweep/summary.tsv`` (Markdown): features, u_dim, the orders it
    fitted, each of :data:`SWEEP_SCORES` on the validation part and the test clips and, where
    recorded, the stochastic subsystem's stationary variance over its data's; the point of
    ``chosen.json`` in bold, the best validation value of each score marked with a
    star, and a point that could not be fitted with its error."""
    sweep = root / "sweep"
    t = pd.read_csv(sweep / "summary.tsv", sep="\t")
    chosen = json.loads((sweep / "chosen.json").read_text())["chosen"]
    key = ("features", "u_dim", "n_det", "n_stoch")

    def same(row, point) -> bool:
        def norm(v):
            return None if v is None or (isinstance(v, float) and math.isnan(v)) else v

        return point is not None and all(norm(row[k]) == norm(point.get(k)) for k in key)

    best = {}
    for col, _ in SWEEP_SCORES:
        v = t.get(f"val_{col}")
        if v is not None and v.notna().any():
            best[col] = v.max() if col.endswith("_corr") else v.min()
    head = ["features", "u_dim", "n_det", "n_stoch"]
    head += [f"{name}: validation / test" for _, name in SWEEP_SCORES]
    # the stochastic subsystem's stationary variance over its training data's, where the
    # sweep recorded it (since it does): about 1 when its samples are as wide as the data
    width = "stochastic_variance_ratio" in t
    if width:
        head.append("stationary / data variance")
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]

    def order(r, k):
        fitted = r.get(f"{k}_fitted")
        asked = "auto" if pd.isna(r[k]) else str(int(r[k]))
        return asked if pd.isna(fitted) else f"{int(fitted)} ({asked})"

    for _, r in t.iterrows():
        cells = [str(r["features"]), str(int(r["u_dim"])), order(r, "n_det"), order(r, "n_stoch")]
        error = r.get("error")
        if isinstance(error, str) and error:
            cells += [f"not fitted: {error}"] + [""] * (len(SWEEP_SCORES) - 1 + width)
        else:
            for col, _ in SWEEP_SCORES:
                val, test = r.get(f"val_{col}", math.nan), r.get(f"test_{col}", math.nan)
                star = " *" if col in best and val == best[col] else ""
                cells.append(f"{_g4(val)}{star} / {_g4(test)}")
            if width:
                ratio = r["stochastic_variance_ratio"]
                cells.append("" if pd.isna(ratio) else _g4(ratio))
        if same(r, chosen):
            cells = [f"**{c}**" if c else c for c in cells]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--dataset", required=True)
    p.add_argument("--results", type=Path, default=Path(DATASET_DIR).parent)
    what = p.add_mutually_exclusive_group()
    what.add_argument("--readme", action="store_true", help="print only the README's demo table")
    what.add_argument(
        "--update-readme", type=Path, metavar="README", help="write the demo table into README"
    )
    what.add_argument("--sweep", action="store_true", help="print every point of the sweep")
    args = p.parse_args()
    root = args.results / args.dataset
    if args.sweep:
        print(sweep_table(root))
        return
    if args.readme:
        print(readme_table(root))
        return
    if args.update_readme:
        text = args.update_readme.read_text()
        new = update_readme(text, root)
        args.update_readme.write_text(new)
        same = "unchanged" if new == text else "rewritten"
        print(f"{args.update_readme}: the demo table {same} from {root}/metrics.tsv")
        return
    t = pd.read_csv(root / "metrics.tsv", sep="\t")
    model = json.loads((root / "model.json").read_text())
    units = int(t[(t["method"] == "full") & (t["metric"] == "rmse_px")]["units"].iloc[0])
    clips = int(t[t["method"] == "full"]["test_clips"].iloc[0])
    print(
        f"**{args.dataset}**: {clips} test clip(s), {units} bootstrap unit(s); model n_det = "
        f"{model['n_det']}, n_stoch = {model['n_stoch']}, u_dim = {model['u_dim']}, "
        f"{model['shape_components']} shape coordinates, horizon {model.get('horizon')}, "
        f"{model.get('n_train_frames')} training frames.\n"
    )
    cols = [c for c, _ in COLUMNS if (t["metric"] == c).any()]
    rows = [(m, f"**{m}**" if m in ("deterministic", "full") else m) for m in ROWS]
    print("\n".join(method_table(t, rows, cols, samples_drawn(root))))
    print(
        "\nMean over units [95 % paired-bootstrap interval]; against `full`: ▲ full better, "
        "▼ full worse, = tie (the interval of the difference contains 0)."
    )
    claims = pd.read_csv(root / "claims.tsv", sep="\t")
    print("\n| claim or goal | holds | measured |\n|---|---|---|")
    for r in claims.itertuples():
        print(f"| {r.statement} | {'**true**' if r.holds else 'false'} | {r.measured} |")
    base = root / "baselines.json"
    if base.is_file():
        b = json.loads(base.read_text())
        lr, arx = b["baselines"].get("lagged_ridge", {}), b["baselines"].get("arx", {})
        print(
            f"\nBaselines chose (cross-validation on the training data): lagged ridge window "
            f"+-{lr.get('window')} frames, penalty {_f(lr.get('alpha', math.nan))}; ARX na = "
            f"{arx.get('na')}, nb = {arx.get('nb')}"
            + (
                f"; SIPPY N4SID order {b['baselines']['n4sid_sippy']['order']}, horizon "
                f"{b['baselines']['n4sid_sippy']['horizon']} (glued sequences)"
                if "n4sid_sippy" in b["baselines"]
                else f"; SIPPY skipped: {b['skipped'].get('n4sid_sippy')}"
            )
            + "."
        )
    chosen = root / "sweep" / "chosen.json"
    if chosen.is_file():
        print("\n" + "\n".join(sweep_choice_lines(json.loads(chosen.read_text()))))


def sweep_choice_lines(c: dict) -> list[str]:
    """What the sweep's ``chosen.json`` chose, and the best point of each feature set (a
    feature set none of whose points could be fitted says so)."""
    columns = [c[k]["column"] for k in ("deterministic", "stochastic")]

    def point(r):
        scores = ", ".join(
            f"{col[len('val_') :]} validation {_f(r.get(col))}, test "
            f"{_f(r.get(col.replace('val_', 'test_')))}"
            for col in columns
        )
        return (
            f"{r['features']}, u_dim {r['u_dim']}, n_det {r.get('n_det_fitted', r['n_det'])}"
            f", n_stoch {r.get('n_stoch_fitted', r['n_stoch'])}: {scores}"
        )

    if c["chosen"] is None:
        errors = "; ".join(f"{n}x {e}" for e, n in c.get("errors", {}).items())
        lines = [f"Sweep: no point could be fitted ({errors})."]
    else:
        by = f"{c['deterministic']['criterion']}, then {c['stochastic']['criterion']}"
        lines = [f"Sweep, chosen on validation by {by}: {point(c['chosen'])}."]
    if c.get("failed_points"):
        lines.append(f"- {c['failed_points']} point(s) could not be fitted")
    for f, r in c["best_per_features"].items():
        lines.append(f"- best {f}: {point(r) if r is not None else 'no point could be fitted'}")
    return lines


if __name__ == "__main__":
    main()
