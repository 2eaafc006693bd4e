"""Summarise `experiments.trace_phases --lanes` folders of Exp. 4 (the numbers of docs/exp4.md's
"The two reset readings, trial by trial" and "Kinematics against the MJX NIMM" sections).

    python docs/exp4_trace_summary.py DIR [DIR ...]

Each DIR holds laneI/phases.csv, laneI/tests.csv and laneI/paths.npz. Pure reading: it runs no
simulation. Per DIR it prints the first test past S2, w1 growth and the share learned in tests,
phase 0 and phase 1 of the exploring trials 1-99 and of the tests 10-90 (start pose and heading,
closest approach to S2, how the phase ended), the w1 increment of a test against the targets it
collected beyond every earlier test, the contact with the long box b2 in the failed phase-1
tests, and the command held into the warm-up with the heading change over it.
"""

from __future__ import annotations

import csv
import sys
from pathlib import Path

import numpy as np

B2_SOUTH, BODY_R, B2_X = 7.5, 0.5, (-36.5, 34.5)  # box b2's south face (y, m), body radius, x extent
MJX_WARMUP_RATIO = 9.89 / 19.44  # heading change over 11 held steps at u = 0.2: MJX / kinematic (calibrate_mjx --lag)


def lanes(d: Path):
    out = []
    for ld in sorted(d.glob("lane*"), key=lambda p: int(p.name[4:])):
        with open(ld / "phases.csv") as fh:
            ph = list(csv.DictReader(fh))
        with open(ld / "tests.csv") as fh:
            te = list(csv.DictReader(fh))
        out.append((ph, te, np.load(ld / "paths.npz")))
    return out


def summary(d: Path):
    L = lanes(d)
    first, share, w1_at = [], [], {t: [] for t in (0, 1, 2, 3, 10, 30, 60, 100, 149)}
    ex0, ex1, te1, inc_new, contact, held = [], [], [], [], [], []
    n_fast = []
    for ph, te, paths in L:
        w1 = {int(r["trial"]): float(r["w1_end"]) for r in ph}
        last = max(w1)
        for t in w1_at:
            w1_at[t].append(w1.get(t, w1[last]))
        inc = {t: w1[t] - w1.get(t - 1, 0.0) for t in w1}
        share.append(sum(max(inc[t], 0.0) for t in w1 if t % 10 == 0) / w1[last])
        n_fast.append(sum(inc.get(t, 0.0) >= 0.2 for t in (10, 20, 30, 40)))
        first.append(next((int(x["trial"]) for x in te if int(x["reached"]) >= 2), 10**6))
        best = 0
        for x in te:
            t, rc = int(x["trial"]), int(x["reached"])
            if t > 0:
                inc_new.append((max(rc - best, 0), inc[t]))
            best = max(best, rc)
        ep, sd, x, y, psi = (paths[k] for k in ("epoch", "sd", "x", "y", "psi"))
        for r in ph:
            t, k = int(r["trial"]), r["phase"]
            if r["test"] == "0" and t < 100 and k == "0":
                ex0.append(r)
            if r["test"] == "0" and t < 100 and k == "1":
                ex1.append(r)
            if r["test"] == "1" and 10 <= t < 100 and k == "1":
                te1.append(r)
            if k == "0" and t >= 1 and "u_held" in r:
                held.append((float(r["u_held"]), float(r["psi_hold"]) - 90.0))
            if r["test"] == "1" and k == "1" and r["end"] == "failure":
                m = (ep == t) & (sd == 1)
                c = (y[m] >= B2_SOUTH - BODY_R - 1e-3) & (x[m] > B2_X[0]) & (x[m] < B2_X[1])
                contact.append((int(c.sum()), float(np.degrees(psi[m][np.argmax(c)])) if c.any() else np.nan,
                                int(r["punished"])))
    fa = np.asarray(first)
    print(f"== {d}: {len(L)} lanes")
    print(f"  first test past S2: median {np.median(fa):.0f}; share by trial 50 / 100 / 150: "
          + " / ".join(f"{np.mean(fa <= t):.2f}" for t in (50, 100, 149)))
    print("  w1 mean after trial " + ", ".join(f"{t}: {np.mean(v):.3f}" for t, v in w1_at.items())
          + f"; share learned in tests {np.mean(share):.2f}")
    print("  lanes by the number of tests 10-40 that add >= 0.2 to w1: " + str(np.bincount(n_fast, minlength=5).tolist()))

    def f(rows, k):
        return np.asarray([float(r[k]) for r in rows])

    print(f"  exploring trials 1-99, phase 0: steps median {np.median(f(ex0, 'steps')):.0f}, "
          f"closest to S1 median {np.median(f(ex0, 'min_dist')):.2f} m")
    for name, rows in (("exploring trials 1-99", ex1), ("tests 10-90", te1)):
        e = [r["end"] for r in rows]
        print(f"  {name}, phase 1 (n {len(rows)}): start ({f(rows, 'x0').mean():.2f}, {f(rows, 'y0').mean():.2f}) "
              f"heading {f(rows, 'psi0').mean():.1f} deg (sd {f(rows, 'psi0').std():.1f}); closest to S2 median "
              f"{np.median(f(rows, 'min_dist')):.1f} m; switched {e.count('switched') / len(e):.2f}, "
              f"failure {e.count('failure') / len(e):.2f}, timeout {e.count('timeout') / len(e):.2f}; "
              f"|a| {f(rows, 'a_abs').mean():.4f}")
    print_increments(inc_new)
    c = np.asarray(contact, float)
    if c.size:
        print(f"  failed phase-1 tests {len(c)}: steps in contact with b2 median {np.median(c[:, 0]):.0f} "
              f"(max {c[:, 0].max():.0f}, share with contact {np.mean(c[:, 0] > 0):.2f}); heading at first contact "
              f"median {np.nanmedian(c[:, 1]):.1f} deg; punished median {np.median(c[:, 2]):.0f}")
    if held:
        h = np.asarray(held)
        u, dp = np.abs(h[:, 0]), np.abs(h[:, 1])
        diff = dp * (1.0 - MJX_WARMUP_RATIO)
        print(f"  warm-up ({len(h)} trial starts): held |u| median {np.median(u):.4f}, 90 % {np.percentile(u, 90):.4f}, "
              f"share >= 0.19 {np.mean(u >= 0.19):.3f}; heading change median {np.median(dp):.2f} deg, 90 % "
              f"{np.percentile(dp, 90):.2f}, max {dp.max():.2f}; difference to MJX median {np.median(diff):.2f}, "
              f"90 % {np.percentile(diff, 90):.2f}, max {diff.max():.2f}")
    return inc_new


def print_increments(inc_new, indent="  "):
    """w1 increment of a test trial by the number of targets it collected beyond every earlier test."""
    for n in range(0, 6):
        v = np.asarray([i for k, i in inc_new if k == n])
        if v.size:
            print(f"{indent}tests collecting {n} targets beyond every earlier test: n {v.size}, w1 increment mean "
                  f"{v.mean():.3f}, share >= 0.2 {np.mean(v >= 0.2):.2f}")
    for name, sel in (("none", [i for k, i in inc_new if k == 0]), (">= 1", [i for k, i in inc_new if k >= 1])):
        v = np.asarray(sel)
        if v.size:
            print(f"{indent}{name} new: n {v.size}, mean {v.mean():.3f}, share >= 0.2 {np.mean(v >= 0.2):.2f}")


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if not argv:
        print(__doc__)
        return 2
    pooled = []
    for d in argv:
        pooled += summary(Path(d))
    if len(argv) > 1:
        print(f"== pooled over {', '.join(argv)}")
        print_increments(pooled)
    return 0


if __name__ == "__main__":
    sys.exit(main())
