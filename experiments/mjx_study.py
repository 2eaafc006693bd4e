"""A reduced learning study under a wall-clock budget, for physics too slow for a full study.

    python -m experiments.mjx_study exp3 [--physics mjx] [--seeds 16] [--epoch-cap 41]
                                    [--budget-s 220] [--chunk-steps 500] [--json OUT]

Runs every seed of the experiment (first condition by default) in one batched call, advanced in
chunks of --chunk-steps control steps, and stops after the first chunk that ends past
--budget-s seconds (compile included) or when every lane has finished. Prints, and writes as
JSON: the per-control-step cost, each seed's trials run, its test-trial progress (phases
reached greedily in each test trial) and w1, and the converged count. A full 60-seed study is
bounded by its slowest seed's sequential control steps; use the per-step cost to project it.
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np


def summarize(res, budget_s: float) -> dict:
    """Per-lane progress of a (possibly stopped) StudyResult."""
    h = res.history
    n = len(res.trials)
    cols = np.arange(h["test"].shape[1])
    tests = [h["reached"][i][h["test"][i] & (cols < res.epochs[i])].tolist() for i in range(n)]
    steps = np.asarray(res.total_steps)
    out = dict(device=res.device, experiment=res.experiment, physics=res.physics, seeds=n,
               budget_s=budget_s, wall_s=res.wall_s, compile_s=res.compile_s,
               stopped_early=bool(res.extra.get("stopped_early", False)),
               epochs=np.asarray(res.epochs).tolist(), total_steps=steps.tolist(),
               converged=int(np.sum(res.converged)), trials=res.trials, test_phases_reached=tests,
               w1=np.asarray(res.w1).tolist())
    out["us_per_control_step"] = 1e6 * res.wall_s / max(int(steps.max()), 1)
    return out


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m experiments.mjx_study", description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter,
                                 epilog="\n\n".join(__doc__.split("\n\n")[1:]))
    ap.add_argument("experiment", help="exp1, exp2, exp3 or a YAML task file")
    ap.add_argument("--physics", default="mjx", choices=("kinematic", "mjx"),
                    help="robot model: mjx (MuJoCo MJX rigid body, needs the [mjx] extra; default) or kinematic")
    ap.add_argument("--seeds", type=int, default=16, help="seeds (lanes) of the one batched call (default 16)")
    ap.add_argument("--condition", default=None, help="condition to run (default: the first)")
    ap.add_argument("--epoch-cap", type=int, default=41,
                    help="trials per seed at most (sets learning.epoch_cap; default 41)")
    ap.add_argument("--budget-s", type=float, default=220.0,
                    help="wall-clock budget in seconds, compile included: the run stops after the first chunk "
                         "that ends past it (default 220)")
    ap.add_argument("--chunk-steps", type=int, default=500,
                    help="control steps per jitted chunk: the budget is checked between chunks (default 500)")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="override a config value, e.g. --set exploration.zeta=0.3 (repeatable)")
    ap.add_argument("--json", default=None, metavar="OUT",
                    help="also write the summary (per-step cost, per-seed progress) as JSON to OUT (checked "
                         "writable before the run)")
    return ap


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)

    from experiments._cli import check_args, check_out_file, fail, parse_sets, run_guarded, write_json_report

    def run() -> int:
        from lmnav import experiment
        from lmnav.config import load_config

        if args.seeds < 1 or args.chunk_steps < 1 or args.epoch_cap < 1 or not args.budget_s >= 0:
            fail("--seeds, --chunk-steps and --epoch-cap must be positive, --budget-s >= 0")
        check_args(args)
        check_out_file(args.json, "--json")  # before the study, not after it
        cfg = load_config(args.experiment, parse_sets(args.set) + [f"learning.epoch_cap={args.epoch_cap}"])
        names = [c for c, _ in cfg.conditions]
        cond = args.condition or names[0]
        if cond not in names:
            fail(f"--condition {cond!r}: not one of {names}")
        t0 = time.perf_counter()

        def progress(sm):
            print(f"  {sm['steps']:,} steps, trials {sm['trials_min']}-{sm['trials_max']}, "
                  f"converged {sm['converged']}/{sm['total']}, {sm['elapsed_s']:.0f} s", file=sys.stderr, flush=True)

        res = experiment.run_study(cfg, seeds=args.seeds, physics=args.physics, chunk_steps=args.chunk_steps,
                                   conditions=[cond], progress=progress,
                                   on_chunk=lambda state: time.perf_counter() - t0 > args.budget_s)
        out = summarize(res, args.budget_s)
        print(f"{out['experiment']} ({out['physics']}) on {out['device']}: {out['us_per_control_step'] / 1e3:.2f} ms "
              f"per control step at {out['seeds']} lanes; {max(out['total_steps']):,} steps in {out['wall_s']:.0f} s "
              f"+ {out['compile_s']:.0f} s compile; trials {min(out['epochs'])}-{max(out['epochs'])}; "
              f"converged {out['converged']}/{out['seeds']}")
        for i, t in enumerate(out["test_phases_reached"]):
            print(f"  seed {i}: {out['epochs'][i]} trials, test phases reached {t}, w1 {out['w1'][i]:.3f}")
        write_json_report(args.json, out)
        return 0

    return run_guarded(run)


if __name__ == "__main__":
    sys.exit(main())
