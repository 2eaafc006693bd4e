"""Trace one seed step by step and summarise every (trial, phase): where tests stop, w1, |w_A|,
the CACLA-gated fraction, the exploration amplitude and the ICO activity per phase.

    python -m experiments.trace_phases exp4 [--lane I | --lanes I,J,...] [--trials N] [--physics mjx] [--set key=value ...] --out DIR

Runs lane I of the config's first condition (the key of ``experiments.stats``' lane I) alone, one
``lmnav.loop.make_step`` per control step inside ``lax.scan`` chunks, for N trials (or until it
converges). ``--lanes`` traces several lanes one after another with one compile (each lane's
parameters are an argument of the jitted chunk) and writes DIR/laneI/ for each. A lane run alone is not bitwise the batched lane (XLA compiles width 1 differently),
so its trial count can differ from the statistics call's after many trials; the dynamics are
the same algorithm. Writes DIR/phases.csv (one row per trial and phase reached), DIR/tests.csv
(one row per test trial) and DIR/paths.npz (the pose of every step of every test trial and of
the trials named by --keep-paths).
"""

from __future__ import annotations

import csv
import sys
from pathlib import Path
from typing import Optional

import numpy as np

from experiments._cli import add_options, check_dir_arg, fail, load_cfg, parser, run_guarded

FIELDS = ("trial", "test", "mode", "phase", "steps", "end", "x0", "y0", "psi0", "u_held", "psi_hold", "eps_abs", "eps_abs_start", "m_mean", "ico_frac",
          "ico_learned", "gated_frac", "a_abs", "u_abs", "min_dist", "punished", "w1_end", "wa_absmax_end")


def build_parser():
    ap = parser("trace_phases", __doc__, "experiment", epilog_from=None)
    ap.add_argument("--lane", type=int, default=0, help="seed index within the first condition (default 0)")
    ap.add_argument("--lanes", type=str, default="", help="comma-separated seed indices (one compile; DIR/laneI each)")
    add_options(ap, "seed", seed=dict(help="base PRNG seed, as experiments.stats --seed"))
    ap.add_argument("--trials", type=int, default=200, help="trials to trace (default 200)")
    ap.add_argument("--chunk", type=int, default=20_000, help="control steps per scan chunk")
    add_options(ap, "set", "physics")
    ap.add_argument("--keep-paths", type=str, default="", help="comma-separated trial numbers whose path to keep")
    return add_options(ap, "out", out=dict(required=True))


def trace(cfg, lane: int, seed: int, n_trials: int, chunk: int, physics: Optional[str] = None):
    """Per-step records of one lane for n_trials trials: dict of numpy arrays (T,)."""
    return next(trace_lanes(cfg, [lane], seed, n_trials, chunk, physics))[1:]


def trace_lanes(cfg, lanes, seed: int, n_trials: int, chunk: int, physics: Optional[str] = None):
    """Yield (lane, static, records, trials) for each lane in turn; one jitted chunk for all of
    them (the lane's parameters are its argument)."""
    import jax
    import jax.numpy as jnp

    from lmnav import experiment, loop
    from lmnav.envs.physics import DEFAULT, make_body

    batch = experiment.prepare(cfg, max(lanes) + 1, seed, [cfg.conditions[0][0]])
    st = batch.static
    body = make_body(st, physics or DEFAULT)
    step = loop.make_step(st, body)

    def chunk_fn(s, p):
        def f(s, _):
            pre = s.task
            s2, m = step(s, p)
            # the trial a step belongs to: a step that starts a trial (reset pending) runs in the new one
            epoch = jnp.where(pre.reset_pending & ~loop.is_done(st, s), pre.epoch + 1, pre.epoch)
            rec = dict(epoch=epoch, sd=s2.task.sd, sd_before=jnp.where(pre.reset_pending, 0, pre.sd),
                       u=m["u"], a=m["a"], eps=m["eps"], ico=m["ico"], m=m["m"], r=m["r"], learn=m["learn"],
                       gated=m["learn"] & (m["r"] + m["v"] - s.agent.v_prev > 0), ico_learned=m["ico_learned"],
                       failure=m["failure"], x=m["pose"][0], y=m["pose"][1], psi=m["pose"][2],
                       w1=s2.agent.ico.w1, wa=jnp.max(jnp.abs(s2.agent.w[1])), done=loop.is_done(st, s2),
                       motor_u=s.task.motor_u)
            return s2, rec
        return jax.lax.scan(f, s, None, length=chunk)

    run = jax.jit(chunk_fn)
    for lane in lanes:
        p = jax.tree_util.tree_map(lambda a: a[lane], batch.params)
        s = loop.init_state(st, body, batch.keys[lane], p)
        out = []
        while True:
            s, rec = run(s, p)
            rec = jax.device_get(rec)
            out.append(rec)
            if bool(rec["done"][-1]) or int(rec["epoch"][-1]) >= n_trials + st.first_epoch:
                break
        recs = {k: np.concatenate([o[k] for o in out]) for k in out[0]}
        keep = recs["epoch"] < n_trials + st.first_epoch
        if recs["done"].any():
            keep &= np.cumsum(recs["done"]) <= 1
        yield lane, st, {k: v[keep] for k, v in recs.items()}, int(s.task.trials)


def summarise(cfg, st, recs):
    """One row per (trial, phase) and the test trials' end phases."""

    lm = np.asarray(st.lm_xy)[list(st.seq)]
    rows, tests = [], []
    ep = recs["epoch"]
    bounds = np.flatnonzero(np.diff(ep)) + 1
    for seg in np.split(np.arange(len(ep)), bounds):
        e = int(ep[seg[0]])
        test = e % st.test_every == 0
        mode = "test" if test else ("explore" if e % 2 == 0 else "actor+eps")
        ph = recs["sd_before"][seg]
        reached = int(recs["sd"][seg[-1]])
        for k in np.unique(ph):
            idx = seg[ph == k]
            n = len(idx)
            if k < reached:
                end = "switched"
            elif reached >= st.n_phases:
                end = "goal"
            else:  # the phase counter ran out (timeout) or the IR failure ended the trial
                end = "timeout" if n > st.phase_timeout else "failure"
            dist = np.hypot(recs["x"][idx] - lm[min(k, len(lm) - 1), 0], recs["y"][idx] - lm[min(k, len(lm) - 1), 1])
            learn = recs["learn"][idx]
            rows.append(dict(
                trial=e, test=int(test), mode=mode, phase=int(k), steps=n, end=end,
                x0=float(recs["x"][idx[0]]), y0=float(recs["y"][idx[0]]),
                psi0=float(np.degrees(recs["psi"][idx[0]])),
                # the command applied at the phase's first step (phase 0: the one held over from the
                # previous trial through the warm-up) and the heading after bind.motor_hold_steps steps
                u_held=float(recs["motor_u"][idx[0]]),
                psi_hold=float(np.degrees(recs["psi"][idx[min(st.motor_hold_steps, n - 1)]])),
                eps_abs=float(np.mean(np.abs(recs["eps"][idx]))), eps_abs_start=float(np.mean(np.abs(recs["eps"][idx[:50]]))),
                m_mean=float(np.mean(recs["m"][idx])), ico_frac=float(np.mean(recs["ico"][idx] != 0)),
                ico_learned=int(recs["ico_learned"][idx].sum()),
                gated_frac=float(recs["gated"][idx].sum() / max(learn.sum(), 1)),
                a_abs=float(np.mean(np.abs(recs["a"][idx]))), u_abs=float(np.mean(np.abs(recs["u"][idx]))),
                min_dist=float(dist.min()), punished=int((recs["r"][idx] < 0).sum()),
                w1_end=float(recs["w1"][idx[-1]]), wa_absmax_end=float(recs["wa"][idx[-1]])))
        if test:
            tests.append(dict(trial=e, reached=reached, steps=len(seg), w1=float(recs["w1"][seg[-1]]),
                              wa_absmax=float(recs["wa"][seg[-1]])))
    return rows, tests, bounds


def write_trace(out: Path, cfg, st, recs, trials: int, keep_paths: str, lane: int) -> None:
    rows, tests, bounds = summarise(cfg, st, recs)
    out.mkdir(parents=True, exist_ok=True)
    with open(out / "phases.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, FIELDS)
        w.writeheader()
        for r in rows:
            w.writerow({k: (f"{v:.5g}" if isinstance(v, float) else v) for k, v in r.items()})
    with open(out / "tests.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, ("trial", "reached", "steps", "w1", "wa_absmax"))
        w.writeheader()
        for r in tests:
            w.writerow({k: (f"{v:.5g}" if isinstance(v, float) else v) for k, v in r.items()})
    keep = {int(t) for t in keep_paths.split(",") if t.strip()}
    sel = (recs["epoch"] % st.test_every == 0) | np.isin(recs["epoch"], list(keep))
    np.savez_compressed(out / "paths.npz", **{k: recs[k][sel] for k in ("epoch", "sd", "x", "y", "psi", "u", "a",
                                                                       "eps", "ico")})
    print(f"{cfg.name} lane {lane}: {len(set(recs['epoch'].tolist()))} trials traced, "
          f"converged after {trials if trials > 0 else '-'}; tests (trial: phases reached) "
          + " ".join(f"{t['trial']}:{t['reached']}" for t in tests), flush=True)
    print(f"wrote {out}: phases.csv, tests.csv, paths.npz", flush=True)


def _main(args) -> int:
    check_dir_arg(args.out, "--out")
    cfg = load_cfg(args)
    if args.lanes:
        try:
            lanes = sorted({int(t) for t in args.lanes.split(",") if t.strip()})
        except ValueError:
            fail(f"--lanes {args.lanes!r}: expected comma-separated lane numbers")
        if not lanes or lanes[0] < 0:
            fail("--lanes: expected lane numbers >= 0")
        for lane, st, recs, trials in trace_lanes(cfg, lanes, args.seed, args.trials, args.chunk, args.physics):
            write_trace(args.out / f"lane{lane}", cfg, st, recs, trials, args.keep_paths, lane)
        return 0
    st, recs, trials = trace(cfg, args.lane, args.seed, args.trials, args.chunk, args.physics)
    write_trace(args.out, cfg, st, recs, trials, args.keep_paths, args.lane)
    return 0


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    return run_guarded(lambda: _main(args))


if __name__ == "__main__":
    sys.exit(main())
