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

``--lag N`` (with ``--config exp4``: the control period 0.04 s) measures the start from rest after
a teleport, MJX against the kinematic stand-in (its ``robot.speed_lag`` and with no lag): the path
length and heading after each of the first N control steps at u = 0 and at the held commands
u = +-0.2, and the deficit against driving at the steady speed and yaw rate from t = 0.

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


def lag_table(config: str, us=(0.0, 0.2, -0.2), n_steps: int = 15, steady_s: float = 3.0):
    """The start from rest (a teleport), MJX vs the kinematic body with and without its speed lag.

    Returns dict name -> (path (n_steps + 1, lanes) m, heading change (n_steps + 1, lanes) rad)
    for "mjx", "kinematic" (robot.speed_lag of ``config``) and "instant" (speed_lag 0), plus
    "steady": (v m/s, yaw rate rad/s per lane) of MJX over the last second of ``steady_s``."""
    from lmnav.config import apply_overrides
    from lmnav.envs import geometry
    from lmnav.envs import physics as phys
    from lmnav.envs.mjx_nimm import make_mjx_nimm_body
    from lmnav.params import params_from_config

    st = calibration_static(config)
    n_long = max(int(round(steady_s / st.dt)), n_steps)
    out = {}
    poses = drive(make_mjx_nimm_body(st), us, n_long)
    res, _ = measure(poses, list(us), st.dt)
    out["steady"] = (np.array([res[u][0] for u in us]), np.array([res[u][1] for u in us]))
    for name, lag in (("mjx", None), ("kinematic", load_config(config).robot.speed_lag), ("instant", 0.0)):
        if lag is not None:
            cfg = apply_overrides(load_config(config), [f"robot.speed_lag={lag}"])
            # the kinematic body keeps the arena's obstacles (its collision code needs at least one);
            # the start is open space, and n_steps x 4.5 cm stays clear of them (checked below)
            stk = dataclasses.replace(static_from_config(cfg), start=st.start)
            body, p = phys.make_body(stk), params_from_config(cfg)
            poses = drive(_with_params(body, p), us, n_steps)
        hit = jax.vmap(lambda px, py: geometry.collides(stk.obstacles, px, py, stk.body_radius))
        if name == "kinematic" and bool(jnp.any(hit(jnp.asarray(poses[: n_steps + 1, :, 0].ravel()),
                                                    jnp.asarray(poses[: n_steps + 1, :, 1].ravel())))):
            raise ValueError(f"--lag {n_steps}: the kinematic body reaches an obstacle of {config}; use fewer steps")
        seg = np.linalg.norm(np.diff(poses[: n_steps + 1, :, :2], axis=0), axis=-1)
        path = np.concatenate([np.zeros((1, len(us))), np.cumsum(seg, axis=0)], 0)
        psi = np.unwrap(poses[: n_steps + 1, :, 2], axis=0)
        out[name] = (path, psi - psi[0])
    return out


class _with_params:
    """A kinematic body whose step(state, u, go) uses fixed params (the MJX call signature)."""

    def __init__(self, body, p):
        self.body, self.p = body, p

    def init(self, key=None):
        return self.body.init()

    def step(self, state, u, go):
        return self.body.step(state, u, go, self.p)

    def pose(self, state):
        return self.body.pose(state)


def print_lag(config: str, n_steps: int, us=(0.0, 0.2, -0.2)):
    t = lag_table(config, us, n_steps)
    st = calibration_static(config)
    v, om = t["steady"]
    print(f"start from rest ({config}, dt {st.dt} s): MJX steady v = {v[0]:.3f} m/s; yaw rate at u = "
          + ", ".join(f"{u:+.2f}: {o:+.3f} rad/s" for u, o in zip(us, om)))
    print("path m (deficit) heading change deg (deficit) after n control steps; deficit: steady motion "
          "from t = 0 minus the value (MJX: its own last-second speed and yaw rate; kinematic: the instant body)")
    for j, u in enumerate(us):
        print(f"u = {u:+.2f}")
        print(f"{'n':>3} " + " ".join(f"{nm:>30}" for nm in ("mjx", "kinematic", "instant")))
        ip, ih = t["instant"]
        for n in range(1, n_steps + 1):
            row = []
            for nm in ("mjx", "kinematic", "instant"):
                path, dpsi = t[nm]
                # each model against its own steady motion: MJX its last-second speed and yaw
                # rate, the kinematic bodies the instant one (speed x n dt, -turn_rate u n dt)
                rp, rh = (v[j] * n * st.dt, om[j] * n * st.dt) if nm == "mjx" else (ip[n, j], ih[n, j])
                row.append(f"{path[n, j]:6.3f} ({rp - path[n, j]:+.3f}) "
                           f"{np.degrees(dpsi[n, j]):+6.2f} ({np.degrees(rh - dpsi[n, j]):+5.2f})")
            print(f"{n:3d} " + " ".join(f"{r:>30}" for r in row))
    return t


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
    ap.add_argument("--lag", type=int, default=0, metavar="N",
                    help="only the start from rest: the first N control steps, MJX vs the kinematic speed lag")
    args = ap.parse_args(argv)
    from lmnav.envs.mjx_nimm import make_mjx_nimm_body

    config = args.config
    if args.lag:
        if not 1 <= args.lag <= 1000:
            print("--lag: must lie in 1..1000", file=sys.stderr)
            return 2
        print_lag(config, args.lag)
        return 0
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
