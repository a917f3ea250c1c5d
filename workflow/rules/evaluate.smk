rule baselines:
    input:
        train=rules.train_list.output.list,
        model=rules.fit.output.model,
    output:
        baselines="results/{dataset}/baselines.npz",
        summary=report(
            "results/{dataset}/baselines.json",
            caption="../report/baselines.rst",
            category="5. Evaluation",
            subcategory="{dataset}",
            labels={"table": "what each baseline chose"},
        ),
    params:
        split=setting("split"),
        evaluate=setting("evaluate"),
        code=package_code("baselines.py"),
    resources:
        mem_mb=lambda wildcards, attempt: 3000 * attempt,
        runtime=30,
    threads: 1
    priority: 1  # on the longest chain (rule fit)
    log:
        "logs/{dataset}/baselines.log",
    benchmark:
        "benchmarks/{dataset}/baselines.tsv"
    conda:
        "../envs/facedyn.yaml"
    script:
        "../scripts/baselines.py"


for d in BATCH_DATASETS:
    for b, batch in enumerate(d.test_batches):

        rule:
            name:
                batch_rule("evaluate", d, b)
            input:
                train=dataset_file(rules.train_list.output.list, d.name),
                model=dataset_file(rules.fit.output.model, d.name),
                baselines=dataset_file(rules.baselines.output.baselines, d.name),
                test_tracks=clip_files("tracks", d, batch),
                test_sounds=separate_sounds(d, batch),
                videos=[d.video[c] for c in batch],
                truths=[t for t in (d.truth[c] for c in batch) if t],
            output:
                tsv=[
                    report(
                        clip_file("metrics_tsv", d, c),
                        caption="../report/metrics.rst",
                        category="5. Evaluation",
                        subcategory=f"{d.name}: {c}",
                        labels={"clip": c, "table": "metrics"},
                    )
                    for c in batch
                ],
                json=clip_files("metrics_json", d, batch),
                npz=clip_files("evaluation", d, batch),
                units=clip_files("units", d, batch),
                observed=clip_files("observed", d, batch),
            params:
                truths=[d.truth[c] or None for c in batch],
                test_sounds=[sound_of(d.name, c) for c in batch],
                split=d.config["split"],
                evaluate=d.config["evaluate"],
                seed=d.config["synthesis"]["seed"],
                calibrated=d.config["synthesis"]["calibrated"],
                code=package_code("evaluate.py"),
            resources:
                mem_mb=lambda wildcards, attempt: 3000 * attempt,
                runtime=60,
            threads: 1
            group:
                BATCH_GROUPS["evaluate"]
            priority: 1  # on the longest chain (rule fit)
            log:
                f"logs/{d.name}/evaluate/batch{b}.log",
            benchmark:
                f"benchmarks/{d.name}/evaluate/batch{b}.tsv"
            conda:
                "../envs/facedyn.yaml"
            script:
                "../scripts/evaluate.py"

        rule:
            name:
                batch_rule("error_figures", d, b)
            input:
                evaluations=clip_files("evaluation", d, batch),
                metrics=clip_files("metrics_json", d, batch),
                tsv=clip_files("metrics_tsv", d, batch),
                videos=[d.video[c] for c in batch],
            output:
                field=[
                    report(
                        clip_file("error_field", d, c),
                        caption="../report/error_field.rst",
                        category="5. Evaluation",
                        subcategory=f"{d.name}: {c}",
                        labels={"clip": c, "figure": "Fig. 3 error field"},
                    )
                    for c in batch
                ],
                trace=[
                    report(
                        clip_file("point_error", d, c),
                        caption="../report/point_error.rst",
                        category="5. Evaluation",
                        subcategory=f"{d.name}: {c}",
                        labels={"clip": c, "figure": "Fig. 3 point error"},
                    )
                    for c in batch
                ],
                bars=[
                    report(
                        clip_file("metrics_figure", d, c),
                        caption="../report/metrics_bars.rst",
                        category="5. Evaluation",
                        subcategory=f"{d.name}: {c}",
                        labels={"clip": c, "figure": "metrics by method"},
                    )
                    for c in batch
                ],
            params:
                point=d.config["evaluate"]["point"],
                code=package_code("error_figures.py"),
            resources:
                mem_mb=lambda wildcards, attempt: 1000 * attempt,
                runtime=30,
            threads: 1
            group:
                BATCH_GROUPS["error_figures"]
            log:
                f"logs/{d.name}/error_figures/batch{b}.log",
            benchmark:
                f"benchmarks/{d.name}/error_figures/batch{b}.tsv"
            conda:
                "../envs/facedyn.yaml"
            script:
                "../scripts/error_figures.py"


rule innovations_figure:
    input:
        model=rules.fit.output.model,
    output:
        figure=report(
            "results/{dataset}/figures/innovations.png",
            caption="../report/innovations.rst",
            category="3. Identification",
            subcategory="{dataset}",
            labels={"figure": "Fig. 1 innovation densities"},
        ),
    params:
        code=package_code("innovations_figure.py"),
    resources:
        mem_mb=lambda wildcards, attempt: 1000 * attempt,
        runtime=10,
    threads: 1
    log:
        "logs/{dataset}/innovations_figure.log",
    benchmark:
        "benchmarks/{dataset}/innovations_figure.tsv"
    conda:
        "../envs/facedyn.yaml"
    script:
        "../scripts/innovations_figure.py"


rule metrics_summary:
    input:
        tables=per_test("metrics_tsv"),
        units=per_test("units"),
        observed=per_test("observed"),
        model=rules.fit.output.summary,
    output:
        tsv=report(
            "results/{dataset}/metrics.tsv",
            caption="../report/metrics_summary.rst",
            category="5. Evaluation",
            subcategory="{dataset}",
            labels={"table": "every method against the paper's model, with intervals"},
        ),
        html=report(
            "results/{dataset}/tables/metrics.html",
            caption="../report/metrics_summary.rst",
            category="5. Evaluation",
            subcategory="{dataset}",
            labels={"table": "metrics with bootstrap intervals (html)"},
        ),
        claims=report(
            "results/{dataset}/claims.tsv",
            caption="../report/claims.rst",
            category="5. Evaluation",
            subcategory="{dataset}",
            labels={"table": "the paper's claims and the goals, true or false"},
        ),
        observed=report(
            "results/{dataset}/metrics_observed.tsv",
            caption="../report/metrics_observed.rst",
            category="5. Evaluation",
            subcategory="{dataset}",
            labels={"table": "cold start against observed start (first 0.2 s seen)"},
        ),
    params:
        evaluate=setting("evaluate"),
        code=package_code("metrics_summary.py"),
    resources:
        mem_mb=lambda wildcards, attempt: 1000 * attempt,
        runtime=10,
    threads: 1
    log:
        "logs/{dataset}/metrics_summary.log",
    benchmark:
        "benchmarks/{dataset}/metrics_summary.tsv"
    conda:
        "../envs/facedyn.yaml"
    script:
        "../scripts/metrics_summary.py"


rule evaluation_figures:
    input:
        evaluations=per_test("evaluation"),
        tsv=rules.metrics_summary.output.tsv,
    output:
        pit=report(
            "results/{dataset}/figures/pit.png",
            caption="../report/pit.rst",
            category="5. Evaluation",
            subcategory="{dataset}",
            labels={"figure": "calibration (PIT histograms)"},
        ),
        spectra=report(
            "results/{dataset}/figures/spectra.png",
            caption="../report/spectra.rst",
            category="5. Evaluation",
            subcategory="{dataset}",
            labels={"figure": "aperture and velocity spectra"},
        ),
        scores=report(
            "results/{dataset}/figures/scores.png",
            caption="../report/scores.rst",
            category="5. Evaluation",
            subcategory="{dataset}",
            labels={"figure": "differences from the paper's model"},
        ),
    params:
        code=package_code("evaluation_figures.py"),
    resources:
        mem_mb=lambda wildcards, attempt: 1000 * attempt,
        runtime=10,
    threads: 1
    log:
        "logs/{dataset}/evaluation_figures.log",
    benchmark:
        "benchmarks/{dataset}/evaluation_figures.tsv"
    conda:
        "../envs/facedyn.yaml"
    script:
        "../scripts/evaluation_figures.py"


# Only with a `datasets:` list (all_outputs asks for it): the methods across the datasets.
rule datasets_summary:
    input:
        tables=[dataset_file(rules.metrics_summary.output.tsv, name) for name in DATASETS],
    output:
        tsv=report(
            "results/summary/metrics.tsv",
            caption="../report/datasets_summary.rst",
            category="7. Across datasets",
            labels={"table": "every method against the paper's model, over datasets"},
        ),
        html=report(
            "results/summary/metrics.html",
            caption="../report/datasets_summary.rst",
            category="7. Across datasets",
            labels={"table": "metrics over datasets and per dataset (html)"},
        ),
        figure=report(
            "results/summary/methods.png",
            caption="../report/datasets_summary_figure.rst",
            category="7. Across datasets",
            labels={"figure": "methods per dataset and over datasets"},
        ),
    params:
        names=list(DATASETS),
        code=package_code("datasets_summary.py"),
    resources:
        mem_mb=lambda wildcards, attempt: 1000 * attempt,
        runtime=10,
    threads: 1
    log:
        "logs/summary/datasets_summary.log",
    benchmark:
        "benchmarks/summary/datasets_summary.tsv"
    conda:
        "../envs/facedyn.yaml"
    script:
        "../scripts/datasets_summary.py"
