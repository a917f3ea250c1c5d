rule render:
    input:
        model=rules.fit.output.model,
        trajectories=rules.synthesize.output.trajectories,
        tracks=rules.track.output.tracks,
        video=clip_video,
        sound=clip_sound,
    output:
        video=report(
            "results/{dataset}/test/{clip}/side_by_side.mp4",
            caption="../report/side_by_side.rst",
            category="4. Synthesis",
            subcategory="{dataset}: {clip}",
            labels={"clip": "{clip}", "figure": "side-by-side video"},
        ),
        filmstrip=report(
            "results/{dataset}/test/{clip}/figures/filmstrip.png",
            caption="../report/filmstrip.rst",
            category="4. Synthesis",
            subcategory="{dataset}: {clip}",
            labels={"clip": "{clip}", "figure": "Fig. 4 filmstrip"},
        ),
    params:
        split=setting("split"),
        n_frames=setting("evaluate", "filmstrip_frames"),
    resources:
        mem_mb=lambda wildcards, attempt: 2000 * attempt,
        runtime=30,
    threads: 1
    log:
        "logs/{dataset}/test/{clip}/render.log",
    benchmark:
        "benchmarks/{dataset}/test/{clip}/render.tsv"
    conda:
        "../envs/facedyn.yaml"
    script:
        "../scripts/render.py"
