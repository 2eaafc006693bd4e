"""A reduced learning study under a wall-clock budget, for physics too slow for a full study.

    python -m experiments.mjx_study exp3 [--physics mjx] [--seeds 16] [--epoch-cap 41]
                                    [--budget-s 220] [--chunk-steps 500] [--json OUT]
                                    [--checkpoint-dir DIR [--resume]]

Runs every seed of the experiment (first condition by default) in one batched call, advanced in
chunks of --chunk-steps control steps, and stops after the first chunk that ends past
--budget-s seconds (compile included) or when every lane has finished. Prints, and writes as
JSON: the per-control-step cost, each seed's trials run, its test-trial progress (phases
reached greedily in each test trial) and w1, and the converged count. A full 60-seed study is
bounded by its slowest seed's sequential control steps; use the per-step cost to project it.
With --checkpoint-dir the batched state is saved after every chunk, and --resume continues a
stopped study (another budget) from the newest checkpoint.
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
    # this call's steps: a resumed run counted its earlier sessions' steps too (its slowest lane
    # advances chunk_steps per chunk while it runs)
    done = int(steps.max())
    if res.extra.get("resumed_from_chunk") is not None:
        done = min(done, int(res.extra["chunks_this_session"]) * int(res.extra["chunk_steps"]))
    out["steps_this_call"] = done
    out["us_per_control_step"] = 1e6 * res.wall_s / max(done, 1)
    return out


def build_parser() -> argparse.ArgumentParser:
    from experiments._cli import add_options, parser

    ap = parser("mjx_study", __doc__, "experiment", "physics", "seeds", "condition",
                physics=dict(default="mjx", help="robot model: mjx (MuJoCo MJX rigid body, needs the [mjx] extra; "
                                                 "default) or kinematic"),
                seeds=dict(default=16, help="seeds (lanes) of the one batched call (default 16)"),
                condition=dict(action="store", help="condition to run (default: the first)"))
    ap.add_argument("--epoch-cap", type=int, default=41,
                    help="trials per seed at most (sets learning.epoch_cap; default 41)")
    ap.add_argument("--budget-s", type=float, default=220.0,
                    help="wall-clock budget in seconds, compile included: the run stops after the first chunk "
                         "that ends past it (default 220)")
    return add_options(ap, "chunk_steps", "set", "json", "geometry", "checkpoint_dir", "resume", "devices",
                       devices=dict(help="shard the lanes over at most N devices (default 1 for MJX: an MJX lane's "
                                         "last bits depend on its batch width, so sharding changes the results)"),
                       chunk_steps=dict(default=500, help="control steps per jitted chunk: the budget is checked "
                                                          "between chunks (default 500)"),
                       json=dict(help="also write the summary (per-step cost, per-seed progress) as JSON to OUT "
                                      "(checked writable before the run)"),
                       geometry=dict(help="exp3 --physics mjx: override an AmosGeometry field of the hexapod, e.g. "
                                          "walls=plane (repeatable; see docs/mjx_amos_cost.md)"),
                       checkpoint_dir=dict(help="save the batched state after every chunk (resumable "
                                                           "with --resume)"))


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)

    from experiments._cli import check_args, check_out_file, fail, load_cfg, run_guarded, write_json_report

    def run() -> int:
        from lmnav import experiment

        check_args(args)
        check_out_file(args.json, "--json")  # before the study, not after it
        cfg = load_cfg(args, [f"learning.epoch_cap={args.epoch_cap}"])
        names = [c for c, _ in cfg.conditions]
        cond = args.condition or names[0]
        if cond not in names:
            fail(f"--condition {cond!r}: not one of {names}")
        body = None
        from lmnav.envs.physics import mjx_robot

        robot = mjx_robot(cfg.robot.kind) if args.physics == "mjx" else None
        if args.geometry:
            if robot is None or robot.geometry is None:
                fail("--geometry: only for the MJX AMOS hexapod (exp3 --physics mjx)")
            try:
                geom = robot.geometry(args.geometry)
            except ValueError as e:
                fail(str(e))
            body = robot.make(experiment.prepare(cfg, args.seeds, 0, [cond]).static, geom)
        t0 = time.perf_counter()

        def progress(sm):
            print(f"  {sm['steps']:,} steps, trials {sm['trials_min']}-{sm['trials_max']}, "
                  f"converged {sm['converged']}/{sm['total']}, {sm['elapsed_s']:.0f} s", file=sys.stderr, flush=True)

        if args.resume and args.checkpoint_dir is None:
            fail("--resume needs --checkpoint-dir")
        if args.checkpoint_dir is None:
            res = experiment.run_study(cfg, seeds=args.seeds, physics=args.physics, chunk_steps=args.chunk_steps,
                                       conditions=[cond], progress=progress, body=body,
                                       on_chunk=lambda state: time.perf_counter() - t0 > args.budget_s, devices=args.devices)
        else:
            from lmnav.study import run_with_checkpoints

            res = run_with_checkpoints(cfg, seeds=args.seeds, physics=args.physics, chunk_steps=args.chunk_steps,
                                       conditions=[cond], progress=progress, checkpoint_dir=args.checkpoint_dir,
                                       resume=args.resume, keep=1, body=body,
                                       should_stop=lambda: time.perf_counter() - t0 > args.budget_s, devices=args.devices)
        out = summarize(res, args.budget_s)
        if robot is not None and robot.geometry is not None:
            import dataclasses

            out["geometry"] = dataclasses.asdict(body.geom if body is not None else robot.defaults)
        out.update(command="python -m experiments.mjx_study " + " ".join(argv if argv is not None else sys.argv[1:]),
                   resumed_from_chunk=res.extra.get("resumed_from_chunk"),
                   elapsed_total_s=res.extra.get("elapsed_total_s", res.wall_s))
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
