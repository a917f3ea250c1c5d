# The sweep: every (speech features, n_det, n_stoch, u_dim) point is fitted on the training
# data less a validation part and scored there (what it chooses on) and on the test clips
# (reported only). A job does a batch of the points of one speech feature set and input
# dimension (config jobs.sweep_points, default 1: each point its own job; the demo config
# batches its points, whose fits take about a job's start-up), reading the training clips
# once. Outputs stay per point (SWEEP_POINT in common.smk).
# sweep_summary chooses features, u_dim and n_det on the validation deterministic RMSE,
# then n_stoch on the full model's validation energy score (facedyn.identify.orders); with
# model.from_sweep the fit rule reads its chosen.json.
for d in BATCH_DATASETS:
    for b, batch in enumerate(d.sweep_batches):

        rule:
            name:
                batch_rule("sweep", d, b)
            input:
                test_tracks=clip_files("tracks", d, d.test),
                test_sounds=separate_sounds(d, d.test),
                train=dataset_file(rules.train_list.output.list, d.name),
            output:
                metrics=sweep_point_files(d, batch),
            params:
                # each point's orders (None: the automatic ones), input dimension, features
                points=[
                    {
                        "features": f,
                        "n_det": None if nd == "auto" else nd,
                        "n_stoch": None if ns == "auto" else ns,
                        "u_dim": u,
                    }
                    for f, nd, ns, u in batch
                ],
                test_sounds=[sound_of(d.name, c) for c in d.test],
                audio=d.config["audio"],
                model=section_without(d, "model", "from_sweep"),
                split=d.config["split"],
                samples=d.config["sweep"]["samples"],
                seed=d.config["synthesis"]["seed"],
                validation_fraction=d.config["sweep"]["validation_fraction"],
                code=package_code("sweep.py"),
            resources:
                mem_mb=lambda wildcards, attempt: 1500 * attempt,
                runtime=20 * len(batch),
            threads: 1
            log:
                f"logs/{d.name}/sweep/batch{b}.log",
            benchmark:
                f"benchmarks/{d.name}/sweep/batch{b}.tsv"
            conda:
                "../envs/facedyn.yaml"
            script:
                "../scripts/sweep.py"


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
