"""Trials to convergence of the authors' committed Exp. 4 C++ code, rebuilt and run headless,
against the authors' reported runs and lmnav's Exp. 4 statistics (docs/exp4.md, "The authors'
committed code, rebuilt").

    python docs/exp4_authors_cpp.py table RUNDIR [--authors GITDIR] [--csv OUT]
    python docs/exp4_authors_cpp.py phase0 RUNDIR --authors GITDIR [--trials 11] [--csv OUT]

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
LMNAV = {  # lmnav's 60-seed calls, two key sets each (docs/exp4.md, "Results")
    "lmnav, reset (26, -15) (default)": ("exp4_trials.csv", "exp4_seed1_trials.csv"),
    "lmnav, reset (27, -15) (robot.reset=null)": ("exp4_reset27_trials.csv", "exp4_reset27_seed1_trials.csv"),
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
    args = ap.parse_args(argv)
    if args.cmd == "phase0":
        return phase0(args)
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
