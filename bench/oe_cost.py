"""Cost of facedyn.identify._oe.oe_refine on face-sized data: 200 sequences x 75 samples, m = 4
inputs, p = 20 outputs, n = 8 and 16 states (a random stable system, each clip started at
rest for its first input, white output noise of 10 % of the output's scale), from a
perturbed start; both initial-state conventions.

Run:  .venv/bin/python bench/oe_cost.py [--K 200] [--T 75] [--orders 8 16] [--max-iter 200]
Prints one line per (n, initial): wall time of oe_refine, iterations, time per
cost-and-gradient evaluation, the cost at the start and at the end, and the true system's.
"""

from __future__ import annotations

import argparse
import time
import warnings

import numpy as np

from facedyn.identify import _subspace as ss
from facedyn.identify._oe import _Problem, oe_refine


def data(rng, n, K, T, m=4, p=20):
    A = ss.random_stable_matrix(n, rng, 0.5, 0.95)
    B, C, D = (
        rng.standard_normal((n, m)),
        rng.standard_normal((p, n)),
        0.3 * rng.standard_normal((p, m)),
    )
    us, ys = [], []
    for _ in range(K):
        u = ss.simulate(
            0.7 * np.eye(m), np.eye(m), np.eye(m), np.zeros((m, m)), rng.standard_normal((T, m))
        )
        y = ss.simulate(A, B, C, D, u, np.linalg.solve(np.eye(n) - A, B @ u[0]))
        us.append(u)
        ys.append(y + 0.1 * y.std() * rng.standard_normal(y.shape))
    mu, my = np.concatenate(us).mean(0), np.concatenate(ys).mean(0)
    return (A, B, C, D), [u - mu for u in us], [y - my for y in ys]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--K", type=int, default=200)
    ap.add_argument("--T", type=int, default=75)
    ap.add_argument("--orders", type=int, nargs="+", default=[8, 16])
    ap.add_argument("--max-iter", type=int, default=200)
    ap.add_argument("--seed", type=int, default=7)
    args = ap.parse_args(argv)
    warnings.simplefilter("ignore")
    for n in args.orders:
        rng = np.random.default_rng(args.seed + n)
        (A, B, C, D), us, ys = data(rng, n, args.K, args.T)
        Ap = ss.stabilize_matrix(A + 0.02 * rng.standard_normal((n, n)), 0.99)[0]
        start = (Ap, B + 0.1 * rng.standard_normal(B.shape), C, D)
        for initial in ("rest", "fitted"):
            prob = _Problem(us, ys, initial, True, np.ones(20), np.ones(4), 1.0)
            P = start[1] if initial == "rest" else start[2]
            t0 = time.perf_counter()
            for _ in range(5):
                prob.evaluate(Ap, P)
            per_eval = (time.perf_counter() - t0) / 5
            t0 = time.perf_counter()
            r = oe_refine(*start, us, ys, initial=initial, max_iter=args.max_iter)
            wall = time.perf_counter() - t0
            truth = oe_refine(A, B, C, D, us, ys, initial=initial, max_iter=0).cost_start
            print(
                f"K={args.K} T={args.T} m=4 p=20 n={n} initial={initial}: oe_refine {wall:.2f} s, "
                f"{r.iterations} iterations, {1e3 * per_eval:.1f} ms per cost+gradient; cost "
                f"{r.cost_start:.4g} -> {r.cost_end:.4g} (true system {truth:.4g}); "
                f"converged={r.converged} ({r.message})",
                flush=True,
            )


if __name__ == "__main__":
    main()
