"""The S1 pass of Exp. 4 (docs/exp4.md, "The S1 pass: why the phase-1 turn is learned with the
wrong sign"): where the actor-only approach switches to phase 1 at S1, and the sign of the
phase-1 turn that follows, in either physics. Run from the repository root:

    python docs/exp4_s1_pass.py run --physics kinematic --lanes 0,1,2,3,4,5,6,7 --trials 61 --out DIR_K
    python docs/exp4_s1_pass.py run --physics mjx --lanes 0,1,2,3,4,5,6,7 --trials 61 --out DIR_M
    python docs/exp4_s1_pass.py table DIR_K DIR_M --authors GITDIR
    python docs/exp4_s1_pass.py replay --physics kinematic --authors GITDIR   # and --physics mjx

GITDIR is the bare git directory of a local mirror of Wisienkas/gorobots_edu (HEAD 6ceb473);
nothing is downloaded. ``run`` traces the lanes of exp4's first condition (the keys of
``experiments.stats --seed 0``; one lane at a time at width 1 with one compile, as
``experiments.trace_phases --lanes``) and writes DIR/s1pass.csv, one row per lane and trial.
``table`` prints per DIR, for the exploring trials 11..N-1 and the tests 10..N-1:
* the closest approach to S1 in phase 0, and the distance to S1 and heading at the switch;
* whether the ICO lock is engaged at the switch (it is set within L, 1.17 m of S1, and held
  until the nearest landmark changes);
* whether ICO then homes back onto S1 (> 5 ICO-active phase-1 steps with S1 the nearest);
* whether S2 is reached, and on which side ICO first sees it (the sign of its first output on
  S2; + = right);
* the phase-1 actor's output a at the probe state (15.6, -2.8, 171 deg, SD = 1) after trials 10,
  30 and N-1, and its mean change over the exploring trials that reach S2 (negative = left, the
  turn S2 needs);
* the first test past S2.
With ``--authors`` it adds a at the probe for the authors' logged actor (sim/actor_Weights, row r
= after trial r). ``replay`` drives the authors' logged weights of row r, frozen, through test
trial 10 from the reset pose in the given physics, and prints the same S1-pass numbers.
"""

from __future__ import annotations

import argparse
import csv
import io
import math
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

PROBE = (15.6, -2.8, 171.0, 1)  # on the S1 -> S2 line, heading at S2, in phase 1
AUTHORS_FILE = "archive/bassel/nimm/nimm_rl_ico_mg_large_environment/sim/actor_Weights"
FIELDS = ("lane", "trial", "test", "ph1", "min_s1", "d_switch", "psi_switch", "locked", "home_s1", "reached_s2",
          "s2_side", "a_probe")


def probe_input(st, pose, sd):
    """x at a pose with every low-pass settled (d~ = d, theta~ = theta)."""
    import jax.numpy as jnp

    from lmnav.envs import sensors

    raw = np.asarray(sensors.landmark_channels((pose[0], pose[1], math.radians(pose[2])),
                                               jnp.asarray(st.lm_xy, jnp.float32), jnp.asarray(st.lm_dz, jnp.float32), "nimm"))
    th, d = np.arctan2(raw[:, 1], raw[:, 0]), 0.001 * np.hypot(raw[:, 0], raw[:, 1])
    vals = [float(sd) if s == "subgoal" else (th[i] if s == "bearing" else d[i]) for s, i in st.inputs]
    return np.asarray(vals, np.float32) * np.asarray(st.input_scale, np.float32)


def trace(physics: str, lanes, n_trials: int, chunk: int = 4000):
    """Yield (lane, static, per-step records, wall s) for each lane; records run to the first step of trial n_trials."""
    import jax
    import jax.numpy as jnp

    from lmnav import experiment, loop, rbf
    from lmnav.config import load_config
    from lmnav.envs.physics import make_body

    cfg = load_config("exp4")
    batch = experiment.prepare(cfg, max(lanes) + 1, 0, [cfg.conditions[0][0]])
    st = batch.static
    body = make_body(st, physics)
    step = loop.make_step(st, body)
    xp = jnp.asarray(probe_input(st, PROBE[:3], PROBE[3]))

    def chunk_fn(s, p):
        def f(s, _):
            pre = s.task
            s2, m = step(s, p)
            c0 = s2.agent.centre0 if st.centre_quirk else None
            rec = dict(epoch=jnp.where(pre.reset_pending & ~loop.is_done(st, s), pre.epoch + 1, pre.epoch),
                       sd=s2.task.sd, sd_before=jnp.where(pre.reset_pending, 0, pre.sd), ico=m["ico"],
                       idx=s2.agent.ico.index, locked=s2.agent.ico.locked, x=m["pose"][0], y=m["pose"][1],
                       psi=m["pose"][2], a_probe=rbf.features(st.grid, xp, c0) @ s2.agent.w[1],
                       done=loop.is_done(st, s2))
            return s2, rec
        return jax.lax.scan(f, s, None, length=chunk)

    run = jax.jit(chunk_fn)
    for lane in lanes:
        t0 = time.time()
        p = jax.tree_util.tree_map(lambda a: a[lane], batch.params)
        s = loop.init_state(st, body, batch.keys[lane], p)
        out = []
        while not out or (int(out[-1]["epoch"][-1]) < n_trials + st.first_epoch and not bool(out[-1]["done"][-1])):
            s, rec = run(s, p)
            out.append(jax.device_get(rec))
        yield lane, st, {k: np.concatenate([o[k] for o in out]) for k in out[0]}, time.time() - t0


def rows_of(lane, st, R, n_trials):
    """One row per trial: the S1 pass, what follows, and a at the probe after the trial."""
    s1, s2 = (np.asarray(st.lm_xy[st.seq[k]]) for k in (0, 1))
    ep, out = R["epoch"] - st.first_epoch, []
    starts = {int(e): int(np.argmax(ep == e)) for e in np.unique(ep)}
    for e in range(n_trials):
        i = np.flatnonzero(ep == e)
        if not len(i):
            break
        a_after = float(R["a_probe"][starts[e + 1]]) if e + 1 in starts else float("nan")  # batch update: at the next trial's first step
        d1 = np.hypot(R["x"][i] - s1[0], R["y"][i] - s1[1])
        ph0, ph1 = i[R["sd_before"][i] == 0], i[R["sd_before"][i] == 1]
        row = dict(lane=lane, trial=e, test=int(e % st.test_every == 0), ph1=int(len(ph1) > 0),
                   min_s1=float(d1[R["sd_before"][i] == 0].min()) if len(ph0) else np.nan, a_probe=a_after,
                   reached_s2=int(R["sd"][i[-1]] >= 2), d_switch=np.nan, psi_switch=np.nan, locked=0, home_s1=0, s2_side=0)
        if len(ph1):
            j = ph1[0]
            on2 = ph1[(R["idx"][ph1] == 1) & (R["ico"][ph1] != 0)]
            row.update(d_switch=float(np.hypot(R["x"][j] - s1[0], R["y"][j] - s1[1])), psi_switch=math.degrees(R["psi"][j]),
                       locked=int(R["locked"][j]), home_s1=int(((R["idx"][ph1] == 0) & (R["ico"][ph1] != 0)).sum()),
                       s2_side=int(np.sign(R["ico"][on2[0]])) if len(on2) else 0)
        out.append(row)
    return out


def cmd_run(args):
    lanes = sorted({int(t) for t in args.lanes.split(",")})
    args.out.mkdir(parents=True, exist_ok=True)
    rows = []
    for lane, st, R, wall in trace(args.physics, lanes, args.trials):
        rows += rows_of(lane, st, R, args.trials)
        print(f"{args.physics} lane {lane}: {len(R['epoch'])} steps in {wall:.1f} s ({1e3 * wall / len(R['epoch']):.2f} ms/step, "
              "the first lane's includes the compile)", flush=True)
    with open(args.out / "s1pass.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, FIELDS)
        w.writeheader()
        for r in rows:
            w.writerow({k: (f"{v:.5g}" if isinstance(v, float) else v) for k, v in r.items()})
    print(f"wrote {args.out / 's1pass.csv'}")


def q(v):
    """median [10 %, 90 %]"""
    return f"{np.median(v):.2f} [{np.percentile(v, 10):.2f}, {np.percentile(v, 90):.2f}]"


def table(d: Path):
    """(metric -> value) of DIR's exploring trials 11..N-1 and tests 10..N-1, and per-lane lines."""
    with open(d / "s1pass.csv") as fh:
        rows = [{k: float(v) for k, v in r.items()} for r in csv.DictReader(fh)]
    lanes = sorted({int(r["lane"]) for r in rows})
    last = int(max(r["trial"] for r in rows))
    col, per_lane = {"lanes": f"{len(lanes)} ({lanes[0]}-{lanes[-1]}), trials 0-{last}"}, []
    for name, test in (("exploring", 0), ("tests", 1)):
        sel = [r for r in rows if r["test"] == test and r["trial"] >= 11 - test and r["ph1"]]
        f = lambda k, s=sel: np.asarray([r[k] for r in s])  # noqa: E731
        re, lk, hb = f("reached_s2") == 1, f("locked") == 1, f("home_s1") > 5
        col.update({f"{name}: n": f"{len(sel)}",
                    f"{name}: closest to S1 in phase 0, m": q(f("min_s1")),
                    f"{name}: d(S1) at the switch, m": q(f("d_switch")),
                    f"{name}: heading at the switch, deg": q(f("psi_switch")),
                    f"{name}: lock engaged at the switch": f"{lk.mean():.2f}",
                    f"{name}: ICO homes back onto S1 (unlocked / locked switches)":
                        f"{np.mean(hb[~lk]):.2f} / {np.mean(hb[lk]):.2f}",
                    f"{name}: reaches S2": f"{re.mean():.2f}"})
        if test == 0:
            col.update({"exploring: S2-reaching via the return to S1": f"{np.mean(hb[re]):.2f}",
                        "exploring: S2-reaching, S2 first seen on the right (after a return to S1 / without)":
                            f"{np.mean(f('s2_side')[re] > 0):.2f} ({np.mean(f('s2_side')[re & hb] > 0):.2f} / "
                            f"{np.mean(f('s2_side')[re & ~hb] > 0):.2f})"})
    a_last, first = [], []
    for lane in lanes:
        L = {int(r["trial"]): r for r in rows if r["lane"] == lane}
        ex = [r for r in L.values() if not r["test"] and r["trial"] >= 11]
        lk = np.mean([r["locked"] for r in ex if r["ph1"]])
        da = np.asarray([L[int(r["trial"])]["a_probe"] - L[int(r["trial"]) - 1]["a_probe"] for r in ex if r["reached_s2"]])
        first.append(next((int(t) for t, r in sorted(L.items()) if r["test"] and r["reached_s2"]), None))
        a_last.append((lk, L[last]["a_probe"]))
        per_lane.append(f"  lane {lane}: exploring locked at the switch {lk:.2f}; a(probe) after trial 10 / 30 / {last}: "
                        + " / ".join(f"{L[t]['a_probe']:+.4f}" for t in (10, 30, last))
                        + f"; change per S2-reaching exploring trial {np.mean(da) if da.size else np.nan:+.5f} "
                        f"(n {da.size}, negative {np.mean(da < 0) if da.size else np.nan:.2f}); first test past S2 "
                        + (str(first[-1]) if first[-1] else f">{last}"))
    a = np.asarray(a_last)
    col.update({f"a(probe) after trial {last}, lanes negative (= left)": f"{np.sum(a[:, 1] < 0)} / {len(a)}",
                f"a(probe) after trial {last}, median": f"{np.median(a[:, 1]):+.4f}",
                "first test past S2, per lane": ", ".join(str(t) if t else f">{last}" for t in first)})
    return col, per_lane, a


def print_tables(dirs):
    cols, pooled = [], []
    for d in dirs:
        col, per_lane, a = table(d)
        cols.append(col)
        pooled.append(a)
        print(f"== {d}")
        print("\n".join(per_lane))
    a = np.concatenate(pooled)
    print(f"\nover all {len(a)} lanes: correlation of the locked share (exploring) with a(probe) at the end "
          f"{np.corrcoef(a[:, 0], a[:, 1])[0, 1]:+.2f}\n")
    print("| | " + " | ".join(str(d) for d in dirs) + " |")
    print("|---" * (len(dirs) + 1) + "|")
    for k in cols[0]:
        print(f"| {k} | " + " | ".join(c.get(k, "") for c in cols) + " |")


def trial_runner(step, max_steps: int, extra=()):
    """Two jitted helpers over one lane's ``step`` (the docs scripts of Exp. 4 share them):
    ``to_trial(s, p, r)`` -> the state whose next step starts trial r; ``record(s, p)`` -> per step
    of the next ``max_steps``: the subgoal (0 at a trial's first step), the trial start, pose, ICO
    output, e = u - a, the learning flag, the trial's gated count, the ICO lock and the metrics named
    in ``extra``."""
    import jax
    import jax.numpy as jnp

    @jax.jit
    def to_trial(s, p, r):
        return jax.lax.while_loop(lambda s: ~(s.task.reset_pending & (s.task.epoch == r - 1)), lambda s: step(s, p)[0], s)

    @jax.jit
    def record(s, p):
        def f(s, _):
            pre = s.task
            s2, m = step(s, p)
            out = dict(sd=jnp.where(pre.reset_pending, 0, pre.sd), start=pre.reset_pending, pose=m["pose"],
                       ico=m["ico"], e=m["u"] - m["a"], learn=m["learn"], gated=s2.task.trial_gated,
                       locked=s2.agent.ico.locked)
            out.update({k: m[k] for k in extra})
            return s2, out
        return jax.lax.scan(f, s, None, length=max_steps)[1]

    return to_trial, record


def git_show(gitdir: Path, path: str) -> str:
    """A file of the mirror's HEAD, as text (read from the bare git directory; nothing is downloaded)."""
    return subprocess.run(["git", "--git-dir", str(gitdir), "show", f"HEAD:{path}"],
                          check=True, capture_output=True, text=True).stdout


def authors_rows(gitdir: Path, name: str):
    return np.loadtxt(io.StringIO(git_show(gitdir, AUTHORS_FILE.replace("actor", name))))


def authors(gitdir: Path):
    from lmnav import rbf
    from lmnav.config import load_config
    from lmnav.params import static_from_config

    st = static_from_config(load_config("exp4"))
    A = authors_rows(gitdir, "actor")
    a = A @ np.asarray(rbf.features(st.grid, probe_input(st, PROBE[:3], PROBE[3])))  # centre 0 moved: far from SD = 1
    print(f"== authors' actor_Weights ({len(A)} rows): a(probe) after trial 10 / 30 / 60: "
          + " / ".join(f"{a[t]:+.4f}" for t in (10, 30, 60)) + f"; negative in rows 2-60: {np.mean(a[2:61] < 0):.2f}")


def cmd_replay(args):
    """The authors' logged weights after trial r, frozen, driven through test trial 10 from the reset pose."""
    import jax
    import jax.numpy as jnp

    from lmnav import experiment, loop
    from lmnav.config import load_config
    from lmnav.envs.physics import make_body

    A, C = authors_rows(args.authors, "actor"), authors_rows(args.authors, "critic")
    cfg = load_config("exp4")
    b = experiment.prepare(cfg, 1, 0, [cfg.conditions[0][0]])
    st, p = b.static, jax.tree_util.tree_map(lambda a: a[0], b.params)
    body = make_body(st, args.physics)
    step = loop.make_step(st, body)
    s0 = loop.init_state(st, body, b.keys[0], p)
    s1 = np.asarray(st.lm_xy[st.seq[0]])

    def f(s, _):
        pre = s.task
        s, m = step(s, p)
        return s, dict(sd=jnp.where(pre.reset_pending, 0, pre.sd), locked=s.agent.ico.locked, pose=m["pose"])

    run = jax.jit(lambda s: jax.lax.scan(f, s, None, length=400)[1])
    t0 = time.time()
    print(f"{args.physics}: authors' row r (weights after trial r) in test trial 10: closest to S1 in phase 0, "
          "d(S1) and heading at the switch, lock")
    for r in [int(t) for t in args.rows.split(",")]:
        s = s0.replace(body=body.reset(s0.body), agent=s0.agent.replace(w=jnp.asarray(np.stack([C[r], A[r]]), jnp.float32)),
                       task=s0.task.replace(epoch=jnp.asarray(9, s0.task.epoch.dtype), reset_pending=jnp.asarray(True)))
        R = jax.device_get(run(s))
        d1 = np.hypot(R["pose"][:, 0] - s1[0], R["pose"][:, 1] - s1[1])
        j = int(np.argmax(R["sd"] == 1)) if (R["sd"] == 1).any() else len(d1)
        print(f"  row {r:3d}: {d1[:j].min():.2f} m; " + (f"{d1[j]:.2f} m, {math.degrees(R['pose'][j, 2]):.1f} deg, "
              f"locked {int(R['locked'][j])}" if j < len(d1) else "no switch in 400 steps"))
    print(f"  {time.time() - t0:.1f} s, compile included")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run")
    r.add_argument("--physics", choices=("kinematic", "mjx"), default="kinematic")
    r.add_argument("--lanes", default="0,1,2,3")
    r.add_argument("--trials", type=int, default=61)
    r.add_argument("--out", type=Path, required=True)
    rp = sub.add_parser("replay")
    rp.add_argument("--physics", choices=("kinematic", "mjx"), default="kinematic")
    rp.add_argument("--authors", type=Path, required=True, help="bare git directory of the Wisienkas/gorobots_edu mirror")
    rp.add_argument("--rows", default="2,4,6,8,10,12,14,16,18,20,30,40")
    t = sub.add_parser("table")
    t.add_argument("dirs", type=Path, nargs="+")
    t.add_argument("--authors", type=Path, help="bare git directory of the Wisienkas/gorobots_edu mirror")
    args = ap.parse_args(argv)
    if args.cmd == "run":
        cmd_run(args)
    elif args.cmd == "replay":
        cmd_replay(args)
    else:
        print_tables(args.dirs)
        if args.authors:
            authors(args.authors)
    return 0


if __name__ == "__main__":
    sys.exit(main())
