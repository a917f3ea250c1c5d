# Tracking, one job per batch of clips (config jobs.track_clips): the dataset's reference clip
# (the first row of its clip table) alone first, then the other clips in batches, each reusing
# the reference's point set (registration across clips). Outputs stay per clip:
# results/{dataset}/clips/{clip}/tracks.npz, tracks.json and figures/tracked_points.png.
for d in DATASETS.values():
    for b, batch in enumerate(d.track_batches):

        rule:
            name:
                batch_rule("track", d, b)
            input:
                videos=[d.clips.loc[c, "video"] for c in batch],
                reference=[] if b == 0 else clip_tracks(d.name, d.reference),
            output:
                tracks=[clip_tracks(d.name, c) for c in batch],
                stats=[f"results/{d.name}/clips/{c}/tracks.json" for c in batch],
                figures=[
                    report(
                        f"results/{d.name}/clips/{c}/figures/tracked_points.png",
                        caption="../report/tracked_points.rst",
                        category="1. Tracking",
                        subcategory=f"{d.name}: {c}",
                        labels={"dataset": d.name, "clip": c, "figure": "Fig. 2 tracked points"},
                    )
                    for c in batch
                ],
            params:
                tracking=d.config["tracking"],
            resources:
                mem_mb=lambda wildcards, attempt: 1000 * attempt,
                runtime=60,
            threads: 1
            log:
                f"logs/{d.name}/track/batch{b}.log",
            benchmark:
                f"benchmarks/{d.name}/track/batch{b}.tsv"
            conda:
                "../envs/facedyn.yaml"
            script:
                "../scripts/track.py"
