"""Multi-run statistics of one experiment (trials to convergence over many seeds) in one call.

    python -m experiments.stats exp1 [--seeds N] [--out DIR] [--set key=value ...]
                                [--physics kinematic|mjx] [--checkpoint-dir DIR [--resume]]

Every (condition, seed) lane of the config runs in ONE jitted, vmapped computation (advanced in
chunks of --chunk-steps control steps, so that progress can be shown and checkpoints written).
Prints a table per condition beside the paper's and the authors' values; with --out writes
stats.json, trials.csv, policies/ (the learned weights of every seed, for experiments.replay) and
the paper's figures.

Progress: a line after every chunk on stderr (redrawn in place on a terminal, otherwise at most
every --progress-every seconds); --quiet turns it off.

Checkpoints: --checkpoint-dir DIR saves the whole batched state after every chunk (the newest
--keep are kept); --resume continues from the newest, with bitwise the results of an
uninterrupted run (same config, seeds and --chunk-steps; anything else is refused). Ctrl-C
finishes the current chunk, saves it and exits with code 130, printing the command that resumes.

Exit codes: 0 done; 2 bad arguments, config or checkpoint (one line on stderr, nothing written);
130 interrupted (Ctrl-C); 3 stopped by --stop-after-chunks (resume to continue).
"""

from __future__ import annotations

import argparse
import shlex
import signal
import sys
from pathlib import Path

from experiments._cli import (add_options, check_args, check_dir_arg, check_disjoint, check_out_dir, fail, load_cfg,
                             parser, run_guarded)

EXIT_INTERRUPTED = 130
EXIT_STOPPED = 3


def build_parser() -> argparse.ArgumentParser:
    ap = parser("stats", __doc__, "experiment", "seeds", "seed", "out", "set", "physics", "condition", "chunk_steps",
                "checkpoint_dir", "resume", "devices", epilog_from=2,
                out=dict(help="directory for stats.json, trials.csv, policies, figures"),
                devices=dict(help="shard the lanes over at most N devices (default: every device for kinematic "
                                  "physics, the same bits as one; 1 with --physics mjx, whose bits depend on the "
                                  "batch width)"))
    ap.add_argument("--keep", type=int, default=3, help="checkpoints to keep (default 3)")
    ap.add_argument("--stop-after-chunks", type=int, default=None, metavar="K",
                    help="stop (saved, exit 3) after K chunks of this invocation, e.g. for time-limited jobs")
    return add_options(ap, "no_figures", "quiet", "progress_every")


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    args = build_parser().parse_args(argv)
    return run_guarded(lambda: _main(args, argv))


def resume_command(argv: list[str]) -> str:
    """The command line that resumes this run: the same arguments, --resume, no --stop-after-chunks."""
    out, skip = [], False
    for a in argv:
        if skip:
            skip = False
            continue
        if a == "--stop-after-chunks":
            skip = True
            continue
        if a.startswith("--stop-after-chunks="):
            continue
        out.append(a)
    if "--resume" not in out:
        out.append("--resume")
    return shlex.join(["python", "-m", "experiments.stats", *out])


def validate_args(args) -> None:
    check_args(args)
    if args.resume and args.checkpoint_dir is None:
        fail("--resume needs --checkpoint-dir DIR (the directory the interrupted run saved to)")
    if args.no_figures and args.out is None:
        fail("--no-figures only makes sense with --out DIR")
    check_dir_arg(args.checkpoint_dir, "--checkpoint-dir", must_exist=args.resume)
    check_out_dir(args.out, "--out")  # before the study: a run is not lost to an unwritable --out
    check_out_dir(args.checkpoint_dir, "--checkpoint-dir")
    check_disjoint(args.checkpoint_dir, "--checkpoint-dir", args.out, "--out")


def _main(args, argv) -> int:
    validate_args(args)
    from lmnav.experiment import prepare
    from lmnav.io.progress import Progress
    from lmnav.study import report, run_with_checkpoints, stderr_log, write_outputs

    cfg = load_cfg(args)
    batch = prepare(cfg, args.seeds, args.seed, args.condition)  # validates conditions before any work
    from lmnav.envs.physics import body_unless_default

    body = body_unless_default(batch.static, args.physics)  # a ConfigError names a missing MJX install

    prog = Progress(cfg.learning.epoch_cap, quiet=args.quiet, every_s=args.progress_every, label=cfg.name)
    log = (lambda m: None) if args.quiet else stderr_log
    interrupted = {"flag": False}

    def on_sigint(signum, frame):
        if interrupted["flag"]:
            raise KeyboardInterrupt
        interrupted["flag"] = True
        what = ("saving a checkpoint and stopping" if args.checkpoint_dir
                else "stopping (no --checkpoint-dir: nothing is saved)")
        print(f"\ninterrupt: finishing the current chunk, then {what} (Ctrl-C again to abort at once)",
              file=sys.stderr, flush=True)

    old = signal.signal(signal.SIGINT, on_sigint)
    try:
        res = run_with_checkpoints(cfg, seeds=args.seeds, seed=args.seed, physics=args.physics,
                                   chunk_steps=args.chunk_steps, progress=prog, conditions=args.condition,
                                   checkpoint_dir=args.checkpoint_dir, resume=args.resume, keep=args.keep,
                                   should_stop=lambda: interrupted["flag"], body=body,
                                   stop_after_chunks=args.stop_after_chunks, devices=args.devices)
    finally:
        signal.signal(signal.SIGINT, old)
        prog.close()
    if res.extra.get("stopped_early"):
        code = EXIT_INTERRUPTED if interrupted["flag"] else EXIT_STOPPED
        why = ("interrupted" if interrupted["flag"]
               else f"stopped after {args.stop_after_chunks} chunk(s) (--stop-after-chunks)")
        if args.checkpoint_dir is not None:
            print(f"{why}: checkpoint of chunk {res.extra['chunks'] - 1} saved in {args.checkpoint_dir}. "
                  f"Resume with:\n  {resume_command(argv)}", file=sys.stderr, flush=True)
        else:
            print(f"{why}: no --checkpoint-dir, so nothing was saved", file=sys.stderr, flush=True)
        return code
    print(report(cfg, res), flush=True)
    if args.out is not None:
        files = write_outputs(cfg, res, args.out, figures=not args.no_figures, body=body, log=log, argv=argv,
                              sets=args.sets)
        root = args.out.resolve()
        names = sorted({(Path(f).resolve().relative_to(root).parts[0] if Path(f).resolve().is_relative_to(root)
                         else str(f)) for f in files})
        print(f"wrote {args.out}: {', '.join(names)}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
