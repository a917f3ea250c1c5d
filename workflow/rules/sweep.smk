# The sweep: every (speech features, n_det, n_stoch, u_dim) is its own job, fitted on the
# training data less a validation part and scored there (what it chooses on) and on the test
# clips (reported only). sweep_summary chooses features, u_dim and n_det on the validation
# deterministic RMSE, then n_stoch on the full model's validation energy score
# (facedyn.identify.orders); with model.from_sweep the fit rule reads its chosen.json.


rule sweep_point:
    input:
        unpack(test_inputs),
        train=rules.train_list.output.list,
    output:
        metrics="results/{dataset}/sweep/{features}/nd~{nd}/ns~{ns}/u~{u}/metrics.json",
    params:
        audio=setting("audio"),
        model=setting_without("model", "from_sweep"),
        split=setting("split"),
        samples=setting("sweep", "samples"),
        seed=setting("synthesis", "seed"),
        validation_fraction=setting("sweep", "validation_fraction"),
        code=package_code("sweep_point.py"),
    resources:
        mem_mb=lambda wildcards, attempt: 1500 * attempt,
        runtime=20,
    threads: 1
    log:
        "logs/{dataset}/sweep/{features}/nd~{nd}/ns~{ns}/u~{u}/sweep_point.log",
    benchmark:
        "benchmarks/{dataset}/sweep/{features}/nd~{nd}/ns~{ns}/u~{u}/sweep_point.tsv"
    conda:
        "../envs/facedyn.yaml"
    script:
        "../scripts/sweep_point.py"


rule sweep_summary:
    input:
        unpack(main_model_summary),
        points=sweep_points,
    output:
        tsv=report(
            "results/{dataset}/sweep/summary.tsv",
            caption="../report/sweep_summary.rst",
            category="6. Sweep",
            subcategory="{dataset}",
            labels={"table": "validation and test scores over the grid"},
        ),
        heatmap=report(
            "results/{dataset}/sweep/heatmap.png",
            caption="../report/sweep_heatmap.rst",
            category="6. Sweep",
            subcategory="{dataset}",
            labels={"figure": "heatmaps"},
        ),
        chosen=report(
            "results/{dataset}/sweep/chosen.json",
            caption="../report/sweep_chosen.rst",
            category="6. Sweep",
            subcategory="{dataset}",
            labels={"table": "the chosen point"},
        ),
    params:
        criteria=sweep_criteria,
        code=package_code("sweep_summary.py"),
    resources:
        mem_mb=lambda wildcards, attempt: 1000 * attempt,
        runtime=10,
    threads: 1
    log:
        "logs/{dataset}/sweep/sweep_summary.log",
    benchmark:
        "benchmarks/{dataset}/sweep/sweep_summary.tsv"
    conda:
        "../envs/facedyn.yaml"
    script:
        "../scripts/sweep_summary.py"
