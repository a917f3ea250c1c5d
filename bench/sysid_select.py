"""Choose the identification defaults on data that no reported figure uses.

Run:  .venv/bin/python bench/sysid_select.py [--seeds 6]
Writes bench/results/sysid_select.md (and .csv) and prints the table.

What it chooses, declared before the run:
 1. the default ``method`` of facedyn.identify.sysid.DecoupledSubspaceID ("paper" = steps 1-5 of the
    paper's section 4.1, "refined" = those + the prediction-error refinement);
 2. the constant ``ratio`` of the automatic horizon (windows per dimension s (m + p)), among
    2, 4 and 8.
Data (seeds 500 + k, k < --seeds; bench/sysid.py uses 1000 k + 1 and 1000 k + 2, the tests
20040511 and up, so no reported figure comes from these records); classes that the bench
does not use, every order automatic:
 S1  decoupled class (eq. 3), n_d = n_s = 4, m = 4, p = 10, white (even k) or AR(1)
     coloured (odd k) input, one record of T = 300, 1000, 3000 samples;
 S2  joint innovation class x+ = A x + B u + K e, y = C x + D u + e, n = 4, m = 2, p = 6,
     one record of T = 300, 1000, 3000;
 S3  decoupled class, n_d = n_s = 3, m = 4, p = 10, as 40 clips of 75 samples (T = 3000),
     each clip with its own random output offset (standard deviation = the output's).
Metric: one-step prediction-error excess on fresh data of the same system,
tr cov(e_hat) / tr cov(e) - 1, e the true innovations: S1/S2 on 5000 fresh samples from the
causal predictor (initial="zero", the first 100 dropped); S3 on 40 fresh clips with their own
offsets, each clip's nuisance estimated on it (initial="estimate").
Decision rule: for each cell (class x T) take the median excess over seeds. The horizon ratio
is the one with the smallest geometric mean of the cell medians (both methods pooled); then,
at that ratio, the default method is the one with the smaller median in more cells (a tie:
"paper", the simpler one).
"""

from __future__ import annotations

import argparse
import csv
import sys
import time
import warnings
from pathlib import Path

import numpy as np

import facedyn.identify.sysid as sysid_mod
from facedyn._atomic import atomic_path
from facedyn.identify import _subspace as ss
from facedyn.identify.sysid import DecoupledSubspaceID

RATIOS = (2.0, 4.0, 8.0)
METHODS = ("paper", "refined")
SIZES = (300, 1000, 3000)


def cases(k):
    """(name, T, training (u, y), fresh (u, y, e), initial) of seed k."""
    out = []
    for T in SIZES:
        rng = np.random.default_rng(500 + k)
        sysd = ss.random_decoupled_system(rng)
        u, y, _, _ = ss.simulate_decoupled(sysd, T, rng, colored=bool(k % 2))
        u2, y2, e2, _ = ss.simulate_decoupled(sysd, 5000, rng, colored=bool(k % 2))
        out.append(("S1", T, (u, y), (u2, y2, e2), "zero"))
        rng = np.random.default_rng(500 + k)
        sj = ss.random_joint_system(rng, n=4, m=2, p=6)
        u, y, _, _ = ss.simulate_joint(sj, T, rng)
        out.append(("S2", T, (u, y), ss.simulate_joint(sj, 5000, rng)[:3], "zero"))
    rng = np.random.default_rng(500 + k)
    sysd = ss.random_decoupled_system(rng, n_det=3, n_stoch=3)
    clips = []
    for _ in range(80):
        u, y, e, _ = ss.simulate_decoupled(sysd, 75, rng)
        clips.append((u, y + rng.standard_normal(y.shape[1]) * y.std(axis=0), e))
    tr, te = clips[:40], clips[40:]
    out.append(
        (
            "S3",
            3000,
            ([c[0] for c in tr], [c[1] for c in tr]),
            ([c[0] for c in te], [c[1] for c in te], [c[2] for c in te]),
            "estimate",
        )
    )
    return out


def excess(model, fresh, initial):
    u2, y2, e2 = fresh
    inn = model.innovations(u2, y2, initial=initial)
    if initial == "zero":
        inn, e2 = inn[100:], e2[100:]
    else:
        inn, e2 = np.concatenate(inn), np.concatenate(e2)
    return 100 * (inn.var(axis=0).sum() / e2.var(axis=0).sum() - 1)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=6)
    ap.add_argument("--out", default=str(Path(__file__).parent / "results" / "sysid_select"))
    args = ap.parse_args(argv)
    warnings.simplefilter("ignore")
    rows = []
    for k in range(args.seeds):
        for name, T, (u, y), fresh, initial in cases(k):
            for ratio in RATIOS:
                sysid_mod._HORIZON_RATIO = ratio
                for method in METHODS:
                    t0 = time.perf_counter()
                    est = DecoupledSubspaceID(method=method).fit(u, y)
                    dt = time.perf_counter() - t0
                    ex = excess(est, fresh, initial)
                    rows.append(
                        dict(
                            case=name,
                            T=T,
                            seed=k,
                            ratio=ratio,
                            method=method,
                            horizon=est.horizon_,
                            n_det=est.n_det_,
                            n_stoch=est.n_stoch_,
                            excess=ex,
                            time_s=dt,
                        )
                    )
                    print(
                        f"{name} T={T} seed={k} ratio={ratio:g} {method}: h={est.horizon_} "
                        f"n=({est.n_det_},{est.n_stoch_}) excess {ex:.2f}% {dt:.1f}s",
                        flush=True,
                    )
    out = Path(args.out)
    with atomic_path(out.with_suffix(".csv")) as tmp, open(tmp, "w", newline="") as f:
        w = csv.DictWriter(f, list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    cells = sorted({(r["case"], r["T"]) for r in rows})

    def med(case, T, ratio, method, key="excess"):
        return float(
            np.median(
                [
                    r[key]
                    for r in rows
                    if (r["case"], r["T"], r["ratio"], r["method"]) == (case, T, ratio, method)
                ]
            )
        )

    lines = [
        "| case | T | ratio | paper excess % | refined excess % | horizon | paper orders "
        "(median) | refined time s |",
        "|---|---|---|---|---|---|---|---|",
    ]
    gm = {}
    for ratio in RATIOS:
        vals = []
        for c, T in cells:
            a, b = med(c, T, ratio, "paper"), med(c, T, ratio, "refined")
            vals += [a, b]
            lines.append(
                f"| {c} | {T} | {ratio:g} | {a:.3f} | {b:.3f} | "
                f"{med(c, T, ratio, 'paper', 'horizon'):g} | "
                f"({med(c, T, ratio, 'paper', 'n_det'):g}, "
                f"{med(c, T, ratio, 'paper', 'n_stoch'):g}) | "
                f"{med(c, T, ratio, 'refined', 'time_s'):.2f} |"
            )
        gm[ratio] = float(np.exp(np.mean(np.log(np.maximum(vals, 1e-6)))))
    best_ratio = min(gm, key=gm.get)
    wins = sum(med(c, T, best_ratio, "refined") < med(c, T, best_ratio, "paper") for c, T in cells)
    default = "refined" if wins > len(cells) - wins else "paper"
    note = (
        "\nGeometric mean of the cell medians (excess %, both methods) per horizon ratio: "
        + ", ".join(f"{r:g}: {v:.3f}" for r, v in gm.items())
        + f".\nChosen horizon ratio: {best_ratio:g}. At that ratio the refined method has "
        f"the smaller median excess in {wins} of {len(cells)} cells: default method "
        f"{default!r}.\nCommand: .venv/bin/python bench/sysid_select.py "
        + " ".join(sys.argv[1:])
        + "\n"
    )
    text = "# Choosing the identification defaults\n\n" + (__doc__ or "") + "\n"
    text += "\n".join(lines) + "\n" + note
    with atomic_path(out.with_suffix(".md")) as tmp:
        tmp.write_text(text)
    print("\n".join(lines))
    print(note)


if __name__ == "__main__":
    main()
