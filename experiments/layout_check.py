"""Is a lane's result independent of the batch it runs in, on this device?

    python -m experiments.layout_check exp1|exp2|exp3|PATH [--steps N] [--widths 2,3,17,60,256]
                                       [--lane I] [--json FILE]

Runs lane I (default 3) of the experiment's seed batch for N control steps (default 8000) as
the first lane of a batch of 17 (the reference), then at each width W as the last lane of a
batch of W (the other lanes are other seeds), and compares the whole loop state bit for bit.
Prints one line per width (``width 60 position 59: same`` or ``differs``) and, with --json,
writes {experiment, device, jax, steps, lane, "wW_pP": bool, ...}. On the CPU the loop is
compiled for this (``lmnav._xla_cpu``); off the CPU the control step's sums have a fixed order
(``lmnav.rbf.lane_sum``). A batch of one lane is compiled differently and may differ.

Exit codes: 0 every width (other than 1) is the same; 1 some width differs; 2 bad arguments.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from experiments._cli import add_options, check_args, check_out_file, fail, parser, run_guarded

REFERENCE_WIDTH = 17


def build_parser() -> argparse.ArgumentParser:
    ap = parser("layout_check", __doc__, "experiment")
    ap.add_argument("--steps", type=int, default=8000, help="control steps per run (default 8000)")
    ap.add_argument("--widths", default="2,3,17,60,256", help="batch widths to compare (comma list)")
    ap.add_argument("--lane", type=int, default=3, help="the seed lane that is compared (default 3)")
    return add_options(ap, "json", json=dict(type=Path, help="write the result here"))


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    return run_guarded(lambda: _main(args))


def _main(args) -> int:
    check_args(args)
    check_out_file(args.json, "--json")
    try:
        widths = [int(w) for w in args.widths.split(",") if w.strip()]
    except ValueError:
        fail(f"--widths {args.widths!r}: expected a comma list of integers")
    if not widths or min(widths) < 1:
        fail("--widths: every width must be >= 1")
    from lmnav.experiment import MAX_LANES

    if max(widths) >= MAX_LANES:
        fail(f"--widths: every width must be < {MAX_LANES:,}")
    if args.steps < 1:
        fail("--steps: must be >= 1")
    pool = max(max(widths), REFERENCE_WIDTH) + 1
    if not 0 <= args.lane < pool:
        fail(f"--lane: must be in 0..{pool - 1}")

    import jax
    import numpy as np

    from lmnav import experiment
    from lmnav.config import load_config
    from lmnav.io.results import atomic_write_text

    cfg = load_config(args.experiment)
    batch = experiment.prepare(cfg, seeds=pool, conditions=[cfg.conditions[0][0]])

    def lane_state(width, pos):
        return jax.tree_util.tree_leaves(experiment.lane_after(batch, args.lane, width, pos, args.steps))

    ref = lane_state(REFERENCE_WIDTH, 0)
    out = {"experiment": cfg.name, "device": experiment.device_name(), "jax": jax.__version__,
           "steps": args.steps, "lane": args.lane, "reference": f"w{REFERENCE_WIDTH}_p0"}
    all_same = True
    for w in widths:
        got = lane_state(w, w - 1)
        same = all(np.array_equal(a, b, equal_nan=True) for a, b in zip(ref, got))
        out[f"w{w}_p{w - 1}"] = same
        all_same &= same or w == 1
        print(f"width {w} position {w - 1}: {'same' if same else 'differs'}", flush=True)
    if args.json is not None:
        atomic_write_text(args.json, json.dumps(out, indent=1) + "\n")
    return 0 if all_same else 1


if __name__ == "__main__":
    sys.exit(main())
