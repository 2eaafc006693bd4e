"""Replay a learned policy: one greedy trial (actor only, no exploration, no ICO) of a saved seed.

    python -m experiments.replay exp2 --checkpoint DIR [--seed I] [--condition C] [--out OUTDIR]

DIR is the --out directory of ``python -m experiments.stats`` (or its ``policies`` subdirectory).
The config saved with the policies (every --set of the study applied) fixes the arena, the
robot and the parameters; the experiment named on the command line must be the one they were
learned on. Writes ``replay_<condition>_seed<I>.png`` (the arena with the path) and ``.csv``
(step, x, y, psi, u, sd per control step) to OUTDIR (default: DIR/replay) and prints a summary.

Exit codes: 0 done; 2 bad arguments, missing/corrupt policies, seed or condition out of range,
wrong experiment, a seed whose learning diverged (one line on stderr).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from experiments._cli import check_dir_arg, fail, run_guarded


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m experiments.replay", description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter,
                                 epilog="\n\n".join(__doc__.split("\n\n")[1:]))
    ap.add_argument("experiment", help="the experiment the policies were learned on (exp1, exp2, exp3 or a YAML path)")
    ap.add_argument("--checkpoint", type=Path, required=True, metavar="DIR",
                    help="the --out directory of experiments.stats, or its policies/ subdirectory")
    ap.add_argument("--seed", type=int, default=0, help="seed to replay (default 0)")
    ap.add_argument("--condition", default=None, help="condition (default: the first one)")
    ap.add_argument("--out", type=Path, default=None, help="output directory (default: DIR/replay)")
    ap.add_argument("--max-steps", type=int, default=None, help="cap on the control steps of the trial")
    ap.add_argument("--key", type=int, default=None,
                    help="PRNG seed of the sensor/motor noise (default: the one of the stats figures)")
    return ap


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    return run_guarded(lambda: _main(args))


def locate(path: Path) -> tuple[Path, Path]:
    """(policies directory, results directory) for DIR = the --out directory or its policies/ subdirectory."""
    p = Path(path)
    if not p.exists():
        fail(f"--checkpoint: no such directory {p}")
    if not p.is_dir():
        fail(f"--checkpoint: {p} is not a directory")
    if (p / "policies").is_dir():
        return p / "policies", p
    return p, p.parent


def load(path: Path):
    """(weights, meta) of the policies under ``path`` (CLIError / CheckpointError on problems)."""
    from lmnav.io.checkpoint import CheckpointError, load_policies
    from lmnav.study import POLICIES_FORMAT

    from lmnav.study import quiet_async_noise

    pol, _ = locate(path)
    try:
        with quiet_async_noise():
            w, meta = load_policies(pol)
    except CheckpointError as e:
        fail(f"--checkpoint {path}: no readable policies ({' '.join(str(e).split())})")
    if meta.get("format") != POLICIES_FORMAT or "centre0" not in meta or "config" not in meta:
        fail(f"--checkpoint {path}: the policies were saved without their config/centre0 "
             f"(format {meta.get('format')!r}); re-run experiments.stats --out")
    return w, meta


def _main(args) -> int:
    import numpy as np

    from lmnav.config import ConfigError, config_from_dict, load_config

    if args.max_steps is not None and args.max_steps < 1:
        fail(f"--max-steps: must be >= 1, got {args.max_steps}")
    check_dir_arg(args.out, "--out")
    named = load_config(args.experiment)  # validates the experiment name / file
    w, meta = load(args.checkpoint)
    if meta.get("experiment") != named.name:
        fail(f"--checkpoint {args.checkpoint}: these policies were learned on {meta.get('experiment')!r}, "
             f"not {named.name!r}")
    try:
        cfg = config_from_dict(meta["config"])
    except ConfigError as e:
        fail(f"--checkpoint {args.checkpoint}: the saved config does not load with this code ({e})")
    names, conds, seeds = list(meta["condition_names"]), list(meta["conditions"]), list(meta["seeds"])
    cond = args.condition if args.condition is not None else names[0]
    if cond not in names:
        fail(f"--condition {cond!r}: not in these policies (have: {', '.join(names)})")
    n = int(meta["seeds_per_condition"])
    if not 0 <= args.seed < n:
        fail(f"--seed {args.seed}: out of range (the policies hold seeds 0..{n - 1} of {cond})")
    lanes = [i for i, (c, s) in enumerate(zip(conds, seeds)) if c == cond and s == args.seed]
    if len(lanes) != 1 or w.shape[0] != len(conds):
        fail(f"--checkpoint {args.checkpoint}: inconsistent policies (weights {w.shape}, {len(conds)} lanes)")
    lane = lanes[0]
    weights = np.asarray(w[lane])
    if meta["diverged"][lane] or not np.isfinite(weights).all():
        fail(f"seed {args.seed} of {cond} diverged during learning (non-finite weights): nothing to replay")

    import jax

    from lmnav import experiment
    from lmnav.io import plots
    from lmnav.io.results import atomic_write_text
    from lmnav.rollout import greedy_rollout
    from lmnav.study import ROLLOUT_KEY, path_csv_text, safe_name

    batch = experiment.prepare(cfg, n, int(meta["seed"]), names)
    if weights.shape != (2, batch.static.grid.size):
        fail(f"--checkpoint {args.checkpoint}: weights of shape {weights.shape} do not fit the config's "
             f"{batch.static.grid.size} RBF units")
    from lmnav.envs.physics import DEFAULT, body_unless_default

    physics = meta.get("physics", DEFAULT)
    try:
        body = body_unless_default(batch.static, physics)
    except ConfigError as e:
        fail(f"the policies were learned with --physics {physics}, not available here ({e})")
    p = jax.tree_util.tree_map(lambda a: a[lane], batch.params)
    key = jax.random.PRNGKey(ROLLOUT_KEY if args.key is None else args.key)
    roll = greedy_rollout(batch.static, weights, np.asarray(meta["centre0"][lane], np.float32), p, key,
                          max_steps=args.max_steps, body=body)
    _, results_dir = locate(args.checkpoint)
    out = args.out if args.out is not None else results_dir / "replay"
    stem = f"replay_{safe_name(cond)}_seed{args.seed}"
    t = meta["trials"][lane]
    learned = f"converged after {t} trials" if t is not None else "did not converge within the epoch cap"
    nph = batch.static.n_phases
    pose = roll["pose"]
    length = float(np.sum(np.hypot(*np.diff(pose[:, :2], axis=0).T))) if len(pose) > 1 else 0.0
    png = plots.plot_arena(cfg, pose[:, :2], out / f"{stem}.png",
                           title=f"{cfg.name}: greedy path of {cond} seed {args.seed} "
                                 f"(reached {roll['reached']}/{nph}; {learned})")
    csv = atomic_write_text(out / f"{stem}.csv", path_csv_text(roll))
    print(f"{cfg.name} {cond} seed {args.seed} ({learned}): greedy trial of {roll['steps']} control steps, "
          f"{length:.1f} m, reached {roll['reached']} of {nph} targets"
          + (" (final goal)" if roll["reached"] >= nph else ""))
    print(f"wrote {png} and {csv}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
