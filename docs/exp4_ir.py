"""The NIMM's IR rays and its contact with an obstacle: lmnav's stand-in against the authors' rebuilt
program, from the program's own log of its pose and raw IR values (docs/exp4.md, "The IR rays at
a wall").

The log (``irlog.txt``, one row per control step) comes from the rebuilt program with a few lines
added to ``sim/main.cpp``'s ``addCallback`` (written out in docs/exp4.md): trial E, stepnumber,
failure flag, the main body's centre (x, y, z) and its axis (zx, zy = the capsule's axis, the
direction of travel), the eight raw IR values ir4..ir11 (the robot's sensor channels 4-11, before
the agent's noise), the controller's side sums and their low-passes.

    python docs/exp4_ir.py check LOG [LOG ...] [--set KEY=VALUE ...] [--out CSV]
        per ray: the program's value against lmnav's ray model at the program's pose, split by
        whether the program's ray starts inside an obstacle
    python docs/exp4_ir.py contacts LOG [LOG ...] [--out CSV]
        per trial that ended by an IR failure: how far the centre is from the obstacle it pushes
        into when it stops and at the failure, the angle of incidence, the front and side rays,
        and how many steps the punishment (a low-pass > 0.5) came before the failure (> 0.8)
    python docs/exp4_ir.py lmnav --lanes 0,1,2 --steps N [--seed K] [--set KEY=VALUE ...] --out PREFIX
        lmnav's own lanes written as logs of the same format (PREFIX_lane<N>.csv), for ``contacts``
    python docs/exp4_ir.py mjx [--steps 200] [--set KEY=VALUE ...]
        the MJX NIMM and the kinematic body driven head-on into a box face: stop distance, front rays
    python docs/exp4_ir.py table LABEL=CSV [LABEL=CSV ...]
        the ``contacts`` CSVs side by side: medians per angle of incidence, walls and boxes apart
"""

from __future__ import annotations

import argparse
import csv
import math
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from exp4_authors_cpp import read_log  # noqa: E402  (the Exp. 4 docs scripts share it)

# The program's rays in the body frame (forward, left), from fourwheeledrpos.cpp with size 1:
# width 0.5, length 0.5; front origins at length/2 + width/2 - width/60 on the capsule's axis,
# +-width/10 to the side, turned +-pi/10; side origins at +-width/2 (the second one width/6 lower),
# turned pi/4 and pi/6. Channels 4-11 of the sensor bank, in lmnav's names: front right, front
# left, left 45, left 30, the two rear rays (unused), right 45, right 30 (``check`` confirms it).
CPP_CHANNELS = ("ir4", "ir5", "ir6", "ir7", "ir10", "ir11")  # ir8, ir9: the rear rays
PUNISH, FAIL = 0.5, 0.8  # IR low-pass thresholds (spec exp4 §4.7)
HEAD_ON = 10.0  # deg: a contact whose heading is within this of the face's inward normal


def body_of(overrides):
    from lmnav.config import load_config
    from lmnav.envs.physics import make_body
    from lmnav.params import static_from_config

    return make_body(static_from_config(load_config("exp4", list(overrides))), "kinematic")


def boxes(body):
    """The walls' and boxes' arrays of the NumPy oracle (lmnav.baseline_numpy), for its caster."""
    from lmnav import baseline_numpy as bn

    return bn._obstacle_arrays(body.obstacles)


def ray_hits(box, origins, dirs, ranges, inside: str):
    """(length, starts inside) of each ray (N, R) against every box: the NumPy oracle's caster
    (baseline_numpy.cast_rays, lmnav's geometry.cast_rays mirrored) over all N x R rays, ``inside``
    its rule for a ray that starts inside a box ("zero" or ODE's "exit"). origins, dirs: (N, R, 2)."""
    from lmnav import baseline_numpy as bn

    n, r = origins.shape[:2]
    ln = bn.cast_rays(box, origins.reshape(-1, 2), dirs.reshape(-1, 2), np.tile(ranges, n), inside).reshape(n, r)
    dx, dy = bn._offsets(box, origins[..., 0, None], origins[..., 1, None])  # zero inside a box
    return ln, ((dx == 0) & (dy == 0)).any(-1)


def world_rays(x, y, psi, offsets, angles):
    cp, sp = np.cos(psi)[:, None], np.sin(psi)[:, None]
    off = np.asarray(offsets, np.float64)
    ox = x[:, None] + cp * off[:, 0] - sp * off[:, 1]
    oy = y[:, None] + sp * off[:, 0] + cp * off[:, 1]
    th = psi[:, None] + np.asarray(angles, np.float64)
    return np.stack([ox, oy], -1), np.stack([np.cos(th), np.sin(th)], -1)


def cpp_layout(rays):
    """The program's ray origins (forward, left) in lmnav's ray order (lmnav's angles and ranges):
    front 0.4917 m ahead instead of the stand-in's 0.5."""
    front = 0.25 + 0.25 - 0.5 / 60
    return tuple((front, o[1]) if abs(o[0] - 0.5) < 1e-9 else tuple(o) for o in rays.offsets)


def steps_of(paths):
    cols = ["E", "stepnumber", "failure", "x", "y", "zx", "zy", *CPP_CHANNELS, "irl_lp", "irr_lp"]
    out = []
    for p in paths:
        # E counts the program's resets, which run on each of the control step's 4 simulation steps
        for e, d in enumerate(read_log(Path(p), cols).values()):
            d = dict(d)
            d["psi"] = np.arctan2(d["zy"], d["zx"])
            d["E"] = np.full(len(d["x"]), e)
            d["log"] = str(p)
            out.append(d)
    return out


def cmd_check(args) -> int:
    body = body_of(args.set)
    box, rays = boxes(body), body.rays
    ranges = np.asarray(rays.ranges, np.float64)
    models = {  # lmnav's ray order: front_right, front_left, left45, left30, right45, right30 = ir4 ir5 ir6 ir7 ir10 ir11
        "lmnav (origins 0.5, inside = 0)": (rays.offsets, "zero"),
        "program's origins, inside = 0": (cpp_layout(rays), "zero"),
        "program's origins, inside = exit (ODE)": (cpp_layout(rays), "exit"),
    }
    acc, n_steps, n_trials, n_inside = {}, 0, 0, 0
    for t in steps_of(args.logs):  # trial by trial (the arrays are steps x rays x obstacles)
        x, y, psi = t["x"], t["y"], t["psi"]
        cpp = np.stack([t[c] for c in CPP_CHANNELS], -1)
        _, inside = ray_hits(box, *world_rays(x, y, psi, cpp_layout(rays), rays.angles), ranges, "exit")
        n_steps, n_trials, n_inside = n_steps + len(x), n_trials + 1, n_inside + int(inside.sum())
        for name, (offs, rule) in models.items():
            ln, _ = ray_hits(box, *world_rays(x, y, psi, offs, rays.angles), ranges, rule)
            val = np.maximum(0.0, (ranges - ln) / ranges)
            for j, r in enumerate(rays.names):
                for where, m in (("outside", ~inside[:, j]), ("inside", inside[:, j])):
                    if not m.any():
                        continue
                    d = val[m, j] - cpp[m, j]
                    a = acc.setdefault((name, r, CPP_CHANNELS[j], where), np.zeros(6))
                    a += [m.sum(), (m & ((cpp[:, j] > 0) | (val[:, j] > 0))).sum(), cpp[m, j].sum(),
                          val[m, j].sum(), (d * d).sum(), 0.0]
                    a[5] = max(a[5], float(np.abs(d).max()))
    print(f"{n_steps} control steps of {n_trials} trials; the program's ray starts inside an obstacle in "
          f"{n_inside} ray-steps")
    rows = []
    for (name, r, ch, where), a in acc.items():
        rows.append(dict(model=name, ray=r, channel=ch, origin=where, steps=int(a[0]), seen=int(a[1]),
                         mean_cpp=a[2] / a[0], mean_lmnav=a[3] / a[0], rms=math.sqrt(a[4] / a[0]), max_abs=a[5]))
    for r in rows:
        print(f"{r['model']:<40} {r['ray']:<12} {r['channel']:<5} {r['origin']:<8} n {r['steps']:>7} "
              f"seen {r['seen']:>6}  program {r['mean_cpp']:.4f}  lmnav {r['mean_lmnav']:.4f}  "
              f"rms {r['rms']:.4f}  max {r['max_abs']:.4f}")
    _write(args.out, rows)
    return 0


def contact(box, x, y, psi):
    """Per step: distance from the centre to the nearest obstacle, the angle (deg) between the
    heading and the inward normal of that obstacle (0 = head-on), and the obstacle's index."""
    from lmnav import baseline_numpy as bn

    _, _, cs, sn = box
    dx, dy = bn._offsets(box, x[:, None], y[:, None])  # from each obstacle's closest point, its frame
    dist = np.hypot(dx, dy)
    k = dist.argmin(-1)
    i = np.arange(len(x))
    dxk, dyk, csk, snk = dx[i, k], dy[i, k], cs[k], sn[k]
    nx, ny = csk * dxk - snk * dyk, snk * dxk + csk * dyk  # outward, world
    inc = np.degrees(np.arctan2(np.sin(psi) * (-nx) - np.cos(psi) * (-ny), np.cos(psi) * (-nx) + np.sin(psi) * (-ny)))
    return dist[i, k], inc, k


def cmd_contacts(args) -> int:
    body = body_of([])
    box = boxes(body)
    rows, head_on = [], []
    for t in steps_of(args.logs):
        f = np.nonzero(t["failure"] > 0)[0]
        if not len(f):
            continue
        end = int(f[0])
        lp = np.maximum(t["irl_lp"], t["irr_lp"])
        if lp[end] <= FAIL:  # the trial ended otherwise (a subgoal phase's timeout, the goal)
            continue
        above = np.nonzero(lp[: end + 1] > PUNISH)[0]
        dist, inc, which = contact(box, t["x"], t["y"], t["psi"])
        v = np.hypot(np.diff(t["x"]), np.diff(t["y"])) / 0.04
        moving = np.nonzero(v[:end] > 0.3)[0]
        stop = int(moving[-1]) + 1 if len(moving) else 0
        if abs(inc[stop]) < HEAD_ON:
            head_on.append(dist[stop:end + 1])
        rows.append(dict(log=t["log"], trial=int(t["E"][0]), steps=end + 1,
                         punished=int(end + 1 - above[0]) if len(above) else 0,
                         stop_step=stop + 1, dist_at_stop=float(dist[stop]), dist_at_failure=float(dist[end]),
                         incidence_deg=float(inc[stop]), obstacle=int(which[stop]),
                         front_at_failure=float(t["ir4"][end] + t["ir5"][end]),
                         side_at_failure=float(t["ir6"][end] + t["ir7"][end] + t["ir10"][end] + t["ir11"][end]),
                         lp_at_failure=float(lp[end])))
    for r in rows:
        print(f"trial {r['trial']:>4}: {r['steps']:>4} steps, punished {r['punished']:>3}, stops at step "
              f"{r['stop_step']:>4} {r['dist_at_stop']:.3f} m from the face (incidence {r['incidence_deg']:+6.1f} deg), "
              f"{r['dist_at_failure']:.3f} m at the failure; front {r['front_at_failure']:.3f}, "
              f"side {r['side_at_failure']:.3f}")
    if rows:
        for k in ("punished", "dist_at_stop", "dist_at_failure", "front_at_failure"):
            a = np.array([r[k] for r in rows], float)
            q = np.percentile(a, [25, 50, 75])
            print(f"{k}: median {q[1]:.3f} (quartiles {q[0]:.3f}-{q[2]:.3f}), n {len(a)}")
    if head_on:
        d = np.concatenate(head_on)
        q = np.percentile(d, [25, 50, 75])
        r = float(body.body_radius)
        print(f"head-on contacts (|incidence| < {HEAD_ON} deg at the stop): {len(head_on)}; the centre's distance "
              f"from the face over their {len(d)} steps from the stop to the failure: median {q[1]:.4f} m "
              f"(quartiles {q[0]:.4f}-{q[2]:.4f}); body radius {r} - median = {r - q[1]:.4f} m")
    _write(args.out, rows)
    return 0


def cmd_lmnav(args) -> int:
    """lmnav's own runs (lanes of ``--seed``'s keys) written as a log of the program's format."""
    import jax
    import jax.numpy as jnp

    from lmnav import experiment, loop
    from lmnav.config import load_config
    from lmnav.envs.physics import make_body

    cfg = load_config("exp4", list(args.set))
    lanes = [int(v) for v in args.lanes.split(",")]
    b = experiment.prepare(cfg, max(lanes) + 1, args.seed, [cfg.conditions[0][0]])
    st = b.static
    body = make_body(st, "kinematic")
    step = loop.make_step(st, body)
    ranges = jnp.asarray(st.rays.ranges, jnp.float32)

    def run(key, p):
        s = loop.init_state(st, body, key, p)

        def f(s, _):
            epoch = s.task.epoch
            vals = jnp.maximum(0.0, (ranges - body.ray_lengths(s.body)) / ranges)
            s2, m = step(s, p)
            return s2, dict(E=epoch, stepnumber=s.task.stepnumber, failure=m["failure"], pose=m["pose"], ir=vals,
                            lp=s2.sensors.rays)
        return jax.lax.scan(f, s, None, length=args.steps)[1]

    sel = np.asarray(lanes)
    keys = b.keys[sel]
    params = jax.tree_util.tree_map(lambda a: a[sel], b.params)
    out = jax.device_get(jax.jit(jax.vmap(run))(keys, params))
    # lmnav's ray order front_right, front_left, left45, left30, right45, right30 -> channels 4, 5, 6, 7, 10, 11
    ch = dict(zip(CPP_CHANNELS, range(6)))
    for li, lane in enumerate(lanes):
        path = Path(f"{args.out}_lane{lane}.csv")
        with open(path, "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(["E", "stepnumber", "failure", "x", "y", "zx", "zy", *CPP_CHANNELS, "irl_lp", "irr_lp"])
            o = {k: v[li] for k, v in out.items()}
            for t in range(args.steps):
                x, y, psi = o["pose"][t]
                w.writerow([int(o["E"][t]), int(o["stepnumber"][t]), int(o["failure"][t]), f"{x:.6f}", f"{y:.6f}",
                            f"{math.cos(psi):.6f}", f"{math.sin(psi):.6f}",
                            *(f"{o['ir'][t][ch[c]]:.6f}" for c in CPP_CHANNELS),
                            f"{o['lp'][t][0]:.6f}", f"{o['lp'][t][1]:.6f}"])
        print(f"wrote {path}: {args.steps} steps, trials {int(o['E'][0])}-{int(o['E'][-1])}")
    return 0


def cmd_mjx(args) -> int:
    """The MJX NIMM (and the kinematic body) driven straight into the south face of box b3 (y = 7.5)
    at x = 26 from y = 4, heading north, u = 0: per step the centre's distance from the face and
    the two front rays' values (sensors.ray_inside of configs/exp4.yaml, exit)."""
    import jax
    import jax.numpy as jnp

    from lmnav.config import load_config
    from lmnav.envs.physics import make_body
    from lmnav.params import params_from_config, static_from_config

    cfg = load_config("exp4", ["robot.start=[26, 4, 90]", "robot.reset=null"] + list(args.set))
    st, p = static_from_config(cfg), params_from_config(cfg).env
    ranges = jnp.asarray(st.rays.ranges, jnp.float32)
    for physics in ("kinematic", "mjx"):
        body = make_body(st, physics)

        def run(s0):
            def f(s, _):
                x, y, psi = body.pose(s)
                vals = jnp.maximum(0.0, (ranges - body.ray_lengths(s)) / ranges)
                return body.step(s, jnp.float32(0.0), jnp.float32(1.0), p), jnp.stack([x, y, psi, vals[0], vals[1]])
            return jax.lax.scan(f, s0, None, length=args.steps)[1]

        out = np.asarray(jax.jit(run)(body.init()))
        gap = 7.5 - out[:, 1]
        v = np.diff(out[:, 1]) / st.dt
        top = int(np.argmax(v))
        k = top + int(np.argmax(v[top:] < 0.3)) + 1  # the first step below 0.3 m/s after full speed
        print(f"{physics:>9}: stops at step {k}, {gap[k]:.3f} m from the face; over steps {k}-{args.steps - 1}: "
              f"distance {gap[k:].min():.3f}-{gap[k:].max():.3f} m (median {np.median(gap[k:]):.3f}), "
              f"front rays {np.median(out[k:, 3]):.3f} / {np.median(out[k:, 4]):.3f} (median), "
              f"heading drift {np.degrees(out[-1, 2] - out[0, 2]):+.2f} deg")
    return 0


BINS = ((0, 10), (10, 20), (20, 30), (30, 45), (45, 60), (60, 90))


def cmd_table(args) -> int:
    """Medians per angle of incidence, walls and boxes apart, of ``contacts`` CSVs, side by side."""
    print(f"{'':<34}{'':>6}" + "".join(f"{f'{lo}-{hi} deg':>18}" for lo, hi in BINS))
    print(f"{'':<34}{'':>6}" + "".join(f"{'n pun front stop':>18}" for _ in BINS))
    for spec in args.csvs:
        label, _, path = spec.rpartition("=")
        rows = list(csv.DictReader(open(path)))
        for what, keep in (("walls", lambda r: int(r["obstacle"]) < 4), ("boxes", lambda r: int(r["obstacle"]) >= 4)):
            sel = [r for r in rows if keep(r)]
            inc = np.array([abs(float(r["incidence_deg"])) for r in sel])
            cells = []
            for lo, hi in BINS:
                m = (inc >= lo) & (inc < hi)
                if not m.any():
                    cells.append(f"{'-':>18}")
                    continue
                med = [np.median([float(r[k]) for r, ok in zip(sel, m) if ok])
                       for k in ("punished", "front_at_failure", "dist_at_stop")]
                cells.append(f"{int(m.sum()):>5} {med[0]:>3.0f} {med[1]:>4.2f} {med[2]:.3f}")
            print(f"{(label or path)[:34]:<34}{what:>6}" + "".join(cells))
    print("n: IR failures; pun: punished steps before the failure; front: the two front rays at the failure; stop:"
          " the centre's distance (m) from the face when it stops (medians)")
    return 0


def _write(path, rows):
    if not path or not rows:
        return
    with open(path, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    c = sub.add_parser("check")
    c.add_argument("logs", nargs="+")
    c.add_argument("--set", action="append", default=[])
    c.add_argument("--out")
    k = sub.add_parser("contacts")
    k.add_argument("logs", nargs="+")
    k.add_argument("--out")
    lm = sub.add_parser("lmnav")
    lm.add_argument("--lanes", default="0,1,2")
    lm.add_argument("--seed", type=int, default=0)
    lm.add_argument("--steps", type=int, default=40000)
    lm.add_argument("--set", action="append", default=[])
    lm.add_argument("--out", required=True, help="path prefix: OUT_lane<N>.csv")
    mj = sub.add_parser("mjx")
    mj.add_argument("--steps", type=int, default=200)
    mj.add_argument("--set", action="append", default=[])
    tb = sub.add_parser("table")
    tb.add_argument("csvs", nargs="+", help="LABEL=CSV (or CSV) files written by contacts --out")
    args = ap.parse_args(argv)
    return {"check": cmd_check, "contacts": cmd_contacts, "lmnav": cmd_lmnav, "mjx": cmd_mjx,
            "table": cmd_table}[args.cmd](args)


if __name__ == "__main__":
    sys.exit(main())
