# The training clips' tracks, sounds and videos as one list, the one input of every rule that
# reads them all (facedyn.pipeline.train_list: a dry run resolves each file once, not once
# per reader).
rule train_list:
    input:
        unpack(train_inputs),
    output:
        list="results/{dataset}/train.tsv",
    params:
        clips=lambda wildcards: list(ds(wildcards).train),
        sounds=lambda wildcards: [sound_of(wildcards.dataset, c) for c in ds(wildcards).train],
        code=package_code("train_list.py"),
    threads: 1
    log:
        "logs/{dataset}/train_list.log",
    benchmark:
        "benchmarks/{dataset}/train_list.tsv"
    conda:
        "../envs/facedyn.yaml"
    script:
        "../scripts/train_list.py"


rule fit:
    input:
        unpack(sweep_choice),
        train=rules.train_list.output.list,
    output:
        model="results/{dataset}/model.npz",
        summary="results/{dataset}/model.json",
    params:
        audio=setting("audio"),
        model=setting_without("model", "from_sweep"),
        split=setting("split"),
        sweep=sweep_grid_for_fit,
        code=package_code("fit.py"),
    resources:
        mem_mb=lambda wildcards, attempt: 4000 * attempt,
        runtime=60,
    threads: 1
    # the fit, the baselines and the evaluation are the run's longest chain: started before
    # the sweep, the synthesis and the figures when they are ready at the same time
    priority: 1
    log:
        "logs/{dataset}/fit.log",
    benchmark:
        "benchmarks/{dataset}/fit.tsv"
    conda:
        "../envs/facedyn.yaml"
    script:
        "../scripts/fit.py"


# The speech input as the model sees it, for the test clips only (where a person looks),
# one job per batch of test clips.
for d in BATCH_DATASETS:
    for b, batch in enumerate(d.test_batches):

        rule:
            name:
                batch_rule("speech_figure", d, b)
            input:
                model=dataset_file(rules.fit.output.model, d.name),
                tracks=clip_files("tracks", d, batch),
                sounds=[sound_of(d.name, c) for c in batch],
            output:
                figures=[
                    report(
                        clip_file("speech_figure", d, c),
                        caption="../report/speech.rst",
                        category="2. Speech input",
                        subcategory=f"{d.name}: {c}",
                        labels={"clip": c, "figure": "spectrogram and the model's u(t)"},
                    )
                    for c in batch
                ],
            params:
                split=d.config["split"],
                roles=["train" if c in d.train else "test" for c in batch],
                code=package_code("speech_figure.py"),
            resources:
                mem_mb=lambda wildcards, attempt: 1000 * attempt,
                runtime=30,
            threads: 1
            log:
                f"logs/{d.name}/speech_figure/batch{b}.log",
            benchmark:
                f"benchmarks/{d.name}/speech_figure/batch{b}.tsv"
            conda:
                "../envs/facedyn.yaml"
            script:
                "../scripts/speech_figure.py"


rule summary_tables:
    input:
        model=rules.fit.output.summary,
        tracks=dataset_tracks_stats,
    output:
        model=report(
            "results/{dataset}/tables/model.html",
            caption="../report/model_table.rst",
            category="3. Identification",
            subcategory="{dataset}",
            labels={"table": "identified model (model.json)"},
        ),
        tracks=report(
            "results/{dataset}/tables/tracks.html",
            caption="../report/tracks_table.rst",
            category="1. Tracking",
            subcategory="{dataset}",
            labels={"table": "tracking statistics (tracks.json)"},
        ),
    params:
        code=package_code("summary_tables.py"),
    resources:
        mem_mb=lambda wildcards, attempt: 500 * attempt,
        runtime=5,
    threads: 1
    log:
        "logs/{dataset}/summary_tables.log",
    benchmark:
        "benchmarks/{dataset}/summary_tables.tsv"
    conda:
        "../envs/facedyn.yaml"
    script:
        "../scripts/summary_tables.py"
