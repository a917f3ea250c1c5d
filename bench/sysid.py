"""Benchmark facedyn.identify.sysid (both methods) against SIPPY (N4SID, MOESP, CVA, PARSIM-K) and
nfoursid on random systems, and on the DaISy records under one declared protocol.

Run:  .venv/bin/python bench/sysid.py [--seeds 5] [--sizes 300 3000 30000] [--no-daisy]
Writes bench/results/sysid.md and bench/results/sysid.csv and prints the tables.

Random systems (seeds 1000 k + 1 for class a, 1000 k + 2 for class b, k < --seeds): m = 4
inputs, p = 10 outputs, Laplace sources through a random mixing, stochastic output variance
half the deterministic one, white Gaussian input:
 (a) the paper's decoupled class (eq. 3), n_d = n_s = 3 (peers get n = n_d + n_s = 6);
 (b) the joint innovation class x+ = A x + B u + K e, y = C x + D u + e, n = 6 (facedyn gets
     n_det = n_stoch = 6: G and H of a joint model of order n each have McMillan degree n).
facedyn: "paper" = steps 1-5 of the paper's section 4.1, "refined" = the same + the
prediction-error refinement (applied when T p n_theta <= 2e7 and T p n_theta^2 <= 2e11:
here T = 300 and 3000; at
T = 30000 "refined" returns the subspace estimate, and the row "refined (forced)" lifts the
budget once to say what the refinement would cost there). Both run with their defaults:
orders fixed as above, everything else automatic (horizon from the data length: 5 at
T = 300, 10 from T = 1000 on). Peers run at horizon 10 and, where facedyn's automatic
horizon differs (T = 300), also at that horizon ("h5"), so no peer is judged at a horizon
that only handicaps it.
Metrics (medians over seeds), judged on a fresh record of 5000 samples of the same system:
 eig_err  largest matched |eigenvalue difference| (Hungarian) against the true poles;
 det_fit  100 (1 - ||yd - yd_hat|| / ||yd - mean||) of the deterministic simulation;
 excess   tr cov(one-step prediction error) / tr cov(e) - 1 (percent), the causal predictor
          from zero initial state, the first 100 samples dropped;
 amari    Amari index of FastICA (facedyn.identify.ica.DynamicICA) on each method's residuals;
 time_s   fit wall time (same run, no memory tracing); peak_mb: tracemalloc peak of a second
          fit on the first seed (not measured for fits over 30 s).
nfoursid is not run at T = 30000 (it needs ~7 GB and ~2 minutes); a peer taking over 60 s at
T = 30000 on its first seed is not run on further seeds.

DaISy (../shared/data/daisy), one protocol for every record, declared in
tests/test_daisy.py (protocol(), imported here): the deterministic model class of the
published figures, n_stoch = 0; n_det = the literature's order where one is published (CSTR
5, steam generator 9), else the automatic rule; horizon = the published s; everything else
default. Metric (Sima 2000, Table 7): norm(y - ye, 1) / norm(y, 1), the matrix 1-norm
(largest column sum), ye the simulation of (A_d, B_d, C_d, D_d) from the fitted initial
state and offset, on the identification record. CSTR and the steam generator are detrended
(their literature setup) and have no published MOESP figure: they are held-out checks, with
SIPPY's MOESP at the same order and horizon as a reference.
"""

from __future__ import annotations

import argparse
import csv
import sys
import time
import tracemalloc
import warnings
from pathlib import Path

import numpy as np
import scipy.linalg as sla
from scipy.optimize import linear_sum_assignment

import facedyn.identify.sysid as sysid_mod
from facedyn._atomic import atomic_path
from facedyn.identify import _subspace as ss
from facedyn.identify.ica import DynamicICA, amari_index
from facedyn.identify.sysid import DecoupledSubspaceID

M, P, N_ORDER, HORIZON, T_FRESH, BURN = 4, 10, 6, 10, 5000, 300
DAISY = Path(__file__).resolve().parents[2] / "shared" / "data" / "daisy"

# the DaISy protocol is declared once, in the test that judges it
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
import test_daisy  # noqa: E402


# ----------------------------------------------------------------------------- systems
def system_a(rng):
    s = ss.random_decoupled_system(rng, n_det=3, n_stoch=3, m=M, p=P)
    s["poles"] = np.concatenate([np.linalg.eigvals(s["A_d"]), np.linalg.eigvals(s["A_s"])])
    return s


def system_b(rng):
    s = ss.random_joint_system(rng, n=N_ORDER, m=M, p=P)
    return {**s, "D_d": s["D"], "D": s["M"], "poles": np.linalg.eigvals(s["A"])}


def simulate(sysd, kind, T, rng):
    if kind == "b":
        u, y, e, yd = ss.simulate_joint({**sysd, "D": sysd["D_d"], "M": sysd["D"]}, T, rng, BURN)
        return u, y, yd, e
    Tt = T + BURN
    u = rng.standard_normal((Tt, M))
    e = rng.laplace(scale=1 / np.sqrt(2), size=(Tt, P)) @ sysd["D"].T
    yd = ss.simulate(sysd["A_d"], sysd["B_d"], sysd["C_d"], sysd["D_d"], u)
    ys = ss.simulate(sysd["A_s"], sysd["K_s"], sysd["C_s"], np.eye(P), e)
    return u[BURN:], (yd + ys)[BURN:], yd[BURN:], e[BURN:]


# ----------------------------------------------------------------------------- methods
class JointModel:
    """A peer's innovation model x+ = A x + B u + K e, y = C x + D u + e."""

    def __init__(self, A, B, C, D, K):
        self.A, self.B, self.C, self.D, self.K = (
            np.asarray(x, dtype=float) for x in (A, B, C, D, K)
        )

    def poles(self):
        return np.linalg.eigvals(self.A)

    def det(self, u):
        return ss.simulate(self.A, self.B, self.C, self.D, u)

    def residuals(self, u, y):
        AK = self.A - self.K @ self.C
        Bz = np.hstack([self.B - self.K @ self.D, self.K])
        Dz = np.hstack([self.D, np.zeros((y.shape[1], y.shape[1]))])
        return y - ss.simulate(AK, Bz, self.C, Dz, np.hstack([u, y]))


class OursModel:
    def __init__(self, est, kind):
        self.est, self.kind = est, kind

    def poles(self):
        """Class (a): poles of both subsystems; class (b): those of A_d (the joint system's
        poles are the poles of its input-output transfer function)."""
        lam = np.linalg.eigvals(self.est.A_d_)
        if self.kind == "a":
            lam = np.concatenate([lam, np.linalg.eigvals(self.est.A_s_)])
        return lam

    def det(self, u):
        return self.est.simulate_deterministic(u)

    def residuals(self, u, y):
        return self.est.innovations(u, y)


def fit_ours(method, forced=False):
    def fit(u, y, kind, horizon):
        n = (3, 3) if kind == "a" else (N_ORDER, N_ORDER)
        old = sysid_mod._PEM_MAX_ENTRIES, sysid_mod._PEM_MAX_FLOPS
        if forced:
            sysid_mod._PEM_MAX_ENTRIES, sysid_mod._PEM_MAX_FLOPS = 10**12, 1e16
        try:
            est = DecoupledSubspaceID(n_det=n[0], n_stoch=n[1], method=method).fit(u, y)
        finally:
            sysid_mod._PEM_MAX_ENTRIES, sysid_mod._PEM_MAX_FLOPS = old
        return OursModel(est, kind)

    return fit


def fit_sippy(method, horizon_kind):
    def fit(u, y, kind, horizon):
        from sippy_unipi import system_identification

        h = HORIZON if horizon_kind == "h10" else horizon
        mdl = system_identification(
            y.T, u.T, method, SS_f=h, SS_p=h, SS_fixed_order=N_ORDER, SS_D_required=True
        )
        return JointModel(mdl.A, mdl.B, mdl.C, mdl.D, mdl.K)

    return fit


def fit_nfoursid(horizon_kind):
    def fit(u, y, kind, horizon):
        import pandas as pd
        from nfoursid.nfoursid import NFourSID

        h = HORIZON if horizon_kind == "h10" else horizon
        cols = [f"u{i}" for i in range(M)] + [f"y{i}" for i in range(P)]
        n4 = NFourSID(
            pd.DataFrame(np.hstack([u, y]), columns=cols),
            output_columns=cols[M:],
            input_columns=cols[:M],
            num_block_rows=h,
        )
        n4.subspace_identification()
        sysn, cov = n4.system_identification(rank=N_ORDER)
        R, S, Q = cov[:P, :P], cov[P:, :P], cov[P:, P:]
        A, C = sysn.a, sysn.c
        Pk = sla.solve_discrete_are(A.T, C.T, Q, R, s=S)
        K = (A @ Pk @ C.T + S) @ np.linalg.inv(C @ Pk @ C.T + R)
        return JointModel(A, sysn.b, C, sysn.d, K)

    return fit


OURS = {"facedyn paper": fit_ours("paper"), "facedyn refined": fit_ours("refined")}
PEERS = {
    f"{name} ({hk})": fn
    for hk in ("h10", "hauto")
    for name, fn in (
        ("SIPPY N4SID", fit_sippy("N4SID", hk)),
        ("SIPPY MOESP", fit_sippy("MOESP", hk)),
        ("SIPPY CVA", fit_sippy("CVA", hk)),
        ("SIPPY PARSIM-K", fit_sippy("PARSIM-K", hk)),
        ("nfoursid", fit_nfoursid(hk)),
    )
}


def eig_error(est, true):
    if len(est) != len(true):
        return np.nan
    cost = np.abs(est[:, None] - true[None, :])
    r, c = linear_sum_assignment(cost)
    return float(cost[r, c].max())


def evaluate(model, sysd, kind, rng, ica_seed):
    u, y, yd, e = simulate(sysd, kind, T_FRESH, rng)
    yd_hat = model.det(u)
    fit = 100 * (1 - np.linalg.norm(yd - yd_hat) / np.linalg.norm(yd - yd.mean(axis=0)))
    res = model.residuals(u, y)[100:]
    if not np.all(np.isfinite(res)) or np.abs(res).max() > 1e6 * np.abs(y).max():
        raise FloatingPointError("residuals diverge (unstable one-step predictor)")
    excess = 100 * (res.var(axis=0).sum() / e[100:].var(axis=0).sum() - 1)
    ica = DynamicICA(random_state=ica_seed).fit(res)
    am = amari_index(ica.mixing_, sysd["D"])
    return eig_error(model.poles(), sysd["poles"]), fit, excess, am


def timed(fit, *args):
    t0 = time.perf_counter()
    model = fit(*args)
    return model, time.perf_counter() - t0


def peak_mb(fit, *args):
    tracemalloc.start()
    try:
        fit(*args)
        return tracemalloc.get_traced_memory()[1] / 2**20
    finally:
        tracemalloc.stop()


def run_random(args, rows, notes):
    skipped, failures = set(), {}
    for kind in ("a", "b"):
        for T in args.sizes:
            methods = dict(OURS)
            if T >= 30000:
                methods["facedyn refined (forced)"] = fit_ours("refined", forced=True)
            h_auto = DecoupledSubspaceID()._params([np.zeros((T, M))], [np.zeros((T, P))])[0]
            for name, fn in PEERS.items():
                if "(hauto)" in name and h_auto == HORIZON:
                    continue
                if name.startswith("nfoursid") and T >= 30000:
                    continue
                methods[name.replace("hauto", f"h{h_auto}")] = fn
            per = {name: [] for name in methods}
            for seed in range(args.seeds):
                rng = np.random.default_rng(1000 * seed + (1 if kind == "a" else 2))
                sysd = system_a(rng) if kind == "a" else system_b(rng)
                u, y, _, _ = simulate(sysd, kind, T, rng)
                for name, fit in methods.items():
                    if (name, kind, T) in skipped or (name.endswith("(forced)") and seed > 0):
                        continue
                    try:
                        model, dt = timed(fit, u, y, kind, h_auto)
                    except Exception as exc:  # a peer failing is a result, not a crash
                        print(f"  {name} failed on {kind} T={T} seed {seed}: {exc!r}"[:200])
                        failures[(name, kind, T)] = failures.get((name, kind, T), 0) + 1
                        continue
                    # memory: a second fit on the first seed (not for fits over 30 s)
                    mem = peak_mb(fit, u, y, kind, h_auto) if seed == 0 and dt < 30 else np.nan
                    try:
                        met = evaluate(
                            model, sysd, kind, np.random.default_rng(10_000 + seed), seed
                        )
                    except Exception as exc:  # e.g. an unstable peer predictor
                        print(f"  {name} evaluation failed ({type(exc).__name__}): NaN")
                        met = (np.nan,) * 4
                        failures[(name, kind, T)] = failures.get((name, kind, T), 0) + 1
                    per[name].append((*met, dt, mem))
                    if T >= 30000 and dt > 60 and not name.endswith("(forced)"):
                        skipped.add((name, kind, T))
                    print(
                        f"{kind} T={T} seed={seed} {name}: eig {met[0]:.3f} fit {met[1]:.1f} "
                        f"excess {met[2]:.2f}% amari {met[3]:.3f} {dt:.2f}s {mem:.0f}MB",
                        flush=True,
                    )
            for name, vals in per.items():
                if not vals:
                    continue
                v = np.array(vals)
                med = np.nanmedian(v, axis=0)
                rows.append(
                    {
                        "class": kind,
                        "T": T,
                        "method": name,
                        "runs": len(vals),
                        "eig_err": med[0],
                        "det_fit_%": med[1],
                        "excess_%": med[2],
                        "amari": med[3],
                        "time_s": med[4],
                        "peak_mb": float(np.nanmax(v[:, 5])),
                    }
                )
    notes.append(
        f"Peers skipped after one seed at T=30000 (> 60 s): {sorted(skipped) or 'none'}. "
        f"Failures (fit or unstable predictor; NaN, excluded from medians): {failures or 'none'}."
    )


def run_daisy(rows):
    try:
        import sippy_unipi  # noqa: F401

        peers = True
    except ImportError:
        peers = False
    for name, (_, _, s, n, published, _) in test_daisy.RECORDS.items():
        u, y = test_daisy.record(DAISY, name)
        row = {"record": name, "s": s, "published_n": n, "published_MOESP": published}
        for method in ("paper", "refined", "oe"):
            t0 = time.perf_counter()
            est, err = test_daisy.identify(DAISY, name, method)
            row[f"{method}_n"] = est.n_det_
            row[f"{method}_err"] = err
            row[f"{method}_s"] = time.perf_counter() - t0
            row[f"{method}_corrections"] = len(est.corrections_)
        if peers:  # a peer MOESP at the same order and horizon
            row["SIPPY_MOESP_err_same_n"] = test_daisy.peer_moesp_error(u, y, s, row["paper_n"])
        print(row, flush=True)
        rows.append(row)


def table(rows):
    keys = list(rows[0])
    lines = ["| " + " | ".join(keys) + " |", "|" + "---|" * len(keys)]
    for r in rows:
        lines.append(
            "| "
            + " | ".join(f"{v:.4g}" if isinstance(v, float) else str(v) for v in r.values())
            + " |"
        )
    return lines


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--sizes", type=int, nargs="+", default=[300, 3000, 30000])
    ap.add_argument("--no-daisy", action="store_true")
    ap.add_argument("--out", default=str(Path(__file__).parent / "results" / "sysid"))
    args = ap.parse_args(argv)
    warnings.simplefilter("ignore")
    rows, notes, drows = [], [], []
    if args.seeds:
        run_random(args, rows, notes)
    if not args.no_daisy and DAISY.is_dir():
        run_daisy(drows)
    out = Path(args.out)
    if rows:
        with atomic_path(out.with_suffix(".csv")) as tmp, open(tmp, "w", newline="") as f:
            w = csv.DictWriter(f, list(rows[0]))
            w.writeheader()
            w.writerows(rows)
    text = "# facedyn.identify.sysid vs SIPPY and nfoursid\n\n" + (__doc__ or "") + "\n"
    if rows:
        text += "## Random systems\n\n" + "\n".join(table(rows)) + "\n\n" + "\n".join(notes)
    if drows:
        text += "\n\n## DaISy\n\n" + "\n".join(table(drows)) + "\n"
    text += "\nCommand: .venv/bin/python bench/sysid.py " + " ".join(sys.argv[1:]) + "\n"
    with atomic_path(out.with_suffix(".md")) as tmp:
        tmp.write_text(text)
    print(text)


if __name__ == "__main__":
    main()
