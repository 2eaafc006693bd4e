"""Measure how the MJX robots turn when they walk/drive obliquely into a wall (robot.contact_turn_rate).

    python -m experiments.contact_turn exp3|exp2 [--headings 100,110,...] [--steps N] [--json OUT]

The robot starts near the arena's west wall (inner face x = x_min) heading into it at several
angles, with u = 0, and is stepped with ``--physics mjx``. Once in contact the rigid-body robot
turns to face the wall instead of sliding along it. The script fits the kinematic stand-in's
contact model psi' = c sin(phi) (phi the angle from the heading to the inward wall normal): the
kinematic body is run from the same starts for a grid of c (one vmapped call per start) and c
minimises the squared heading difference to MJX over each run up to the step where the MJX
heading first comes within 5 deg of the wall normal. It prints the fit and the headings of MJX,
the plain slide and the fitted contact turn. Runs on the CPU in about a minute (MJX compile included).
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

from experiments._cli import add_options, check_args, check_out_file, fail, parser, run_guarded, write_json_report

# per robot: start offset from the wall (m), y of the start (m), control steps, default headings
SETUPS = {"amos": (0.45, -3.0, 600), "nimm": (0.8, -20.0, 200)}
HEADINGS = (100, 105, 110, 120, 135, 150, 165)


def build_parser():
    ap = parser("contact_turn", __doc__, "experiment", epilog_from=None,
                experiment=dict(help="exp3 (AMOS) or exp2 (NIMM): whose robot and arena"))
    ap.add_argument("--headings", default=",".join(map(str, HEADINGS)), help="start headings (deg, CCW from +x)")
    ap.add_argument("--steps", type=int, default=None, help="control steps per run (default: AMOS 600, NIMM 200)")
    return add_options(ap, "json", "geometry", json=dict(type=Path),
                       geometry=dict(help="exp3: override an AmosGeometry field of the MJX hexapod (repeatable)"))


def trajectory(cfg, physics: str, steps: int, geometry=()):
    """(steps, 3) array of (x, y, psi) from the config's start pose, u = 0, motors on
    (``geometry``: AmosGeometry KEY=VALUE overrides for the MJX AMOS body)."""
    import jax
    import jax.numpy as jnp
    import numpy as np

    from lmnav import experiment
    from lmnav.envs import physics as phys
    from lmnav.params import params_from_config

    b = experiment.prepare(cfg, seeds=1)
    robot = phys.mjx_robot(b.static.kind) if geometry and physics == "mjx" else None
    if robot is not None and robot.geometry is not None:
        body = robot.make(b.static, robot.geometry(geometry))
    else:
        body = phys.make_body(b.static, physics)
    p = params_from_config(cfg).env  # the body reads the environment's parameters

    def run(s0):
        def f(s, _):
            x, y, psi = body.pose(s)
            return body.step(s, jnp.float32(0.0), jnp.float32(1.0), p), jnp.stack([x, y, psi])
        return jax.lax.scan(f, s0, None, length=steps)[1]

    tr = np.asarray(jax.jit(run)(body.init(jax.random.PRNGKey(0))), np.float64)
    tr[:, 2] = np.unwrap(tr[:, 2])
    return tr


def kinematic_headings(cfg, steps: int, rates):
    """(len(rates), steps) headings of the kinematic body from the config's start, u = 0, with
    robot.contact_turn_rate = each of ``rates`` (one vmapped call)."""
    import dataclasses

    import jax
    import jax.numpy as jnp
    import numpy as np

    from lmnav.config import apply_overrides
    from lmnav.loop import make_body
    from lmnav.params import params_from_config, static_from_config

    cfg = apply_overrides(cfg, ["robot.contact_turn_rate=1.0", "robot.collision=slide"])
    body, p = make_body(static_from_config(cfg)), params_from_config(cfg).env

    def run(rate):
        q = dataclasses.replace(p, contact_turn_rate=rate)

        def f(s, _):
            return body.step(s, jnp.float32(0.0), jnp.float32(1.0), q), body.pose(s)[2]
        return jax.lax.scan(f, body.init(), None, length=steps)[1]

    return np.unwrap(np.asarray(jax.jit(jax.vmap(run))(jnp.asarray(rates, jnp.float32)), np.float64), axis=-1)


def fit_rate(cfgs, mjx_psi, steps: int):
    """c (rad/s) for which the kinematic body's headings best match the MJX ones (least squares
    over every run, each up to the step where the MJX heading first comes within 5 deg of the wall
    normal), and the rms heading error (deg)."""
    import numpy as np

    grid = np.arange(0.0, 2.0001, 0.005)
    err, n = np.zeros(len(grid)), 0
    for cfg, psi in zip(cfgs, mjx_psi):
        near = np.nonzero(psi > math.pi - math.radians(5))[0]
        end = int(near[0]) + 1 if len(near) else steps
        kin = kinematic_headings(cfg, steps, grid)[:, :end]
        err += np.sum((kin - psi[None, :end]) ** 2, axis=1)
        n += end
    k = int(np.argmin(err))
    return float(grid[k]), math.degrees(math.sqrt(err[k] / max(n, 1)))


def _main(args) -> int:
    from lmnav.config import apply_overrides, load_config

    check_args(args)
    check_out_file(args.json, "--json")
    base = load_config(args.experiment)
    kind = base.robot.kind
    off, y0, steps = SETUPS[kind]
    steps = args.steps or steps
    if steps < 10:
        fail("--steps: must be >= 10")
    try:
        headings = [float(h) for h in args.headings.split(",") if h.strip()]
    except ValueError:
        fail(f"--headings {args.headings!r}: expected comma-separated degrees")
    if not headings or any(not 90.0 < h < 270.0 for h in headings):
        fail("--headings: each must point into the west wall (90 < heading < 270 deg)")
    if args.geometry:
        from lmnav.envs.physics import mjx_robot

        robot = mjx_robot(kind)
        if robot.geometry is None:
            fail("--geometry: only for the AMOS hexapod (exp3)")
        try:
            robot.geometry(args.geometry)
        except ValueError as e:
            fail(str(e))
    x_wall = base.arena.x_range[0]
    dt = base.robot.dt
    cfgs, runs = [], {}
    for h in headings:
        cfg = apply_overrides(base, [f"robot.start=[{x_wall + off}, {y0}, {h}]"])
        tr = trajectory(cfg, "mjx", steps, tuple(args.geometry))
        cfgs.append(cfg)
        runs[h] = tr
        near = [i for i in range(steps) if tr[i, 2] > math.pi - math.radians(5)]
        print(f"mjx {kind} heading {h:5.1f}: " + (f"faces the wall (within 5 deg) after {near[0]} steps" if near
                                                  else f"heading {math.degrees(tr[-1, 2]):.0f} deg at the end"),
              flush=True)
    c, rms = fit_rate(cfgs, [runs[h][:, 2] for h in headings], steps)
    print(f"\nfitted contact turn rate c = {c:.3f} rad/s (heading rms {rms:.1f} deg over {len(headings)} runs, "
          f"dt {dt} s)")
    out = {"experiment": args.experiment, "robot": kind, "geometry": list(args.geometry), "contact_turn_rate": c,
           "rms_deg": rms, "runs": {}}
    every = max(steps // 8, 1)
    print(f"\nheading (deg) / y (m) every {every} steps: MJX, kinematic slide, kinematic slide + contact turn c")
    for h, tr in runs.items():
        rows = {"mjx": tr}
        for name, rate in (("slide", 0.0), ("turn", c)):
            cfg = apply_overrides(base, [f"robot.start=[{x_wall + off}, {y0}, {h}]", f"robot.contact_turn_rate={rate}",
                                         "robot.collision=slide"])
            rows[name] = trajectory(cfg, "kinematic", steps)
        for name, t in rows.items():
            print(f"{h:5.1f} {name:5s} " + " ".join(f"{math.degrees(t[i, 2]):4.0f}/{t[i, 1]:6.2f}"
                                                 for i in range(0, steps, every)))
        out["runs"][str(h)] = {k: t[::every].round(4).tolist() for k, t in rows.items()}
    write_json_report(args.json, out)
    return 0


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    return run_guarded(lambda: _main(args))


if __name__ == "__main__":
    sys.exit(main())
