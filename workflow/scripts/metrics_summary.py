"""Snakemake adapter of rule metrics_summary: intervals of every comparison, the claims."""

from facedyn.pipeline._common import run_logged
from facedyn.pipeline.summary import observed_summary, summarize

sm = snakemake  # noqa: F821 (injected by Snakemake)
run_logged(
    sm.log[0],
    summarize,
    list(sm.input.tables),
    sm.output.tsv,
    units=list(sm.input.units),
    model_json=sm.input.model,
    claims=sm.output.claims,
    html=sm.output.html,
    n_resamples=sm.params.evaluate["bootstrap"],
    seed=sm.params.evaluate["bootstrap_seed"],
)
observed_summary(list(sm.input.observed), sm.output.observed)
