"""Ablations and the paper-vs-code variants of one experiment, every variant x seeds.

    python -m experiments.ablations exp1|exp2|exp3 [--seeds N] [--out DIR] [--only NAME ...]

Variants (each a set of config overrides; see docs/fidelity.md):
  code            the default config (the authors' code as the spec describes it)
  paper           variant=paper: the paper's text where it differs (spec §5)
  no_ico          ico.enabled=false
  no_sd           without the Subgoal-Definer input (one representation for all phases)
  eq7             Eq. 7 instead of Eq. 10 (Exp. 2 only)
  no_threshold    no 0.01 activation threshold (dense RBF evaluation)
  batch / online  the frozen batch update vs per-sample updates

Variants that only change traced values share one batched call with the default; a variant that
changes a static setting (the grid, the exploration form, the threshold) is its own batched
call. Writes ablations.md, ablations.csv and ablations.png with --out.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from experiments._cli import fail, parse_sets, run_guarded


def variants_for(cfg) -> dict:
    sd_inputs = [i for i, inp in enumerate(cfg.inputs) if inp.signal == "subgoal"]
    out = {
        "code": [],
        "paper": ["variant=paper"],
        "no_ico": ["ico.enabled=false"],
        "no_threshold": ["learning.activation_threshold=0"],
        "batch": ["learning.update=batch"],
        "online": ["learning.update=online"],
    }
    if sd_inputs:
        out["no_sd"] = [f"__drop_input__={sd_inputs[0]}"]
    if cfg.exploration.form == "eq10":
        out["eq7"] = ["exploration.form=eq7"]
    return out


def variant_config(cfg, overrides, condition=None):
    """The config of one variant: the base condition's overrides baked in, then the variant's."""
    from lmnav.config import apply_overrides, config_from_dict, config_to_dict

    cond = dict(cfg.conditions)[condition or cfg.conditions[0][0]]
    d = config_to_dict(apply_overrides(cfg, [f"{k}={'true' if v is True else 'false' if v is False else v}"
                                             for k, v in cond]) if cond else cfg)
    d["conditions"], d["paper"], d["authors"] = {"default": {}}, {}, {}
    cfg = config_from_dict(d)
    drops = [int(o.split("=", 1)[1]) for o in overrides if o.startswith("__drop_input__=")]
    rest = [o for o in overrides if not o.startswith("__drop_input__=")]
    if drops:
        d = config_to_dict(cfg)
        d["inputs"] = [inp for i, inp in enumerate(d["inputs"]) if i not in drops]
        cfg = config_from_dict(d)
    return apply_overrides(cfg, rest) if rest else cfg


def build_parser():
    ap = argparse.ArgumentParser(prog="python -m experiments.ablations", description=__doc__.split("\n\n")[0])
    ap.add_argument("experiment")
    ap.add_argument("--seeds", type=int, default=None, help="seeds per variant (default: the config's)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, default=None)
    ap.add_argument("--only", action="append", default=None, help="run only these variants (repeatable)")
    ap.add_argument("--set", dest="sets", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--chunk-steps", type=int, default=100_000)
    ap.add_argument("--quiet", action="store_true")
    return ap


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    return run_guarded(lambda: _main(args))


def _main(args) -> int:
    import numpy as np

    from lmnav.config import load_config
    from lmnav.experiment import run_study
    from lmnav.io.progress import Progress
    from lmnav.io.results import atomic_write_text, summarize

    if args.seeds is not None and args.seeds < 1:
        fail("--seeds: must be >= 1")
    base = load_config(args.experiment, parse_sets(args.sets))
    allv = variants_for(base)
    names = args.only or list(allv)
    unknown = [n for n in names if n not in allv]
    if unknown:
        fail(f"--only: unknown variant(s) {unknown} (have: {', '.join(allv)})")
    cond = base.conditions[0][0]
    cfgs = {n: variant_config(base, allv[n], cond) for n in names}  # validates every variant first
    rows = []
    for n in names:
        c = cfgs[n]
        prog = Progress(c.learning.epoch_cap, quiet=args.quiet, label=f"{n}: ")
        res = run_study(c, seeds=args.seeds, seed=args.seed, chunk_steps=args.chunk_steps, progress=prog)
        prog.close()
        s = summarize(res.trials)
        rows.append(dict(variant=n, n=s["n"], converged_fraction=s["converged"] / s["n"], mean=s["mean"],
                         sd=s["sd"], median=s["median"], w1_mean=float(np.mean(res.w1)),
                         wa_absmax_median=float(np.median(np.abs(res.weights[:, 1]).max(-1))),
                         wall_s=res.wall_s))
        print(_fmt_row(rows[-1]), flush=True)
    md = _markdown(base.name, cond, rows)
    print(md)
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        atomic_write_text(args.out / "ablations.md", md)
        hdr = list(rows[0])
        atomic_write_text(args.out / "ablations.csv",
                          ",".join(hdr) + "\n" + "\n".join(",".join("" if r[k] is None else str(r[k]) for k in hdr)
                                                           for r in rows) + "\n")
        _bar(rows, args.out / "ablations.png", f"{base.name} ({cond})")
    return 0


def _fmt_row(r):
    f = lambda v: "-" if v is None else f"{v:.1f}"  # noqa: E731
    return (f"{r['variant']:<13} conv {r['converged_fraction']:.2f}  trials {f(r['mean'])} ± {f(r['sd'])} "
            f"(median {f(r['median'])})  w1 {r['w1_mean']:.3f}  max|w_A| {r['wa_absmax_median']:.2f}")


def _markdown(name, cond, rows):
    f = lambda v: "–" if v is None else f"{v:.1f}"  # noqa: E731
    lines = [f"### {name} ({cond})", "", "| variant | converged | trials mean ± sd | median | mean w1 | median max abs w_A |",
             "|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['variant']} | {r['converged_fraction']:.0%} | {f(r['mean'])} ± {f(r['sd'])} | "
                     f"{f(r['median'])} | {r['w1_mean']:.3f} | {r['wa_absmax_median']:.2f} |")
    return "\n".join(lines) + "\n"


def _bar(rows, path, title):
    from lmnav.io.plots import plot_condition_bars

    plot_condition_bars({r["variant"]: r["mean"] or 0.0 for r in rows}, {r["variant"]: r["sd"] or 0.0 for r in rows},
                        None, path, title=title)


if __name__ == "__main__":
    sys.exit(main())
