rule track:
    input:
        video=clip_video,
        reference=reference_tracks,
    output:
        tracks="results/{dataset}/clips/{clip}/tracks.npz",
        stats="results/{dataset}/clips/{clip}/tracks.json",
        figure=report(
            "results/{dataset}/clips/{clip}/figures/tracked_points.png",
            caption="../report/tracked_points.rst",
            category="1. Tracking",
            subcategory="{dataset}: {clip}",
            labels={"dataset": "{dataset}", "clip": "{clip}", "figure": "Fig. 2 tracked points"},
        ),
    params:
        tracking=setting("tracking"),
    resources:
        mem_mb=lambda wildcards, attempt: 1000 * attempt,
        runtime=30,
    threads: 1
    log:
        "logs/{dataset}/clips/{clip}/track.log",
    benchmark:
        "benchmarks/{dataset}/clips/{clip}/track.tsv"
    conda:
        "../envs/facedyn.yaml"
    script:
        "../scripts/track.py"
