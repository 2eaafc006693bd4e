"""Ablations and the paper-vs-code variants of one experiment, every variant x seeds.

    python -m experiments.ablations exp1|exp2|exp3 [--seeds N] [--out DIR] [--only NAME ...]
                                    [--seed-range A:B]
    python -m experiments.ablations exp1 --merge DIR [DIR ...] --out DIR

Variants (each a set of config overrides; see docs/fidelity.md):
  code            the default config (the authors' code as the spec describes it)
  paper           variant=paper: the paper's text where it differs (spec §5)
  no_ico          ico.enabled=false
  no_sd           without the Subgoal-Definer input (one representation for all phases)
  eq7             Eq. 7 instead of Eq. 10 (Exp. 2 only)
  no_threshold    no 0.01 activation threshold (dense RBF evaluation)
  batch / online  the frozen batch update vs per-sample updates
  sequential      the batch update replayed in order against the weights being updated
                  (learning.replay=sequential), the third reading of the trial-end update
  ico_gate        w1 learns only while the current phase explores too
                  (ico.learn_gate=current_phase; the spec gates on the landmark's phase only)

Variants whose static settings are equal (they change only traced values, e.g. ``no_ico``) run
as one batch; a variant that changes a static setting (the grid, the exploration form, the update
mode, the threshold) is its own batched call. A variant identical to the default is left out
and named in the table (e.g. ``online`` in Exp. 1, whose default update is online).

With --out it writes ablations.md, ablations.csv, ablations.png and ablations_lanes.csv (one row
per variant x seed), rewritten after each batched call so that a stopped study keeps the groups
it finished. ``--seed-range A:B`` runs seeds A..B-1 only (the same keys as in the full
run), so a study can be spread over processes or machines; ``--merge`` combines their
ablations_lanes.csv files into the table.
"""

from __future__ import annotations

import sys
from pathlib import Path

from experiments._cli import add_options, check_args, check_out_dir, fail, load_cfg, parser, run_guarded


def variants_for(cfg) -> dict:
    sd_inputs = [i for i, inp in enumerate(cfg.inputs) if inp.signal == "subgoal"]
    out = {
        "code": [],
        "paper": ["variant=paper"],
        "no_ico": ["ico.enabled=false"],
        "no_threshold": ["learning.activation_threshold=0"],
        "batch": ["learning.update=batch"],
        "online": ["learning.update=online"],
        "sequential": ["learning.update=batch", "learning.replay=sequential"],
        "ico_gate": ["ico.learn_gate=current_phase"],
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
    ap = parser("ablations", __doc__, "experiment", "seeds", "seed",
                seeds=dict(help=f"seeds per variant (default {DEFAULT_SEEDS}); excludes --seed-range"))
    ap.add_argument("--seed-range", default=None, metavar="A:B",
                    help="run seeds A..B-1 only (the same keys as in the full run), to spread a study over processes")
    add_options(ap, "out", out=dict(help="folder for ablations.md/.csv/.png, ablations_lanes.csv and manifest.json "
                                         "(checked writable before the runs)"))
    ap.add_argument("--only", action="append", default=None, metavar="NAME",
                    help="run only this variant (repeatable; names above)")
    ap.add_argument("--merge", nargs="+", type=Path, default=None, metavar="DIR",
                    help="combine the ablations_lanes.csv of these output folders into one table (no runs; "
                         "needs --out)")
    return add_options(ap, "set", "chunk_steps", "quiet",
                       set=dict(help="override a config value for every variant, e.g. --set learning.epoch_cap=300 "
                                     "(repeatable)"),
                       chunk_steps=dict(help="control steps per jitted chunk (default 100000; progress is shown "
                                             "after each)"))


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    args.argv = list(sys.argv[1:] if argv is None else argv)
    return run_guarded(lambda: _main(args))


DEFAULT_SEEDS = 60  # per variant (issue 9: the tables are at 60 seeds per variant)
LANE_FIELDS = ("variant", "seed", "trials", "converged", "diverged", "w1", "wa_absmax", "epochs", "total_steps")


def _seed_range(args):
    if args.seed_range is None:
        return 0, args.seeds or DEFAULT_SEEDS
    try:
        a, b = (int(x) for x in args.seed_range.split(":"))
    except ValueError:
        fail(f"--seed-range {args.seed_range!r}: expected A:B with integers A < B")
    if a < 0 or b <= a:
        fail(f"--seed-range {args.seed_range!r}: expected 0 <= A < B")
    if args.seeds is not None:
        fail("--seed-range and --seeds exclude each other")
    return a, b - a


def _main(args) -> int:
    check_args(args)
    check_out_dir(args.out, "--out")  # before the runs
    from lmnav.io.results import new_run_id

    args.run_id = new_run_id()  # shared by every rewrite of this run's files (manifest.json)
    base = load_cfg(args)
    cond = base.conditions[0][0]
    if args.merge:
        if args.out is None:
            fail("--merge needs --out")
        lanes, skipped = _read_lanes(args.merge)
        return _write(args, base, cond, _rows(lanes), skipped, lanes)
    allv = variants_for(base)
    names = args.only or list(allv)
    unknown = [n for n in names if n not in allv]
    if unknown:
        fail(f"--only: unknown variant(s) {unknown} (have: {', '.join(allv)})")
    first, nseeds = _seed_range(args)
    cfgs = {n: variant_config(base, allv[n], cond) for n in names}  # validates every variant first
    def partial(lanes, skipped):  # after each batched call: the finished groups are on disk
        if args.out is not None:
            _write(args, base, cond, _rows(lanes), skipped, lanes, echo=False)

    lanes, skipped = _run_variants(args, cfgs, first, nseeds, on_group=partial)
    return _write(args, base, cond, _rows(lanes), skipped, lanes)


def _run_variants(args, cfgs, first, nseeds, on_group=None):
    """Run the variants (grouped by static settings) and return per-lane records.

    on_group(lanes so far, skipped) is called after each batched call, so an interrupted study
    keeps the groups it finished."""
    import dataclasses

    import numpy as np

    from lmnav.config import config_to_dict
    from lmnav.experiment import concat_batches, prepare, run_study
    from lmnav.io.progress import Progress
    from lmnav.params import static_from_config

    default = config_to_dict(cfgs["code"]) if "code" in cfgs else None
    skipped = {n: "code" for n in cfgs if n != "code" and default is not None and config_to_dict(cfgs[n]) == default}
    groups: dict = {}
    for n, c in cfgs.items():
        if n not in skipped:
            groups.setdefault(static_from_config(c), []).append(n)
    lanes = []
    order = {n: i for i, n in enumerate(cfgs)}
    for members in groups.values():
        parts = []
        for n in members:
            b = prepare(cfgs[n], seeds=nseeds, seed=args.seed, first_seed=first)
            parts.append(dataclasses.replace(b, conditions=[n] * len(b.conditions), condition_names=[n]))
        batch = concat_batches(parts)
        c0 = cfgs[members[0]]
        prog = Progress(c0.learning.epoch_cap, quiet=args.quiet, label=f"{'+'.join(members)}: ")
        res = run_study(c0, chunk_steps=args.chunk_steps, progress=prog, batch=batch)
        prog.close()
        wa = np.abs(res.weights[:, 1]).max(-1)
        group = dict(members=members, lanes=len(res.trials), device=res.device, wall_s=res.wall_s,
                     compile_s=res.compile_s)  # for report.html (not in ablations_lanes.csv)
        for i, n in enumerate(res.conditions):
            lanes.append(dict(variant=n, seed=res.seeds[i], trials=res.trials[i], converged=bool(res.converged[i]),
                              diverged=bool(res.diverged[i]), w1=float(res.w1[i]), wa_absmax=float(wa[i]),
                              epochs=int(res.epochs[i]), total_steps=int(res.total_steps[i]), group=group,
                              last_reached=_last_reached(res, i)))
        print(f"{'+'.join(members)}: {len(res.trials)} lanes, wall {res.wall_s:.1f} s, "
              f"compile {res.compile_s:.1f} s on {res.device}", flush=True)
        lanes.sort(key=lambda r: (order[r["variant"]], r["seed"]))
        if on_group is not None:
            on_group(lanes, skipped)
    return lanes, skipped


def _rows(lanes):
    import numpy as np

    from lmnav.io.results import summarize

    rows = []
    for n in dict.fromkeys(r["variant"] for r in lanes):
        ls = [r for r in lanes if r["variant"] == n]
        s = summarize([r["trials"] for r in ls])
        rows.append(dict(variant=n, n=s["n"], converged_fraction=s["converged"] / s["n"], mean=s["mean"],
                         sd=s["sd"], median=s["median"], min=s["min"], max=s["max"],
                         diverged=sum(r["diverged"] for r in ls), w1_mean=float(np.mean([r["w1"] for r in ls])),
                         wa_absmax_median=float(np.median([r["wa_absmax"] for r in ls]))))
    return rows


def _read_lanes(dirs):
    import csv

    from lmnav.safeio import InputError, check_file_size

    lanes, seen = [], set()
    for d in dirs:
        f = d / "ablations_lanes.csv"
        if not f.is_file():
            fail(f"--merge: {f} not found")
        try:
            check_file_size(f, 64 << 20, "--merge")
        except InputError as e:
            fail(str(e))
        with open(f, newline="", encoding="utf-8", errors="replace") as fh:
            for line, r in enumerate(csv.DictReader(fh), start=2):
                try:
                    key = (str(r["variant"]), int(r["seed"]))
                    rec = dict(variant=key[0], seed=key[1], trials=int(r["trials"]) if r["trials"] else None,
                               converged=r["converged"] == "True", diverged=r["diverged"] == "True",
                               w1=float(r["w1"]), wa_absmax=float(r["wa_absmax"]), epochs=int(r["epochs"]),
                               total_steps=int(r["total_steps"]))
                except (KeyError, TypeError, ValueError) as e:
                    fail(f"--merge: {f} line {line}: not an ablations_lanes.csv row ({type(e).__name__}: {e})")
                if key in seen:
                    fail(f"--merge: variant {key[0]} seed {key[1]} appears twice")
                seen.add(key)
                lanes.append(rec)
    lanes.sort(key=lambda r: r["seed"])
    return lanes, {}


def _last_reached(res, i):
    """Phases the lane's last test trial reached (None without a test trial)."""
    import numpy as np

    tests = np.flatnonzero(np.asarray(res.history["test"][i][: int(res.epochs[i])]))
    return int(res.history["reached"][i][tests[-1]]) if tests.size else None


def _write(args, base, cond, rows, skipped, lanes=None, echo=True) -> int:
    from lmnav.io.report import ablations_report
    from lmnav.io.results import atomic_write_text, begin_outputs, finish_outputs

    name = base.name
    md = _markdown(name, cond, rows, skipped)
    if echo:
        for r in rows:
            print(_fmt_row(r), flush=True)
        print(md)
    if args.out is not None:
        begin_outputs(args.out)  # no manifest until this rewrite is complete
        files = [atomic_write_text(args.out / "ablations.md", md)]
        hdr = list(rows[0])
        files.append(atomic_write_text(args.out / "ablations.csv", ",".join(hdr) + "\n" + "\n".join(
            ",".join("" if r[k] is None else str(r[k]) for k in hdr) for r in rows) + "\n"))
        if lanes:
            files.append(atomic_write_text(args.out / "ablations_lanes.csv", ",".join(LANE_FIELDS) + "\n" + "\n".join(
                ",".join("" if r[k] is None else str(r[k]) for k in LANE_FIELDS) for r in lanes) + "\n"))
        files.append(_bar(rows, args.out / "ablations.png", f"{name} ({cond})"))
        files.append(ablations_report(base, cond, rows, lanes or [], args.out, skipped, args.argv, args.sets,
                                      variants=variants_for(base)))
        finish_outputs(args.out, args.run_id, files, experiment=name)
    return 0


def _fmt_row(r):
    f = lambda v: "-" if v is None else f"{v:.1f}"  # noqa: E731
    return (f"{r['variant']:<13} conv {r['converged_fraction']:.2f}  trials {f(r['mean'])} ± {f(r['sd'])} "
            f"(median {f(r['median'])})  w1 {r['w1_mean']:.3f}  max|w_A| {r['wa_absmax_median']:.2f}")


def _markdown(name, cond, rows, skipped=None):
    f = lambda v: "–" if v is None else f"{v:.1f}"  # noqa: E731
    lines = [f"### {name} ({cond})", "",
             "| variant | n | converged | trials mean ± sd | median | max | mean w1 | median max abs w_A |",
             "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['variant']} | {r['n']} | {r['converged_fraction']:.0%} | {f(r['mean'])} ± {f(r['sd'])} | "
                     f"{f(r['median'])} | {r['max'] if r['max'] is not None else '–'} | {r['w1_mean']:.3f} | "
                     f"{r['wa_absmax_median']:.2f} |")
    for n, same in (skipped or {}).items():
        lines.append(f"\n`{n}` is the same configuration as `{same}` here and was not run twice.")
    return "\n".join(lines) + "\n"


def _bar(rows, path, title):
    """Mean ± sd of the converged runs per variant; each label carries the converged count, and a
    variant with no converged run has no bar but a "0/n converged" mark."""
    from lmnav.io.plots import plot_condition_bars

    return plot_condition_bars({r["variant"]: r["mean"] for r in rows}, {r["variant"]: r["sd"] for r in rows}, None,
                               path, title=title,
                               counts={r["variant"]: (round(r["converged_fraction"] * r["n"]), r["n"]) for r in rows})


if __name__ == "__main__":
    sys.exit(main())
