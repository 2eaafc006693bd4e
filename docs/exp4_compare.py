"""Compare Exp. 4 statistics runs: the windows, a two-sample KS test against a reference run,
and the test-progress table of docs/exp4.md (the share of seeds whose tests had passed a target by
trial T), from the docs/results files.

    python docs/exp4_compare.py exp4 exp4_reset27 exp4_seed1 [--ref exp4]

Each name N reads docs/results/N_stats.json, N_trials.csv and N_tests.csv. Pure reading: it runs
no simulation.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
RESULTS = HERE / "results"
WINDOWS = {"mean": (130, 210), "sd": (45, 120), "converged": 0.95}  # issue 22
AUTHORS = (168.67, 74.69, 30)  # Results_ENV1_22_10.txt: mean, population sd, n
TARGETS = {1: "S1", 2: "S2", 5: "S5", 11: "the goal"}  # "reached" counts the targets collected
TRIALS = (50, 100, 150, 200, 300)


def load(name: str):
    st = json.loads((RESULTS / f"{name}_stats.json").read_text())
    with open(RESULTS / f"{name}_trials.csv") as fh:
        trials = list(csv.DictReader(fh))
    with open(RESULTS / f"{name}_tests.csv") as fh:
        tests = list(csv.DictReader(fh))
    return st, trials, tests


def summary(trials):
    conv = [int(r["trials"]) for r in trials if r["status"] == "converged"]
    n = len(trials)
    t = np.asarray(conv, float)
    return dict(n=n, converged=len(conv), mean=float(t.mean()), sd=float(t.std()), median=float(np.median(t)),
                q1=float(np.percentile(t, 25)), q3=float(np.percentile(t, 75)), min=int(t.min()), max=int(t.max()),
                se=float(t.std() / math.sqrt(len(t))), trials=conv)


def windows(s):
    lo, hi = WINDOWS["mean"]
    slo, shi = WINDOWS["sd"]
    return {"mean": lo <= s["mean"] <= hi, "sd": slo <= s["sd"] <= shi,
            "converged": s["converged"] / s["n"] >= WINDOWS["converged"]}


def progress(tests, n_seeds: int):
    """{T: {k: share of seeds whose tests at trials <= T had collected >= k targets}} and the mean
    trial of the first test that collected >= k (over the seeds that did)."""
    best = {}
    for r in tests:
        best.setdefault(r["seed"], []).append((int(r["trial"]), int(r["reached"])))
    table = {T: {k: sum(any(t <= T and rc >= k for t, rc in v) for v in best.values()) / n_seeds for k in TARGETS}
             for T in TRIALS}
    first = {}
    for k in TARGETS:
        f = [min(t for t, rc in v if rc >= k) for v in best.values() if any(rc >= k for _, rc in v)]
        first[k] = (float(np.mean(f)), float(np.median(f)), len(f)) if f else None
    ends = {}
    for r in tests:
        if int(r["reached"]) < 11:
            ends[int(r["reached"])] = ends.get(int(r["reached"]), 0) + 1
    return table, first, ends, len(tests)


def main(argv=None) -> int:
    sys.path.insert(0, str(HERE.parent))
    from lmnav.io.report import ks_2samp

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("names", nargs="+")
    ap.add_argument("--ref", default="exp4")
    ap.add_argument("--pool", nargs="*", default=[], help="also KS each run against these runs pooled")
    args = ap.parse_args(argv)
    ref = summary(load(args.ref)[1])
    m, sd, n = AUTHORS
    for name in args.names:
        st, trials, tests = load(name)
        s = summary(trials)
        w = windows(s)
        pv = st.get("provenance") or {}
        print(f"== {name}: {pv.get('command', st.get('command'))} (commit {pv.get('commit', st.get('commit'))}, "
              f"{st.get('device')}, "
              f"wall {st.get('wall_s', float('nan')):.1f} s + {st.get('compile_s', float('nan')):.1f} s compile)")
        print(f"  trials {s['mean']:.1f} +- {s['sd']:.1f} (population sd), median {s['median']:.0f} "
              f"(quartiles {s['q1']:.0f}, {s['q3']:.0f}), min {s['min']}, max {s['max']}, "
              f"{s['converged']}/{s['n']} converged; SE {s['se']:.1f}")
        print("  windows: " + ", ".join(f"{k} {'met' if v else 'MISSED'}" for k, v in w.items()))
        z = (s["mean"] - m) / math.sqrt(s["se"] ** 2 + (sd / math.sqrt(n)) ** 2)
        print(f"  vs the authors' {m} +- {sd} (n {n}): {z:+.2f} combined SE")
        if name != args.ref:
            ks = ks_2samp(s["trials"], ref["trials"])
            print(f"  KS against {args.ref} ({ref['mean']:.1f} +- {ref['sd']:.1f}): D = {ks['D']:.3f}, "
                  f"p = {ks['p']:.3g}; difference of means {s['mean'] - ref['mean']:+.1f} "
                  f"({(s['mean'] - ref['mean']) / math.hypot(s['se'], ref['se']):+.2f} combined SE)")
        if args.pool and name not in args.pool:
            pooled = [t for p in args.pool for t in summary(load(p)[1])["trials"]]
            ks = ks_2samp(s["trials"], pooled)
            print(f"  KS against {'+'.join(args.pool)} pooled ({len(pooled)} converged, {np.mean(pooled):.1f} +- "
                  f"{np.std(pooled):.1f}): D = {ks['D']:.3f}, p = {ks['p']:.3g}")
        table, first, ends, n_tests = progress(tests, s["n"])
        print("  | trial T | " + " | ".join(TARGETS.values()) + " |")
        for T, row in table.items():
            print(f"  | {T} | " + " | ".join(f"{row[k]:.2f}" for k in TARGETS) + " |")
        print("  first test past: " + "; ".join(
            f"{TARGETS[k]} mean {f[0]:.1f} median {f[1]:.0f} ({f[2]} seeds)" for k, f in first.items() if f))
        print(f"  {n_tests} tests; failed tests by the phase they ended in (targets collected): "
              + ", ".join(f"{k}: {v}" for k, v in sorted(ends.items())))
    return 0


if __name__ == "__main__":
    sys.exit(main())
