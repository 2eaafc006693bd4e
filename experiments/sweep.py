"""Hyperparameter sweep of one experiment: every (configuration, seed) pair in one batched call.

    python -m experiments.sweep exp1 --grid exploration.zeta=0.1:1.0:5 --grid ico.mu=0.1:0.9:5 \\
        --seeds 16 --out DIR [--condition with_ico] [--set KEY=VALUE ...] [--quiet]
    python -m experiments.sweep exp1 --sample 40 --range zeta=0.1:1.0 --range mu=0.1:0.9 --out DIR

--grid KEY=START:STOP:NUM (inclusive linspace) or KEY=V1,V2,... (repeatable: the cartesian
product); short names zeta, mu, eta, lambda, predictive_range, reflex_range. Only traced
parameters can be swept; static settings (e.g. --set learning.epoch_cap=300) are fixed for the
whole sweep with --set. The lanes are sharded over all local devices (--devices N: the first N).

Writes DIR/sweep.csv (one row per configuration), DIR/sweep_seeds.csv (one row per seed),
DIR/sweep.json (table, per-seed results, metadata: device, wall, compile, lane-steps/s) and, for
a grid of two or more keys, heatmaps of mean trials to convergence and of the converged fraction
for each pair of keys (averaged over the other keys). Bad arguments: one message, exit code 2,
nothing written.
"""

from __future__ import annotations

import argparse
import itertools
import sys

from experiments._cli import add_options, check_args, check_out_dir, fail, load_cfg, parse_sets, parser, run_guarded


def build_parser() -> argparse.ArgumentParser:
    ap = parser("sweep", __doc__, "experiment", epilog_from=2)
    ap.add_argument("--grid", action="append", default=[], metavar="KEY=SPEC",
                    help="a grid axis: KEY=START:STOP:NUM or KEY=V1,V2,... (repeatable)")
    ap.add_argument("--sample", type=int, default=None, metavar="N",
                    help="instead of a grid: N configurations drawn uniformly from the --range boxes")
    ap.add_argument("--range", dest="ranges", action="append", default=[], metavar="KEY=LO:HI",
                    help="with --sample: the range of a key (repeatable)")
    ap.add_argument("--sample-seed", type=int, default=0, help="PRNG seed of --sample (default 0)")
    add_options(ap, "seeds", "seed", "condition", "set", "out", "devices", "chunk_steps",
                seeds=dict(help="seeds per configuration (default: the config's)"),
                condition=dict(help="sweep only this condition (repeatable; default: every condition of the config)"),
                set=dict(help="override a config value for the whole sweep (static ones too), repeatable"),
                out=dict(help="directory for sweep.csv, sweep.json, heatmaps"))
    ap.add_argument("--no-compact", action="store_true", help="keep finished lanes in the batch")
    return add_options(ap, "no_figures", "quiet", "progress_every", no_figures=dict(help="with --out: skip the heatmaps"))


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    args.argv = list(sys.argv[1:] if argv is None else argv)
    return run_guarded(lambda: _main(args))


def _spec(args):
    from lmnav import sweep as sw

    if args.sample is not None:
        if args.grid:
            fail("--grid and --sample exclude each other")
        if args.sample < 1:
            fail("--sample: must be >= 1")
        if not args.ranges:
            fail("--sample needs at least one --range KEY=LO:HI")
        ranges = {}
        for r in args.ranges:
            if "=" not in r:
                fail(f"--range {r!r}: expected KEY=LO:HI")
            k, v = r.split("=", 1)
            kk = sw.resolve_key(k)
            if kk in ranges:
                fail(f"--range: {kk} given twice")
            ranges[kk] = v
        return sw.sample(args.sample, ranges, args.sample_seed)
    if args.ranges:
        fail("--range needs --sample N")
    if not args.grid:
        fail("give at least one --grid KEY=START:STOP:NUM (or --sample N with --range)")
    return sw.grid(*args.grid)


def _short(key: str) -> str:
    return key.split(".")[-1]


def _main(args) -> int:
    import jax

    from lmnav import sweep as sw
    from lmnav.config import config_to_dict
    from lmnav.io.progress import Progress
    from lmnav.io.results import atomic_write_text, begin_outputs, dumps_json, finish_outputs, new_run_id
    from lmnav.safeio import out_file

    check_args(args)
    check_out_dir(args.out, "--out")
    cfg = load_cfg(args)
    spec = _spec(args)
    pl = sw.plan(cfg, spec, args.seeds, args.seed, args.condition)  # every check before any work
    if args.devices is not None:
        if not 1 <= args.devices <= jax.device_count():
            fail(f"--devices: must be between 1 and {jax.device_count()} (available), got {args.devices}")
    n_conf = pl.n_configs
    swept = set(pl.keys)
    for ov in parse_sets(args.sets):
        if ov.split("=", 1)[0].strip() in swept:
            print(f"note: --set {ov} is overridden by the sweep of {ov.split('=', 1)[0].strip()}", file=sys.stderr)
    if not args.quiet:
        print(f"{cfg.name}: {n_conf} configurations x {pl.seeds} seeds = {pl.n_lanes} lanes "
              f"({', '.join(pl.keys)}; conditions {', '.join(dict.fromkeys(pl.conditions))})", file=sys.stderr)
    prog = Progress(cfg.learning.epoch_cap, quiet=args.quiet, every_s=args.progress_every, label="sweep ")
    try:
        res = sw.sweep(cfg, pl, chunk_steps=args.chunk_steps, progress=prog, devices=args.devices,
                       compact=not args.no_compact)
    finally:
        prog.close()

    import pandas as pd

    with pd.option_context("display.max_rows", 500, "display.width", 200, "display.max_columns", 50):
        cols = ["condition", *res.keys, "n", "converged_fraction", "mean", "sd", "median", "w1_mean", "diverged"]
        print(res.table[cols].to_string(index=False, float_format=lambda v: f"{v:.4g}"))
    print(f"{res.lanes} lanes on {res.device}: wall {res.wall_s:.1f} s (run) + {res.compile_s:.1f} s (compile), "
          f"{res.lane_steps_per_s:,.0f} lane-steps/s")
    if args.out is None or jax.process_index() != 0:  # multi-host: process 0 writes
        return 0
    out = begin_outputs(args.out)  # no manifest until every file of this run is written
    run_id = new_run_id()
    files = [atomic_write_text(out / "sweep.csv", res.table.to_csv(index=False)),
             atomic_write_text(out / "sweep_seeds.csv", res.per_seed.to_csv(index=False))]
    payload = res.to_json()
    payload["metadata"]["argv"] = args.argv
    payload["metadata"]["sets"] = list(args.sets)
    payload["metadata"]["run_id"] = run_id
    payload["config"] = config_to_dict(cfg)
    files.append(atomic_write_text(out / "sweep.json", dumps_json(payload)))
    if not args.no_figures and res.kind == "grid" and len(res.keys) >= 2:
        conds = list(dict.fromkeys(res.conditions))
        for a, b in itertools.combinations(res.keys, 2):
            for c in conds:
                suffix = f"_{c}" if len(conds) > 1 else ""
                for value, name in (("mean", "trials"), ("converged_fraction", "converged")):
                    path = out_file(out, f"heatmap_{name}_{_short(a)}_{_short(b)}{suffix}.png")
                    files.append(sw.plot_heatmap(res, a, b, value, path, condition=c))
    from lmnav.io.report import sweep_report

    files.append(sweep_report(cfg, res, out, args.argv, args.sets))
    files.append(finish_outputs(out, run_id, files, experiment=cfg.name))
    print(f"wrote {', '.join(str(f) for f in files)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
