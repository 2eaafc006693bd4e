"""Replay a learned policy: one greedy trial (actor only, no exploration, no ICO) of a saved seed.

    python -m experiments.replay exp2 --checkpoint DIR [--seed I] [--condition C] [--out OUTDIR]
                                 [--animate PATH.gif] [--physics mjx --video PATH.gif|.mp4]

DIR is the --out directory of ``python -m experiments.stats`` (or its ``policies`` subdirectory).
The config saved with the policies (every --set of the study applied) fixes the arena, the
robot and the parameters; the experiment named on the command line must be the one they were
learned on. Writes ``replay_<condition>_seed<I>.png`` (the arena with the path) and ``.csv``
(step, x, y, psi, u, sd per control step) to OUTDIR (default: DIR/replay) and prints a summary.

--animate PATH.gif: the learning of that seed as a GIF, one frame per test trial (E = 0, 10, 20,
...): the lane is re-run with its per-trial weights recorded (bitwise the study's run where the
policies carry its width schedule) and the weights of each test trial are driven greedily from the
start; each frame names the trial and the targets reached. --physics mjx runs the greedy trial on
the MuJoCo MJX robot (NIMM or AMOS II) instead of the body the policy was learned with; --video
PATH (.gif, or .mp4 with an ffmpeg on PATH) renders it with MuJoCo's offscreen renderer
(MUJOCO_GL=egl on a GPU machine, osmesa on a CPU one: apt-get install -y libosmesa6) and writes
PATH's first frame as PATH.png (also --video-frame N: that frame).

Exit codes: 0 done; 2 bad arguments, missing/corrupt policies, seed or condition out of range,
wrong experiment, a seed whose learning diverged (one line on stderr).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from experiments._cli import add_options, check_args, check_out_dir, fail, parser, run_guarded
from lmnav.safeio import safe_name


def build_parser() -> argparse.ArgumentParser:
    ap = parser("replay", __doc__, "experiment",
                experiment=dict(help="the experiment the policies were learned on (exp1, exp2, exp3 or a YAML path)"))
    ap.add_argument("--checkpoint", type=Path, required=True, metavar="DIR",
                    help="the --out directory of experiments.stats, or its policies/ subdirectory")
    add_options(ap, "seed", "condition", "out", seed=dict(help="seed to replay (default 0)"),
                condition=dict(action="store", help="condition (default: the first one)"),
                out=dict(help="output directory (default: DIR/replay)"))
    ap.add_argument("--max-steps", type=int, default=None, help="cap on the control steps of the trial")
    ap.add_argument("--key", type=int, default=None,
                    help="PRNG seed of the sensor/motor noise (default: the one of the stats figures)")
    ap.add_argument("--animate", type=Path, default=None, metavar="PATH.gif",
                    help="write the learning of this seed (greedy path at every test trial) as a GIF")
    add_options(ap, "physics", physics=dict(default=None, help="body of the greedy trial (default: the one the "
                                                                "policies were learned with)"))
    ap.add_argument("--video", type=Path, default=None, metavar="PATH",
                    help="with --physics mjx: render the greedy trial (.gif, or .mp4 with ffmpeg)")
    ap.add_argument("--video-size", default="480x360", metavar="WxH", help="video frame size (default 480x360)")
    ap.add_argument("--video-fps", type=float, default=10.0, help="video frames per second of simulated time "
                                                                  "(default 10: one frame per 0.1 s)")
    ap.add_argument("--video-frame", type=int, default=None, metavar="N",
                    help="save frame N of the video as PNG (default: a frame one third into the trial)")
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
    bad = _bad_meta(meta)
    if bad:
        fail(f"--checkpoint {path}: the policies' metadata is corrupt ({bad})")
    return w, meta


def _check_same_run(path, results_dir: Path, meta) -> None:
    """With a manifest.json (experiments.stats writes it last), the policies must be the files of
    that run: a kill -9 during a later write cannot pass another run's policies off as these."""
    from lmnav.io.results import MANIFEST_FILE, verify_outputs

    if not (results_dir / MANIFEST_FILE).is_file():
        return
    run_id, problems = verify_outputs(results_dir)
    pol = [p for p in problems if p.startswith("policies/")]
    if pol or (run_id and meta.get("run_id") and meta["run_id"] != run_id):
        fail(f"--checkpoint {path}: the policies are not those of the run recorded in "
             f"{results_dir / MANIFEST_FILE} ({pol[0] if pol else 'run id ' + str(meta['run_id'])}); "
             "the folder mixes two runs")


def _bad_meta(meta) -> str:
    """'' when every metadata field replay uses is plain data of the right type and length (the
    saved config itself is validated by config_from_dict, whose number parser runs no code)."""
    from lmnav.envs.physics import BACKENDS, DEFAULT

    def lst(k, ok):
        v = meta.get(k)
        return isinstance(v, list) and all(ok(x) for x in v)

    is_int = lambda x: isinstance(x, int) and not isinstance(x, bool)  # noqa: E731
    checks = [
        ("experiment", isinstance(meta.get("experiment"), str)), ("config", isinstance(meta.get("config"), dict)),
        ("physics", meta.get("physics", DEFAULT) in BACKENDS),
        ("seed", is_int(meta.get("seed"))), ("seeds_per_condition", is_int(meta.get("seeds_per_condition"))
                                               and meta["seeds_per_condition"] >= 1),
        ("condition_names", lst("condition_names", lambda x: isinstance(x, str)) and meta["condition_names"]),
        ("conditions", lst("conditions", lambda x: isinstance(x, str))), ("seeds", lst("seeds", is_int)),
        ("trials", lst("trials", lambda x: x is None or is_int(x))), ("diverged", lst("diverged", lambda x: isinstance(x, bool))),
        ("centre0", lst("centre0", lambda x: isinstance(x, list))),
    ]
    for k, ok in checks:
        if not ok:
            return f"field {k!r}"
    n = len(meta["conditions"])
    for k in ("seeds", "trials", "diverged", "centre0"):
        if len(meta[k]) != n:
            return f"field {k!r} has {len(meta[k])} entries for {n} lanes"
    return ""


def _main(args) -> int:
    import numpy as np

    from lmnav.config import ConfigError, config_from_dict, load_config

    if args.max_steps is not None and args.max_steps < 1:
        fail(f"--max-steps: must be >= 1, got {args.max_steps}")
    check_args(args)
    from experiments._media import check_media_args

    check_media_args(args)
    named = load_config(args.experiment)  # validates the experiment name / file
    w, meta = load(args.checkpoint)
    _, results_dir = locate(args.checkpoint)
    out = args.out if args.out is not None else results_dir / "replay"
    check_out_dir(out, "--out")  # before the rollout
    _check_same_run(args.checkpoint, results_dir, meta)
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
    from lmnav.safeio import out_file
    from lmnav.study import ROLLOUT_KEY, path_csv_text

    batch = experiment.prepare(cfg, n, int(meta["seed"]), names)
    if weights.shape != (2, batch.static.grid.size):
        fail(f"--checkpoint {args.checkpoint}: weights of shape {weights.shape} do not fit the config's "
             f"{batch.static.grid.size} RBF units")
    from lmnav.envs.physics import DEFAULT, body_unless_default

    physics = args.physics or meta.get("physics", DEFAULT)
    try:
        body = body_unless_default(batch.static, physics)
    except ConfigError as e:
        fail(f"the policies were learned with --physics {physics}, not available here ({e})")
    p = jax.tree_util.tree_map(lambda a: a[lane], batch.params)
    key = jax.random.PRNGKey(ROLLOUT_KEY if args.key is None else args.key)
    try:
        c0 = np.asarray(meta["centre0"][lane], np.float32)
    except (TypeError, ValueError):
        fail(f"--checkpoint {args.checkpoint}: the policies' metadata is corrupt (centre0 of lane {lane})")
    from experiments._media import qpos_of

    roll = greedy_rollout(batch.static, weights, c0, p, key,
                          max_steps=args.max_steps, body=body, record=qpos_of if args.video else None)
    stem = f"replay_{safe_name(cond)}_seed{args.seed}"
    t = meta["trials"][lane]
    learned = f"converged after {t} trials" if t is not None else "did not converge within the epoch cap"
    nph = batch.static.n_phases
    pose = roll["pose"]
    length = float(np.sum(np.hypot(*np.diff(pose[:, :2], axis=0).T))) if len(pose) > 1 else 0.0
    png = plots.plot_arena(cfg, pose[:, :2], out_file(out, f"{stem}.png"),
                           title=f"{cfg.name}: greedy path of {cond} seed {args.seed} "
                                 f"(reached {roll['reached']}/{nph}; {learned})")
    csv = atomic_write_text(out_file(out, f"{stem}.csv"), path_csv_text(roll))
    print(f"{cfg.name} {cond} seed {args.seed} ({learned}): greedy trial of {roll['steps']} control steps, "
          f"{length:.1f} m, reached {roll['reached']} of {nph} targets"
          + (" (final goal)" if roll["reached"] >= nph else ""))
    print(f"wrote {png} and {csv}")
    from experiments._media import animate_and_video

    animate_and_video(args, cfg, meta, batch, lane, weights, key, body, physics, roll, f"{cfg.name} {cond} seed {args.seed}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
