"""Calibrate the MJX NIMM against the ODE robot of the original (spec §2.2, §3.2, §8).

Drives the MJX robot (``lmnav.envs.mjx_nimm``) from standstill for ``--seconds`` (default 3 s)
at constant steering u, one vmapped lane per u in {0, +-0.05, +-0.1, +-0.2, +-0.27, 0.4}, in an
obstacle-free copy of the Exp. 1 arena (robot at the centre, heading north), and measures

* speed v(u) (m/s): path length over the last second / 1 s;
* yaw rate (rad/s) over the last second, and the yaw rate per unit u k(u) = -yaw rate / u
  (positive = clockwise for u > 0, the original's convention);
* rise time (s): when the speed from standstill at u = 0 first reaches 95 % of its steady value
  (speed = position difference over one control period, taken as the speed at the period's
  midpoint; the crossing is interpolated linearly between periods). The 90 % time is printed too.

Targets (log-measured ODE robot) and tolerances, all checked (exit code 1 if any fails):

* v(0) = 1.13 m/s within 15 %, and v(u) within 15 % of 1.13 for every |u| <= 0.27 ("independent
  of u");
* k(u) = 4.12 rad/s per unit u within 15 % for every 0 < |u| <= 0.27 (linear and clockwise;
  the logs give 4.1-4.4 in different segments); u = 0.4 is reported only (the original's curve
  flattens there too);
* yaw drift at u = 0 below 0.01 rad/s;
* rise time <= 0.23 s (full speed within ~0.2 s, +15 %).

Measured with the defaults of ``NIMM_PHYSICS`` (MJX 3.17 JAX implementation, float32, CPU):
v(0) = 1.128 m/s, v(0.2) = 1.133, v(0.27) = 1.141, v(0.4) = 1.218 m/s; k = 4.200 (u = 0.05),
4.200 (0.1), 4.198 (0.2), 4.206 (0.27), 3.92 (0.4), the same for -u; drift 0.000 rad/s; rise
time 0.225 s to 95 % (0.214 s to 90 %).

``--bench`` also times one control step (step + rays) in the full Exp. 1 arena at 1 and 60
lanes and prints the compile times (2-core CPU: ~0.2-0.4 ms at 1 lane, ~2.7 ms at 60 lanes).

    python -m experiments.calibrate_mjx [--robot nimm] [--seconds 3] [--bench]
    python -m experiments.calibrate_mjx --robot amos [calibrate_amos options]
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

from lmnav.config import load_config
from lmnav.envs.geometry import Obstacles
from lmnav.params import static_from_config

TARGET_SPEED = 1.13  # m/s at u = 0 (spec §2.2)
TARGET_YAW_PER_U = 4.12  # rad/s per unit u, clockwise for u > 0
TARGET_RISE = 0.2  # s, standstill -> full speed
REL_TOL = 0.15
MAX_DRIFT = 0.01  # rad/s at u = 0
LINEAR_UP_TO = 0.27  # |u| range in which the yaw rate is checked
US = (0.0, 0.05, -0.05, 0.1, -0.1, 0.2, -0.2, 0.27, -0.27, 0.4)


def calibration_static(config: str = "exp1"):
    """The Static of ``config`` with no walls or boxes, robot at the arena centre heading north."""
    st = static_from_config(load_config(config))
    return dataclasses.replace(st, start=(5.0, -4.0, 90.0), obstacles=Obstacles((), (), (), ()))


def drive(body, us, n_steps: int):
    """Poses (n_steps + 1, len(us), 3) of one lane per constant steering u, from standstill."""
    us = jnp.asarray(us, jnp.float32)
    d0 = jax.tree_util.tree_map(lambda x: jnp.broadcast_to(x, (us.shape[0],) + x.shape), body.init())

    def roll(d):
        def f(dd, _):
            dd = jax.vmap(lambda a, u: body.step(a, u, 1.0))(dd, us)
            return dd, jnp.stack(jax.vmap(body.pose)(dd), -1)
        return jax.lax.scan(f, d, None, length=n_steps)[1]

    p0 = jnp.stack(jax.vmap(body.pose)(d0), -1)
    return np.concatenate([np.asarray(p0)[None], np.asarray(jax.jit(roll)(d0))], 0)


def measure(poses, us, dt: float):
    """dict u -> (speed m/s, yaw rate rad/s, k = -yaw/u) over the last second; rise time (s)."""
    n_last = int(round(1.0 / dt))
    xy, psi = poses[..., :2], np.unwrap(poses[..., 2], axis=0)
    step_len = np.linalg.norm(np.diff(xy, axis=0), axis=-1)  # (n, lanes)
    out = {}
    for j, u in enumerate(us):
        v = step_len[-n_last:, j].sum() / (n_last * dt)
        om = (psi[-1, j] - psi[-1 - n_last, j]) / (n_last * dt)
        out[u] = (v, om, -om / u if u else float("nan"))
    j0 = list(us).index(0.0)
    return out, rise_time(step_len[:, j0] / dt, out[0.0][0], dt)


def rise_time(speed, v_ss, dt: float, frac: float = 0.95):
    """First time (s) the speed reaches frac * v_ss. speed[i] is the mean speed over control
    period i, i.e. the speed at its midpoint (i + 0.5) dt; the crossing is interpolated linearly."""
    i = int(np.argmax(speed >= frac * v_ss))
    t = (np.arange(len(speed)) + 0.5) * dt
    if i == 0:
        return float(t[0])
    a, b = speed[i - 1], speed[i]
    return float(t[i - 1] + (frac * v_ss - a) / (b - a) * dt)


def check(results, rise):
    """[(name, measured, target, ok)] of every calibrated quantity."""
    rows = []
    lo, hi = TARGET_SPEED * (1 - REL_TOL), TARGET_SPEED * (1 + REL_TOL)
    for u, (v, om, k) in results.items():
        if abs(u) <= LINEAR_UP_TO:
            rows.append((f"speed at u={u:+.2f} (m/s)", v, f"{TARGET_SPEED} +-15%", lo <= v <= hi))
    klo, khi = TARGET_YAW_PER_U * (1 - REL_TOL), TARGET_YAW_PER_U * (1 + REL_TOL)
    for u, (v, om, k) in results.items():
        if u == 0.0:
            rows.append(("yaw drift at u=0 (rad/s)", om, f"|.| < {MAX_DRIFT}", abs(om) < MAX_DRIFT))
        elif abs(u) <= LINEAR_UP_TO:
            rows.append((f"yaw rate per u at u={u:+.2f} (rad/s)", k, f"{TARGET_YAW_PER_U} +-15% (clockwise)",
                         klo <= k <= khi))
        else:
            rows.append((f"yaw rate per u at u={u:+.2f} (rad/s)", k, "(reported only)", True))
    rows.append(("rise time to 95% (s)", rise, f"~{TARGET_RISE}, <= {TARGET_RISE * (1 + REL_TOL):.2f}",
                 rise <= TARGET_RISE * (1 + REL_TOL)))
    return rows


def bench(config: str, lanes=(1, 60), n_steps: int = 100):
    """[(lanes, compile s, ms per control step)] for step + rays in the full arena of ``config``."""
    from lmnav.envs.mjx_nimm import make_mjx_nimm_body

    body = make_mjx_nimm_body(static_from_config(load_config(config)))
    out = []
    for b in lanes:
        d = jax.tree_util.tree_map(lambda x: jnp.broadcast_to(x, (b,) + x.shape), body.init())
        us = jnp.linspace(-0.3, 0.3, b)

        def chunk(dd, u):
            def f(c, _):
                c = jax.vmap(lambda a, uu: body.step(a, uu, 1.0))(c, u)
                return c, jax.vmap(body.ray_lengths)(c)
            return jax.lax.scan(f, dd, None, length=n_steps)

        fn = jax.jit(chunk)
        t0 = time.perf_counter()
        res = jax.block_until_ready(fn(d, us))
        t_compile = time.perf_counter() - t0
        best = float("inf")
        for _ in range(3):
            t0 = time.perf_counter()
            res = jax.block_until_ready(fn(res[0], us))
            best = min(best, time.perf_counter() - t0)
        out.append((b, t_compile, best / n_steps * 1e3))
    return out


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    pre = argparse.ArgumentParser(add_help=False)
    pre.add_argument("--robot", choices=("nimm", "amos"), default="nimm")
    robot, rest = pre.parse_known_args(argv)
    if robot.robot == "amos":  # the hexapod has its own calibration (experiments.calibrate_amos)
        from experiments import calibrate_amos

        return calibrate_amos.main(rest)
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], parents=[pre])
    ap.add_argument("--config", default="exp1", help="NIMM config whose robot and dt are used")
    ap.add_argument("--seconds", type=float, default=3.0, help="drive time per lane (s)")
    ap.add_argument("--bench", action="store_true", help="also time a control step at 1 and 60 lanes")
    args = ap.parse_args(argv)
    from lmnav.envs.mjx_nimm import make_mjx_nimm_body

    config = args.config
    st = calibration_static(config)
    body = make_mjx_nimm_body(st)
    n = int(round(args.seconds / st.dt))
    t0 = time.perf_counter()
    poses = drive(body, US, n)
    wall = time.perf_counter() - t0
    results, rise = measure(poses, US, st.dt)
    j0 = US.index(0.0)
    rise90 = rise_time(np.linalg.norm(np.diff(poses[:, j0, :2], axis=0), axis=-1) / st.dt, results[0.0][0], st.dt, 0.9)
    print(f"MJX NIMM calibration ({config} arena without obstacles, dt {st.dt} s, {args.seconds} s per lane, "
          f"{len(US)} lanes; {wall:.1f} s incl. compile)")
    print(f"{'u':>6} {'speed m/s':>10} {'yaw rad/s':>10} {'k = -yaw/u':>11}")
    for u, (v, om, k) in results.items():
        print(f"{u:+6.2f} {v:10.3f} {om:+10.3f} {k:11.3f}")
    rows = check(results, rise)
    print(f"rise time from standstill (u = 0): 90 % at {rise90:.3f} s, 95 % at {rise:.3f} s")
    print()
    w = max(len(r[0]) for r in rows)
    for name, val, target, ok in rows:
        print(f"{name:<{w}}  {val:8.3f}  target {target:<28} {'ok' if ok else 'OUT OF TOLERANCE'}")
    if args.bench:
        print()
        for b, tc, ms in bench(config):
            print(f"bench {config}: {b:3d} lanes: compile {tc:5.1f} s, {ms:6.2f} ms per control step (step + rays)")
    bad = [r[0] for r in rows if not r[3]]
    if bad:
        print(f"FAIL: {len(bad)} value(s) out of tolerance: {', '.join(bad)}")
        return 1
    print("all calibrated values within tolerance")
    return 0


if __name__ == "__main__":
    sys.exit(main())
