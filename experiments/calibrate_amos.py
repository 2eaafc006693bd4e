"""Calibrate the MJX AMOS II hexapod against the log-fitted kinematics of spec §4.2.

Walks the robot (``lmnav.envs.mjx_amos``) in an obstacle-free copy of the Exp. 3 arena for
``--seconds`` (default 40 s) at constant steering u in {0, +-0.2, +-0.4} (one vmapped lane per u),
drops the first ``--settle`` seconds (CPG start-up and gait transient), and measures

* path speed v(u) (m/s): the trunk displacement summed over CPG-period windows (32 control steps
  = 3.2 s, so the gait ripple cancels), divided by the time;
* yaw rate (rad/s): slope of a line fitted to the unwrapped heading;
* yaw rate per unit u: least-squares slope through the origin over the u != 0 lanes;
* speed drop k: least-squares fit of v(u) / v(0) = 1 - k |u|.

Targets (spec §4.2): v(0) = 0.041 m/s, yaw = -0.14 u rad/s (u > 0 clockwise), both within 20 %;
k ~ 0.3 ("roughly": accepted in [0.15, 0.5]); the yaw drift at u = 0 must stay below
0.01 rad/s. Exit code 1 when any of these is outside its tolerance.

``--bench`` also times one control step (10 MJX substeps) in the full Exp. 3 arena (all walls and
boxes, so all contact pairs) at 1, 4 and 16 lanes.

    python -m experiments.calibrate_amos [--seconds 40] [--settle 10] [--bench]
"""

from __future__ import annotations

import dataclasses
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

from lmnav.config import load_config
from lmnav.envs.geometry import Obstacles
from lmnav.envs.mjx_amos import geometry_with, make_mjx_amos_body
from lmnav.params import static_from_config

TARGET_SPEED = 0.041  # m/s at u = 0
TARGET_YAW_PER_U = -0.14  # rad/s per unit u
TARGET_DROP = 0.3  # v = v0 (1 - k |u|)
REL_TOL = 0.2
DROP_RANGE = (0.15, 0.5)
MAX_DRIFT = 0.01  # rad/s at u = 0
US = (0.0, 0.2, -0.2, 0.4, -0.4)
WINDOW = 32  # control steps per speed window (~ one CPG period)


def calibration_static(config: str = "exp3"):
    """The Exp. 3 Static with no walls or boxes, the robot at the arena centre heading north."""
    st = static_from_config(load_config(config))
    return dataclasses.replace(st, start=(3.5, -3.0, 90.0), obstacles=Obstacles((), (), (), ()))


def walk(body, us, n_steps: int) -> np.ndarray:
    """Poses (lanes, n_steps, 3) = (x, y, psi) after each control step at constant u per lane."""

    def roll(u):
        def f(s, _):
            s = body.step(s, u, 1.0, None)
            return s, jnp.stack(body.pose(s))

        return jax.lax.scan(f, body.init(), None, length=n_steps)[1]

    return np.asarray(jax.jit(jax.vmap(roll))(jnp.asarray(us, jnp.float32)))


def measure(poses: np.ndarray, dt: float, settle_steps: int):
    """Path speed (m/s) and yaw rate (rad/s) of one lane's poses (n_steps, 3)."""
    p = poses[settle_steps - 1:]
    n_win = (len(p) - 1) // WINDOW
    q = p[: n_win * WINDOW + 1: WINDOW, :2]
    speed = np.linalg.norm(np.diff(q, axis=0), axis=1).sum() / (n_win * WINDOW * dt)
    psi = np.unwrap(p[:, 2])
    t = np.arange(len(psi)) * dt
    yaw = np.polyfit(t, psi, 1)[0]
    return float(speed), float(yaw)


def bench(config: str = "exp3", lanes=(1, 4, 16), n_steps: int = 100, geom=None):
    """ms per control step (10 substeps) in the full arena, per lane count."""
    st = static_from_config(load_config(config))
    body = make_mjx_amos_body(st, *(() if geom is None else (geom,)))
    out = {}
    for n in lanes:
        def roll(u):
            return jax.lax.scan(lambda s, _: (body.step(s, u, 1.0, None), None), body.init(), None, length=n_steps)[0]

        fn = jax.jit(jax.vmap(roll))
        us = jnp.linspace(-0.4, 0.4, n)
        jax.block_until_ready(fn(us))
        t0 = time.perf_counter()
        jax.block_until_ready(fn(us))
        out[n] = (time.perf_counter() - t0) / n_steps * 1e3
    return out


def main(argv=None) -> int:
    from experiments._cli import add_options, parser

    ap = parser("calibrate_amos", __doc__, epilog_from=None)
    ap.add_argument("--config", default="exp3")
    ap.add_argument("--seconds", type=float, default=40.0)
    ap.add_argument("--settle", type=float, default=10.0)
    ap.add_argument("--bench", action="store_true")
    a = add_options(ap, "geometry", "json", geometry=dict(help="override an AmosGeometry field, e.g. --geometry "
                                                                 "walls=box (repeatable)"),
                    json=dict(help="write the figures as JSON")).parse_args(argv)

    try:
        geom = geometry_with(a.geometry)
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    st = calibration_static(a.config)
    body = make_mjx_amos_body(st, geom)
    dt = body.control_interval * float(body.mj_model.opt.timestep)
    n = int(round(a.seconds / dt))
    settle = int(round(a.settle / dt))
    t0 = time.perf_counter()
    poses = walk(body, US, n)
    wall = time.perf_counter() - t0
    res = {u: measure(poses[i], dt, settle) for i, u in enumerate(US)}

    print(f"MJX AMOS II calibration: {a.seconds:g} s walks ({n} control steps of {dt:g} s), "
          f"first {a.settle:g} s dropped; {len(US)} lanes in {wall:.1f} s (incl. compile)")
    print(f"{'u':>6} {'speed m/s':>10} {'target':>8} {'yaw rad/s':>10} {'target':>8} {'yaw/u':>8}")
    v0 = res[0.0][0]
    for u in US:
        v, w = res[u]
        tv = TARGET_SPEED * (1 - TARGET_DROP * abs(u))
        print(f"{u:+6.1f} {v:10.4f} {tv:8.4f} {w:+10.4f} {TARGET_YAW_PER_U * u:+8.4f} "
              f"{(w / u if u else float('nan')):+8.3f}")
    nz = [u for u in US if u != 0.0]
    uu = np.array(nz)
    ww = np.array([res[u][1] for u in nz])
    yaw_per_u = float((uu * ww).sum() / (uu * uu).sum())
    rel = np.array([1.0 - res[u][0] / v0 for u in nz])
    au = np.abs(uu)
    drop = float((au * rel).sum() / (au * au).sum())
    drift = res[0.0][1]

    checks = [
        ("speed at u=0 (m/s)", v0, TARGET_SPEED, abs(v0 / TARGET_SPEED - 1) <= REL_TOL, f"+-{REL_TOL:.0%}"),
        ("yaw rate per unit u (rad/s)", yaw_per_u, TARGET_YAW_PER_U,
         abs(yaw_per_u / TARGET_YAW_PER_U - 1) <= REL_TOL, f"+-{REL_TOL:.0%}"),
        ("speed drop k in v0(1-k|u|)", drop, TARGET_DROP, DROP_RANGE[0] <= drop <= DROP_RANGE[1],
         f"[{DROP_RANGE[0]}, {DROP_RANGE[1]}]"),
        ("yaw drift at u=0 (rad/s)", drift, 0.0, abs(drift) <= MAX_DRIFT, f"|.|<={MAX_DRIFT}"),
    ]
    ok = True
    print()
    for name, val, tgt, good, tol in checks:
        ok &= bool(good)
        print(f"{name:30s} measured {val:+.4f}  target {tgt:+.4f} ({tol})  {'OK' if good else 'OUT OF TOLERANCE'}")

    if a.bench:
        print()
        for lanes, ms in bench(a.config, geom=geom).items():
            print(f"cost: {lanes:3d} lanes: {ms:7.2f} ms per control step (10 substeps), {ms / lanes:.2f} ms per lane")
    print("\nCALIBRATION", "OK" if ok else "FAILED")
    if a.json:
        import json

        from lmnav.io.results import atomic_write_text

        rec = dict(geometry=dataclasses.asdict(geom), seconds=a.seconds, settle=a.settle,
                   lanes={f"{u:+.1f}": dict(speed=res[u][0], yaw=res[u][1]) for u in US},
                   speed_u0=v0, yaw_per_u=yaw_per_u, speed_drop=drop, yaw_drift_u0=drift, ok=bool(ok))
        atomic_write_text(a.json, json.dumps(rec, indent=1) + "\n")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
