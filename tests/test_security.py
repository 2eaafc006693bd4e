"""Hostile and broken input (issue 23): one test (or more) per numbered case. Each reproduction
exits 2 with one line naming the cause, no traceback, and leaves nothing half-written.

Most cases are checked in-process or by CLI runs that stop before any compile; three run a tiny
study (2 seeds, epoch cap 3): the sweep name escape, the disk-full policies save and kill -9.
"""

from __future__ import annotations

import errno
import json
import os
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from conftest import ROOT, run_module

from lmnav.config import ConfigError, load_config
from lmnav.safeio import InputError, load_yaml_text, parse_number

EXPLOIT = ("[(c)for(c)in().__class__.__base__.__subclasses__()if(c.__name__=='catch_warnings')][0]()"
           "._module.__builtins__['open']('pwned','w').write('x')")
EXP1 = (ROOT / "configs/exp1.yaml").read_text()


class _Done:
    def __init__(self, rc, out, err):
        self.returncode, self.stdout, self.stderr = rc, out, err


def run_inproc(capsys, module, *args):
    """``python -m module args`` in this process (same code path as the CLI, no interpreter start:
    the background load of a shared machine makes each start take seconds)."""
    import importlib

    capsys.readouterr()
    try:
        rc = importlib.import_module(module).main([str(a) for a in args])
    except SystemExit as e:  # argparse
        rc = e.code
    out, err = capsys.readouterr()
    return _Done(rc, out, err)


def one_error_line(p, *needles):
    """rc 2, stderr is exactly one 'error: ...' line containing every needle, no traceback."""
    err = p.stderr.strip().splitlines()
    assert p.returncode == 2, (p.returncode, p.stderr[-2000:])
    assert len(err) == 1 and err[0].startswith("error: "), p.stderr[-2000:]
    assert "Traceback" not in p.stderr + p.stdout
    for n in needles:
        assert n in err[0], (n, err[0])
    return err[0]


def write_cfg(tmp_path, text, name="cfg.yaml"):
    p = tmp_path / name
    p.write_text(text)
    return p


def with_zeta(value: str) -> str:
    import re

    out, n = re.subn(r"(?m)^(\s+zeta:).*$", lambda m: f"{m.group(1)} {json.dumps(value)}", EXP1, count=1)
    assert n == 1
    return out


# --------------------------------------------------------------------------------------------
# 1. No code runs from a config value (whitelisted arithmetic instead of eval)
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("text,value", [
    ("pi - 0.2", 3.141592653589793 - 0.2), ("180/3.5", 180 / 3.5), ("-pi", -3.141592653589793),
    ("-PI - 0.2", -3.141592653589793 - 0.2), ("(1 + 2) * 3", 9.0), ("2**-3", 0.125), ("1e-3", 1e-3),
    ("+4", 4.0), ("2 ** 10", 1024.0), ("1_000", 1000.0), ("-2**2", -4.0), ("(((1)))", 1.0)])
def test_arithmetic_still_parses(text, value):
    assert parse_number(text) == pytest.approx(value, rel=0, abs=0)


@pytest.mark.parametrize("text", [
    EXPLOIT, "9**9**9", "10**400", "2**65", "1e308*10", "__import__('os')", "().__class__", "a", "pi()",
    "1 if 1 else 0", "[1]", "1j", "True", "lambda: 1", "1/0", "0**-1", "(-8)**0.5", "1<2", "1,2", "x=1",
    "-" * 50 + "1", "(1+" * 30 + "1" + ")" * 30, "1+" * 150 + "1", "", "inf", "nan", "\u0661"])
def test_anything_else_is_refused_quickly(text):
    t = time.perf_counter()
    with pytest.raises(InputError, match="zeta"):
        parse_number(text, "zeta")
    assert time.perf_counter() - t < 2


def test_every_shipped_config_loads_and_its_expressions_parse():
    for p in sorted((ROOT / "configs").glob("**/*.yaml")):
        load_config(p)


def test_exploit_in_a_config_runs_nothing_and_exits_2(env, tmp_path):
    cfg = write_cfg(tmp_path, with_zeta(EXPLOIT))
    p = run_module(env, "experiments.stats", cfg, "--seeds", "2", "--set", "learning.epoch_cap=3", timeout=120)
    one_error_line(p, "exploration.zeta", "expected a number")
    assert not (ROOT / "pwned").exists() and not (tmp_path / "pwned").exists()


def test_power_tower_is_refused_at_once(capsys, tmp_path):
    t = time.perf_counter()
    p = run_inproc(capsys, "experiments.stats", write_cfg(tmp_path, with_zeta("9**9**9")), "--seeds", "2")
    one_error_line(p, "exploration.zeta", "exponent")
    one_error_line(run_inproc(capsys, "experiments.stats", "exp1", "--set", "exploration.zeta=9**9**9"),
                   "exploration.zeta")
    assert time.perf_counter() - t < 30


def test_exploit_in_saved_policy_metadata_runs_nothing(env, tmp_path):
    import numpy as np

    from lmnav.config import config_to_dict
    from lmnav.io.checkpoint import save_policies
    from lmnav.study import POLICIES_FORMAT

    cfg = config_to_dict(load_config("exp1"))
    cfg["exploration"]["zeta"] = EXPLOIT
    meta = dict(format=POLICIES_FORMAT, experiment="exp1", config=cfg, physics="kinematic", seed=0,
                seeds_per_condition=1, condition_names=["with_ico"], conditions=["with_ico"], seeds=[0],
                trials=[None], converged=[False], diverged=[False], centre0=[[0.0, 0.0]], fingerprint="x")
    save_policies(tmp_path / "run" / "policies", np.zeros((1, 2, 4), np.float32), meta)
    p = run_module(env, "experiments.replay", "exp1", "--checkpoint", tmp_path / "run", timeout=120)
    one_error_line(p, "exploration.zeta", "saved config")
    assert not (ROOT / "pwned").exists() and not (tmp_path / "run" / "replay").exists()


def test_tampered_checkpoint_records_are_refused(tmp_path):
    from lmnav.io import checkpoint as ckpt

    for bad in ({"dtype": "O"}, {"dtype": "not-a-dtype"}, {"shape": [2**39, 2**39]}, {"shape": "x"}):
        recs = [{"path": "['weights']", "dtype": "<f4", "shape": [1, 2, 4], "sha256": "0", **bad}]
        with pytest.raises(ckpt.CheckpointError, match="corrupt"):
            ckpt._check_records(tmp_path, 0, recs)


# --------------------------------------------------------------------------------------------
# 2. Alias bombs and oversized files; 3. duplicate keys
# --------------------------------------------------------------------------------------------

BOMB = "a0: &a0 [x, x, x, x, x, x, x, x, x]\n" + "".join(
    f"a{i}: &a{i} [*a{i - 1}, *a{i - 1}, *a{i - 1}, *a{i - 1}, *a{i - 1}, *a{i - 1}, *a{i - 1}, *a{i - 1}, *a{i - 1}]\n"
    for i in range(1, 10))


def test_alias_bomb_is_refused_before_it_expands(env, tmp_path):
    import re

    text, n = re.subn(r"(?m)^description:.*$", lambda m: "description:\n" + textwrap.indent(BOMB, "  "), EXP1)
    assert n == 1
    cfg = write_cfg(tmp_path, text)
    assert cfg.stat().st_size < 8000
    t = time.perf_counter()
    with pytest.raises(ConfigError, match="alias"):
        load_config(cfg)
    assert time.perf_counter() - t < 1
    one_error_line(run_module(env, "experiments.stats", cfg, timeout=60), "alias", "not allowed")


def test_aliases_in_set_values_are_refused_too():
    with pytest.raises(ConfigError, match="alias"):
        load_config("exp1", ["description=[&a [1], *a]"])


def test_a_file_over_the_size_limit_is_not_read(tmp_path, monkeypatch):
    import builtins

    big = tmp_path / "big.yaml"
    big.write_text(EXP1 + "#" * (1 << 20))
    opened = []
    real = builtins.open
    monkeypatch.setattr(builtins, "open", lambda f, *a, **k: opened.append(f) or real(f, *a, **k))
    with pytest.raises(ConfigError, match="limit"):
        load_config(big)
    assert str(big) not in map(str, opened)


def test_deep_nesting_and_huge_literals_are_one_line_errors():
    for text in ("[" * 5000 + "]" * 5000, "a: " + "9" * 5000, "description: !!python/object:os.system [ls]"):
        with pytest.raises(InputError):
            load_yaml_text(text, "config")


@pytest.mark.parametrize("text,path", [
    (EXP1 + "\nseeds: 3\n", "seeds"),
    (EXP1.replace("  zeta:", "  zeta: 0.1\n  zeta:", 1), "exploration.zeta"),
    (EXP1.replace("role: subgoal", "role: subgoal, role: goal", 1), "arena.landmarks[0].role"),
])
def test_duplicate_keys_are_refused_with_their_path(tmp_path, text, path):
    cfg = write_cfg(tmp_path, text)
    with pytest.raises(ConfigError, match=r"duplicate key") as e:
        load_config(cfg)
    assert f"{path}: duplicate key" in str(e.value)


def test_duplicate_keys_cli(capsys, tmp_path):
    cfg = write_cfg(tmp_path, EXP1.replace("  zeta:", "  zeta: 0.1\n  zeta:", 1))
    one_error_line(run_inproc(capsys, "experiments.stats", cfg), "exploration.zeta: duplicate key")


# --------------------------------------------------------------------------------------------
# 4. Subgoals and goals inside the arena, outside the boxes; transmitters anywhere
# --------------------------------------------------------------------------------------------


def test_subgoal_outside_the_arena_is_refused():
    with pytest.raises(ConfigError, match=r"arena.landmarks\[0\].position: subgoal .* outside the arena"):
        load_config("exp1", ["arena.landmarks.0.position=[100, 0]"])


def test_goal_inside_a_box_is_refused():
    cfg = load_config("exp2")
    box = cfg.arena.boxes[0].centre
    goal = [i for i, lm in enumerate(cfg.arena.landmarks) if lm.role == "goal"][0]
    with pytest.raises(ConfigError, match=rf"arena.landmarks\[{goal}\].position: goal .* inside arena.boxes\[0\]"):
        load_config("exp2", [f"arena.landmarks.{goal}.position=[{box[0]}, {box[1]}]"])


def test_transmitters_may_lie_outside():
    cfg = load_config("exp2")
    t = [lm for lm in cfg.arena.landmarks if lm.role == "transmitter"]
    assert t and any(not cfg.arena.x_range[0] < lm.position[0] < cfg.arena.x_range[1] for lm in t)


def test_target_outside_cli(capsys):
    one_error_line(run_inproc(capsys, "experiments.stats", "exp1", "--set", "arena.landmarks.0.position=[100,0]"), "arena.landmarks[0].position", "outside the arena")


# --------------------------------------------------------------------------------------------
# 5. Unbounded sizes: refused before anything is allocated
# --------------------------------------------------------------------------------------------


def test_seeds_beyond_the_cap_cli(capsys):
    one_error_line(run_inproc(capsys, "experiments.stats", "exp1", "--seeds", "1000000000"), "--seeds")
    one_error_line(run_inproc(capsys, "experiments.sweep", "exp1", "--grid", "zeta=0.1:1:1000000000"),
                   "exploration.zeta", "cap")


def test_lane_cap_and_memory_estimate(monkeypatch):
    from lmnav import experiment, sweep

    cfg = load_config("exp1")
    t = time.perf_counter()
    with pytest.raises(ConfigError, match="cap"):
        experiment.prepare(cfg, seeds=10**9)
    with pytest.raises(ConfigError, match="cap"):
        sweep.plan(cfg, sweep.grid("zeta=0.1:1:1000", "mu=0.1:0.9:1000"), seeds=2)
    assert time.perf_counter() - t < 30
    monkeypatch.setattr(experiment, "available_memory", lambda n_devices=1: 1 << 30)
    with pytest.raises(ConfigError, match=r"--seeds: 40,000 lanes need about .* more than the 1.0 GiB available"):
        experiment.prepare(cfg, seeds=20_000)
    with pytest.raises(ConfigError, match="more than the 1.0 GiB available"):
        sweep.plan(cfg, sweep.grid("zeta=0.1:1:100", "mu=0.1:0.9:100"), seeds=2)
    assert experiment.prepare(cfg, seeds=2).keys.shape[0] == 4  # small studies are unaffected


@pytest.mark.parametrize("module,args", [
    ("experiments.stats", ["exp1", "--seeds", "20000"]),
    ("experiments.ablations", ["exp1", "--seeds", "20000", "--only", "code"]),
    ("experiments.mjx_study", ["exp1", "--physics", "kinematic", "--seeds", "40000"]),
    ("experiments.bench", ["exp1", "--lanes", "40000", "--skip-stats", "--skip-loop", "--skip-numpy"]),
    ("experiments.sweep", ["exp1", "--grid", "zeta=0.1:1:100", "--grid", "mu=0.1:0.9:100", "--seeds", "2"]),
])
def test_every_cli_refuses_what_will_not_fit(module, args, monkeypatch, capsys):
    import importlib

    from lmnav import experiment

    monkeypatch.setattr(experiment, "available_memory", lambda n_devices=1: 1 << 30)
    rc = importlib.import_module(module).main(args)
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "1.0 GiB available" in err[0], err


def test_integer_options_are_bounded(capsys):
    one_error_line(run_inproc(capsys, "experiments.stats", "exp1", "--chunk-steps", str(10**14)),
                   "--chunk-steps")
    one_error_line(run_inproc(capsys, "experiments.stats", "exp1", "--seed", str(10**30)), "--seed")


# --------------------------------------------------------------------------------------------
# 6. Output names stay inside --out (one place: lmnav.safeio.out_file)
# --------------------------------------------------------------------------------------------


def test_sweep_condition_name_cannot_escape(env, tmp_path):
    evil = "x/../../ESCAPED"
    text = EXP1.replace("conditions:", f"conditions:\n  {json.dumps(evil)}: {{ico.enabled: true}}", 1)
    work = tmp_path / "a" / "b"
    work.mkdir(parents=True)
    out = work / "out"
    cfg = write_cfg(tmp_path, text)
    p = run_module(env, "experiments.sweep", cfg, "--grid", "zeta=0.1,0.2", "--grid", "mu=0.2,0.3", "--seeds", "1",
                   "--set", "learning.epoch_cap=2", "--chunk-steps", "3000", "--quiet",
                   "--out", out, timeout=400)
    assert p.returncode == 0, p.stderr[-2000:]
    made = sorted(q.relative_to(tmp_path) for q in tmp_path.rglob("*") if q.is_file() and q != cfg)
    assert made and all(q.parts[:3] == ("a", "b", "out") for q in made), made
    assert any("ESCAPED" in q.name and q.suffix == ".png" for q in made)
    from lmnav.io.results import verify_outputs

    assert verify_outputs(out)[1] == []


def test_out_file_keeps_names_inside(tmp_path):
    from lmnav.safeio import out_file, safe_name

    for name in ("../../x", "/etc/passwd", "a/../../b", "..", "\u00e9\u00e9", "x" * 500):
        p = out_file(tmp_path, name)
        assert p.parent == tmp_path and not p.name.startswith(".") and len(p.name) <= 100
    assert safe_name("with_ico") == "with_ico"


def test_conditions_whose_file_names_collide_are_refused(tmp_path):
    text = EXP1.replace("conditions:", "conditions:\n  'a/b': {ico.enabled: true}\n  'a_b': {ico.enabled: true}", 1)
    with pytest.raises(ConfigError, match="file name 'a_b'"):
        load_config(write_cfg(tmp_path, text))


# --------------------------------------------------------------------------------------------
# 7. Output paths checked before the work; 9. overlapping folders
# --------------------------------------------------------------------------------------------


@pytest.fixture
def readonly_dir(tmp_path):
    """A read-only folder even for root: a read-only tmpfs mount (skipped where mounting is not
    allowed); the /proc cases below need no mount."""
    d = tmp_path / "ro"
    d.mkdir()
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", "ro,size=64k", "tmpfs", str(d)], capture_output=True)
    if r.returncode != 0:
        pytest.skip(f"cannot mount a read-only tmpfs here: {r.stderr.decode().strip()}")
    yield d
    subprocess.run(["umount", str(d)], check=False)


@pytest.mark.parametrize("module,flag", [("experiments.stats", "--out"), ("experiments.bench", "--json"),
                                         ("experiments.mjx_study", "--json"), ("experiments.sweep", "--out"),
                                         ("experiments.ablations", "--out")])
def test_unwritable_output_is_refused_before_the_work(capsys, module, flag, tmp_path):
    target = "/proc/lmnav_out" + (".json" if flag == "--json" else "")
    extra = ["--grid", "zeta=0.1,0.2"] if module.endswith("sweep") else []
    t = time.perf_counter()
    one_error_line(run_inproc(capsys, module, "exp1", flag, target, *extra), flag, "lmnav_out")
    assert time.perf_counter() - t < 60
    afile = tmp_path / "afile"
    afile.write_text("x")
    one_error_line(run_inproc(capsys, module, "exp1", flag, afile / "sub", *extra), flag, "not a directory")


def test_read_only_out_as_root(capsys, readonly_dir):
    one_error_line(run_inproc(capsys, "experiments.stats", "exp1", "--out", readonly_dir / "out"),
                   "--out", "not writable", "Read-only")


@pytest.mark.parametrize("ck,out", [("X/policies", "X"), ("X", "X"), ("X", "X/results"), ("X/.", "X")])
def test_overlapping_folders_are_refused(capsys, tmp_path, ck, out):
    p = run_inproc(capsys, "experiments.stats", "exp1", "--checkpoint-dir", tmp_path / ck, "--out", tmp_path / out)
    one_error_line(p, "--checkpoint-dir", "--out")
    assert not (tmp_path / "X").exists()


def test_directory_as_config_path(capsys, tmp_path):
    d = tmp_path / "cfg.yaml"
    d.mkdir()
    one_error_line(run_inproc(capsys, "experiments.stats", d), "is a directory")
    one_error_line(run_inproc(capsys, "experiments.stats", tmp_path), "is a directory")


# --------------------------------------------------------------------------------------------
# 8. A full disk during the policies write; 10. kill -9 mid-write
# --------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def tiny_result():
    from lmnav.study import run_with_checkpoints

    cfg = load_config("exp1", ["learning.epoch_cap=3"])
    return cfg, run_with_checkpoints(cfg, seeds=2, chunk_steps=3000)


@pytest.fixture
def full_disk(tmp_path):
    """A 256 KiB tmpfs, filled to leave about 16 KiB free (skipped where mounting is not allowed)."""
    d = tmp_path / "disk"
    d.mkdir()
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=256k", "tmpfs", str(d)], capture_output=True)
    if r.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {r.stderr.decode().strip()}")
    (d / "filler").write_bytes(b"\0" * (240 << 10))
    yield d
    subprocess.run(["umount", str(d)], check=False)


def test_disk_full_during_the_policies_write(tiny_result, full_disk, capsys):
    from experiments._cli import run_guarded
    from lmnav.study import write_outputs

    cfg, res = tiny_result
    out = full_disk / "out"
    rc = run_guarded(lambda: write_outputs(cfg, res, out, figures=False))
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1, err
    assert "No space left on device" in err[0] and str(out) in err[0], err
    left = [p.name for p in full_disk.rglob("*")]
    assert not [n for n in left if "tmp" in n], left
    assert "manifest.json" not in left  # the folder says it is incomplete


def test_disk_full_in_any_atomic_write_names_the_file(tmp_path, monkeypatch, capsys):
    from experiments._cli import run_guarded
    from lmnav.io import results as rio

    def enospc(*a, **k):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(rio.os, "replace", enospc)
    rc = run_guarded(lambda: rio.atomic_write_text(tmp_path / "stats.json", "{}"))
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and err == [f"error: {tmp_path / 'stats.json'}: No space left on device"], err
    assert list(tmp_path.iterdir()) == []


def test_orbax_failure_leaves_no_tmp_folder(tmp_path, monkeypatch):
    import numpy as np
    import orbax.checkpoint as ocp

    from lmnav.io import checkpoint as ckpt

    real = ocp.CheckpointManager.save

    def fail_after_tmp(self, step, *a, **k):
        (Path(self.directory) / f"{step}.orbax-checkpoint-tmp").mkdir()
        raise ValueError("RESOURCE_EXHAUSTED: Failed writing: No space left on device [os_error_code='28']")

    monkeypatch.setattr(ocp.CheckpointManager, "save", fail_after_tmp)
    with pytest.raises(ckpt.CheckpointError, match=r"cannot write .*policies/0: No space left on device"):
        ckpt.save_policies(tmp_path / "policies", np.zeros((1, 2, 3)), {})
    assert list(tmp_path.iterdir()) == []
    monkeypatch.setattr(ocp.CheckpointManager, "save", real)


KILL = """
import os, signal, sys
from experiments import stats
from lmnav.io import checkpoint
out = sys.argv[1]
tiny = ["exp1", "--seeds", "2", "--set", "learning.epoch_cap=3", "--chunk-steps", "3000", "--no-figures", "--quiet"]
assert stats.main(tiny + ["--out", out]) == 0
checkpoint.save_policies = lambda *a, **k: os.kill(os.getpid(), signal.SIGKILL)
stats.main(tiny + ["--seed", "1", "--out", out])
"""


def test_kill_9_mid_write_leaves_a_folder_that_says_so(env, tmp_path):
    from lmnav.io.checkpoint import load_policies
    from lmnav.io.results import read_stats, verify_outputs

    out = tmp_path / "out"
    p = subprocess.run([sys.executable, "-c", KILL, str(out)], cwd=ROOT, env=env, capture_output=True, text=True,
                       timeout=400)
    assert p.returncode == -9, p.stderr[-2000:]
    run_id, problems = verify_outputs(out)
    assert run_id is None and problems and "manifest.json: missing" in problems[0]
    _, meta = load_policies(out / "policies")
    assert read_stats(out)["run_id"] != meta["run_id"]  # stats.json is the second run's, the policies the first's
    assert not [q for q in out.rglob("*") if q.name.endswith(".tmp") or "orbax-checkpoint-tmp" in q.name]


def test_manifest_detects_a_file_of_another_run(tmp_path):
    from lmnav.io import results as rio

    rio.begin_outputs(tmp_path)
    f = rio.atomic_write_text(tmp_path / "a.csv", "1\n")
    rio.finish_outputs(tmp_path, "run-1", [f])
    assert rio.verify_outputs(tmp_path) == ("run-1", [])
    f.write_text("2\n")
    assert rio.verify_outputs(tmp_path) == ("run-1", ["a.csv: not the file of run run-1"])


# --------------------------------------------------------------------------------------------
# 11. Small things
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("module", ["experiments.ablations", "experiments.mjx_study"])
def test_help_explains_every_option(module):
    import importlib

    ap = importlib.import_module(module).build_parser()
    for action in ap._actions:
        assert action.help and len(action.help) > 10, f"{module}: {action.option_strings or action.dest} has no help"


def test_progress_line_keeps_the_eta_at_any_width():
    from lmnav.io.progress import Progress

    p = Progress(1500, label="code+no_ico+batch: ")
    s = dict(trials_min=12, trials_median=300.0, trials_max=1500, converged=55, total=120, done=60,
             steps=12_345_678, elapsed_s=400.0, diverged=1)
    assert len(p.line(s)) > 120
    for w in (200, 119, 100, 80, 60, 40, 20, 12):
        t = p.line(s, w)
        assert len(t) <= w and "ETA" in t, (w, t)
