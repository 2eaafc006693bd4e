"""Benchmark of the batched control step, against a Python loop of single-seed runs and NumPy.

    python -m experiments.bench [exp1|exp2|exp3] [--lanes 1,60,512,4096] [--steps N]
                                [--seeds-stats N] [--skip-stats] [--json OUT]

Measures, with compile time kept apart from run time:

* the batched control step (``runner.Executor(static).chunk`` on an ``experiment.prepare``
  batch) at each lane count: latency (us per batched step) and throughput (lane-steps/s) over a
  fixed number of steps, with the epoch cap raised so that no lane can finish inside the window;
  plus the compiled chunk's HLO size (lines, instructions, fusions) and XLA's cost analysis;
* baseline (a): the single-seed jitted chunk (``loop.make_chunk``, the body of ``loop.make_run``)
  called in a Python loop over the seeds of one batch, against the vmapped batch of the same seeds;
* baseline (b): the NumPy step of ``lmnav.baseline_numpy`` for one seed (us per step), against
  the batched step per lane-step;
* the wall time of the full statistics call ``experiment.run_study(cfg)`` (minutes on a CPU:
  ``--skip-stats`` leaves it out).

The table goes to stdout; ``--json OUT`` writes every number with the device, the CPU model and
the load average (shared machines make timings noisy: rerun the baseline on the same machine).
Runs unchanged on CPU and GPU (JAX picks the default backend).
"""

from __future__ import annotations

import math
import os
import platform
import re
import sys
import time


def _cpu_model() -> str:
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.lower().startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def _hlo_stats(compiled) -> dict:
    out: dict = {}
    try:
        txt = compiled.as_text()
        lines = txt.splitlines()
        out["hlo_lines"] = len(lines)
        out["hlo_instructions"] = sum(1 for ln in lines if re.match(r"\s*(ROOT\s+)?%?[\w.\-]+ = ", ln))
        out["hlo_fusions"] = len(re.findall(r" fusion\(", txt))
        out["hlo_computations"] = sum(1 for ln in lines if re.match(r"^(ENTRY\s+)?%?[\w.\-]+ .*\{\s*$", ln))
    except Exception as e:  # pragma: no cover - backend without HLO text
        out["hlo_error"] = repr(e)
    try:
        ca = compiled.cost_analysis()
        if isinstance(ca, (list, tuple)):
            ca = ca[0] if ca else {}
        if ca:
            out["cost_flops"] = float(ca.get("flops", float("nan")))
            out["cost_bytes_accessed"] = float(ca.get("bytes accessed", float("nan")))
            out["cost_transcendentals"] = float(ca.get("transcendentals", float("nan")))
    except Exception as e:  # pragma: no cover
        out["cost_error"] = repr(e)
    return out


def _timed(fn, repeats: int):
    ts = []
    out = None
    for _ in range(repeats):
        t = time.perf_counter()
        out = fn()
        ts.append(time.perf_counter() - t)
    return out, ts


def bench_cfg(name: str, sets: list[str], steps: int):
    from lmnav.config import load_config

    cfg = load_config(name, sets)
    # the epoch cap sizes the history (part of the per-step cost), so it stays the config's unless
    # the window could end more trials than that (trials of >= 10 steps); bench_batch reports any
    # lane that finished anyway
    cap = max(cfg.learning.epoch_cap, cfg.learning.first_epoch + steps // 10 + 2)
    if cap != cfg.learning.epoch_cap:
        cfg = load_config(name, list(sets) + [f"learning.epoch_cap={cap}"])
    return cfg


def lanes_batch(cfg, lanes: int):
    import jax

    from lmnav import experiment

    ncond = len(cfg.conditions)
    b = experiment.prepare(cfg, seeds=max(1, math.ceil(lanes / ncond)))
    take = lambda a: a[:lanes]  # noqa: E731
    return b.static, jax.tree_util.tree_map(take, b.params), b.keys[:lanes]


def bench_batch(cfg, lanes: int, steps: int, repeats: int, warmup: int, physics: str = "kinematic",
                devices=None) -> dict:
    """The batched chunk at ``lanes`` lanes, sharded over ``runner.study_devices(lanes, devices)``
    devices (as ``run_study`` shards a study)."""
    import jax
    import numpy as np

    from lmnav import loop, runner
    from lmnav.envs.physics import DEFAULT, make_body

    static, params, keys = lanes_batch(cfg, lanes)
    n_dev = runner.study_devices(lanes, devices, layout_independent=physics == DEFAULT)
    ex = runner.executor(static, n_dev, make_body(static, physics))  # a body given: a fresh (uncached) executor
    keys, params = ex.place(keys), ex.place(params)
    t = time.perf_counter()
    s0 = jax.block_until_ready(ex.init(keys, params))
    init_s = time.perf_counter() - t
    k = ex.put_repl(np.asarray(steps, np.int32))
    w = ex.put_repl(np.asarray(warmup, np.int32))
    t = time.perf_counter()
    compiled = ex.compile(ex.chunk.lower(s0, params, k))  # the runner's options (GPU: command buffers)
    compile_s = time.perf_counter() - t
    if warmup:
        s0 = jax.block_until_ready(compiled(s0, params, w))
    s1, ts = _timed(lambda: jax.block_until_ready(compiled(s0, params, k)), repeats)
    done = int(loop.is_done(static, s1).sum())
    adv = jax.device_get(s1.task.total_steps - s0.task.total_steps)
    best = min(ts)
    res = dict(lanes=lanes, devices=ex.n, steps=steps, warmup=warmup, init_s=init_s, compile_s=compile_s, run_s=ts,
               run_s_best=best, us_per_step=best / steps * 1e6, lane_steps_per_s=lanes * steps / best,
               lanes_finished=done, steps_advanced_min=int(adv.min()), steps_advanced_max=int(adv.max()),
               trial_starts_in_window=int(jax.device_get(s1.task.epoch - s0.task.epoch).sum()))
    res.update(_hlo_stats(compiled))
    if "cost_flops" in res:  # XLA counts a while body once: about one batched step
        res["cost_flops_per_lane_step"] = res["cost_flops"] / lanes
        res["cost_bytes_per_lane_step"] = res["cost_bytes_accessed"] / lanes
    return res


def bench_loop(cfg, lanes: int, steps: int, batch_run_s: float | None, repeats: int,
               physics: str = "kinematic") -> dict:
    """Baseline (a): the single-seed jitted chunk in a Python loop over the batch's seeds."""
    import jax
    import jax.numpy as jnp

    from lmnav import _xla_cpu, loop
    from lmnav.envs.physics import make_body

    static, params, keys = lanes_batch(cfg, lanes)
    body = make_body(static, physics)
    init1 = jax.jit(lambda key, p: loop.init_state(static, body, key, p))
    chunk1 = jax.jit(loop.make_chunk(static, body))
    ps = [jax.tree_util.tree_map(lambda a, i=i: a[i], params) for i in range(lanes)]
    states = [init1(keys[i], ps[i]) for i in range(lanes)]
    jax.block_until_ready(states)
    k = jnp.asarray(steps, jnp.int32)
    t = time.perf_counter()
    compiled = _xla_cpu.compile(chunk1.lower(states[0], ps[0], k))
    compile_s = time.perf_counter() - t

    def run_all():
        outs = [compiled(states[i], ps[i], k) for i in range(lanes)]
        return jax.block_until_ready(outs)

    _, ts = _timed(run_all, repeats)
    best = min(ts)
    res = dict(lanes=lanes, steps=steps, compile_s=compile_s, run_s=ts, run_s_best=best,
               us_per_seed_step=best / (lanes * steps) * 1e6, lane_steps_per_s=lanes * steps / best)
    if batch_run_s:
        res["batch_run_s"] = batch_run_s
        res["speedup_batch_vs_loop"] = best / batch_run_s
    return res


def bench_numpy(cfg, steps: int) -> dict:
    """Baseline (b): the NumPy step for one seed (NumPy randomness), us per step."""
    import jax
    import numpy as np

    from lmnav import loop
    from lmnav.baseline_numpy import NumpyAgent

    static, params, keys = lanes_batch(cfg, 1)
    p0 = jax.tree_util.tree_map(lambda a: a[0], params)
    s0 = loop.init_state(static, loop.make_body(static), keys[0], p0)
    agent = NumpyAgent.from_jax_state(static, p0, s0)
    rng = np.random.default_rng(0)
    for _ in range(min(50, steps)):
        agent.step_numpy_rng(rng)
    t = time.perf_counter()
    for _ in range(steps):
        agent.step_numpy_rng(rng)
    dt = time.perf_counter() - t
    return dict(steps=steps, run_s=dt, us_per_step=dt / steps * 1e6, lane_steps_per_s=steps / dt,
                trial_starts=agent.epoch - static.first_epoch)


def bench_mjx_breakdown(cfg, lanes: int, steps: int, repeats: int) -> list[dict]:
    """Where an MJX control step's time goes: the physics alone (substeps x mjx.step), the rays,
    one mjx.step, and the physics with fewer solver iterations / contact slots. us per call of
    ``lanes`` lanes, each timed over ``steps`` calls in one jitted fori_loop."""
    import dataclasses

    import jax
    import jax.numpy as jnp

    from lmnav import _xla_cpu
    from lmnav.envs import physics as phys_mod

    static, params, keys = lanes_batch(cfg, lanes)
    robot = phys_mod.mjx_robot(static.kind)
    base, make = robot.defaults, robot.make
    variants = [("default", {}), ("iterations=1", dict(iterations=1)), ("ls_iterations=2", dict(ls_iterations=2))]
    if hasattr(base, "max_contact_points"):
        variants.append(("max_contact_points=4", dict(max_contact_points=4)))
    def timed(fn, state):
        """us per call of fn: (state, acc) -> (state, acc), ``steps`` calls in one fori_loop."""
        def loop(s0):
            return jax.lax.fori_loop(0, steps, lambda _, c: fn(*c), (s0, jnp.zeros((), jnp.float32)))
        f = jax.jit(loop)
        t = time.perf_counter()
        c = _xla_cpu.compile(f.lower(state))
        comp = time.perf_counter() - t
        jax.block_until_ready(c(state))
        _, ts = _timed(lambda: jax.block_until_ready(c(state)), repeats)
        return min(ts) / steps * 1e6, comp

    out = []
    for name, kw in variants:
        body = make(static, dataclasses.replace(base, **kw)) if kw else phys_mod.make_body(static, "mjx")
        s0 = jax.vmap(body.init)(keys)
        rec = dict(variant=name, lanes=lanes, substeps=int(getattr(body, "n_substeps", None) or getattr(body, "control_interval", 1)))
        vstep = jax.vmap(lambda s: body.step(s, 0.1, 1.0))
        rec["physics_us"], rec["compile_s"] = timed(lambda s, acc: (vstep(s), acc), s0)
        if name == "default":
            data = s0.data if hasattr(s0, "data") else s0
            rec["contact_slots"] = int(data.contact.dist.shape[-1]) if hasattr(data, "contact") else None
            def rays(s, acc):  # the pose moves with acc, so XLA cannot hoist the casts out of the loop
                d = s.data if hasattr(s, "data") else s
                d = d.replace(qpos=d.qpos + 1e-12 * acc)
                s = s.replace(data=d) if hasattr(s, "data") else d
                return s, acc + jnp.sum(jax.vmap(body.ray_lengths)(s))

            rec["rays_us"], _ = timed(rays, s0)
            from mujoco import mjx

            def one(s, acc):
                if hasattr(s, "data"):
                    return s.replace(data=jax.vmap(lambda d: mjx.step(body.model, d))(s.data)), acc
                return jax.vmap(lambda d: mjx.step(body.model, d))(s), acc

            rec["mjx_step_us"], _ = timed(one, s0)
        out.append(rec)
        print(f"  mjx {name}: {rec['physics_us']:.0f} us per physics control step at {lanes} lanes",
              file=sys.stderr, flush=True)
    return out


def bench_stats(name: str, sets: list[str], seeds: int | None, physics: str = "kinematic", devices=None) -> dict:
    from lmnav import experiment
    from lmnav.config import load_config

    cfg = load_config(name, sets)
    t = time.perf_counter()
    res = experiment.run_study(cfg, seeds=seeds, physics=physics, devices=devices)
    total = time.perf_counter() - t
    import numpy as np

    return dict(seeds_per_condition=seeds or cfg.seeds, lanes=len(res.conditions), total_s=total,
                wall_s=res.wall_s, compile_s=res.compile_s, converged=int(np.sum(res.converged)),
                total_steps_max=int(np.max(res.total_steps)), total_steps_sum=int(np.sum(res.total_steps)),
                widths_compiled=res.extra.get("widths_compiled"), device=res.device)


def env_info() -> dict:
    import jax
    import numpy as np

    d = jax.devices()[0]
    env = dict(device=str(d), device_kind=getattr(d, "device_kind", d.platform), platform=d.platform,
               device_count=jax.device_count(), cpu_model=_cpu_model(), cpu_count=os.cpu_count(),
               jax=jax.__version__, numpy=np.__version__, python=platform.python_version())
    from lmnav.learner import window_kernel

    env["pallas_window"] = window_kernel.enabled()  # the agent's default (experiments.latency sets its own)
    try:
        env["loadavg"] = list(os.getloadavg())
    except OSError:
        pass
    return env


def _fmt(x, nd=1):
    if x is None:
        return "-"
    if isinstance(x, float):
        if x != 0 and (abs(x) >= 1e6 or abs(x) < 1e-2):
            return f"{x:.3g}"
        return f"{x:.{nd}f}"
    return str(x)


def print_table(out: dict):
    env = out["env"]
    print(f"\n== {out['experiment']} ({out['args'].get('physics', 'kinematic')}) on {env['device']} ({env['device_kind']}); CPU {env['cpu_model']} "
          f"x{env['cpu_count']}; load {env.get('loadavg')}")
    hdr = ("lanes", "compile s", "us/step", "lane-steps/s", "x NumPy/lane", "HLO lines", "instr", "fusions",
           "flops/lane-step", "bytes/lane-step")
    rows = []
    npus = out.get("numpy", {}).get("us_per_step")
    for r in out["batch"]:
        sp = npus * r["lanes"] / r["us_per_step"] if npus else None
        rows.append((r["lanes"], _fmt(r["compile_s"]), _fmt(r["us_per_step"]), f"{r['lane_steps_per_s']:.3g}",
                     _fmt(sp), r.get("hlo_lines"), r.get("hlo_instructions"), r.get("hlo_fusions"),
                     _fmt(r.get("cost_flops_per_lane_step"), 0), _fmt(r.get("cost_bytes_per_lane_step"), 0)))
    w = [max(len(str(h)), *(len(str(rw[i])) for rw in rows)) for i, h in enumerate(hdr)]
    print("  ".join(str(h).rjust(w[i]) for i, h in enumerate(hdr)))
    for rw in rows:
        print("  ".join(str(c).rjust(w[i]) for i, c in enumerate(rw)))
    for r in out["batch"]:
        if r["lanes_finished"]:
            print(f"  warning: {r['lanes_finished']} of {r['lanes']} lanes finished inside the window")
    if "loop" in out:
        a = out["loop"]
        print(f"(a) Python loop over {a['lanes']} single-seed jitted chunks, {a['steps']} steps each: "
              f"{a['run_s_best']:.3f} s ({a['us_per_seed_step']:.1f} us/seed-step, compile {a['compile_s']:.1f} s)"
              + (f"; vmapped batch {a['batch_run_s']:.3f} s -> speed-up x{a['speedup_batch_vs_loop']:.1f}"
                 if "speedup_batch_vs_loop" in a else ""))
    if "numpy" in out:
        b = out["numpy"]
        print(f"(b) NumPy step, one seed: {b['us_per_step']:.1f} us/step ({b['lane_steps_per_s']:.3g} lane-steps/s)")
    if "stats" in out:
        s = out["stats"]
        print(f"statistics call run_study ({s['lanes']} lanes): {s['total_s']:.1f} s total "
              f"(compile {s['compile_s']:.1f} s, run {s['wall_s']:.1f} s), {s['converged']} converged")
    for r in out.get("mjx_breakdown", []):
        extra = ""
        if "mjx_step_us" in r:
            extra = (f"; one mjx.step {r['mjx_step_us']:.0f} us, rays {r['rays_us']:.0f} us, "
                     f"{r['contact_slots']} contact slots")
        print(f"MJX physics, {r['variant']}: {r['physics_us']:.0f} us per control step ({r['substeps']} substeps) "
              f"at {r['lanes']} lanes{extra}")
    print("(flops/bytes: XLA cost analysis of the compiled chunk, whose while body it counts once)")


def main(argv=None) -> int:
    from experiments._cli import add_options, parser

    ap = parser("bench", __doc__, "experiment", epilog_from=None,
                experiment=dict(nargs="?", default="exp1", help="config name or path (default exp1)"))
    ap.add_argument("--lanes", default="1,60,512,4096", help="comma-separated lane counts")
    ap.add_argument("--steps", type=int, default=1000, help="control steps per timed batch call")
    ap.add_argument("--repeats", type=int, default=3, help="timed calls per lane count (best is reported)")
    ap.add_argument("--warmup", type=int, default=0,
                    help="untimed steps before the window (0: time the first steps of a run)")
    ap.add_argument("--loop-lanes", type=int, default=None,
                    help="seeds of baseline (a) (default: the config's conditions x seeds)")
    ap.add_argument("--loop-steps", type=int, default=None, help="steps per seed of baseline (a) (default --steps)")
    ap.add_argument("--numpy-steps", type=int, default=None, help="steps of baseline (b) (default min(--steps, 2000))")
    ap.add_argument("--seeds-stats", type=int, default=None, help="seeds per condition of the statistics call")
    ap.add_argument("--skip-stats", action="store_true", help="leave out the full statistics call")
    ap.add_argument("--skip-loop", action="store_true", help="leave out baseline (a)")
    ap.add_argument("--skip-numpy", action="store_true", help="leave out baseline (b)")
    add_options(ap, "set", "physics", "devices",
                devices=dict(help="shard the timed batches and the statistics call over at most N devices (default: "
                                  "all, as a study shards: at least 2 lanes a device; 1: one device)"))
    ap.add_argument("--mjx-breakdown", type=int, default=None, metavar="LANES",
                    help="with --physics mjx: time the physics step's parts and solver variants at LANES lanes")
    args = add_options(ap, "json").parse_args(argv)

    from experiments._cli import (check_args, check_lane_count, check_out_file, parse_sets, run_guarded,
                                  write_json_report)

    def run() -> int:
        from experiments._cli import fail
        from lmnav.config import load_config

        try:
            lanes = [int(x) for x in args.lanes.split(",") if x.strip()]
        except ValueError:
            fail(f"--lanes {args.lanes!r}: expected comma-separated integers")
        if not lanes or min(lanes) < 1 or args.steps < 1:
            fail("--lanes and --steps must be positive")
        check_args(args)
        check_out_file(args.json, "--json")  # before the benchmark, not after it
        sets = parse_sets(args.sets)
        base = load_config(args.experiment, sets)
        cfg = bench_cfg(args.experiment, sets, args.steps + args.warmup)
        check_lane_count(cfg, max(lanes + [args.loop_lanes or 1]), "--lanes")
        out = dict(experiment=base.name, args=vars(args), env=env_info(), batch=[])
        for n in lanes:
            r = bench_batch(cfg, n, args.steps, args.repeats, args.warmup, args.physics, args.devices)
            out["batch"].append(r)
            print(f"  lanes {n} ({r['devices']} device{'s' if r['devices'] > 1 else ''}): compile {r['compile_s']:.1f} s, {r['us_per_step']:.1f} us/step, "
                  f"{r['lane_steps_per_s']:.3g} lane-steps/s", file=sys.stderr, flush=True)
        if args.mjx_breakdown:
            if args.physics != "mjx":
                fail("--mjx-breakdown needs --physics mjx")
            out["mjx_breakdown"] = bench_mjx_breakdown(cfg, args.mjx_breakdown, args.steps, args.repeats)
        if not args.skip_numpy and args.physics == "kinematic":
            out["numpy"] = bench_numpy(cfg, args.numpy_steps or min(args.steps, 2000))
            for r in out["batch"]:
                r["speedup_vs_numpy_per_lane_step"] = out["numpy"]["us_per_step"] * r["lanes"] / r["us_per_step"]
        if not args.skip_loop:
            nl = args.loop_lanes or len(base.conditions) * base.seeds
            ls = args.loop_steps or args.steps
            batch = next((r for r in out["batch"] if r["lanes"] == nl and r["steps"] == ls and not args.warmup), None)
            if batch is None:
                batch = bench_batch(cfg, nl, ls, args.repeats, 0, args.physics, 1)
                out["loop_batch"] = batch
            out["loop"] = bench_loop(cfg, nl, ls, batch["run_s_best"], max(1, min(args.repeats, 2)), args.physics)
        if not args.skip_stats:
            print("  statistics call (run_study) ...", file=sys.stderr, flush=True)
            out["stats"] = bench_stats(args.experiment, sets, args.seeds_stats, args.physics, args.devices)
        print_table(out)
        write_json_report(args.json, out)
        return 0

    return run_guarded(run)


if __name__ == "__main__":
    sys.exit(main())
