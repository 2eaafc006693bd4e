"""Where the MJX AMOS II control step's time goes, and what each cost lever buys.

    python -m experiments.amos_cost [--lanes 4] [--steps 20] [--repeats 5] [--variants a,b,...]
                                    [--components V1,V2] [--contacts V1,V2] [--threads N] [--json OUT]

For each variant (a set of :class:`lmnav.envs.mjx_amos.AmosGeometry` overrides, see VARIANTS) the
hexapod is built in the full Exp. 3 arena (four walls, four boxes: every contact pair), walked
for 30 control steps from the start (lanes at different u, so feet are on the ground and the
state is realistic), and then timed:

* ``step``: one control step as the study runs it (CPG, 18 servo targets, ``substeps`` x
  mjx.step), vmapped over ``--lanes`` lanes, ``--steps`` steps in one jitted fori_loop; the
  variants' loops are compiled first and then timed round-robin (``--repeats`` rounds,
  alternating), so that a loaded machine slows every variant alike; the median round is given;
* ``--components V1,V2``: for these variants, one mjx.step split into its
  parts, each timed alone on the walked state (position kinematics + inertia, collision,
  constraint rows, velocity/actuation/smooth acceleration, solver, implicit integration), the
  two ultrasonic rays and the CPG + target mapping; with the XLA cost analysis (flops, bytes)
  and the HLO op count (instructions outside fusions: a proxy of kernel launches on a GPU) of
  each part;
* ``--contacts V1,V2``: over 600-step walks from :func:`census_starts` (the Exp. 3 start at three
  u, the contact-turn starts against the west wall, two corners), the number of contacts active
  (dist < 0) per substep (max, mean, histogram) and the solver iterations actually used.

All times are us per call of all lanes together, on the machine it runs on (name it with the
numbers; a loaded CPU inflates them, the round-robin keeps the comparison fair).
"""

from __future__ import annotations

import dataclasses
import json
import os
import re
import statistics
import sys
import time

# name -> AmosGeometry overrides; "before" is the geometry of commit 1ff2c84 (the 14.3 ms study)
BEFORE = dict(walls="box", max_contact_points=-1, ls_iterations=8, iterations=5, substeps=0, solver="Newton",
              cone="pyramidal", feet_vs_obstacles="front")
_A = dict(BEFORE, walls="plane", max_contact_points=16)
VARIANTS = {
    "before": BEFORE,
    "default": {},
    "walls=plane": dict(BEFORE, walls="plane"),
    "max_contact_points=16": dict(BEFORE, max_contact_points=16),
    "ls_iterations=4": dict(BEFORE, ls_iterations=4),
    "ls_iterations=2": dict(BEFORE, ls_iterations=2),
    "iterations=2": dict(BEFORE, iterations=2),
    "iterations=1": dict(BEFORE, iterations=1),
    "substeps=5": dict(BEFORE, substeps=5),
    "feet_vs_obstacles=none": dict(BEFORE, feet_vs_obstacles="none"),
    "solver=CG": dict(BEFORE, solver="CG"),
    "cone=elliptic": dict(BEFORE, cone="elliptic"),
    "A=plane+K16": _A,
    "B=A+ls4+it2": dict(_A, ls_iterations=4, iterations=2),
    "C=A+ls4+it1": dict(_A, ls_iterations=4, iterations=1),
    "D=B+substeps5": dict(_A, ls_iterations=4, iterations=2, substeps=5),
}


def _pmap(fn, items, threads: int):
    """fn over items in a thread pool (XLA compiles release the GIL), results in order."""
    from concurrent.futures import ThreadPoolExecutor

    if threads <= 1:
        return [fn(x) for x in items]
    with ThreadPoolExecutor(threads) as ex:
        return list(ex.map(fn, items))


def _body(static, **kw):
    from lmnav.envs import mjx_amos

    return mjx_amos.make_mjx_amos_body(static, dataclasses.replace(mjx_amos.DEFAULT_GEOMETRY, **kw))


def _arena_static(config="exp3"):
    from lmnav.config import load_config
    from lmnav.params import static_from_config

    return static_from_config(load_config(config))


def hlo_ops(compiled) -> int:
    """Instructions outside fusion bodies and reduction appliers of an optimized HLO module
    (entry, while bodies/conditions, conditional branches): a proxy of the kernels a GPU launches."""
    text = compiled.as_text()
    inner = set(re.findall(r"(?:calls|to_apply)=(%[\w.\-]+)", text))
    n, skip = 0, True
    for line in text.splitlines():
        s = line.strip()
        head = re.match(r"^(ENTRY\s+)?(%[\w.\-]+)\s*\(.*\{$", s)
        if head and " = " not in s:
            skip = head.group(2) in inner
            continue
        if s == "}":
            skip = True
            continue
        if skip or " = " not in s:
            continue
        mm = re.search(r"(?<![\w\[])([a-z][a-z0-9\-_]*)\(", s.split(" = ", 1)[1])
        op = mm.group(1) if mm else ""
        if op in ("parameter", "constant", "get-tuple-element", "tuple", "bitcast", ""):
            continue
        n += 1
    return n


def _cost(compiled) -> dict:
    try:
        c = compiled.cost_analysis()
        c = c[0] if isinstance(c, (list, tuple)) else c
        return dict(flops=float(c.get("flops", 0.0)), bytes=float(c.get("bytes accessed", 0.0)))
    except Exception:  # noqa: BLE001 - the analysis is optional on some backends
        return {}


def _perturb(tree, acc):
    """Every float leaf + 1e-30 acc: the loop carry feeds each timed call, so XLA cannot hoist it."""
    import jax
    import jax.numpy as jnp

    def f(x):
        if hasattr(x, "dtype") and jnp.issubdtype(x.dtype, jnp.floating):
            return x + (1e-30 * acc).astype(x.dtype)
        return x

    return jax.tree_util.tree_map(f, tree)


def _sum_float(tree):
    import jax
    import jax.numpy as jnp

    leaves = [jnp.sum(x).astype(jnp.float32) for x in jax.tree_util.tree_leaves(tree)
              if hasattr(x, "dtype") and jnp.issubdtype(x.dtype, jnp.floating)]
    return sum(leaves) if leaves else jnp.float32(0)


def compile_loop(fn, x, steps: int):
    """fn(x) -> outputs called ``steps`` times in a fori_loop (outputs summed into the carry, the
    input perturbed by it); returns (compiled loop, compile s, compiled single call)."""
    import jax
    import jax.numpy as jnp

    def loop(x0):
        def body(_, acc):
            return acc + _sum_float(fn(_perturb(x0, acc)))
        return jax.lax.fori_loop(0, steps, body, jnp.float32(0))

    t = time.perf_counter()
    c = jax.jit(loop).lower(x).compile()
    comp = time.perf_counter() - t
    return c, comp, jax.jit(fn).lower(x).compile()


def time_loop(compiled, x, steps: int, repeats: int) -> dict:
    """us per call (median of ``repeats``), compile s, HLO ops and cost analysis of one call."""
    import jax

    c, comp, single = compiled
    jax.block_until_ready(c(x))
    ts = []
    for _ in range(repeats):
        t = time.perf_counter()
        jax.block_until_ready(c(x))
        ts.append(time.perf_counter() - t)
    return dict(us=statistics.median(ts) / steps * 1e6, compile_s=comp, hlo_ops=hlo_ops(single), **_cost(single))


def components(body, states, steps: int, repeats: int, threads: int = 1) -> dict:
    """us per call (all lanes) of each part of one mjx.step, the rays and the CPG."""
    import jax
    from mujoco.mjx._src import collision_driver, constraint, forward, smooth, solver

    from lmnav.envs import cpg as cpgmod

    m = body.model

    def pos_smooth(d):
        d = smooth.kinematics(m, d)
        d = smooth.com_pos(m, d)
        d = smooth.crb(m, d)
        d = smooth.factor_m(m, d)
        return smooth.transmission(m, d)

    def vel_act_acc(d):
        d = forward.fwd_velocity(m, d)
        d = forward.fwd_actuation(m, d)
        return forward.fwd_acceleration(m, d)

    parts = {
        "kinematics+inertia": lambda d: (lambda e: (e.xpos, e.geom_xpos, e._impl.qLD, e._impl.actuator_moment))(
            pos_smooth(d)),
        "collision": lambda d: collision_driver.collision(m, d)._impl.contact,
        "constraint rows": lambda d: constraint.make_constraint(m, d)._impl.efc_J,
        "velocity+actuation+smooth acc": lambda d: vel_act_acc(d).qacc_smooth,
        "solver": lambda d: solver.solve(m, d).qacc,
        "integrate (implicitfast)": lambda d: forward.implicit(m, d).qpos,
        "mjx.step (all)": lambda d: mjx_step(m, d),
    }

    def mjx_step(m_, d):
        from mujoco import mjx

        return mjx.step(m_, d).qpos

    data = states.data
    jobs = [(name, jax.vmap(f), data) for name, f in parts.items()]
    jobs.append(("rays (2)", jax.vmap(body.ray_lengths), states))
    jobs.append(("CPG + targets", jax.vmap(
        lambda o: body._ctrl(cpgmod.leg_targets(cpgmod.cpg_step(o), 0.1, body.geom.fti_command), 1.0)), states.cpg))
    compiled = _pmap(lambda j: (j[0], compile_loop(j[1], j[2], steps)), jobs, threads)
    return {name: time_loop(c, x, steps, repeats) for (name, c), (_, _, x) in zip(compiled, jobs)}


def step_loops(bodies: dict, lanes: int, steps: int, threads: int = 1):
    """Compiled (fn, states, us) per variant: ``steps`` vmapped control steps in one fori_loop."""
    import jax

    import jax.numpy as jnp

    us = jnp.linspace(-0.4, 0.4, lanes)

    def build(item):
        name, body = item
        s0 = jax.tree_util.tree_map(lambda x: jnp.broadcast_to(x, (lanes,) + jnp.shape(x)), body.init())
        vstep = jax.vmap(lambda s, u, b=body: b.step(s, u, 1.0, None))
        fn = jax.jit(lambda s, u, vs=vstep: jax.lax.fori_loop(0, steps, lambda _, c: vs(c, u), s))
        t = time.perf_counter()
        c = fn.lower(s0, us).compile()
        comp = time.perf_counter() - t
        print(f"  compiled {name}: {comp:.1f} s", file=sys.stderr, flush=True)
        return name, dict(fn=c, s0=s0, us=us, compile_s=comp, hlo_ops=hlo_ops(c), times=[])

    out = dict(_pmap(build, list(bodies.items()), threads))
    for L in out.values():  # walk (at least 30 control steps) to a realistic state, feet on the ground
        for _ in range(-(-30 // steps)):
            L["s0"] = jax.block_until_ready(L["fn"](L["s0"], L["us"]))
    return {n: out[n] for n in bodies}


def round_robin(loops: dict, steps: int, repeats: int) -> dict:
    """Median us per control step (all lanes) per variant, the variants timed alternately."""
    import jax

    names = list(loops)
    for r in range(repeats):
        order = names if r % 2 == 0 else names[::-1]
        for n in order:
            L = loops[n]
            t = time.perf_counter()
            jax.block_until_ready(L["fn"](L["s0"], L["us"]))
            L["times"].append(time.perf_counter() - t)
    return {n: dict(us_per_step=statistics.median(L["times"]) / steps * 1e6,
                    us_per_step_min=min(L["times"]) / steps * 1e6, compile_s=L["compile_s"], hlo_ops=L["hlo_ops"])
            for n, L in loops.items()}


def census_starts(static):
    """(x, y, heading deg, u) per census lane: the Exp. 3 start at u = -0.4, 0, 0.4; the contact-turn
    starts 0.45 m from the west wall's face at 100-165 deg (experiments.contact_turn); two corners."""
    from lmnav.envs.mjcf_arena import perimeter_walls

    faces = {n: c for c, n, _ in perimeter_walls(static.obstacles).values()}
    xw, yn, ys = faces[(1.0, 0.0)][0], faces[(0.0, -1.0)][1], faces[(0.0, 1.0)][1]
    x, y, h = static.start
    out = [(x, y, h, u) for u in (-0.4, 0.0, 0.4)]
    out += [(xw + 0.45, -3.0, hh, 0.0) for hh in (100.0, 120.0, 135.0, 150.0, 165.0)]
    out += [(xw + 0.4, yn - 0.4, 135.0, 0.0), (xw + 0.4, ys + 0.4, 225.0, 0.0)]
    return out


def contact_census(body, n: int = 600, static_name: str = "arena"):
    """Active contacts (dist < 0) and solver iterations per substep over an n-step walk per lane
    from :func:`census_starts` (start pose written into the initial qpos)."""
    import jax
    import jax.numpy as jnp
    import numpy as np
    from mujoco import mjx
    from mujoco.mjx._src import solver as S

    m = body.model

    def niter(d):
        """Solver iterations mjx.solver.solve uses on d (its loop, copied, counting; d has had
        forward's position/velocity/acceleration stages)."""
        qacc = d.qacc_smooth
        warm = S.Context.create(m, d.replace(qacc=d.qacc_warmstart), grad=False)
        smth = S.Context.create(m, d.replace(qacc=d.qacc_smooth), grad=False)
        qacc = jnp.where(warm.cost < smth.cost, d.qacc_warmstart, d.qacc_smooth)
        d = d.replace(qacc=qacc)

        def cond(ctx):
            improvement = S._rescale(m, d, ctx.prev_cost - ctx.cost)
            gradient = S._rescale(m, d, S.math.norm(ctx.grad))
            done = ctx.solver_niter >= m.opt.iterations
            done |= improvement < m.opt.tolerance
            done |= gradient < m.opt.tolerance
            return ~done

        def body_(ctx):
            ctx = S._linesearch(m, d, ctx)
            prev_grad, prev_mgrad = ctx.grad, ctx.Mgrad
            ctx = S._update_constraint(m, d, ctx)
            ctx = S._update_gradient(m, d, ctx)
            if m.opt.solver == S.SolverType.NEWTON:
                search = -ctx.Mgrad
            else:
                beta = jnp.dot(ctx.grad, ctx.Mgrad - prev_mgrad)
                beta = jnp.maximum(0, beta / jnp.maximum(1e-15, jnp.dot(prev_grad, prev_mgrad)))
                search = -ctx.Mgrad + beta * ctx.search
            return ctx.replace(search=search, solver_niter=ctx.solver_niter + 1)

        ctx = S.Context.create(m, d)
        return body_(ctx).solver_niter if m.opt.iterations == 1 else jax.lax.while_loop(cond, body_, ctx).solver_niter

    def sub(d):
        from mujoco.mjx._src import forward as F

        pre = F.fwd_acceleration(m, F.fwd_actuation(m, F.fwd_velocity(m, F.fwd_position(m, d))))
        it = niter(pre)
        d1 = mjx.step(m, d)
        c = d1._impl.contact
        active = jnp.sum(c.dist < c.includemargin)
        return d1, (active, it)

    def ctrl_step(s, u):
        from lmnav.envs import cpg as cpgmod

        o = cpgmod.cpg_step(s.cpg)
        cmd = cpgmod.leg_targets(o, u, body.geom.fti_command)
        d = s.data.replace(ctrl=body._ctrl(cmd, 1.0).astype(s.data.ctrl.dtype))
        d, act = jax.lax.scan(lambda dd, _: sub(dd), d, None, length=body.control_interval)
        return s.replace(data=d, cpg=o), act

    starts = census_starts(body.static)
    lanes = len(starts)
    z0 = body.init().data.qpos[2]

    def roll(x, y, h, u):
        s = body.init()
        q = s.data.qpos.at[0].set(x).at[1].set(y).at[2].set(z0)
        q = q.at[3].set(jnp.cos(h / 2)).at[4].set(0.0).at[5].set(0.0).at[6].set(jnp.sin(h / 2))
        s = s.replace(data=s.data.replace(qpos=q))
        return jax.lax.scan(lambda s, _: ctrl_step(s, u), s, None, length=n)

    a = np.array(starts, np.float32)
    a[:, 2] = np.radians(a[:, 2])
    final, (act, it) = jax.jit(jax.vmap(roll))(*map(jnp.asarray, a.T))
    act, it = np.asarray(act), np.asarray(it)
    per_lane = act.reshape(lanes, -1).max(axis=1)
    return dict(where=static_name, lanes=lanes, starts=starts, active_max_per_lane=per_lane.tolist(),
                control_steps=n, substeps=int(act.size),
                active_max=int(act.max()), active_mean=float(act.mean()),
                active_hist={int(k): int(v) for k, v in zip(*np.unique(act, return_counts=True))},
                solver_iterations_max=int(it.max()), solver_iterations_mean=float(it.mean()),
                solver_iterations_hist={int(k): int(v) for k, v in zip(*np.unique(it, return_counts=True))},
                contact_slots=int(final.data._impl.contact.dist.shape[-1]))


def main(argv=None) -> int:
    from experiments._cli import add_options, parser

    ap = parser("amos_cost", __doc__, epilog_from=None)
    ap.add_argument("--lanes", type=int, default=4)
    ap.add_argument("--steps", type=int, default=20)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--variants", default="before,default", help=f"comma list of {', '.join(VARIANTS)}")
    ap.add_argument("--components", default="", metavar="V1,V2", help="per-part breakdown of these variants")
    ap.add_argument("--contacts", default="", metavar="V1,V2", help="active-contact census of these variants")
    ap.add_argument("--census-steps", type=int, default=600, help="control steps per census walk")
    ap.add_argument("--threads", type=int, default=1, help="compile the variants in this many threads")
    a = add_options(ap, "json").parse_args(argv)

    from experiments._cli import fail, run_guarded, write_json_report

    def run() -> int:
        import jax

        names = [v.strip() for v in a.variants.split(",") if v.strip()]
        bad = [v for v in names if v not in VARIANTS]
        if bad or a.lanes < 1 or a.steps < 1 or a.repeats < 1:
            fail(f"--variants: unknown {bad}" if bad else "--lanes, --steps, --repeats must be >= 1")
        st = _arena_static()
        bodies = {n: _body(st, **VARIANTS[n]) for n in names}
        out = dict(device=str(jax.devices()[0]), device_kind=jax.devices()[0].device_kind, lanes=a.lanes,
                   steps=a.steps, repeats=a.repeats, loadavg=list(os.getloadavg()), variants={})
        loops = step_loops(bodies, a.lanes, a.steps, a.threads)
        res = round_robin(loops, a.steps, a.repeats)
        base = res[names[0]]["us_per_step"]
        for n in names:
            b = bodies[n]
            r = res[n]
            r.update(geometry={k: getattr(b.geom, k) for k in VARIANTS["before"]} | dict(
                substeps=b.control_interval, physics_dt=b.mj_model.opt.timestep,
                feet_vs_obstacles=b.geom.feet_vs_obstacles, solver=b.geom.solver, cone=b.geom.cone),
                contact_slots=int(loops[n]["s0"].data._impl.contact.dist.shape[-1]),
                efc_rows=int(loops[n]["s0"].data._impl.efc_J.shape[-2]))
            out["variants"][n] = r
            print(f"{n:24s} {r['us_per_step'] / 1e3:8.2f} ms per control step at {a.lanes} lanes "
                  f"(x{r['us_per_step'] / base:.2f} of {names[0]}), {r['contact_slots']} contact slots, "
                  f"{r['efc_rows']} constraint rows, {r['hlo_ops']} HLO ops, compile {r['compile_s']:.0f} s", flush=True)
        write_json_report(a.json, out)  # the timings, before the (optional) breakdowns
        if a.components:
            for n in [v.strip() for v in a.components.split(",") if v.strip() in bodies]:
                s0 = loops[n]["s0"]
                comp = components(bodies[n], s0, a.steps, a.repeats, a.threads)
                out["variants"][n]["components"] = comp
                print(f"\n{n}: one mjx.step and the per-control-step extras, {a.lanes} lanes", flush=True)
                for k, v in comp.items():
                    print(f"  {k:32s} {v['us']:9.1f} us  {v['hlo_ops']:6d} HLO ops  "
                          f"{v.get('flops', float('nan')) / 1e3:9.1f} kflop", flush=True)
        if a.contacts:
            out["contacts"] = {}
            for n in [v.strip() for v in a.contacts.split(",") if v.strip() in bodies]:
                cc = contact_census(bodies[n], a.census_steps)
                out["contacts"][n] = cc
                print(f"\n{n}: active contacts per substep max {cc['active_max']} mean {cc['active_mean']:.2f} "
                      f"of {cc['contact_slots']} slots; histogram {cc['active_hist']}; solver iterations "
                      f"max {cc['solver_iterations_max']} mean {cc['solver_iterations_mean']:.2f} "
                      f"{cc['solver_iterations_hist']}", flush=True)
        write_json_report(a.json, out)
        return 0

    return run_guarded(run)


if __name__ == "__main__":
    sys.exit(main())
