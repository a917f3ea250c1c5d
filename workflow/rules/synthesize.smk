rule synthesize:
    input:
        model=rules.fit.output.model,
        tracks=rules.track.output.tracks,
        sound=clip_sound,
    output:
        trajectories="results/{dataset}/test/{clip}/synth.npz",
    params:
        split=setting("split"),
        synthesis=setting("synthesis"),
    resources:
        mem_mb=lambda wildcards, attempt: 1000 * attempt,
        runtime=10,
    threads: 1
    log:
        "logs/{dataset}/test/{clip}/synthesize.log",
    benchmark:
        "benchmarks/{dataset}/test/{clip}/synthesize.tsv"
    conda:
        "../envs/facedyn.yaml"
    script:
        "../scripts/synthesize.py"
