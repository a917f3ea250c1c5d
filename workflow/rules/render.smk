# Side-by-side videos and the Fig. 4 filmstrips, one job per batch of test clips.
for d in BATCH_DATASETS:
    for b, batch in enumerate(d.test_batches):

        rule:
            name:
                batch_rule("render", d, b)
            input:
                model=dataset_file(rules.fit.output.model, d.name),
                trajectories=clip_files("synth", d, batch),
                tracks=clip_files("tracks", d, batch),
                videos=[d.video[c] for c in batch],
                sounds=separate_sounds(d, batch),
            output:
                videos=[
                    report(
                        clip_file("side_by_side", d, c),
                        caption="../report/side_by_side.rst",
                        category="4. Synthesis",
                        subcategory=f"{d.name}: {c}",
                        labels={"clip": c, "figure": "side-by-side video"},
                    )
                    for c in batch
                ],
                filmstrips=[
                    report(
                        clip_file("filmstrip", d, c),
                        caption="../report/filmstrip.rst",
                        category="4. Synthesis",
                        subcategory=f"{d.name}: {c}",
                        labels={"clip": c, "figure": "Fig. 4 filmstrip"},
                    )
                    for c in batch
                ],
            params:
                split=d.config["split"],
                n_frames=d.config["evaluate"]["filmstrip_frames"],
                sounds=[sound_of(d.name, c) for c in batch],
                code=package_code("render.py"),
            resources:
                mem_mb=lambda wildcards, attempt: 2000 * attempt,
                runtime=60,
            threads: 1
            group:
                BATCH_GROUPS["render"]
            log:
                f"logs/{d.name}/render/batch{b}.log",
            benchmark:
                f"benchmarks/{d.name}/render/batch{b}.tsv"
            conda:
                "../envs/facedyn.yaml"
            script:
                "../scripts/render.py"
