# The test clips' motion from their speech, one job per batch of test clips (jobs.test_clips).
for d in BATCH_DATASETS:
    for b, batch in enumerate(d.test_batches):

        rule:
            name:
                batch_rule("synthesize", d, b)
            input:
                model=dataset_file(rules.fit.output.model, d.name),
                tracks=clip_files("tracks", d, batch),
                sounds=[sound_of(d.name, c) for c in batch],
            output:
                trajectories=clip_files("synth", d, batch),
            params:
                split=d.config["split"],
                synthesis=d.config["synthesis"],
                code=package_code("synthesize.py"),
            resources:
                mem_mb=lambda wildcards, attempt: 1000 * attempt,
                runtime=30,
            threads: 1
            group:
                BATCH_GROUPS["synthesize"]
            log:
                f"logs/{d.name}/synthesize/batch{b}.log",
            benchmark:
                f"benchmarks/{d.name}/synthesize/batch{b}.tsv"
            conda:
                "../envs/facedyn.yaml"
            script:
                "../scripts/synthesize.py"
