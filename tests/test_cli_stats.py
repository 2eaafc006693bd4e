"""experiments.stats end to end: progress lines, Ctrl-C (SIGINT) -> checkpoint + exit 130 + resume,
divergence reporting, and argument/config validation (exit 2, one line, nothing written).

Tiny runs only (2 seeds, epoch cap 6-8, small chunks); CLI runs are subprocesses sharing a
persistent JAX compilation cache under .pytest_cache.
"""

from __future__ import annotations

import io
import json
import re
import shlex
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from conftest import ROOT, TINY, run_module

from experiments import stats
from lmnav.io import checkpoint as ckpt
from lmnav.io.progress import Progress, eta_seconds, format_duration
from lmnav.io.results import read_trials_csv

PROGRESS_RE = re.compile(r"^(exp\d): trials min/med/max \d+/\d+/\d+ \(cap \d+\) \| converged \d+/\d+, "
                         r"finished \d+/\d+, diverged \d+ \| [\d,]+ steps \| elapsed \d+:\d\d \| ETA (\?|\d+:\d\d)$")




def cli(env, *args, timeout=400):
    return run_module(env, "experiments.stats", *args, timeout=timeout)


# --------------------------------------------------------------------------------------------
# Ctrl-C
# --------------------------------------------------------------------------------------------


def test_sigint_saves_exits_130_and_resumes_to_the_uninterrupted_result(env, tmp_path):
    ck, out = tmp_path / "ck", tmp_path / "out"
    study = ["exp2", "--seeds", "2", "--set", "learning.epoch_cap=8", "--chunk-steps", "1000", "--no-figures"]
    p = subprocess.Popen([sys.executable, "-m", "experiments.stats", *study, "--progress-every", "0",
                          "--checkpoint-dir", str(ck), "--out", str(out)],
                         cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    head = []
    try:
        for line in p.stderr:
            head.append(line)
            if "trials min/med/max" in line:
                p.send_signal(signal.SIGINT)
                break
        _, tail = p.communicate(timeout=300)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
    err = "".join(head) + tail
    assert p.returncode == 130, err
    assert "interrupt: finishing the current chunk" in err and "Traceback" not in err
    progress = [ln for ln in err.splitlines() if "trials min/med/max" in ln]
    assert progress and all(PROGRESS_RE.match(ln) for ln in progress), progress
    assert "Resume with:" in err
    assert ckpt.latest_step(ck) is not None, "no checkpoint saved on Ctrl-C"
    assert not out.exists(), "an interrupted run must not write results"
    cmd = shlex.split(err.split("Resume with:")[1].strip().splitlines()[0])
    assert cmd[:3] == ["python", "-m", "experiments.stats"] and cmd[-1] == "--resume"
    r = subprocess.run([sys.executable, *cmd[1:]], cwd=ROOT, env=env, capture_output=True, text=True, timeout=400)
    assert r.returncode == 0, r.stderr
    assert "resumed after chunk" in r.stdout
    u = cli(env, *study, "--quiet", "--out", tmp_path / "uninterrupted")
    assert u.returncode == 0, u.stderr
    assert (out / "trials.csv").read_bytes() == (tmp_path / "uninterrupted/trials.csv").read_bytes()
    w1, m1 = ckpt.load_policies(out / "policies")
    w2, m2 = ckpt.load_policies(tmp_path / "uninterrupted/policies")
    assert np.array_equal(w1, w2, equal_nan=True) and m1["centre0"] == m2["centre0"]


# --------------------------------------------------------------------------------------------
# Divergence
# --------------------------------------------------------------------------------------------


def test_diverged_seeds_are_reported_and_never_converged(env, tmp_path):
    out = tmp_path / "o"
    r = cli(env, "exp1", "--condition", "with_ico", *TINY, "--set", "learning.actor_lr=1e30", "--quiet",
            "--no-figures", "--out", out)
    assert r.returncode == 0, r.stderr
    assert "trials min/med/max" not in r.stderr  # --quiet
    assert "DIVERGED" in r.stdout and "seeds 0, 1" in r.stdout
    payload = json.loads((out / "stats.json").read_text())
    assert payload["config"]["learning"]["actor_lr"] == 1e30  # the --set override is on record
    s = payload["conditions"]["with_ico"]
    assert s["diverged"] == 2 and s["diverged_seeds"] == [0, 1]
    assert s["converged"] == 0 and s["trials"] == [None, None] and s["mean"] is None
    rows = read_trials_csv(out)
    assert [(r_["converged"], r_["trials"]) for r_ in rows] == [(False, None), (False, None)]
    text = (out / "trials.csv").read_text().splitlines()
    assert text[0] == "seed,condition,trials,converged,diverged,status,epochs"
    assert all(",0,1,diverged," in ln for ln in text[1:])
    w, meta = ckpt.load_policies(out / "policies")
    assert meta["diverged"] == [True, True] and not np.isfinite(w).all()


# --------------------------------------------------------------------------------------------
# Validation: exit 2, one line, nothing written
# --------------------------------------------------------------------------------------------

BAD = [
    (["exp1", "--set", "learning.nope=1"], "unknown key"),
    (["exp1", "--set", "nokey"], "expected KEY=VALUE"),
    (["exp1", "--set", "learning.epoch_cap=abc"], "learning.epoch_cap"),
    (["exp1", "--set", "learning.epoch_cap=0"], "learning.epoch_cap"),
    (["exp9"], "unknown experiment"),
    (["{tmp}/missing.yaml"], "no such file"),
    (["{tmp}/evil.yaml"], "not valid YAML"),
    (["exp1", "--seeds", "0"], "--seeds"),
    (["exp1", "--resume"], "--resume needs --checkpoint-dir"),
    (["exp1", "--chunk-steps", "0"], "--chunk-steps"),
    (["exp1", "--keep", "0", "--checkpoint-dir", "{tmp}/ck"], "--keep"),
    (["exp1", "--progress-every", "-1"], "--progress-every"),
    (["exp1", "--stop-after-chunks", "0"], "--stop-after-chunks"),
    (["exp1", "--condition", "nope"], "unknown"),
    (["exp1", "--no-figures"], "--out"),
    (["exp1", "--out", "{tmp}/afile"], "not a directory"),
    (["exp1", "--checkpoint-dir", "{tmp}/afile"], "not a directory"),
    (["exp1", "--checkpoint-dir", "{tmp}/ck", "--resume"], "no such directory"),
]


@pytest.mark.parametrize("argv,expect", BAD, ids=[f"{i}-{e[:18]}" for i, (_, e) in enumerate(BAD)])
def test_bad_input_exits_2_with_one_line_and_writes_nothing(argv, expect, tmp_path, capsys):
    (tmp_path / "afile").write_text("x")
    marker = tmp_path / "hacked"
    (tmp_path / "evil.yaml").write_text(f"!!python/object/apply:os.system ['touch {marker}']\n")
    before = sorted(p.name for p in tmp_path.iterdir())
    argv = [a.replace("{tmp}", str(tmp_path)) for a in argv]
    rc = stats.main(argv + ["--out", str(tmp_path / "o")] if "--out" not in argv and "--no-figures" not in argv
                    else argv)
    err = capsys.readouterr().err
    assert rc == 2, err
    assert err.startswith("error: ") and expect in err, err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert sorted(p.name for p in tmp_path.iterdir()) == before  # no output dir, no checkpoint dir
    assert not marker.exists()  # yaml.safe_load: no object construction


@pytest.mark.parametrize("argv", [["exp1", "--seeds", "abc"], ["exp1", "--physics", "bogus"], []])
def test_argparse_errors_exit_2(argv, capsys):
    with pytest.raises(SystemExit) as e:
        stats.main(argv)
    assert e.value.code == 2
    assert "Traceback" not in capsys.readouterr().err


def test_bad_input_in_a_real_process(env, tmp_path):
    r = cli(env, "exp1", "--seeds", "0", "--out", tmp_path / "o")
    assert r.returncode == 2 and r.stdout == ""
    assert r.stderr.strip() == "error: --seeds: must be >= 1, got 0"
    assert not (tmp_path / "o").exists()


# --------------------------------------------------------------------------------------------
# Progress lines (unit)
# --------------------------------------------------------------------------------------------


def _summ(tmin, tmed, tmax, done, total=4, conv=0, el=10.0, div=0):
    return dict(trials_min=tmin, trials_median=tmed, trials_max=tmax, converged=conv, done=done, total=total,
                steps=12345, elapsed_s=el, diverged=div)


class _Clock:
    def __init__(self):
        self.t = 0.0

    def __call__(self):
        return self.t


def test_progress_line_and_non_interactive_rate(monkeypatch):
    clock = _Clock()
    monkeypatch.setattr("lmnav.io.progress.time.monotonic", clock)
    buf = io.StringIO()
    prog = Progress(100, every_s=10.0, stream=buf, label="exp1")
    prog(_summ(2, 3, 5, 0, el=4.0))
    line = buf.getvalue().strip()
    assert PROGRESS_RE.match(line), line
    assert line == ("exp1: trials min/med/max 2/3/5 (cap 100) | converged 0/4, finished 0/4, diverged 0 "
                    "| 12,345 steps | elapsed 0:04 | ETA 3:16")
    clock.t = 3.0
    prog(_summ(3, 4, 6, 0))  # held back: < 10 s since the last line
    assert len(buf.getvalue().splitlines()) == 1
    clock.t = 12.0
    prog(_summ(4, 5, 7, 1))
    assert len(buf.getvalue().splitlines()) == 2
    clock.t = 13.0
    prog(_summ(5, 6, 8, 2))  # held back ...
    prog.close()  # ... and printed on close (e.g. after an early stop)
    assert len(buf.getvalue().splitlines()) == 3
    clock.t = 14.0
    prog(_summ(6, 6, 8, 4, conv=3))  # the final line is always printed
    assert buf.getvalue().splitlines()[-1].endswith("ETA 0:00")


def test_progress_quiet_and_tty():
    buf = io.StringIO()
    q = Progress(10, quiet=True, stream=buf)
    q(_summ(1, 1, 1, 0))
    q.close()
    assert buf.getvalue() == "" and len(q.lines) == 1

    class TTY(io.StringIO):
        def isatty(self):
            return True

    t = TTY()
    p = Progress(10, stream=t, every_s=1e9)
    p(_summ(1, 1, 1, 0))
    p(_summ(2, 2, 2, 1))
    p.close()
    assert t.getvalue().count("\r") == 2 and t.getvalue().endswith("\n")


def test_eta():
    assert eta_seconds(_summ(0, 0, 0, 0), 100) == float("inf")  # nothing known yet
    assert format_duration(float("inf")) == "?"
    assert eta_seconds(_summ(3, 3, 3, 4), 100) == 0.0  # all finished
    # half the lanes finished after 10 s -> 10 s; cap bound (100-10)*10/10 = 90 s -> 10 s
    assert eta_seconds(_summ(10, 20, 30, 2), 100) == pytest.approx(10.0)
    # no lane finished: the slowest lane reaching the cap: (100 - 5) * 10 / 5 = 190 s
    assert eta_seconds(_summ(5, 6, 7, 0), 100) == pytest.approx(190.0)
    assert format_duration(3725) == "1:02:05" and format_duration(65) == "1:05"


# --------------------------------------------------------------------------------------------
# A config cannot make lmnav write outside --out
# --------------------------------------------------------------------------------------------


@pytest.mark.filterwarnings("ignore:No artists with labels")  # plots.plot_histogram with nothing to label
def test_condition_names_cannot_escape_the_output_directory(tmp_path):
    from lmnav.config import load_config
    from lmnav.experiment import StudyResult
    from lmnav.study import safe_name, write_figures

    assert safe_name("../../etc/passwd") == "_.._etc_passwd" and safe_name("with_ico") == "with_ico"
    assert "/" not in safe_name("a/b") and not safe_name("..").startswith(".")
    cfg = load_config("exp1")
    evil = "../../escaped"
    n = 2
    res = StudyResult(
        experiment="exp1", physics="kinematic", conditions=[evil] * n, seeds=list(range(n)), condition_names=[evil],
        trials=[None] * n, converged=np.zeros(n, bool), diverged=np.ones(n, bool), epochs=np.ones(n, int),
        total_steps=np.ones(n, int), w1=np.zeros(n), weights=np.full((n, 2, 4), np.nan, np.float32), history={},
        wall_s=0.0, compile_s=0.0, device="cpu")
    out = tmp_path / "a" / "b" / "out"
    out.mkdir(parents=True)
    files = write_figures(cfg, res, out)
    assert files and all(Path(f).resolve().parent == out.resolve() for f in files)
    assert sorted(p.name for p in tmp_path.rglob("*") if p.is_file()) == [Path(f).name for f in files]


# --------------------------------------------------------------------------------------------
# Where censored seeds stopped (report, stats.json "censored", tests.csv)
# --------------------------------------------------------------------------------------------


def _fake_result(reached_per_trial, test_every=10, cap=60):
    """A one-lane StudyResult whose history is hand-written: trials 0, 10, 20, ... are tests."""
    from lmnav.experiment import StudyResult

    n = len(reached_per_trial)
    hist = {k: np.zeros((1, cap), np.int32) for k in ("steps", "reached")}
    hist["test"] = np.zeros((1, cap), bool)
    hist["reached"][0, :n] = reached_per_trial
    hist["steps"][0, :n] = 100 + np.arange(n)
    hist["test"][0, :n] = (np.arange(n) % test_every) == 0
    return StudyResult(experiment="exp2", physics="kinematic", conditions=["with_ico"], seeds=[7],
                       condition_names=["with_ico"], trials=[None], converged=np.array([False]),
                       diverged=np.array([False]), epochs=np.array([n]), total_steps=np.array([1]),
                       w1=np.zeros(1), weights=np.zeros((1, 2, 3)), history=hist, wall_s=0.0, compile_s=0.0,
                       device="cpu")


def test_stuck_phase_and_tests_csv_by_hand():
    from lmnav import study
    from lmnav.config import load_config

    # tests (trials 0, 10, ..., 50) reach 0, 2, 3, 1, 1, 1: the last three end in phase 1 and no
    # test got further after trial 30
    reached = [0] * 60
    for t, r in zip(range(0, 60, 10), (0, 2, 3, 1, 1, 1)):
        reached[t] = r
    res = _fake_result(reached)
    tests = study.test_progress(res, 0)
    assert tests == [(0, 0, 100), (10, 2, 110), (20, 3, 120), (30, 1, 130), (40, 1, 140), (50, 1, 150)]
    sp = study.stuck_phase(tests, last=3)
    assert sp == {"phase": 1, "tests_ending_there": 3, "of_last": 3, "no_test_further_since_trial": 30,
                  "first_test_trial": 0}
    assert study.stuck_phase(tests, last=6)["phase"] == 1  # mode of 0, 2, 3, 1, 1, 1
    assert study.stuck_phase([]) is None
    cfg = load_config("exp2")
    det = study.censored_detail(cfg, res)["with_ico"]
    assert det[0]["seed"] == 7 and det[0]["phase"] == 1 and det[0]["target"] == cfg.arena.sequence[1]
    text = study.tests_csv_text(cfg, res).splitlines()
    assert text[0] == "seed,condition,trial,reached,steps" and text[1:3] == ["7,with_ico,0,0,100", "7,with_ico,10,2,110"]
    assert len(text) == 7
    assert (f"test trials ended in phase 1 (before {cfg.arena.sequence[1]}); no test got further since trial 30"
            in study.report(cfg, res))
    never = _fake_result([1 if t % 10 == 0 else 0 for t in range(40)])  # every test ends in phase 1
    assert "no test ever got further" in study.report(cfg, never)
