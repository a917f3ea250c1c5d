rule demo_clip:
    output:
        video="data/demo/demo.mp4",
        wav="data/demo/demo.wav",
        truth="data/demo/truth.npz",
    params:
        seed=config["demo"]["seed"],
        seconds=config["demo"]["seconds"],
        code=package_code("demo_clip.py"),
    resources:
        mem_mb=lambda wildcards, attempt: 1000 * attempt,
        runtime=10,
    threads: 1
    log:
        "logs/demo_clip.log",
    benchmark:
        "benchmarks/demo_clip.tsv"
    conda:
        "../envs/facedyn.yaml"
    script:
        "../scripts/demo_clip.py"
