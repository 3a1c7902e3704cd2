"""Fit and score time of our detectors against scikit-learn.

N rows of F features (Gaussian data), 100 trees, psi = 256. Our timings are for
the jitted functions after a warm-up call on the same shapes; scikit-learn runs
with n_jobs=-1 on the same machine's CPUs. The one-class SVM is fitted on a
subsample of `--svm-samples` rows on both sides (ours draws it inside `fit`),
then scores all N rows.

    python experiments/bench_detectors.py --out experiments/results/bench_detectors.md
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import time

import numpy as np

from provenance import command, commit, device_kind


def timed(fn, repeats=3):
    best = float("inf")
    out = None
    for _ in range(repeats):
        t = time.time()
        out = fn()
        best = min(best, time.time() - t)
    return best, out


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--sizes", default="10000,100000,1000000")
    parser.add_argument("--features", type=int, default=17)
    parser.add_argument("--trees", type=int, default=100)
    parser.add_argument("--svm-samples", type=int, default=1024)
    parser.add_argument("--out", default=None)
    args = parser.parse_args()

    import jax
    from sklearn.ensemble import IsolationForest
    from sklearn.svm import OneClassSVM

    from agpo_jax.detectors import iforest, ocsvm

    device = device_kind()
    fit_if = jax.jit(lambda k, x: iforest.fit(k, x, n_trees=args.trees))
    score_if = jax.jit(iforest.score)
    fit_svm = jax.jit(lambda k, x: ocsvm.fit(k, x, max_samples=args.svm_samples))
    score_svm = jax.jit(ocsvm.score)
    rows = []
    for n in [int(s) for s in args.sizes.split(",")]:
        rng = np.random.default_rng(0)
        x_np = rng.normal(size=(n, args.features)).astype(np.float32)
        x = jax.device_put(x_np)
        key = jax.random.PRNGKey(0)
        jax.block_until_ready(score_if(fit_if(key, x), x))  # compile
        t_fit, params = timed(lambda: jax.block_until_ready(fit_if(key, x)))
        t_score, _ = timed(lambda: jax.block_until_ready(score_if(params, x)))
        sk = IsolationForest(n_estimators=args.trees, max_samples=256, n_jobs=-1, random_state=0)
        t_sk_fit, _ = timed(lambda: sk.fit(x_np), repeats=1)
        t_sk_score, _ = timed(lambda: sk.score_samples(x_np), repeats=1)
        rows.append(dict(detector="iforest", n=n, ours_fit=t_fit, ours_score=t_score,
                         sklearn_fit=t_sk_fit, sklearn_score=t_sk_score))
        jax.block_until_ready(score_svm(fit_svm(key, x), x))
        t_fit, params = timed(lambda: jax.block_until_ready(fit_svm(key, x)))
        t_score, _ = timed(lambda: jax.block_until_ready(score_svm(params, x)))
        sub = x_np[rng.choice(n, min(n, args.svm_samples), replace=False)]
        sk_svm = OneClassSVM(nu=0.5, gamma="scale")
        t_sk_fit, _ = timed(lambda: sk_svm.fit(sub), repeats=1)
        t_sk_score, _ = timed(lambda: sk_svm.decision_function(x_np), repeats=1)
        rows.append(dict(detector="ocsvm", n=n, ours_fit=t_fit, ours_score=t_score,
                         sklearn_fit=t_sk_fit, sklearn_score=t_sk_score,
                         solver_steps=int(params.n_iter)))
        print(json.dumps(rows[-2]), json.dumps(rows[-1]), flush=True)

    revision = commit()
    lines = [f"# bench_detectors: {args.features} features, {args.trees} trees, psi 256; "
             f"one-class SVM on {args.svm_samples} rows", "",
             f"- device: {device} (ours); scikit-learn on the same machine's {os.cpu_count()} CPUs, n_jobs=-1",
             f"- date: {datetime.date.today().isoformat()}", f"- commit: {revision}",
             f"- command: `{command('experiments/bench_detectors.py')}`",
             "- ours: best of 3 calls after a warm-up (compile) call; scikit-learn: one call", "",
             "| detector | rows | fit ours s | fit sklearn s | score ours s | score sklearn s | score speed-up |",
             "|---|---:|---:|---:|---:|---:|---:|"]
    for r in rows:
        lines.append(f"| {r['detector']} | {r['n']:,} | {r['ours_fit']:.4f} | {r['sklearn_fit']:.4f} | "
                     f"{r['ours_score']:.4f} | {r['sklearn_score']:.3f} | "
                     f"{r['sklearn_score'] / max(r['ours_score'], 1e-9):,.0f}x |")
    table = "\n".join(lines) + "\n"
    print(table)
    if args.out:
        with open(args.out, "w") as f:
            f.write(table)


if __name__ == "__main__":
    main()
