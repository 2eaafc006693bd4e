"""Multi-run statistics of one experiment (trials to convergence over many seeds) in one call.

    python -m experiments.stats exp1 [--seeds N] [--out DIR] [--set key=value ...]
                                [--physics kinematic|mjx] [--checkpoint-dir DIR [--resume]]

Every (condition, seed) lane of the config runs in ONE jitted, vmapped computation (advanced in
chunks so that progress can be shown and checkpoints written). Prints a table per condition
beside the paper's and the authors' values; with --out writes stats.json, trials.csv and the
paper's figures. Bad arguments or configs: one message, exit code 2.
"""

from __future__ import annotations

import argparse
import signal
import sys
from pathlib import Path

from experiments._cli import fail, parse_sets, run_guarded


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m experiments.stats", description=__doc__.split("\n\n")[0])
    ap.add_argument("experiment", help="exp1, exp2, exp3 or a path to a YAML task file")
    ap.add_argument("--seeds", type=int, default=None, help="seeds per condition (default: the config's)")
    ap.add_argument("--seed", type=int, default=0, help="base PRNG seed (default 0)")
    ap.add_argument("--out", type=Path, default=None, help="directory for stats.json, trials.csv, figures")
    ap.add_argument("--set", dest="sets", action="append", default=[], metavar="KEY=VALUE",
                    help="override a config value, e.g. --set exploration.zeta=0.3 (repeatable)")
    ap.add_argument("--physics", choices=("kinematic", "mjx"), default="kinematic")
    ap.add_argument("--condition", action="append", default=None, help="run only this condition (repeatable)")
    ap.add_argument("--chunk-steps", type=int, default=100_000, help="control steps per jitted chunk")
    ap.add_argument("--checkpoint-dir", type=Path, default=None, help="save the batched state every chunk")
    ap.add_argument("--resume", action="store_true", help="continue from the newest checkpoint")
    ap.add_argument("--keep", type=int, default=3, help="checkpoints to keep (default 3)")
    ap.add_argument("--no-figures", action="store_true", help="with --out: skip the figures")
    ap.add_argument("--quiet", action="store_true", help="no progress output")
    ap.add_argument("--progress-every", type=float, default=10.0, help="seconds between progress lines (non-tty)")
    return ap


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    return run_guarded(lambda: _main(args))


def _main(args) -> int:
    from lmnav.config import load_config
    from lmnav.experiment import prepare
    from lmnav.io.progress import Progress
    from lmnav.study import run_with_checkpoints, write_outputs, report

    if args.seeds is not None and args.seeds < 1:
        fail("--seeds: must be >= 1")
    if args.chunk_steps < 1:
        fail("--chunk-steps: must be >= 1")
    if args.resume and args.checkpoint_dir is None:
        fail("--resume needs --checkpoint-dir")
    cfg = load_config(args.experiment, parse_sets(args.sets))
    prepare(cfg, args.seeds, args.seed, args.condition)  # validates conditions before any work
    if args.out is not None and args.out.exists() and not args.out.is_dir():
        fail(f"--out: {args.out} exists and is not a directory")

    prog = Progress(cfg.learning.epoch_cap, quiet=args.quiet, every_s=args.progress_every)
    interrupted = {"flag": False}

    def on_sigint(signum, frame):
        if interrupted["flag"]:
            raise KeyboardInterrupt
        interrupted["flag"] = True
        print("\ninterrupt: finishing the current chunk, then saving and stopping (Ctrl-C again to abort)",
              file=sys.stderr)

    old = signal.signal(signal.SIGINT, on_sigint)
    try:
        res = run_with_checkpoints(cfg, seeds=args.seeds, seed=args.seed, physics=args.physics,
                                   chunk_steps=args.chunk_steps, progress=prog, conditions=args.condition,
                                   checkpoint_dir=args.checkpoint_dir, resume=args.resume, keep=args.keep,
                                   should_stop=lambda: interrupted["flag"])
    finally:
        signal.signal(signal.SIGINT, old)
        prog.close()
    if res.extra.get("stopped_early"):
        where = args.checkpoint_dir
        if where is not None:
            cmd = " ".join(["python -m experiments.stats", args.experiment, *[f"--set {s}" for s in args.sets],
                            f"--checkpoint-dir {where}", "--resume"]
                           + ([f"--seeds {args.seeds}"] if args.seeds else []) + ([f"--out {args.out}"] if args.out else []))
            print(f"stopped after a chunk; checkpoint saved in {where}. Resume with:\n  {cmd}", file=sys.stderr)
        else:
            print("stopped after a chunk (no --checkpoint-dir, so nothing was saved)", file=sys.stderr)
        return 130
    print(report(cfg, res))
    if args.out is not None:
        files = write_outputs(cfg, res, args.out, figures=not args.no_figures)
        print(f"wrote {', '.join(str(f) for f in files)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
