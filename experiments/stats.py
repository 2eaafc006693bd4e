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

from experiments._cli import (check_args, check_dir_arg, check_disjoint, check_out_dir, fail, parse_sets,
                             run_guarded)

EXIT_INTERRUPTED = 130
EXIT_STOPPED = 3


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m experiments.stats", description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter,
                                 epilog="\n\n".join(__doc__.split("\n\n")[2:]))
    ap.add_argument("experiment", help="exp1, exp2, exp3 or a path to a YAML task file")
    ap.add_argument("--seeds", type=int, default=None, help="seeds per condition (default: the config's)")
    ap.add_argument("--seed", type=int, default=0, help="base PRNG seed (default 0)")
    ap.add_argument("--out", type=Path, default=None, help="directory for stats.json, trials.csv, policies, figures")
    ap.add_argument("--set", dest="sets", action="append", default=[], metavar="KEY=VALUE",
                    help="override a config value, e.g. --set exploration.zeta=0.3 (repeatable)")
    ap.add_argument("--physics", choices=("kinematic", "mjx"), default="kinematic")
    ap.add_argument("--condition", action="append", default=None, help="run only this condition (repeatable)")
    ap.add_argument("--chunk-steps", type=int, default=100_000, help="control steps per jitted chunk (default 100000)")
    ap.add_argument("--checkpoint-dir", type=Path, default=None, help="save the batched state after every chunk")
    ap.add_argument("--resume", action="store_true", help="continue from the newest checkpoint in --checkpoint-dir")
    ap.add_argument("--keep", type=int, default=3, help="checkpoints to keep (default 3)")
    ap.add_argument("--stop-after-chunks", type=int, default=None, metavar="K",
                    help="stop (saved, exit 3) after K chunks of this invocation, e.g. for time-limited jobs")
    ap.add_argument("--no-figures", action="store_true", help="with --out: skip the figures")
    ap.add_argument("--quiet", action="store_true", help="no progress output")
    ap.add_argument("--progress-every", type=float, default=10.0, metavar="SECONDS",
                    help="seconds between progress lines when stderr is not a terminal (default 10; 0: every chunk)")
    return ap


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
    if args.seeds is not None and args.seeds < 1:
        fail(f"--seeds: must be >= 1, got {args.seeds}")
    check_args(args)
    if args.chunk_steps < 1:
        fail(f"--chunk-steps: must be >= 1, got {args.chunk_steps}")
    if args.keep < 1:
        fail(f"--keep: must be >= 1, got {args.keep}")
    if not args.progress_every >= 0:
        fail(f"--progress-every: must be >= 0 seconds, got {args.progress_every}")
    if args.stop_after_chunks is not None and args.stop_after_chunks < 1:
        fail(f"--stop-after-chunks: must be >= 1, got {args.stop_after_chunks}")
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
    from lmnav.config import load_config
    from lmnav.experiment import prepare
    from lmnav.io.progress import Progress
    from lmnav.study import report, run_with_checkpoints, stderr_log, write_outputs

    cfg = load_config(args.experiment, parse_sets(args.sets))
    batch = prepare(cfg, args.seeds, args.seed, args.condition)  # validates conditions before any work
    body = None
    if args.physics != "kinematic":
        try:
            from lmnav.envs.physics import make_body

            body = make_body(batch.static, args.physics)
        except ImportError as e:
            fail(f"--physics {args.physics}: not available ({e}); install the extra: pip install -e '.[mjx]'")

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
                                   stop_after_chunks=args.stop_after_chunks)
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
