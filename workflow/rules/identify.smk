rule fit:
    input:
        unpack(train_inputs),
        unpack(sweep_choice),
    output:
        model="results/{dataset}/model.npz",
        summary="results/{dataset}/model.json",
    params:
        audio=setting("audio"),
        model=setting_without("model", "from_sweep"),
        split=setting("split"),
        sweep=sweep_grid_for_fit,
    resources:
        mem_mb=lambda wildcards, attempt: 4000 * attempt,
        runtime=60,
    threads: 1
    log:
        "logs/{dataset}/fit.log",
    benchmark:
        "benchmarks/{dataset}/fit.tsv"
    conda:
        "../envs/facedyn.yaml"
    script:
        "../scripts/fit.py"


rule speech_figure:
    input:
        model=rules.fit.output.model,
        tracks=rules.track.output.tracks,
        sound=clip_sound,
    output:
        figure=report(
            "results/{dataset}/figures/speech/{clip}.png",
            caption="../report/speech.rst",
            category="2. Speech input",
            subcategory="{dataset}: {clip}",
            labels={"clip": "{clip}", "figure": "spectrogram and the model's u(t)"},
        ),
    params:
        split=setting("split"),
        role=clip_role,
    resources:
        mem_mb=lambda wildcards, attempt: 1000 * attempt,
        runtime=10,
    threads: 1
    log:
        "logs/{dataset}/speech_figure/{clip}.log",
    benchmark:
        "benchmarks/{dataset}/speech_figure/{clip}.tsv"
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
        facedyn=FACEDYN,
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
    shell:
        "{params.facedyn} tables --model {input.model} --tracks {input.tracks} "
        "--out-model {output.model} --out-tracks {output.tracks} > {log} 2>&1"
