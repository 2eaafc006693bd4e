"""Trials to convergence of the authors' committed Exp. 4 C++ code, rebuilt and run headless,
against the authors' reported runs and lmnav's Exp. 4 statistics (docs/exp4.md, "The authors'
committed code, rebuilt").

    python docs/exp4_authors_cpp.py table RUNDIR [--authors GITDIR] [--csv OUT]
    python docs/exp4_authors_cpp.py phase0 RUNDIR --authors GITDIR [--trials 11] [--csv OUT]
    python docs/exp4_authors_cpp.py yaw RUNDIR [--out TXT]
    python docs/exp4_authors_cpp.py tests RUNDIR [--lmnav TESTS_CSV ...] [--out TXT]
    python docs/exp4_authors_cpp.py start RUNDIR [--out TXT]

RUNDIR holds one directory per seed, ``seed<N>/``, each with the ``Results_ENV1_22_10.txt`` that the
authors' ``RobotState::reset_robot_state`` appends to (``WRITE_AVERAGE_FILE`` 1): one line
``Epochs Number = E`` at convergence, or ``Fail to lean!!!! 1000 iterations`` at the epoch cap.
A seed without the file did not end (its run was stopped) and is listed as such. GITDIR is a
local mirror of ``Wisienkas/gorobots_edu`` (the authors' own results file is read from it);
without it the authors' figures of docs/exp4.md are used.

``phase0``: from each seed's ``actor_Weights`` / ``critic_Weights`` (one row per trial end, the
rebuild with ``WRITE_CRITIC_ACTOR_WEIGHTS_TO_TEXT_FILE`` 1), the change per trial on the phase-0
units (1,500 units = 5 x 5 x 5 x 12 in C order, the subgoal last: units with index % 12 == 0),
sum of |row E+1 - row E| (row 0 = zeros), beside the same of the authors' logged files. Pure
reading: it runs no simulation.

``yaw``: the robot's yaw response to the command u, from each seed's ``steplog.csv`` (the step-log
build: per control step E, stepnumber, u_clipped, robot_heading, ...). It fits the heading change
of each step, psi(t+1) - psi(t), on u(t), u(t-1), ... (a free impulse response of 8 steps, the
instant model -k u(t), and a first-order lag of the yaw rate, omega' = (-k u - omega) / tau, whose
mean over each step turns the robot), prints the mean response to a jump of u (|du| > 0.1), and
then drives lmnav's kinematic body (configs/exp4.yaml) open loop with each logged trial's motor
commands (the previous trial's last u for the 11 held steps) with ``robot.turn_lag`` 0 and the
config's value, against the logged heading: per step and over 1 s (25 steps). Steps 0-40 of each
trial (the start from rest) are left out of the fits; teleports (|dpsi| > 3 rad/s) everywhere.

``tests``: how soon the greedy tests get past S2 and S5. The authors' program prints
``current goal = N`` (targets collected) at the end of every trial into its stdout
(``seed<N>/stdout.log``); the test trials are E = 0, 10, 20, ... For each seed the first test
with N >= 2 (past S2) and N >= 5, against the same from lmnav's ``tests.csv`` files (column
``reached``).

``start``: the start from rest after each teleport, from the step logs: the median path covered
after n control steps (trials 1, 2, ...; the first 80 steps), the distance lost against the steady
speed, the first-order lag tau that fits that path (the ``robot.speed_lag`` model: path =
v (t - tau (1 - exp(-t / tau)))), and the heading change over the 12 held steps against what the
held command would give at full speed; beside lmnav's kinematic body (configs/exp4.yaml) from rest.
"""

from __future__ import annotations

import argparse
import csv
import re
import subprocess
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
RESULTS = HERE / "results"
AUTHORS_FILE = "archive/bassel/nimm/nimm_rl_ico_mg_large_environment/sim/Results_ENV1_22_10.txt"
AUTHORS_REPORTED = (168.67, 74.69, 30)  # mean, population sd, n (docs/exp4.md)
LMNAV = {  # lmnav's 60-seed calls, two key sets each (docs/exp4.md, "Results" and "Lockstep")
    "lmnav f5d5807/c1111db, reset (26, -15)": ("exp4_trials.csv", "exp4_seed1_trials.csv"),
    "lmnav f5d5807/c1111db, reset (27, -15)": ("exp4_reset27_trials.csv", "exp4_reset27_seed1_trials.csv"),
    "lmnav a0e8cef (yaw lag), reset (26, -15)": ("exp4_turnlag_trials.csv", "exp4_turnlag_seed1_trials.csv"),
    "lmnav 0f682d6 (yaw lag + start 0.28 s), reset (26, -15) (default)": ("exp4_measured_trials.csv",
                                                                          "exp4_measured_seed1_trials.csv"),
    "lmnav 0f682d6 (yaw lag + start 0.28 s), reset (27, -15) (the rebuilt code's)": (
        "exp4_measured_reset27_trials.csv", "exp4_measured_reset27_seed1_trials.csv"),
    "lmnav 0f682d6 (yaw lag + start 0.28 s), every trial at (26, -15)": (
        "exp4_measured_start26_trials.csv", "exp4_measured_start26_seed1_trials.csv"),
    "lmnav dffce3f (+ contact depth 0.05 m, rays' ODE rule), reset (26, -15) (default)": (
        "exp4_contact_trials.csv", "exp4_contact_seed1_trials.csv"),
    "lmnav dffce3f (+ contact depth 0.05 m, rays' ODE rule), reset (27, -15) (the rebuilt code's)": (
        "exp4_contact_reset27_trials.csv", "exp4_contact_reset27_seed1_trials.csv"),
    "lmnav dffce3f (+ contact depth 0.05 m, rays' ODE rule), every trial at (26, -15)": (
        "exp4_contact_start26_trials.csv", "exp4_contact_start26_seed1_trials.csv"),
}
_EPOCHS = re.compile(r"Epochs Number\s*=\s*(\d+)")


def read_runs(rundir: Path):
    """[(seed, status, epochs)] with status converged / capped / unfinished."""
    out = []
    for d in sorted(rundir.glob("seed*"), key=lambda p: int(re.sub(r"\D", "", p.name) or 0)):
        if not d.is_dir() or not re.fullmatch(r"seed\d+", d.name):
            continue
        seed = int(d.name[4:])
        f = d / "Results_ENV1_22_10.txt"
        if not f.exists():
            out.append((seed, "unfinished", None))
            continue
        txt = f.read_text(errors="replace")
        m = _EPOCHS.search(txt)
        if m:
            out.append((seed, "converged", int(m.group(1))))
        elif "Fail to lean" in txt:
            out.append((seed, "capped", None))
        else:
            out.append((seed, "unfinished", None))
    return out


def authors_runs(gitdir):
    if not gitdir:
        return None
    txt = subprocess.run(["git", f"--git-dir={gitdir}", "show", f"HEAD:{AUTHORS_FILE}"], check=True,
                         capture_output=True, text=True).stdout
    return [int(v) for v in _EPOCHS.findall(txt)]


def lmnav_rows(files):
    rows = []
    for name in files:
        with open(RESULTS / name) as fh:
            rows += list(csv.DictReader(fh))
    return rows


AUTHORS_WEIGHTS = "archive/bassel/nimm/nimm_rl_ico_mg_large_environment/sim/{}_Weights"


def _weights(text: str):
    rows = [np.array([float(v) for v in ln.split()]) for ln in text.splitlines() if ln.strip()]
    return np.vstack([np.zeros(rows[0].size)] + rows)


def phase0_changes(w, trials: int):
    ph0 = np.arange(w.shape[1]) % 12 == 0
    return [float(np.abs(w[e + 1] - w[e])[ph0].sum()) if e + 1 < len(w) else None for e in range(trials + 1)]


def phase0(args) -> int:
    if not args.authors:
        print("phase0: --authors GITDIR is required (the logged weight files)", file=sys.stderr)
        return 2
    cols = {}
    for kind in ("actor", "critic"):
        txt = subprocess.run(["git", f"--git-dir={args.authors}", "show", "HEAD:" + AUTHORS_WEIGHTS.format(kind)],
                             check=True, capture_output=True, text=True).stdout
        cols[("logged", kind)] = phase0_changes(_weights(txt), args.trials)
    seeds = []
    for d in sorted(args.rundir.glob("seed*"), key=lambda p: int(re.sub(r"\D", "", p.name) or 0)):
        if (d / "actor_Weights").exists() and (d / "critic_Weights").exists():
            seeds.append(d.name)
            for kind in ("actor", "critic"):
                cols[(d.name, kind)] = phase0_changes(_weights((d / f"{kind}_Weights").read_text()), args.trials)
    if not seeds:
        print(f"phase0: no seed directory of {args.rundir} has actor_Weights and critic_Weights", file=sys.stderr)
        return 2
    names = ["logged"] + seeds
    for kind in ("actor", "critic"):
        print(f"{kind}, phase-0 units, sum |change| per trial")
        print(f"{'E':>3} " + " ".join(f"{n:>9}" for n in names))
        for e in range(args.trials + 1):
            vals = [cols[(n, kind)][e] for n in names]
            print(f"{e:>3} " + " ".join(f"{v:>9.4f}" if v is not None else f"{'-':>9}" for v in vals))
        med = [float(np.median([v for v in cols[(n, kind)][3:10] if v is not None])) for n in names]
        print("median over trials 3-9: " + " ".join(f"{n} {v:.4f}" for n, v in zip(names, med)))
    if args.csv:
        with open(args.csv, "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(["run", "trial", "actor_phase0", "critic_phase0"])
            for n in names:
                for e in range(args.trials + 1):
                    w.writerow([n, e, cols[(n, "actor")][e], cols[(n, "critic")][e]])
    return 0


DT = 0.04  # Exp. 4's control period (s)
NK = 8  # steps of the free impulse response


def read_log(path: Path, columns=None):
    """{trial E: {column: array}} of a step log, the trials in order; ``columns``: those only (None:
    all). A row with an empty field among them (a stopped run's last line) is skipped."""
    out = {}
    with open(path, newline="") as fh:
        for row in csv.DictReader(fh):
            keys = columns or list(row)
            if any(row.get(k) in (None, "") for k in keys):
                continue
            d = out.setdefault(int(float(row["E"])), {})
            for k in keys:
                d.setdefault(k, []).append(float(row[k]))
    return {e: {k: np.asarray(v) for k, v in out[e].items()} for e in sorted(out)}


def read_steplog(path: Path):
    """One dict of arrays per trial (E) of a step log: u, psi, stepnumber."""
    log = read_log(path, ("E", "stepnumber", "u_clipped", "robot_heading"))
    return [dict(u=d["u_clipped"], psi=np.unwrap(d["robot_heading"]), step=d["stepnumber"]) for d in log.values()]


def lag_impulse(tau: float, n: int = NK, dt: float = DT):
    """Heading change per step of dt after a unit jump of the command at step 0 (per unit of k dt),
    first-order lag tau: the mean of omega over step j is 1 - (tau / dt) (1 - a) a^j, a = exp(-dt / tau)."""
    if tau <= 0:
        return np.eye(n)[0]
    a = np.exp(-dt / tau)
    r = 1.0 - (tau / dt) * (1.0 - a) * a ** np.arange(n)
    return np.diff(np.r_[0.0, r])


def yaw_design(trials, skip: int = 40):
    """(y, X): y = (psi(t+1) - psi(t)) / dt, X[:, j] = u(t - j), for steps t > skip of every trial."""
    ys, xs = [], []
    for tr in trials:
        u, dpsi = tr["u"], np.diff(tr["psi"]) / DT
        for t in range(max(skip, NK), len(dpsi)):
            if abs(dpsi[t]) <= 3.0:
                ys.append(dpsi[t])
                xs.append(u[t - np.arange(NK)])
    return np.asarray(ys), np.asarray(xs)


def yaw_fits(y, X):
    """Free impulse, instant model and the best first-order lag (tau on a 1 ms grid, k by least squares)."""
    free, *_ = np.linalg.lstsq(X, y, rcond=None)
    out = {"free": (free, float(np.sqrt(np.mean((y - X @ free) ** 2))))}
    best = None
    for tau in np.r_[0.0, np.arange(0.001, 0.2005, 0.001)]:
        z = X @ lag_impulse(tau)
        k = float(z @ y / (z @ z))
        rms = float(np.sqrt(np.mean((y - k * z) ** 2)))
        if tau == 0:
            out["instant"] = (k, rms)
        if best is None or rms < best[2]:
            best = (float(tau), k, rms)
    out["lag"] = best
    return out


def jump_response(trials, jump: float = 0.1, skip: int = 40):
    """Mean yaw rate change per unit jump of u at step t, for steps t-1 ... t+5 (the rate of step t-3 as the base)."""
    acc = {k: [] for k in range(-1, 6)}
    for tr in trials:
        u, dpsi, step = tr["u"], np.diff(tr["psi"]) / DT, tr["step"]
        for t in np.flatnonzero(np.abs(np.diff(u)) > jump) + 1:
            if step[t] <= skip or t - 3 < 0 or t + 5 >= len(dpsi):
                continue
            du = u[t] - u[t - 1]
            for k in acc:
                acc[k].append((dpsi[t + k] - dpsi[t - 3]) / du)
    return {k: float(np.median(v)) for k, v in acc.items()}, len(acc[0])


def lmnav_headings(trials, overrides):
    """lmnav's kinematic body (configs/exp4.yaml with ``overrides``) driven by each trial's motor commands
    from rest: the heading change of every step (the body's yaw does not depend on its position here)."""
    import jax
    import jax.numpy as jnp

    from lmnav import loop
    from lmnav.config import load_config
    from lmnav.params import params_from_config, static_from_config

    cfg = load_config("exp4", overrides)
    st, p = static_from_config(cfg), params_from_config(cfg).env
    body = loop.make_body(st)
    hold = cfg.bind.motor_hold_steps

    @jax.jit
    def run(m):
        def f(s, mu):
            n = body.step(s, mu, jnp.float32(1.0), p)
            return n, n.psi - s.psi
        return jax.lax.scan(f, body.reset(body.init()), m)[1]

    out, last = [], 0.0
    for tr in trials:
        m = np.where(tr["step"] < hold, last, tr["u"]).astype(np.float32)
        out.append(np.asarray(run(jnp.asarray(m)))[:-1] / DT)
        last = float(tr["u"][-1])
    return out


def steplog_files(rundir: Path, cmd: str):
    """RUNDIR/seed<N>/steplog.csv in seed order; [] (with a message) when there is none."""
    files = sorted(rundir.glob("seed*/steplog.csv"), key=lambda p: int(re.sub(r"\D", "", p.parent.name) or 0))
    if not files:
        print(f"{cmd}: no seed*/steplog.csv under {rundir}", file=sys.stderr)
    return files


def yaw(args) -> int:
    files = steplog_files(args.rundir, "yaw")
    if not files:
        return 2
    trials, lines = [], []
    for f in files:
        trials += read_steplog(f)
    y, X = yaw_design(trials)
    fits = yaw_fits(y, X)
    free, rms_free = fits["free"]
    k0, rms0 = fits["instant"]
    tau, k, rms = fits["lag"]
    say = lines.append
    say(f"step logs: {len(files)} seeds, {len(trials)} trials, {len(y)} steps after step 40 "
        f"(heading change per step of {DT} s against u(t - j))")
    say(f"free impulse, j = 0..{NK - 1} (rad/s per unit u): " + " ".join(f"{v:+.3f}" for v in free)
        + f"; sum {free.sum():+.3f}; rms {rms_free:.4f} rad/s")
    say(f"instant, -k u(t): k {-k0:.3f}; rms {rms0:.4f} rad/s")
    say(f"first-order lag: tau {tau:.3f} s, k {-k:.3f}; rms {rms:.4f} rad/s; impulse "
        + " ".join(f"{v:+.3f}" for v in k * lag_impulse(tau)))
    jr, n_j = jump_response(trials)
    say(f"after a jump of u at step t (|du| > 0.1, {n_j} jumps), yaw-rate change per unit du, steps t-1..t+5: "
        + " ".join(f"{jr[j]:+.3f}" for j in sorted(jr)))
    for name, ov in (("robot.turn_lag=0", ["robot.turn_lag=0"]), ("configs/exp4.yaml", [])):
        pred = lmnav_headings(trials, ov)
        e1, e25 = [], []
        for tr, ph in zip(trials, pred):
            dpsi = np.diff(tr["psi"]) / DT
            ok = (tr["step"][:-1] > 11) & (np.abs(dpsi) <= 3.0)
            e1.append((ph - dpsi)[ok] * DT)
            t = np.flatnonzero(tr["step"][:-1] > 11)
            for s0 in range(int(t[0]) if len(t) else len(dpsi), len(dpsi) - 25, 25):
                if np.all(np.abs(dpsi[s0:s0 + 25]) <= 3.0):
                    e25.append(float((ph[s0:s0 + 25] - dpsi[s0:s0 + 25]).sum() * DT))
        e1, e25 = np.concatenate(e1), np.asarray(e25)
        say(f"lmnav's body, {name}: heading error per step rms {np.degrees(np.sqrt(np.mean(e1 ** 2))):.3f} deg; "
            f"over 1 s (25 steps, {len(e25)} windows) rms {np.degrees(np.sqrt(np.mean(e25 ** 2))):.2f} deg, "
            f"90th pct |err| {np.degrees(np.quantile(np.abs(e25), 0.9)):.2f} deg")
    print("\n".join(lines))
    if args.out:
        args.out.write_text("\n".join(lines) + "\n")
    return 0


def start_paths(trials_xy, n: int = 80):
    """(median path after k steps for k = 0..n-1, median steady speed) over trials of >= n steps."""
    paths, speeds = [], []
    for x, y in trials_xy:
        if len(x) < n:
            continue
        s = np.r_[0.0, np.cumsum(np.hypot(np.diff(x), np.diff(y)))]
        paths.append(s[:n])
        speeds.append((s[n - 1] - s[n - 21]) / (20 * DT))
    return np.median(np.asarray(paths), 0), float(np.median(speeds))


def lag_path(tau: float, v: float, n: int):
    t = np.arange(n) * DT
    return v * (t - tau * (1.0 - np.exp(-t / tau))) if tau > 0 else v * t


def fit_start_lag(path, v):
    """tau (1 ms grid) whose first-order path fits the measured one best (least squares over the steps)."""
    taus = np.arange(0.001, 0.6005, 0.001)
    err = [float(np.sum((lag_path(t, v, len(path)) - path) ** 2)) for t in taus]
    return float(taus[int(np.argmin(err))])


def start(args) -> int:
    files = steplog_files(args.rundir, "start")
    if not files:
        return 2
    xy, held = [], []
    for f in files:
        last = None
        for e, d in read_log(f, ("E", "robot_x", "robot_y", "robot_heading", "u_clipped")).items():
            if e >= 1:
                xy.append((d["robot_x"], d["robot_y"]))
                if last is not None and abs(last) > 0.02 and len(d["E"]) > 12:
                    h = np.unwrap(d["robot_heading"])
                    held.append((h[12] - h[0]) / (-4.33 * last * 12 * DT))
            last = d["u_clipped"][-1]
    path, v = start_paths(xy)
    tau = fit_start_lag(path, v)
    lines = [f"step logs: {len(files)} seeds, {len(xy)} trial starts (trials >= 1, >= 80 steps); steady speed {v:.3f} m/s"]
    ks = (1, 2, 5, 10, 12, 15, 20, 30, 79)
    lines.append("path after k steps (m), rebuilt code: " + ", ".join(f"{k}: {path[k]:.3f}" for k in ks)
                 + f"; lost against the steady speed after 79 steps: {v * 79 * DT - path[79]:.3f} m")
    lines.append(f"first-order lag fitted to that path: tau {tau:.3f} s (lost v tau = {v * tau:.3f} m); path "
                 + ", ".join(f"{k}: {lag_path(tau, v, 80)[k]:.3f}" for k in ks))
    lines.append(f"heading change over the 12 held steps / -4.33 u_held 12 dt (|u_held| > 0.02, {len(held)} starts): "
                 f"median {np.median(held):.3f}" if held else "no start with a held |u| > 0.02")
    import jax.numpy as jnp

    from lmnav import loop
    from lmnav.config import load_config
    from lmnav.params import params_from_config, static_from_config

    for name, ov in (("robot.speed_lag=0.05", ["robot.speed_lag=0.05"]), ("configs/exp4.yaml", [])):
        cfg = load_config("exp4", ov)
        st, p = static_from_config(cfg), params_from_config(cfg).env
        body = loop.make_body(st)
        s, pts = body.reset(body.init()), []
        for _ in range(80):
            pts.append((float(s.x), float(s.y)))
            s = body.step(s, jnp.float32(0.0), jnp.float32(1.0), p)
        lp = np.r_[0.0, np.cumsum(np.hypot(*np.diff(np.asarray(pts), axis=0).T))]
        lines.append(f"lmnav's body, {name} (speed {float(p.speed):.3f}): path " + ", ".join(f"{k}: {lp[k]:.3f}" for k in ks)
                     + f"; lost {float(p.speed) * 79 * DT - lp[79]:.3f} m")
    print("\n".join(lines))
    if args.out:
        args.out.write_text("\n".join(lines) + "\n")
    return 0


_GOAL = re.compile(r"current goal = (\d+)")


def cpp_tests(rundir: Path):
    """{seed: [targets collected at the end of trial E] for E = 0, 1, ...} from each seed's stdout.log."""
    out = {}
    for f in rundir.glob("seed*/stdout.log"):
        if re.fullmatch(r"seed\d+", f.parent.name):
            out[int(f.parent.name[4:])] = [int(v) for v in _GOAL.findall(f.read_text(errors="replace"))]
    return out


def first_test_past(goals, k: int, every: int = 10):
    """The first test trial E >= every (E % every == 0) whose run collected >= k targets, else None."""
    for e in range(every, len(goals), every):
        if goals[e] >= k:
            return e
    return None


def _describe(v, n):
    if not v:
        return f"0 of {n} seeds"
    return (f"{len(v)} of {n} seeds; mean {np.mean(v):.1f}, median {np.median(v):.0f} "
            f"(quartiles {np.percentile(v, 25):.0f}-{np.percentile(v, 75):.0f})")


def tests(args) -> int:
    runs = cpp_tests(args.rundir)
    if not runs:
        print(f"tests: no seed*/stdout.log with 'current goal' lines under {args.rundir}", file=sys.stderr)
        return 2
    sets = {"authors' code, rebuilt": {s: g for s, g in runs.items() if g}}
    for name in args.lmnav:
        by = {}
        with open(name, newline="") as fh:
            for row in csv.DictReader(fh):
                by.setdefault(int(row["seed"]), {})[int(row["trial"])] = int(row["reached"])
        sets[f"lmnav {name}"] = {s: [t.get(e, -1) for e in range(max(t) + 1)] for s, t in by.items()}
    lines = []
    for name, runs_ in sets.items():
        for k, label in ((2, "past S2"), (5, "past S5")):
            v = [e for e in (first_test_past(g, k) for g in runs_.values()) if e is not None]
            lines.append(f"{name}: first test {label}: {_describe(v, len(runs_))}")
    print("\n".join(lines))
    if args.out:
        args.out.write_text("\n".join(lines) + "\n")
    return 0


def main(argv=None) -> int:
    sys.path.insert(0, str(HERE.parent))
    sys.path.insert(0, str(HERE))
    from exp4_compare import summary  # the same summary as the other Exp. 4 comparisons

    from lmnav.io.report import ks_2samp

    ap = argparse.ArgumentParser(prog="python docs/exp4_authors_cpp.py", description=__doc__.split("\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    t = sub.add_parser("table")
    t.add_argument("rundir", type=Path)
    t.add_argument("--authors", default=None, metavar="GITDIR")
    t.add_argument("--csv", type=Path, default=None, metavar="OUT", help="write seed,status,epochs here")
    ph = sub.add_parser("phase0")
    ph.add_argument("rundir", type=Path)
    ph.add_argument("--authors", default=None, metavar="GITDIR")
    ph.add_argument("--trials", type=int, default=11)
    ph.add_argument("--csv", type=Path, default=None, metavar="OUT")
    yw = sub.add_parser("yaw")
    yw.add_argument("rundir", type=Path)
    yw.add_argument("--out", type=Path, default=None, metavar="TXT")
    ts = sub.add_parser("tests")
    ts.add_argument("rundir", type=Path)
    ts.add_argument("--lmnav", action="append", default=[], metavar="TESTS_CSV")
    ts.add_argument("--out", type=Path, default=None, metavar="TXT")
    sa = sub.add_parser("start")
    sa.add_argument("rundir", type=Path)
    sa.add_argument("--out", type=Path, default=None, metavar="TXT")
    args = ap.parse_args(argv)
    if args.cmd == "start":
        return start(args)
    if args.cmd == "tests":
        return tests(args)
    if args.cmd == "phase0":
        return phase0(args)
    if args.cmd == "yaw":
        return yaw(args)
    if not args.rundir.is_dir():
        print(f"rundir: {args.rundir} is not a directory", file=sys.stderr)
        return 2
    runs = read_runs(args.rundir)
    if args.csv:
        with open(args.csv, "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(["seed", "status", "epochs"])
            w.writerows(runs)
    ended = [dict(trials=e, status=st) for _, st, e in runs if st != "unfinished"]
    conv = [r["trials"] for r in ended if r["status"] == "converged"]
    rows = {}
    if conv:
        rows["authors' code, rebuilt"] = summary(ended)
    auth = authors_runs(args.authors)
    if auth:
        rows["authors' results file"] = summary([dict(trials=e, status="converged") for e in auth])
    for name, files in LMNAV.items():
        rows[name] = summary(lmnav_rows(files))
    unfinished = [s for s, st, _ in runs if st == "unfinished"]
    print(f"rebuilt code: {len(runs)} seed directories, {len(conv)} converged, "
          f"{sum(1 for r in runs if r[1] == 'capped')} capped at 1,000, {len(unfinished)} unfinished"
          + (f" ({', '.join(map(str, unfinished))})" if unfinished else ""))
    if not auth:
        print(f"authors' reported: mean {AUTHORS_REPORTED[0]}, sd {AUTHORS_REPORTED[1]}, n {AUTHORS_REPORTED[2]}")
    ref = rows.get("authors' code, rebuilt")
    hdr = f"{'':44} {'n':>4} {'conv':>4} {'mean':>7} {'sd':>7} {'se':>6} {'median':>7} {'q1-q3':>11} {'min-max':>9}  KS vs rebuilt"
    print(hdr)
    for name, d in rows.items():
        ks = "" if ref is None or name == "authors' code, rebuilt" else ks_2samp(d["trials"], ref["trials"])
        kss = f"D {ks['D']:.2f} p {ks['p']:.3f}" if ks else ""
        print(f"{name:44} {d['n']:>4} {d['converged']:>4} {d['mean']:>7.1f} {d['sd']:>7.1f} {d['se']:>6.1f} "
              f"{d['median']:>7.0f} {d['q1']:>5.0f}-{d['q3']:<5.0f} {d['min']:>4}-{d['max']:<4}  {kss}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
