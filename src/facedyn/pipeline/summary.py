"""The summary rules: a dataset's metrics table, its figures, and the table across datasets."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from facedyn._atomic import atomic_path
from facedyn.errors import ResultsTableError
from facedyn.evaluate.params import EvaluateParams
from facedyn.figures.tables import _comparison_html, _comparison_rows, _html_document
from facedyn.pipeline._common import PathLike


def _read_tsv(path: PathLike):
    """One results table; an empty (0-byte) or unparsable file is a data error naming it."""
    import pandas as pd

    try:
        df = pd.read_csv(path, sep="\t")
    except (pd.errors.EmptyDataError, pd.errors.ParserError, UnicodeDecodeError) as exc:
        raise ResultsTableError(
            f"{path}: not a tab-separated results table ({exc}); re-create it with the rule or "
            "command that writes it (e.g. remove it and rerun the workflow)."
        ) from exc
    return df


def _unit_table(tables: list[PathLike], units: list[PathLike] | None):
    """Every (unit, method) row over the test clips: the clips' ``units.tsv`` (unit key
    ``clip/unit``), or each clip's metrics table as one unit."""
    import pandas as pd

    frames = []
    if units:
        for t in units:
            clip = Path(t).parent.name
            df = _read_tsv(t)
            df.insert(0, "clip", clip)
            df["unit"] = [f"{clip}/{u}" for u in df["unit"]]
            frames.append(df)
    else:
        for t in tables:
            clip = Path(t).parent.name
            df = _read_tsv(t)
            df.insert(0, "clip", clip)
            df.insert(1, "unit", clip)
            frames.append(df)
    return pd.concat(frames, ignore_index=True)


def summarize(
    tables: list[PathLike],
    out: PathLike,
    *,
    units: list[PathLike] | None = None,
    model_json: PathLike | None = None,
    claims: PathLike | None = None,
    html: PathLike | None = None,
    n_resamples: int = EvaluateParams.bootstrap,
    seed: int = EvaluateParams.bootstrap_seed,
    reference: str = "full",
) -> None:
    """Every method against the paper's model over the test units, with bootstrap intervals.

    Writes ``out``: the long table of :func:`facedyn.evaluate.bootstrap.compare_methods` (per method
    and metric: the mean over units with its 95 % interval, the difference from ``reference``
    with its interval, the fraction of resamples in which ``reference`` wins, and the
    reading). The units are the rows of the test clips' ``units`` tables (blocks of a half
    split), else every metrics table is one unit (a test clip). With ``model_json``, also the
    paper's claims (``claims``, TSV); with ``html``, a table for the report.
    """
    from facedyn.evaluate.bootstrap import compare_methods

    allu = _unit_table(tables, units)
    methods = list(dict.fromkeys(allu["method"]))
    ref = reference if reference in methods else methods[-1]
    table = compare_methods(allu, ref, n_resamples=n_resamples, seed=seed)
    clips = allu.groupby("method", sort=False)["clip"].nunique()
    table.insert(2, "test_clips", table["method"].map(clips).astype(np.int64))
    with atomic_path(out) as tmp:
        table.to_csv(tmp, sep="\t", index=False, float_format="%.6f", na_rep="nan")
    if model_json is not None and claims is not None:
        from facedyn.evaluate.claims import paper_claims

        c = paper_claims(
            allu, json.loads(Path(model_json).read_text()), n_resamples=n_resamples, seed=seed
        )
        with atomic_path(claims) as tmp:
            c.to_csv(tmp, sep="\t", index=False)
    if html is not None:
        _comparison_html(table, html, ref)


def observed_summary(tables: list[PathLike], out: PathLike) -> None:
    """The cold- and observed-start protocols over a dataset's test clips: each column's mean
    over the clips per protocol and method (``clips``: how many scored it), one TSV."""
    import pandas as pd

    frames = [_read_tsv(t) for t in tables]
    df = pd.concat(frames, ignore_index=True)
    keys = ["protocol", "method"]
    cols = [c for c in df.columns if c not in keys]
    order = {m: i for i, m in enumerate(dict.fromkeys(df["method"]))}
    g = df.groupby(keys, sort=False)
    mean = g[cols].mean(numeric_only=True).reset_index()
    mean.insert(2, "clips", g.size().to_numpy())
    mean = mean.sort_values(
        ["protocol", "method"], key=lambda c: c.map(order) if c.name == "method" else c
    )
    with atomic_path(out) as tmp:
        mean.to_csv(tmp, sep="\t", index=False, float_format="%.6f", na_rep="nan")


def summarize_datasets(
    tables: list[PathLike],
    names: list[str],
    out: PathLike,
    *,
    html: PathLike | None = None,
    figure: PathLike | None = None,
    reference: str = "full",
) -> None:
    """The methods across datasets: one table (TSV, ``html``) and one ``figure``.

    Reads each dataset's ``metrics.tsv`` (``tables``, parallel to ``names``) and writes the
    table of :func:`facedyn.evaluate.summary.across_datasets`: per method and metric the mean over
    datasets with its t interval over datasets, the mean difference from ``reference`` with
    its interval and in how many datasets the reference was better, tied or worse; then each
    dataset's own rows (bootstrap intervals over its test units).
    """
    import html as _html

    from facedyn.evaluate.summary import ACROSS, across_datasets, read_dataset_tables
    from facedyn.figures.evaluate import plot_dataset_summary

    summary = across_datasets(read_dataset_tables(tables, names), reference=reference)
    with atomic_path(out) as tmp:
        summary.to_csv(tmp, sep="\t", index=False, float_format="%.6f", na_rep="nan")
    if html is not None:
        n = len(names)
        parts = [
            f"<h3>Every method against the paper's model ({_html.escape(reference)}) over "
            f"{n} dataset(s): mean of the datasets' means [95 % t interval over datasets]; "
            "&Delta; = method - reference; the share is of datasets in which the reference "
            "has the lower loss</h3>",
            _comparison_rows(summary[summary["dataset"] == ACROSS], reference, "better in {} %"),
        ]
        for name in names:
            parts += [
                f"<h3>{_html.escape(name)}: mean over its test units [95 % bootstrap "
                "interval]; the share is of resamples</h3>",
                _comparison_rows(summary[summary["dataset"] == name], reference),
            ]
        _html_document("Metrics across datasets", "".join(parts), html)
    if figure is not None:
        plot_dataset_summary(summary, figure, across=ACROSS)


def evaluation_figures(
    evaluations: list[PathLike],
    metrics_tsv: PathLike,
    *,
    pit: PathLike,
    spectra: PathLike,
    scores: PathLike,
) -> None:
    """Calibration (PIT histograms), spectra (lip aperture, point velocity) and the score
    differences from the paper's model, over every test clip (the report's dataset figures)."""
    import pandas as pd

    from facedyn.figures.evaluate import plot_pit_histograms, plot_score_differences, plot_spectra

    counts: dict[str, np.ndarray] = {}
    psd: dict[str, dict[str, list[np.ndarray]]] = {"aperture": {}, "velocity": {}}
    grids: dict[str, dict[int, np.ndarray]] = {}
    for path in evaluations:
        with np.load(path, allow_pickle=False) as z:
            for key in z.files:
                if key.startswith("pit_"):
                    m = key[4:]
                    counts[m] = counts.get(m, 0) + z[key]
                for kind in ("aperture", "velocity"):
                    if key.startswith(f"psd_{kind}_"):
                        psd[kind].setdefault(key[len(f"psd_{kind}_") :], []).append(z[key])
            for kind, key in (("aperture", "freqs"), ("velocity", "freqs_velocity")):
                grids.setdefault(kind, {}).setdefault(z[key].size, z[key])
    plot_pit_histograms(counts, pit)
    mean_psd = {kind: {m: _mean_same_length(v) for m, v in by.items()} for kind, by in psd.items()}
    freqs = {}
    for kind, by in mean_psd.items():
        size = next((v.size for v in by.values()), 0)
        freqs[kind] = grids.get(kind, {}).get(size, np.zeros(size))
    plot_spectra(freqs, mean_psd, spectra)
    plot_score_differences(pd.read_csv(metrics_tsv, sep="\t"), scores)


def _mean_same_length(arrays: list[np.ndarray]) -> np.ndarray:
    """Mean of the spectra on the most common frequency grid (clips of other lengths left out)."""
    sizes = [a.size for a in arrays]
    n = max(set(sizes), key=sizes.count)
    same = [a for a in arrays if a.size == n and np.all(np.isfinite(a))]
    return np.mean(same, axis=0) if same else np.full(n, np.nan)
