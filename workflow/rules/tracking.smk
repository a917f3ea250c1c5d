# Tracking, one job per batch of clips (config jobs.track_clips): the dataset's reference clip
# (the first row of its clip table) alone first, then the other clips in batches, each reusing
# the reference's point set (registration across clips). Outputs stay per clip (CLIP_FILES
# tracks, tracks_stats and tracked_points in common.smk); the tracked points are drawn for
# the reference and the test clips, not for each of a corpus' training clips.
for d in BATCH_DATASETS:
    for b, batch in enumerate(d.track_batches):

        rule:
            name:
                batch_rule("track", d, b)
            input:
                videos=[d.video[c] for c in batch],
                reference=[] if b == 0 else clip_file("tracks", d, d.reference),
            output:
                tracks=clip_files("tracks", d, batch),
                stats=clip_files("tracks_stats", d, batch),
                figures=[
                    report(
                        clip_file("tracked_points", d, c),
                        caption="../report/tracked_points.rst",
                        category="1. Tracking",
                        subcategory=f"{d.name}: {c}",
                        labels={"dataset": d.name, "clip": c, "figure": "Fig. 2 tracked points"},
                    )
                    for c in batch
                    if c in d.shown
                ],
            params:
                tracking=d.config["tracking"],
                # each clip's figure, or None: only the reference's and the test clips'
                figures=[clip_file("tracked_points", d, c) if c in d.shown else None for c in batch],
                code=package_code("track.py"),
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
