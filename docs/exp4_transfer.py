"""One-trial transfer for Exp. 4 (docs/exp4.md, "One trial from the authors' weights"): does an lmnav
trial, started from the authors' logged weights, change them as the authors' own trial did?

    python docs/exp4_transfer.py run --physics kinematic --lanes 0,1,2,3,4,5,6,7 --trials 2-9 --authors GITDIR --out DIR_K
    python docs/exp4_transfer.py run --physics mjx --lanes 0,1 --trials 2-9 --authors GITDIR --out DIR_M
    python docs/exp4_transfer.py table DIR_K DIR_M --authors GITDIR

GITDIR is the bare git directory of a local mirror of Wisienkas/gorobots_edu (HEAD 6ceb473); nothing
is downloaded. The authors' run logged the critic and actor weights after every trial
(sim/critic_Weights, sim/actor_Weights: row r = after trial r, row 0 is all zeros because trial #0 is
a test with V = 0 and r = 0) and w1 (sim/ICO_weight: its first three rows are not the code's output,
so row r + 3 is w1 after trial r; docs/exp4.md, "The ICO_weight log").

``run``: for each lane (the keys of ``experiments.stats exp4 --seed 0``, one lane at a time at width 1)
lmnav's own run goes to the start of trial r. From that state trial r is run twice:
* ``own``: as it is (lmnav's weights);
* ``authors``: with the weights replaced by the authors' rows r - 1 (critic, actor) and w1 by their
  w1 after trial r - 1; the pending batch increments are cleared, so trial r starts from exactly
  those weights. Everything else (pose, filters, exploration extrema, the key) is lmnav's.
Each run ends with the batch update at the next trial's first step. DIR/transfer.csv has one row per
(lane, trial, variant): the changes of the critic and actor weights on the phase-0 units (subgoal
centre 0) and phase-1 units, their correlation with the authors' own change in trial r (row r minus
row r - 1), and what phase 0 did (steps, learning samples, samples that passed the CACLA gate, ICO
active steps, the sum of e = u - a over ICO-active steps, the closest approach to S1, the S1 switch).
DIR/transfer.npz holds the weight changes. ``--set KEY=VALUE`` runs a diagnostic variant of the
config (for example a different ``robot.turn_rate``); the tables in docs/exp4.md say which.

``table`` prints, per DIR and trial, the median over lanes of the ``authors`` rows beside the
authors' logged change.
"""

from __future__ import annotations

import argparse
import csv
import io
import math
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from exp4_s1_pass import authors_rows, git_show, trial_runner  # noqa: E402

FIELDS = ("lane", "trial", "variant", "steps", "reached", "ph0_steps", "ph0_learn", "ph0_gated", "ph0_ico_steps",
          "ph0_e_ico_sum", "ph0_abs_e_mean", "min_s1", "d_switch", "locked", "dC0", "dC0_authors", "corr_C0", "dC1",
          "dC1_authors", "dA0", "dA0_authors", "corr_A0", "dA1", "dA1_authors", "dw1", "dw1_authors")
MAX_STEPS = 3000  # longer than any trial: 11 phases x 501 steps would be more, but the runs here end by S3


def parse_trials(s: str):
    if "-" in s:
        a, b = (int(t) for t in s.split("-"))
        return list(range(a, b + 1))
    return [int(t) for t in s.split(",")]


def ico_log(gitdir: Path):
    return np.loadtxt(io.StringIO(git_show(gitdir, "archive/bassel/nimm/nimm_rl_ico_mg_large_environment/sim/ICO_weight")))


def corr(a, b):
    if np.std(a) == 0 or np.std(b) == 0:
        return float("nan")
    return float(np.corrcoef(a, b)[0, 1])


def cmd_run(args):
    import jax
    import jax.numpy as jnp

    from lmnav import experiment, loop
    from lmnav.config import load_config
    from lmnav.envs.physics import make_body

    A, C, W = authors_rows(args.authors, "actor"), authors_rows(args.authors, "critic"), ico_log(args.authors)
    cfg = load_config("exp4", args.set)
    lanes, trials = [int(t) for t in args.lanes.split(",")], parse_trials(args.trials)
    if min(trials) < 2:
        raise SystemExit("--trials: from 2 on (the authors' row r - 1 must be a trial end)")
    batch = experiment.prepare(cfg, max(lanes) + 1, 0, [cfg.conditions[0][0]])
    st = batch.static
    body = make_body(st, args.physics)
    step = loop.make_step(st, body)
    sg = np.arange(st.grid.size) % st.grid.shape[-1]  # subgoal centre of each unit (the last input)
    s1 = np.asarray(st.lm_xy[st.seq[0]])

    to_trial, record = trial_runner(step, MAX_STEPS)
    first = jax.jit(lambda s, p: step(s, p)[0])

    @jax.jit
    def through(s, p, n):  # n steps: the trial and the next trial's first step (its batch update)
        return jax.lax.fori_loop(0, n, lambda i, s: step(s, p)[0], s)

    out_dir = Path(args.out)
    out_dir.mkdir(parents=True, exist_ok=True)
    rows, vec = [], {}
    t0 = time.time()
    for lane in lanes:
        p = jax.tree_util.tree_map(lambda a: a[lane], batch.params)
        s = loop.init_state(st, body, batch.keys[lane], p)
        for r in trials:
            s = to_trial(s, p, r)
            dA_auth, dC_auth = A[r] - A[r - 1], C[r] - C[r - 1]
            for variant in ("own", "authors"):
                sv = s
                if variant == "authors":
                    ag = s.agent
                    sv = s.replace(agent=ag.replace(
                        w=jnp.asarray(np.stack([C[r - 1], A[r - 1]]), ag.w.dtype), pend=jnp.zeros_like(ag.pend),
                        ico=ag.ico.replace(w1=jnp.asarray(W[r + 2], ag.ico.w1.dtype))))
                R = jax.device_get(record(sv, p))
                starts = np.flatnonzero(R["start"])
                end = int(starts[1]) if len(starts) > 1 else MAX_STEPS
                s_first = first(sv, p)  # after trial r's first step (nothing pending)
                s_after = through(sv, p, end + 1)
                dw = np.asarray(s_after.agent.w) - np.asarray(s_first.agent.w)
                dw1 = float(s_after.agent.ico.w1 - s_first.agent.ico.w1)
                i = np.arange(end)
                ph0, ph1 = i[R["sd"][:end] == 0], i[R["sd"][:end] == 1]
                dist = np.hypot(R["pose"][:end, 0] - s1[0], R["pose"][:end, 1] - s1[1])
                gated_inc = np.diff(np.asarray(R["gated"][:end]), prepend=0).clip(0)
                ico_on = ph0[R["ico"][ph0] != 0]
                rows.append(dict(
                    lane=lane, trial=r, variant=variant, steps=end, reached=int(R["sd"][:end].max()),
                    ph0_steps=len(ph0), ph0_learn=int(R["learn"][ph0].sum()), ph0_gated=int(gated_inc[ph0[1:]].sum()),
                    ph0_ico_steps=len(ico_on), ph0_e_ico_sum=float(R["e"][ico_on].sum()),
                    ph0_abs_e_mean=float(np.abs(R["e"][ph0]).mean()), min_s1=float(dist[ph0].min()),
                    d_switch=float(dist[ph1[0]]) if len(ph1) else math.nan,
                    locked=int(R["locked"][ph1[0]]) if len(ph1) else -1,
                    dC0=float(np.abs(dw[0][sg == 0]).sum()), dC0_authors=float(np.abs(dC_auth[sg == 0]).sum()),
                    corr_C0=corr(dw[0][sg == 0], dC_auth[sg == 0]),
                    dC1=float(np.abs(dw[0][sg == 1]).sum()), dC1_authors=float(np.abs(dC_auth[sg == 1]).sum()),
                    dA0=float(np.abs(dw[1][sg == 0]).sum()), dA0_authors=float(np.abs(dA_auth[sg == 0]).sum()),
                    corr_A0=corr(dw[1][sg == 0], dA_auth[sg == 0]),
                    dA1=float(np.abs(dw[1][sg == 1]).sum()), dA1_authors=float(np.abs(dA_auth[sg == 1]).sum()),
                    dw1=dw1, dw1_authors=float(W[r + 3] - W[r + 2])))
                vec[f"{variant}_{lane}_{r}"] = dw
                print(f"lane {lane} trial {r} {variant}: reached {rows[-1]['reached']}, phase-0 |dA| {rows[-1]['dA0']:.4f} "
                      f"(authors {rows[-1]['dA0_authors']:.4f}), |dC| {rows[-1]['dC0']:.2f} ({rows[-1]['dC0_authors']:.2f}), "
                      f"{time.time() - t0:.0f} s", flush=True)
    with open(out_dir / "transfer.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=FIELDS)
        w.writeheader()
        w.writerows(rows)
    np.savez_compressed(out_dir / "transfer.npz", **vec)
    print(f"wrote {out_dir / 'transfer.csv'} ({len(rows)} rows) in {time.time() - t0:.1f} s, compile included")


def cmd_table(args):
    for d in args.dirs:
        with open(Path(d) / "transfer.csv") as f:
            rows = list(csv.DictReader(f))
        print(f"== {d}: median over lanes; 'authors' = lmnav's trial from the authors' weights; 'logged' = the authors' own trial")
        print("| trial | lanes | phase-0 critic change: lmnav / logged (corr) | phase-0 actor change: lmnav / logged (corr) | "
              "ratio | own weights: actor change | gated / learning samples | ICO steps | sum e (ICO) |")
        print("|---|---|---|---|---|---|---|---|---|")
        for t in sorted({int(r["trial"]) for r in rows}):
            a = [r for r in rows if int(r["trial"]) == t and r["variant"] == "authors"]
            o = [r for r in rows if int(r["trial"]) == t and r["variant"] == "own"]
            med = lambda rs, k: float(np.nanmedian([float(r[k]) for r in rs]))  # noqa: E731
            lg = float(a[0]["dA0_authors"])
            print(f"| {t} | {len(a)} | {med(a, 'dC0'):.2f} / {float(a[0]['dC0_authors']):.2f} ({med(a, 'corr_C0'):.2f}) | "
                  f"{med(a, 'dA0'):.4f} / {lg:.4f} ({med(a, 'corr_A0'):.2f}) | {med(a, 'dA0') / lg:.1f} | {med(o, 'dA0'):.4f} | "
                  f"{med(a, 'ph0_gated'):.0f} / {med(a, 'ph0_learn'):.0f} | {med(a, 'ph0_ico_steps'):.0f} | {med(a, 'ph0_e_ico_sum'):+.3f} |")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run")
    r.add_argument("--physics", default="kinematic", choices=("kinematic", "mjx"))
    r.add_argument("--lanes", default="0,1,2,3,4,5,6,7")
    r.add_argument("--trials", default="2-9")
    r.add_argument("--authors", type=Path, required=True)
    r.add_argument("--out", required=True)
    r.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="a config override (a diagnostic: the committed results use none)")
    t = sub.add_parser("table")
    t.add_argument("dirs", nargs="+")
    t.add_argument("--authors", type=Path)
    args = ap.parse_args(argv)
    {"run": cmd_run, "table": cmd_table}[args.cmd](args)
    return 0


if __name__ == "__main__":
    sys.exit(main())
