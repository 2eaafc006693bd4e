"""Per-step latency of the batched control loop: compile-option and unroll variants, compared
back to back in one process, with a profile of where a step's time goes.

    python -m experiments.latency exp2 [--physics mjx] [--lanes 60] [--steps 300] [--rounds 3]
                                  [--variants default,cb_while,...] [--unroll 1,2,4]
                                  [--profile VARIANT[:UNROLL],...] [--dump DIR] [--json OUT]

Every (variant, unroll) pair is compiled from the same lowered chunk (the unroll factor changes
the graph, so one lowering per factor); the timed calls alternate between the pairs round by
round (a loaded machine then slows all of them alike) and the best round is reported. Each pair's
final state is compared bit for bit with the first pair's (``same_state``): a compile option or
an unroll factor must not change a lane's numbers. ``repeatable`` compares a pair's first two
calls (the same executable on the same input): False means the device itself is not run-to-run
exact there (e.g. atomic scatter-adds on a GPU), so a False ``same_state`` says nothing of the
option.

Variants are named sets of XLA compile options (:data:`VARIANTS`); on the CPU ``default`` is
``lmnav._xla_cpu``'s. ``--profile`` runs one pair under ``jax.profiler`` and reads the trace:
device kernels per control step, their busy time, and the gaps between them (launch overhead).
"""

from __future__ import annotations

import glob
import os
import sys
import time

from lmnav._xla_gpu import COMMAND_BUFFER_TYPES as CB_WHILE  # the types of lmnav's CANDIDATE

# XLA:GPU command-buffer (CUDA graph) settings, as explicit lists of command types
VARIANTS = {
    "default": {},
    "cb_off": {"xla_gpu_enable_command_buffer": ""},
    "cb_while": {"xla_gpu_enable_command_buffer": CB_WHILE},
    "cb_while_min1": {"xla_gpu_enable_command_buffer": CB_WHILE, "xla_gpu_graph_min_graph_size": 1},
    "cb_all_min1": {"xla_gpu_enable_command_buffer": "FUSION,CUBLAS,CUBLASLT,CUSTOM_CALL,CUDNN,DYNAMIC_SLICE_FUSION,"
                                                     "WHILE,CONDITIONAL", "xla_gpu_graph_min_graph_size": 1},
    "cb_while_conc": {"xla_gpu_enable_command_buffer": CB_WHILE, "xla_gpu_graph_min_graph_size": 1,
                      "xla_gpu_graph_enable_concurrent_region": True},
    # GPU run-to-run determinism (atomic scatter-adds and the like replaced by deterministic kernels)
    "det_ops": {"xla_gpu_deterministic_ops": True},
    "det_excl": {"xla_gpu_exclude_nondeterministic_ops": True},
    "cpu_plain": None,  # CPU: a plain compile (no lmnav._xla_cpu options)
    "block": {},  # default options, the step traced scatter-free (lmnav.learner.agent.SCATTER_WINDOW = False)
    "pallas": {},  # default options, the step traced with the Pallas window kernels (agent.PALLAS = True)
    "pallas_cb": {"xla_gpu_enable_command_buffer": CB_WHILE, "xla_gpu_graph_min_graph_size": 1},  # pallas + cb_while_min1
    # CPU: lmnav._xla_cpu's options plus one more (thunk scheduling / threading levers)
    "cpu_eigen1": {"xla_cpu_multi_thread_eigen": False},
    "cpu_noconc": {"xla_cpu_enable_concurrency_optimized_scheduler": False},
    "cpu_nounroll": {"xla_cpu_disable_loop_unrolling": True},
    "cpu_smallwhile": {"xla_cpu_small_while_loop_byte_threshold": 1 << 20},
}
STEP_VARIANTS = ("block", "pallas", "pallas_cb")  # variants that change the traced step, not the compile options
CPU_ONLY = ("cpu_eigen1", "cpu_noconc", "cpu_nounroll", "cpu_smallwhile")


def _compile(lowered, name: str, profiling: bool = False):
    import jax

    from lmnav import _xla_cpu

    if jax.default_backend() == "cpu":
        if name == "cpu_plain":
            return lowered.compile()
        if name in CPU_ONLY:
            return lowered.compile(compiler_options={**_xla_cpu.CPU_COMPILE_OPTIONS, **VARIANTS[name]})
        if name not in ("default", "block", "pallas"):
            raise SystemExit(f"variant {name}: GPU only")
        return _xla_cpu.compile(lowered)
    if name in CPU_ONLY:
        raise SystemExit(f"variant {name}: CPU only")
    opts = dict(VARIANTS[name] or {})
    if profiling and opts:
        opts["xla_enable_command_buffers_during_profiling"] = True
    return lowered.compile(compiler_options=opts) if opts else lowered.compile()


def _lower_chunk(static, body, unroll: int, s0, params, k, variant: str = "default"):
    """The batched chunk lowered at ``unroll``, the step traced as ``variant`` asks: ``block``
    with the scatter-free window update, ``pallas`` with the Pallas window kernels
    (:data:`STEP_VARIANTS`); any other variant is the default step."""
    import jax

    from lmnav import loop
    from lmnav.learner import agent as agent_mod

    old = agent_mod.SCATTER_WINDOW, agent_mod.PALLAS
    agent_mod.SCATTER_WINDOW = old[0] and variant != "block"
    agent_mod.PALLAS = variant.startswith("pallas")  # the other variants: the XLA window, on every backend
    try:
        return jax.jit(loop.make_batch(static, body, unroll=unroll)[1]).lower(s0, params, k)
    finally:
        agent_mod.SCATTER_WINDOW, agent_mod.PALLAS = old


def _fusions(compiled) -> dict:
    import re

    txt = compiled.as_text()
    return dict(fusions=len(re.findall(r" fusion\(", txt)), whiles=txt.count(" while("),
                conditionals=txt.count(" conditional("), scatters=len(re.findall(r" scatter\(", txt)),
                custom_calls=txt.count(" custom-call("), body_copies=step_body_copies(txt))


def step_body_copies(hlo_text: str) -> int:
    """``copy`` instructions in the control-step body of an optimised HLO module: the body of the
    inner ``while`` of :func:`lmnav.nested_loop.advance` (the second level of loops below the
    entry; loops that XLA:CPU makes of scatters sit below it and are not counted). These are
    loop-carried buffers that XLA's copy insertion duplicates on every iteration (a value moved to
    another tuple slot, or read after its slot was overwritten in place); on a GPU each one is a
    ``memcpy32_post`` kernel. With ``unroll`` K the body holds K steps."""
    import re

    comps, cur, entry = {}, None, None
    for line in hlo_text.splitlines():
        m = re.match(r"^(ENTRY )?(%?[\w.\-]+) ", line)
        if m and line.rstrip().endswith("{"):
            cur = m.group(2).lstrip("%")
            comps[cur] = []
            entry = cur if m.group(1) else entry
        elif cur is not None:
            comps[cur].append(line)

    def loops_below(name, seen=()):  # while bodies reached from ``name`` without entering a while
        out, lines = [], comps.get(name, [])
        for ln in lines:
            if " while(" in ln:
                out += re.findall(r"body=%?([\w.\-]+)", ln)
            else:
                for c in re.findall(r"(?:calls|to_apply|true_computation|false_computation)=%?([\w.\-]+)", ln) + [
                        x.strip().lstrip("%") for g in re.findall(r"branch_computations=\{([^}]*)\}", ln)
                        for x in g.split(",")]:
                    if c not in seen:
                        out += loops_below(c, seen + (name,))
        return out

    inner = {b for outer in set(loops_below(entry)) for b in loops_below(outer)} if entry else set()
    return sum(sum(1 for ln in comps.get(b, []) if re.search(r"\s=\s\S+ copy\(", ln)) for b in inner)


def _profile(compiled, s0, p, k, steps: int, outdir: str) -> dict:
    """Run ``compiled`` under jax.profiler and summarise the device trace per control step."""
    import jax

    jax.profiler.start_trace(outdir)
    jax.block_until_ready(compiled(s0, p, k))
    jax.profiler.stop_trace()
    files = sorted(glob.glob(os.path.join(outdir, "**", "*.xplane.pb"), recursive=True), key=os.path.getmtime)
    if not files:
        return dict(error="no trace written")
    from jax.profiler import ProfileData

    pd = ProfileData.from_file(files[-1])
    out = dict(trace=files[-1], planes=[])
    for plane in pd.planes:
        if not plane.name.startswith("/device:"):
            continue
        for line in plane.lines:
            ev = [(e.start_ns, e.duration_ns, e.name) for e in line.events]
            if not ev:
                continue
            ev.sort()
            busy = sum(d for _, d, _ in ev)
            span = ev[-1][0] + ev[-1][1] - ev[0][0]
            gaps = [b[0] - (a[0] + a[1]) for a, b in zip(ev, ev[1:])]
            names: dict = {}
            for _, d, n in ev:
                c = names.setdefault(n, [0, 0])
                c[0] += 1
                c[1] += d
            top = sorted(names.items(), key=lambda kv: -kv[1][1])[:25]
            gs = sorted(gaps)
            out["planes"].append(dict(
                plane=plane.name, line=line.name, events=len(ev), events_per_step=len(ev) / steps,
                busy_us_per_step=busy / steps / 1e3, span_us_per_step=span / steps / 1e3,
                gap_median_us=(gs[len(gs) // 2] / 1e3) if gs else None,
                gap_p90_us=(gs[int(0.9 * len(gs))] / 1e3) if gs else None,
                top=[dict(name=n[:90], count=c, per_step=c / steps, us_per_step=t / steps / 1e3) for n, (c, t) in top]))
    return out


def main(argv=None) -> int:
    from experiments._cli import add_options, parser

    ap = parser("latency", __doc__, "experiment", "physics", epilog_from=None)
    ap.add_argument("--lanes", type=int, default=60)
    ap.add_argument("--steps", type=int, default=300, help="control steps per timed call")
    ap.add_argument("--rounds", type=int, default=3, help="timed calls per pair (alternating)")
    ap.add_argument("--variants", default="default")
    ap.add_argument("--unroll", default="1")
    ap.add_argument("--profile", default=None, metavar="VARIANT[:UNROLL],...")
    ap.add_argument("--profile-steps", type=int, default=50)
    ap.add_argument("--dump", default=None, metavar="DIR", help="write each pair's optimised HLO here")
    args = add_options(ap, "set", "json").parse_args(argv)

    from experiments._cli import fail, parse_sets, run_guarded, write_json_report

    def run() -> int:
        import jax
        import jax.numpy as jnp
        import numpy as np

        from experiments import bench
        from lmnav import loop
        from lmnav.envs.physics import make_body

        names = [v for v in args.variants.split(",") if v]
        unknown = [v for v in names if v not in VARIANTS]
        if unknown:
            fail(f"--variants: unknown {unknown} (have: {', '.join(VARIANTS)})")
        unrolls = [int(u) for u in args.unroll.split(",") if u]
        cfg = bench.bench_cfg(args.experiment, parse_sets(args.sets), args.steps * (args.rounds + 2) + args.profile_steps)
        static, params, keys = bench.lanes_batch(cfg, args.lanes)
        body = make_body(static, args.physics)
        k = jnp.asarray(args.steps, jnp.int32)
        pairs, s0, out_err = {}, None, []
        for u in unrolls:
            if s0 is None:
                s0 = jax.block_until_ready(jax.jit(loop.make_batch(static, body)[0])(keys, params))
            t = time.perf_counter()
            lowered = _lower_chunk(static, body, u, s0, params, k)
            lower_s = time.perf_counter() - t
            for v in names:
                lowered_v = _lower_chunk(static, body, u, s0, params, k, v) if v in STEP_VARIANTS else lowered
                t = time.perf_counter()
                try:
                    c = _compile(lowered_v, v)
                except Exception as e:  # an option this jaxlib does not know: report, go on
                    print(f"  {v} unroll {u}: compile failed: {' '.join(str(e).split())[:300]}", file=sys.stderr)
                    out_err.append(dict(variant=v, unroll=u, error=" ".join(str(e).split())[:600]))
                    continue
                rec = dict(variant=v, unroll=u, lower_s=lower_s, compile_s=time.perf_counter() - t, run_s=[])
                rec.update(_fusions(c))
                if args.dump:
                    os.makedirs(args.dump, exist_ok=True)
                    with open(os.path.join(args.dump, f"{args.experiment}_{args.physics}_{v}_u{u}.hlo.txt"), "w") as f:
                        f.write(c.as_text())
                pairs[(v, u)] = (c, rec)
                print(f"  compiled {v} unroll {u}: {rec['compile_s']:.1f} s, {rec['fusions']} fusions",
                      file=sys.stderr, flush=True)
        ref, own = None, {}
        for r in range(args.rounds + 1):  # round 0: warm-up (first call, allocations)
            for key, (c, rec) in pairs.items():
                t = time.perf_counter()
                s1 = jax.block_until_ready(c(s0, params, k))
                dt = time.perf_counter() - t
                if r <= 1:
                    leaves = [np.asarray(x) for x in jax.tree_util.tree_leaves(s1)]
                if r == 0:
                    own[key] = leaves
                    if ref is None:
                        ref = leaves
                    rec["same_state"] = all(np.array_equal(a, b, equal_nan=True) for a, b in zip(ref, leaves))
                    rec["steps_advanced"] = int(np.asarray(s1.task.total_steps - s0.task.total_steps).max())
                    rec["trial_starts"] = int(np.asarray(s1.task.epoch - s0.task.epoch).sum())
                else:
                    rec["run_s"].append(dt)
                if r == 1:  # the same executable on the same input again: is the device run-to-run exact?
                    rec["repeatable"] = all(np.array_equal(a, b, equal_nan=True) for a, b in zip(own.pop(key), leaves))
        out = dict(experiment=args.experiment, physics=args.physics, lanes=args.lanes, steps=args.steps,
                   env=bench.env_info(), xla_flags=os.environ.get("XLA_FLAGS", ""), pairs=[],
                   failed=out_err)
        for (c, rec) in pairs.values():
            rec["us_per_step"] = min(rec["run_s"]) / args.steps * 1e6
            rec["us_per_step_median"] = float(np.median(rec["run_s"])) / args.steps * 1e6
            out["pairs"].append(rec)
        out["profiles"] = []
        for spec in [x for x in (args.profile or "").split(",") if x]:
            v, _, u = spec.partition(":")
            u = int(u or unrolls[0])
            kp = jnp.asarray(args.profile_steps, jnp.int32)
            lowered_p = _lower_chunk(static, body, u, s0, params, kp, v)  # as timed above
            c = _compile(lowered_p, v, profiling=True)
            jax.block_until_ready(c(s0, params, kp))
            outdir = os.path.join("/tmp", f"trace_{v}_u{u}_{os.getpid()}")
            out["profiles"].append(dict(variant=v, unroll=u, steps=args.profile_steps,
                                        **_profile(c, s0, params, kp, args.profile_steps, outdir)))
        print(f"\n== {args.experiment} ({args.physics}), {args.lanes} lanes, {args.steps} steps, on "
              f"{out['env']['device_kind']}; load {out['env'].get('loadavg')}")
        print(f"{'variant':>16} {'unroll':>6} {'us/step':>9} {'median':>9} {'fusions':>7} {'whiles':>6} "
              f"{'conds':>5} {'copies':>6} {'compile s':>9} same repeatable")
        for r in out["pairs"]:
            print(f"{r['variant']:>16} {r['unroll']:>6} {r['us_per_step']:>9.1f} {r['us_per_step_median']:>9.1f} "
                  f"{r['fusions']:>7} {r['whiles']:>6} {r['conditionals']:>5} {r['body_copies']:>6} {r['compile_s']:>9.1f} {r['same_state']} {r.get('repeatable')}")
        for prof in out["profiles"]:
            for pl in prof.get("planes", []):
                print(f"profile {prof['variant']}:{prof['unroll']} {pl['plane']} / {pl['line']}: "
                      f"{pl['events_per_step']:.1f} events/step, busy {pl['busy_us_per_step']:.1f} us/step, span "
                      f"{pl['span_us_per_step']:.1f} us/step, gap median {pl['gap_median_us']} us, p90 {pl['gap_p90_us']}")
                for t in pl["top"][:12]:
                    print(f"    {t['per_step']:6.2f}/step {t['us_per_step']:8.2f} us/step  {t['name']}")
        write_json_report(args.json, out)
        return 0

    return run_guarded(run)


if __name__ == "__main__":
    sys.exit(main())
