# The sweep: every (speech features, n_det, n_stoch, u_dim) is its own job, fitted on the
# training data less a validation part and scored there (what it chooses on) and on the test
# clips (reported only).
SWEEP_FEATURES = SWEEP["features"] or [config["audio"]["features"]]
# an order of None is the automatic (cross-validated) one: "auto" in the path
SWEEP_GRID = [
    (f, "auto" if nd is None else nd, "auto" if ns is None else ns, u)
    for f in SWEEP_FEATURES
    for (nd, ns, u) in SWEEP_POINTS
]


rule sweep_point:
    input:
        unpack(train_inputs),
        test_tracks=[f"results/{c}/tracks.npz" for c in TEST_CLIPS],
        test_sounds=[sound_of(c) for c in TEST_CLIPS],
    output:
        metrics="results/{dataset}/sweep/{features}/nd~{nd}/ns~{ns}/u~{u}/metrics.json",
    wildcard_constraints:
        features="periodogram|logmel|mfcc",
        nd=r"\d+|auto",
        ns=r"\d+|auto",
    params:
        audio=config["audio"],
        model=config["model"],
        split=SPLIT,
        samples=config["sweep"]["samples"],
        seed=config["synthesis"]["seed"],
        validation_fraction=config["sweep"]["validation_fraction"],
    resources:
        mem_mb=lambda wildcards, attempt: 1500 * attempt,
        runtime=20,
    threads: 1
    log:
        "logs/{dataset}/sweep/{features}/nd~{nd}/ns~{ns}/u~{u}/sweep_point.log",
    benchmark:
        "benchmarks/{dataset}/sweep/{features}/nd~{nd}/ns~{ns}/u~{u}/sweep_point.tsv"
    conda:
        "../envs/facedyn.yaml"
    script:
        "../scripts/sweep_point.py"


rule sweep_summary:
    input:
        points=expand(
            "results/{dataset}/sweep/{features}/nd~{nd}/ns~{ns}/u~{u}/metrics.json",
            zip,
            dataset=[DATASET] * len(SWEEP_GRID),
            features=[p[0] for p in SWEEP_GRID],
            nd=[p[1] for p in SWEEP_GRID],
            ns=[p[2] for p in SWEEP_GRID],
            u=[p[3] for p in SWEEP_GRID],
        ),
        model=rules.fit.output.summary,
    output:
        tsv=report(
            "results/{dataset}/sweep/summary.tsv",
            caption="../report/sweep_summary.rst",
            category="6. Sweep",
            labels={"table": "validation and test scores over the grid"},
        ),
        heatmap=report(
            "results/{dataset}/sweep/heatmap.png",
            caption="../report/sweep_heatmap.rst",
            category="6. Sweep",
            labels={"figure": "heatmaps"},
        ),
        chosen=report(
            "results/{dataset}/sweep/chosen.json",
            caption="../report/sweep_chosen.rst",
            category="6. Sweep",
            labels={"table": "the chosen point"},
        ),
    params:
        criterion=config["sweep"]["criterion"],
    resources:
        mem_mb=lambda wildcards, attempt: 1000 * attempt,
        runtime=10,
    threads: 1
    log:
        "logs/{dataset}/sweep/sweep_summary.log",
    benchmark:
        "benchmarks/{dataset}/sweep/sweep_summary.tsv"
    conda:
        "../envs/facedyn.yaml"
    script:
        "../scripts/sweep_summary.py"
