"""Lockstep against the authors' rebuilt Exp. 4 code (docs/exp4.md, "Lockstep"): lmnav's trial k, run
from the rebuilt code's own state at the start of its trial k, beside that trial of the code.

    python docs/exp4_lockstep.py run SEEDDIR --trials 2-9 [--set KEY=VALUE ...] --out CSV
    python docs/exp4_lockstep.py table CSV [CSV ...]
    python docs/exp4_lockstep.py readout SEEDDIR [--trials 10,11,12,20]

SEEDDIR is one seed of the step-log build of the authors' program (docs/exp4.md, "The authors'
committed code, rebuilt"): ``steplog.csv`` (one row per control step, with the RL inputs xt0..2 and
the first stored sample's input, sample_in0..2) and ``actor_Weights`` / ``critic_Weights`` (line r =
the weights after trial r). Nothing is downloaded and no C++ runs here.

``run``: lmnav's lane 0 (``configs/exp4.yaml`` with ``robot.reset=null``: the committed code
restores the robot to (27, -15) after every trial) goes to the start of trial k; then the code's
state replaces lmnav's where lmnav keeps one: the critic and actor (line k - 1), w1 (the log's
ico_weight at the trial's first step), unit 0's moved centre (the first stored sample's input), the
distance low-passes of T1 and T2 and the bearing low-pass of T3 (the log's xt at the trial's first
step), the held motor command (the code's last u of trial k - 1) and the exploration's per-phase
running extrema of V / 100 (rebuilt from the log's V). ``--replace`` takes a subset of these (a
diagnostic: which part of the program's state makes the trial the program's; ``critic``: the
critic alone). Pending increments are
cleared. Exploration has almost vanished by trial 2: in the code's trials 2-9 of seeds 1-3, |eps| >
1e-3 in 0-8 of the ~90 phase-0 steps before ICO acts, all of them at steps 11-18. So the trial is
nearly deterministic in both; lmnav's sensor noise and those few steps are its own. The row of each trial: phase-0 steps, the step at which
ICO first acts, targets reached, in both; the change of the actor on the phase-0 units (subgoal
centre 0) in both, |change| and their correlation; and the mean change of a along the code's own
phase-0 inputs of that trial. Because the phase-0 units also take phase-1 samples (the subgoal
Gaussians overlap), a trial that goes on past S1 in one program and not in the other changes
them differently for that reason alone; so the row also has the actor increment of the phase-0
samples alone (input SD = 0, or the phase of ``--phase``: eta_a e phi(x) summed over the samples that pass the CACLA gate),
computed the same way from both programs' samples: their number, the gated ones, |increment|,
correlation and mean along the code's phase-0 inputs.

``readout``: lmnav's RBF network (``lmnav.rbf.features`` with the moved unit 0, ``configs/exp4.yaml``'s
grid) on the code's own inputs of every step of trial k (xt0..2 and the target index), with the
code's weights of line k - 1, against the V and a that the code logged: the largest differences.

``table``: per CSV the median correlation and how many trials reach 0.9, beside the trials whose
timing (ICO onset) matches.
"""

from __future__ import annotations

import argparse
import csv
import sys
from pathlib import Path

import numpy as np

FIELDS = ("seed_dir", "trial", "ph0_steps", "ph0_steps_code", "ico_step", "ico_step_code", "reached", "reached_code",
          "dA0", "dA0_code", "corr_A0", "da_path", "da_path_code", "samples0", "samples0_code", "gated0", "gated0_code",
          "inc0", "inc0_code", "corr_inc0", "inc0_path", "inc0_path_code", "eps_abs", "eps_abs_code", "self_check")
MAX_STEPS = 3000


sys.path.insert(0, str(Path(__file__).resolve().parent))
from exp4_authors_cpp import read_log  # noqa: E402  (the Exp. 4 docs scripts share them)
from exp4_transfer import parse_trials  # noqa: E402


def weights(path: Path):
    """Rows of a weight file (line r = after trial r)."""
    return np.array([[float(v) for v in ln.split()] for ln in path.read_text().splitlines() if ln.strip()])


def first_sample_input(log):
    """The input of the code's first stored sample (the library moves unit 0's centre there)."""
    for e in sorted(log):
        d = log[e]
        idx = np.flatnonzero(d["learn_block"] == 1)
        if len(idx):
            i = idx[0]
            return np.array([d["sample_in0"][i], d["sample_in1"][i], d["sample_in2"][i], d["subgoal_sample_in3"][i]],
                            np.float32)
    raise ValueError("no stored sample in the step log")


def code_subgoal(d):
    """The code's subgoal per step of a trial, 0 at its first step (whose input still carries the previous trial's)."""
    sd = d["subgoal_xt3"].copy()
    sd[0] = 0
    return sd


def code_extrema(log, k: int, n_phases: int, vmax0: float, vmin0: float):
    """The code's per-phase running extrema of v = V_{t-1} / 100 before trial k, rebuilt from its log
    (get_exploration sees the previous step's V and the current target's index)."""
    vmax, vmin = np.full(n_phases, vmax0), np.full(n_phases, vmin0)
    for e in sorted(log):
        if e >= k:
            break
        d = log[e]
        v, ph = d["Vt_old"] / 100.0, d["subgoal_xt3"].astype(int)
        for j in np.unique(ph):
            if 0 <= j < n_phases:
                vmax[j] = max(vmax[j], v[ph == j].max())
                vmin[j] = min(vmin[j], v[ph == j].min())
    return vmax, vmin


REPLACE = ("weights", "w1", "centre0", "extrema", "filters", "held")


def _replace_list(v: str) -> str:
    bad = set(v.split(",")) - set(REPLACE) - {"critic", "none"}
    if bad:
        raise argparse.ArgumentTypeError(f"unknown: {', '.join(sorted(bad))}")
    return v


def corr(a, b):
    return float(np.corrcoef(a, b)[0, 1]) if np.std(a) > 0 and np.std(b) > 0 else float("nan")


def cmd_run(args) -> int:
    import jax
    import jax.numpy as jnp

    from exp4_s1_pass import trial_runner

    from lmnav import experiment, loop, rbf
    from lmnav.config import load_config
    from lmnav.envs.physics import make_body

    sdir = args.seed_dir
    A, C = weights(sdir / "actor_Weights"), weights(sdir / "critic_Weights")
    log = read_log(sdir / "steplog.csv")
    c0 = first_sample_input(log)
    cfg = load_config("exp4", ["robot.reset=null"] + args.set)
    b = experiment.prepare(cfg, 1, 0, [cfg.conditions[0][0]])
    st = b.static
    body = make_body(st, "kinematic")
    step = loop.make_step(st, body)
    to_trial, record = trial_runner(step, MAX_STEPS, extra=("u", "a", "x", "eps"))
    eta = float(cfg.learning.actor_lr)
    first = jax.jit(lambda s, p: step(s, p)[0])

    @jax.jit
    def through(s, p, n):
        return jax.lax.fori_loop(0, n, lambda i, s: step(s, p)[0], s)

    feats = jax.jit(jax.vmap(lambda x: rbf.features(st.grid, x, jnp.asarray(c0))))
    names = [lm.name for lm in cfg.arena.landmarks]
    t1, t2, t3 = (names.index(n) for n in ("T1", "T2", "T3"))
    ph0 = np.arange(st.grid.size) % st.grid.shape[-1] == 0
    p = jax.tree_util.tree_map(lambda a: a[0], b.params)
    s = loop.init_state(st, body, b.keys[0], p)
    rows = []
    for k in parse_trials(args.trials):
        if k < 1 or k not in log or k - 1 not in log or k >= len(A):
            print(f"trial {k}: not in the log or its weights (from 1 on)", file=sys.stderr)
            return 2
        s = to_trial(s, p, k)
        d, dprev = log[k], log[k - 1]
        ag, sens = s.agent, s.sensors
        f32 = jnp.float32
        vmax, vmin = code_extrema(log, k, len(np.asarray(ag.expl.vmax)), float(cfg.exploration.vmax_init),
                                  float(cfg.exploration.vmin_init))
        rep = set(args.replace.split(","))
        w = np.asarray(ag.w)
        if "weights" in rep or "critic" in rep:
            w = np.stack([C[k - 1], A[k - 1] if "weights" in rep else w[1]])
        sv = s.replace(
            agent=ag.replace(
                w=jnp.asarray(w, f32), pend=jnp.zeros_like(ag.pend) if rep & {"weights", "critic"} else ag.pend,
                centre0=jnp.asarray(c0) if "centre0" in rep else ag.centre0,
                ico=ag.ico.replace(w1=jnp.asarray(d["ico_weight"][0], f32)) if "w1" in rep else ag.ico,
                expl=ag.expl.replace(vmax=jnp.asarray(vmax, f32), vmin=jnp.asarray(vmin, f32)) if "extrema" in rep else ag.expl),
            sensors=sens.replace(dist_f=sens.dist_f.at[t1].set(d["xt0"][0] / 0.1).at[t2].set(d["xt1"][0] / 0.1),
                                 bearing=sens.bearing.at[t3].set(d["xt2"][0])) if "filters" in rep else sens,
            task=s.task.replace(motor_u=jnp.asarray(dprev["u_clipped"][-1], f32)) if "held" in rep else s.task)
        R = jax.device_get(record(sv, p))
        starts = np.flatnonzero(R["start"])
        n = int(starts[1]) if len(starts) > 1 else MAX_STEPS
        sd, sd_c = np.asarray(R["sd"][:n]), code_subgoal(d)
        ico, ico_c = np.asarray(R["ico"][:n]), d["ico_out"]
        dA = np.asarray(through(sv, p, n + 1).agent.w[1], np.float64) - np.asarray(first(sv, p).agent.w[1], np.float64)
        dA_c = A[k] - A[k - 1]
        m = (sd_c == args.phase) & (d["stepnumber"] > 0)
        P = np.asarray(feats(jnp.asarray(np.stack([d["xt0"][m], d["xt1"][m], d["xt2"][m], d["subgoal_xt3"][m]], 1),
                                         f32))).astype(np.float64)
        rows.append(dict(seed_dir=sdir.name, trial=k, ph0_steps=int(np.argmax(sd >= 1)), ph0_steps_code=int(np.argmax(sd_c >= 1)),
                         ico_step=int(np.argmax(ico != 0)), ico_step_code=int(np.argmax(ico_c != 0)),
                         reached=int(sd.max()), reached_code=int(sd_c.max()),
                         dA0=float(np.abs(dA[ph0]).sum()), dA0_code=float(np.abs(dA_c[ph0]).sum()),
                         corr_A0=corr(dA[ph0], dA_c[ph0]), da_path=float((P @ dA).mean()), da_path_code=float((P @ dA_c).mean())))
        # the phase-0 samples alone: lmnav's step t stores the sample of step t - 1 (x_{t-1}, e_{t-1})
        learn = np.asarray(R["learn"][:n]).astype(bool)
        gated = np.diff(np.asarray(R["gated"][:n]), prepend=0) > 0
        xs, es = np.asarray(R["x"][:n]), np.asarray(R["e"][:n])
        i = np.flatnonzero(learn[1:]) + 1
        i = i[xs[i - 1, -1] == args.phase]
        g = i[gated[i]]
        inc = eta * (np.asarray(feats(jnp.asarray(xs[g - 1], f32))).astype(np.float64).T @ es[g - 1]) if len(g) else np.zeros(st.grid.size)
        ia = np.flatnonzero(learn[1:] & gated[1:]) + 1  # every gated sample: must give lmnav's own change
        inc_all = eta * (np.asarray(feats(jnp.asarray(xs[ia - 1], f32))).astype(np.float64).T @ es[ia - 1])
        check = float(np.abs(inc_all - dA).max())
        lc = (d["learn_block"] == 1) & (d["subgoal_sample_in3"] == args.phase)
        gc = lc & (d["gate"] == 1)
        Xc = np.stack([d["sample_in0"][gc], d["sample_in1"][gc], d["sample_in2"][gc], d["subgoal_sample_in3"][gc]], 1)
        inc_c = eta * (np.asarray(feats(jnp.asarray(Xc, f32))).astype(np.float64).T @ d["sample_e"][gc]) if gc.any() else np.zeros(st.grid.size)
        ph_l = (sd == args.phase) & (ico == 0)
        ph_c = (sd_c == args.phase) & (ico_c == 0)
        rows[-1].update(eps_abs=float(np.abs(np.asarray(R["eps"][:n])[ph_l]).mean()) if ph_l.any() else float("nan"),
                        eps_abs_code=float(np.abs(d["eps_exploration_out"][ph_c]).mean()) if ph_c.any() else float("nan"))
        rows[-1].update(self_check=check, samples0=len(i), samples0_code=int(lc.sum()), gated0=len(g), gated0_code=int(gc.sum()),
                        inc0=float(np.abs(inc).sum()), inc0_code=float(np.abs(inc_c).sum()), corr_inc0=corr(inc, inc_c),
                        inc0_path=float((P @ inc).mean()), inc0_path_code=float((P @ inc_c).mean()))
        r = rows[-1]
        print(f"{sdir.name} trial {k}: ICO from step {r['ico_step']} (code {r['ico_step_code']}), phase-0 actor change "
              f"{r['dA0']:.4f} (code {r['dA0_code']:.4f}), correlation {r['corr_A0']:+.3f}", flush=True)
    new = not Path(args.out).exists()
    with open(args.out, "a", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=FIELDS)
        if new:
            w.writeheader()
        w.writerows(rows)
    return 0


def cmd_table(args) -> int:
    print("| file | trials | ICO onset on the code's step (+-1) | phase-0 units' actor change: correlation with the code's, "
          "median (>= 0.9) | median |change| / code's | phase-0 samples' increment: correlation, median (>= 0.9) | "
          "median |increment| / code's | its mean along the code's path: median lmnav - code |")
    print("|---|---|---|---|---|---|---|---|")
    for f in args.csv:
        with open(f, newline="") as fh:
            rows = list(csv.DictReader(fh))
        c = np.array([float(r["corr_A0"]) for r in rows])
        on = sum(abs(int(r["ico_step"]) - int(r["ico_step_code"])) <= 1 for r in rows)
        ratio = np.median([float(r["dA0"]) / float(r["dA0_code"]) for r in rows])
        ci = np.array([float(r["corr_inc0"]) for r in rows])
        ri = np.median([float(r["inc0"]) / float(r["inc0_code"]) for r in rows if float(r["inc0_code"]) > 0] or [np.nan])
        dp = np.median([float(r["inc0_path"]) - float(r["inc0_path_code"]) for r in rows])
        print(f"| {Path(f).name} | {len(rows)} | {on} | {np.nanmedian(c):+.2f} ({int(np.sum(c >= 0.9))}) | {ratio:.2f} | "
              f"{np.nanmedian(ci):+.2f} ({int(np.sum(ci >= 0.9))}) | {ri:.2f} | {dp:+.5f} |")
    return 0


def cmd_readout(args) -> int:
    import jax
    import jax.numpy as jnp

    from lmnav import rbf
    from lmnav.config import load_config
    from lmnav.params import static_from_config

    st = static_from_config(load_config("exp4"))
    A, C = weights(args.seed_dir / "actor_Weights"), weights(args.seed_dir / "critic_Weights")
    log = read_log(args.seed_dir / "steplog.csv")
    c0 = first_sample_input(log)
    feats = jax.jit(jax.vmap(lambda x: rbf.features(st.grid, x, jnp.asarray(c0))))
    for k in parse_trials(args.trials):
        d = log[k]
        m = d["stepnumber"] > 0
        P = np.asarray(feats(jnp.asarray(np.stack([d["xt0"][m], d["xt1"][m], d["xt2"][m], d["subgoal_xt3"][m]], 1),
                                         jnp.float32))).astype(np.float64)
        da, dv = np.abs(P @ A[k - 1] - d["actor_out_a"][m]), np.abs(P @ C[k - 1] - d["Vt"][m])
        print(f"{args.seed_dir.name} trial {k}: {int(m.sum())} steps, max |a - a_code| {da.max():.2e} "
              f"(|a_code| up to {np.abs(d['actor_out_a'][m]).max():.3f}), max |V - V_code| {dv.max():.2e} "
              f"(|V_code| up to {np.abs(d['Vt'][m]).max():.2f})")
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python docs/exp4_lockstep.py", description=__doc__.split("\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run")
    r.add_argument("seed_dir", type=Path)
    r.add_argument("--trials", default="2-9")
    r.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    r.add_argument("--replace", default=",".join(REPLACE), type=_replace_list,
                   help="what of the program's state replaces lmnav's (a diagnostic: fewer than all): "
                        + ", ".join(REPLACE) + "; critic = the critic alone")
    r.add_argument("--phase", type=int, default=0,
                   help="the samples' phase (input SD) for the increment columns, and the code's path of that phase")
    r.add_argument("--out", required=True)
    t = sub.add_parser("table")
    t.add_argument("csv", nargs="+")
    ro = sub.add_parser("readout")
    ro.add_argument("seed_dir", type=Path)
    ro.add_argument("--trials", default="10,11,12,20")
    args = ap.parse_args(argv)
    return {"run": cmd_run, "table": cmd_table, "readout": cmd_readout}[args.cmd](args)


if __name__ == "__main__":
    sys.exit(main())
