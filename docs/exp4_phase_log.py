"""Exp. 4, trial by trial and phase by phase, against the authors' weight log (docs/exp4.md, "Phase by
phase: the authors' weight log against lmnav's own runs"). Run from the repository root:

    python docs/exp4_phase_log.py run --lanes 0,1,2,3,4,5,6,7 --trials 60 --out DIR
    python docs/exp4_phase_log.py table DIR --authors GITDIR

GITDIR is the bare git directory of a local mirror of Wisienkas/gorobots_edu (HEAD 6ceb473); nothing
is downloaded. ``run`` runs lmnav's own Exp. 4 lanes (the keys of ``experiments.stats exp4 --seed 0``,
kinematic, one lane at a time at width 1) through trials 0..N and writes
DIR/phases.csv, one row per lane and trial r: the sum of |change| of the critic and the actor weights
in trial r on the units of each phase k (subgoal centre k; dC0..dC4, dA0..dA4), measured as the
authors' sim/critic_Weights and sim/actor_Weights rows r - (r - 1) are; the highest phase reached;
and what the phase-1 learning samples were made of: their number, how many passed the CACLA gate, the ICO-active phase-1 steps
  split by the nearer of S1 and S2 (ICO homing back onto the collected S1, or onto S2), the sum of
  |e| = |u - a| over the gated samples with ICO active and without, and the mean |eps| and scale m
  of the exploration over the ICO-free phase-1 steps.
``table`` prints, per trial, the sum of |change| of the actor and the critic weights on the units of
each phase (subgoal centre k), the authors' beside lmnav's median over lanes, and a summary over
trial blocks. A unit of phase k also takes a share of the samples of phases k - 1 and k + 1 (the
subgoal input is one of the RBF's dimensions): in the authors' log the phase-1 units change by about
1.5 in a trial whose samples are all phase 0's, while a phase >= 2 changes by 0.00 unless the trial
reached it (then by 1.5-5), so "phase-2 critic change > 0.5" says that the trial reached S2.
"""

from __future__ import annotations

import argparse
import csv
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from exp4_s1_pass import authors_rows, trial_runner  # noqa: E402

FIELDS = ("lane", "trial", "test", "reached", *(f"d{w}{k}" for w in "CA" for k in range(5)), "ph1_steps", "ph1_learn", "ph1_gated", "ph1_ico_s1", "ph1_ico_s2",
          "ph1_e_gated_ico", "ph1_e_gated_free", "ph1_eps_free", "ph1_m")
MAX_STEPS = 6000  # longer than a trial that ends in phase 1 or 2 (501 steps a phase)
PHASES = 5


def cmd_run(args):
    import jax

    from lmnav import experiment, loop
    from lmnav.config import load_config
    from lmnav.envs.physics import make_body

    cfg = load_config("exp4")
    lanes = [int(t) for t in args.lanes.split(",")]
    b = experiment.prepare(cfg, max(lanes) + 1, 0, [cfg.conditions[0][0]])
    st = b.static
    body = make_body(st, "kinematic")
    step = loop.make_step(st, body)
    s1, s2 = (np.asarray(st.lm_xy[st.seq[k]]) for k in (0, 1))

    to_trial, record = trial_runner(step, MAX_STEPS, extra=("eps", "m"))
    first = jax.jit(lambda s, p: step(s, p)[0])  # the next trial's first step applies the batch update
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    W = np.zeros((len(lanes), args.trials + 1, 2, st.grid.size), np.float32)
    rows, t0 = [], time.time()
    for li, lane in enumerate(lanes):
        p = jax.tree_util.tree_map(lambda a: a[lane], b.params)
        s = loop.init_state(st, body, b.keys[lane], p)
        for r in range(1, args.trials + 2):
            s = to_trial(s, p, r)  # trial r - 1 has ended
            W[li, r - 1] = np.asarray(first(s, p).agent.w)
            if r > args.trials:
                break
            R = jax.device_get(record(s, p))  # trial r, from the same state
            starts = np.flatnonzero(R["start"])
            end = int(starts[1]) if len(starts) > 1 else MAX_STEPS
            i = np.arange(end)
            ph1 = i[R["sd"][:end] == 1]
            gated = np.diff(np.asarray(R["gated"][:end]), prepend=0).clip(0).astype(bool)
            pos = R["pose"][ph1, :2]
            on = R["ico"][ph1] != 0
            near1 = np.hypot(*(pos - s1).T) < np.hypot(*(pos - s2).T)
            g = gated[ph1]
            free = ph1[~on]
            rows.append(dict(
                lane=lane, trial=r, test=int(r % 10 == 0), reached=int(R["sd"][:end].max()),
                ph1_steps=len(ph1), ph1_learn=int(R["learn"][ph1].sum()), ph1_gated=int(g.sum()),
                ph1_ico_s1=int((on & near1).sum()), ph1_ico_s2=int((on & ~near1).sum()),
                ph1_e_gated_ico=float(np.abs(R["e"][ph1][g & on]).sum()),
                ph1_e_gated_free=float(np.abs(R["e"][ph1][g & ~on]).sum()),
                ph1_eps_free=float(np.abs(R["eps"][free]).mean()) if len(free) else float("nan"),
                ph1_m=float(R["m"][ph1].mean()) if len(ph1) else float("nan")))
        print(f"lane {lane}: {time.time() - t0:.0f} s", flush=True)
    ch = phase_changes(W, st.grid.shape[-1])  # [lane, N, 2, PHASES]
    for row in rows:
        c = ch[lanes.index(row["lane"]), row["trial"] - 1]
        row.update({f"d{w}{k}": float(c[i, k]) for i, w in enumerate("CA") for k in range(PHASES)})
    with open(out / "phases.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=FIELDS)
        w.writeheader()
        w.writerows(rows)
    print(f"wrote {out / 'phases.csv'} ({len(rows)} rows) in {time.time() - t0:.1f} s, "
          "compile included")


def phase_changes(W, n_sub):
    """|change| per trial r = 1..N and phase k: W [..., r, 2, units] -> [..., N, 2, PHASES]."""
    sg = np.arange(W.shape[-1]) % n_sub
    d = np.abs(np.diff(W, axis=-3))
    return np.stack([d[..., sg == k].sum(-1) for k in range(PHASES)], axis=-1)


def cmd_table(args):
    from lmnav.config import load_config
    from lmnav.params import static_from_config

    n_sub = static_from_config(load_config("exp4")).grid.shape[-1]
    rows = list(csv.DictReader(open(Path(args.dir) / "phases.csv")))
    lanes, n = sorted({int(r["lane"]) for r in rows}), max(int(r["trial"]) for r in rows)
    own = np.zeros((len(lanes), n, 2, PHASES))
    for r in rows:
        own[lanes.index(int(r["lane"])), int(r["trial"]) - 1] = [[float(r[f"d{w}{k}"]) for k in range(PHASES)] for w in "CA"]
    auth = np.stack([authors_rows(args.authors, "critic"), authors_rows(args.authors, "actor")], axis=1)[:n + 1]
    a, m = phase_changes(auth, n_sub), np.median(own, axis=0)  # [N, 2, PHASES]
    f = lambda v, p: " ".join(f"{x:.{p}f}" for x in v)  # noqa: E731
    print(f"per trial, sum of |change| on the units of phases 0-{PHASES - 1}: authors || lmnav, median of "
          f"{len(lanes)} lanes")
    print("trial | actor (authors) | critic (authors) || actor (lmnav) | critic (lmnav)")
    for r in range(1, n + 1):
        print(f"{r:3d}{'T' if r % 10 == 0 else ' '} | {f(a[r - 1, 1], 4)} | {f(a[r - 1, 0], 2)} || "
              f"{f(m[r - 1, 1], 4)} | {f(m[r - 1, 0], 2)}")
    print("exploring trials (tests left out), median over the block of the per-trial sum above:")
    for lo, hi in ((1, 9), (11, 24), (25, 39), (41, n)):
        k = np.array([r for r in range(lo, hi + 1) if r % 10 and r <= n]) - 1
        if len(k) == 0:
            continue
        print(f"  trials {lo}-{hi}: the authors' trial reached S2 (phase-2 critic change > 0.5) in "
              f"{int((a[k, 0, 2] > 0.5).sum())} of {len(k)}; lmnav in {int((own[:, k, 0, 2] > 0.5).sum())} of {own[:, k].shape[0] * len(k)}")
        print(f"  trials {lo}-{hi}: actor phase 0 / 1 / 2: authors {f(np.median(a[k, 1, :3], 0), 4)}, "
              f"lmnav {f(np.median(m[k, 1, :3], 0), 4)}; critic phase 1 / 2: authors {f(np.median(a[k, 0, 1:3], 0), 2)}, "
              f"lmnav {f(np.median(m[k, 0, 1:3], 0), 2)}")
    rows = [r for r in rows if r["test"] == "0"]
    if rows:
        print("lmnav's exploring trials, phase-1 learning samples:")
        for lo, hi in ((1, 9), (11, 24), (25, 39), (41, n)):
            sel = [r for r in rows if lo <= int(r["trial"]) <= hi]
            if not sel:
                continue
            y = [r for r in sel if int(r["reached"]) >= 2]
            med = lambda rs, key: np.median([float(r[key]) for r in rs]) if rs else float("nan")  # noqa: E731
            back = sum(int(r["ph1_ico_s1"]) > 0 for r in y)
            print(f"  trials {lo}-{hi}: S2 reached in {len(y)} of {len(sel)} lane trials, {back} of them after ICO homed "
                  f"back onto S1; gated phase-1 samples (median) {med(y, 'ph1_gated'):.0f} of {med(y, 'ph1_learn'):.0f} "
                  f"where S2 was reached, {med(sel, 'ph1_gated'):.0f} of {med(sel, 'ph1_learn'):.0f} over all; "
                  f"sum |e| of the gated samples, ICO on / off, where S2 was reached: {med(y, 'ph1_e_gated_ico'):.2f} / "
                  f"{med(y, 'ph1_e_gated_free'):.2f}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run")
    r.add_argument("--lanes", default="0,1,2,3,4,5,6,7")
    r.add_argument("--trials", type=int, default=60)
    r.add_argument("--out", required=True)
    t = sub.add_parser("table")
    t.add_argument("dir")
    t.add_argument("--authors", type=Path, required=True)
    args = ap.parse_args(argv)
    {"run": cmd_run, "table": cmd_table}[args.cmd](args)
    return 0


if __name__ == "__main__":
    sys.exit(main())
