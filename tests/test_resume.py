"""Checkpoint / resume of experiments.stats: interrupted + resumed == uninterrupted, bit for bit;
refusal of other studies; corrupt or truncated checkpoints are reported, never used.

Tiny runs (exp1, 2 seeds per condition, epoch cap 6, 3000-step chunks); the CLI runs as a
subprocess with a per-session persistent JAX compilation cache.
"""

from __future__ import annotations

import glob
import json
import os
import shutil
from pathlib import Path

import jax
import numpy as np
import pytest

from conftest import TINY, nontrivial_png, run_module

from experiments import stats
from lmnav import experiment, loop, runner
from lmnav.config import load_config
from lmnav.io import checkpoint as ckpt
from lmnav.study import quiet_async_noise





def cli(env, *args, timeout=400):
    return run_module(env, "experiments.stats", *args, timeout=timeout)


@pytest.fixture(scope="module")
def runs(tmp_path_factory, env):
    base = tmp_path_factory.mktemp("resume")
    a = cli(env, "exp1", *TINY, "--quiet", "--keep", "50", "--checkpoint-dir", base / "a_ck",
            "--out", base / "a_out")
    assert a.returncode == 0, a.stderr
    b1 = cli(env, "exp1", *TINY, "--progress-every", "0", "--no-figures", "--keep", "50",
             "--checkpoint-dir", base / "b_ck", "--out", base / "b_out", "--stop-after-chunks", "2")
    assert b1.returncode == stats.EXIT_STOPPED, b1.stderr
    assert not (base / "b_out").exists(), "an interrupted run must not write results"
    b2 = cli(env, "exp1", *TINY, "--quiet", "--no-figures", "--keep", "50", "--checkpoint-dir", base / "b_ck",
             "--out", base / "b_out", "--resume")
    assert b2.returncode == 0, b2.stderr
    return dict(base=base, a=a, b1=b1, b2=b2)



def _target():
    cfg = load_config("exp1", ["learning.epoch_cap=6"])
    batch = experiment.prepare(cfg, 2, 0)
    return jax.eval_shape(loop.make_batch(batch.static)[0], batch.keys, batch.params)


def _leaves_equal(s1, s2) -> bool:
    l1, l2 = jax.tree_util.tree_leaves(s1), jax.tree_util.tree_leaves(s2)
    return len(l1) == len(l2) and all(np.array_equal(np.asarray(x), np.asarray(y), equal_nan=True)
                                      for x, y in zip(l1, l2))


def test_resumed_run_equals_uninterrupted_bitwise(runs):
    base = runs["base"]
    # per-seed results
    assert (base / "a_out/trials.csv").read_bytes() == (base / "b_out/trials.csv").read_bytes()
    wa, ma = ckpt.load_policies(base / "a_out/policies")
    wb, mb = ckpt.load_policies(base / "b_out/policies")
    assert wa.dtype == np.float32 and wa.shape[0] == 4
    assert np.array_equal(wa, wb, equal_nan=True)  # final weights, bitwise
    for k in ("trials", "converged", "diverged", "centre0", "conditions", "seeds"):
        assert ma[k] == mb[k], k
    # the same chunk schedule: every chunk's state bitwise equal, same batch widths
    steps_a, steps_b = ckpt.all_steps(base / "a_ck"), ckpt.all_steps(base / "b_ck")
    assert steps_a == steps_b and len(steps_a) >= 4
    target = _target()
    widths = []
    for st in steps_a:
        sa, meta_a = ckpt.restore(base / "a_ck", target, step=st)
        sb, meta_b = ckpt.restore(base / "b_ck", target, step=st)
        assert _leaves_equal(sa, sb), f"chunk {st} differs"
        assert meta_a["width"] == meta_b["width"] and meta_a["lanes_done"] == meta_b["lanes_done"]
        widths.append(meta_a["width"])
    if runner.study_devices(4) == 1:
        assert widths[0] == 4 and widths[-1] < 4, widths  # lanes were compacted
    else:  # 4 lanes on 2 (host) devices: never below 2 lanes a device (test_host_devices compacts)
        assert set(widths) == {4}, widths
    assert "resumed after chunk 1" in runs["b2"].stdout


def test_exp1_figures(runs):
    """The uninterrupted run wrote the paper's figures (the resumed one did not: same results)."""
    out = runs["base"] / "a_out"
    for name in ("hist_with_ico.png", "hist_without_ico.png", "conditions.png", "actor_weights.png",
                 "ico_weight.png", "arena_greedy.png"):
        nontrivial_png(out / name)
    st = json.loads((out / "stats.json").read_text())
    tr = st["trace"]
    # the traced lane: with_ico seed 0 (nothing converges at epoch cap 6: the first lane that did not diverge)
    assert tr["condition"] == "with_ico" and tr["seed"] == 0
    assert tr["epochs_trace"] == tr["epochs_batched"] == 6
    # the re-run replays the main run's width schedule: bitwise the batched lane
    assert tr["schedule_replayed"] and tr["bitwise_equal"] and tr["max_abs_weight_diff"] == 0.0


def test_stop_message_and_resume_command(runs):
    err = runs["b1"].stderr
    assert "Resume with:" in err and "Traceback" not in err
    cmd = err.split("Resume with:")[1].strip().splitlines()[0]
    assert cmd.startswith("python -m experiments.stats exp1") and cmd.endswith("--resume")
    assert "--stop-after-chunks" not in cmd and "--chunk-steps 3000" in cmd
    assert err.count("trials min/med/max") == 2  # one progress line per chunk (--progress-every 0)


def _main_rc(capsys, argv):
    rc = stats.main([str(a) for a in argv])
    err = capsys.readouterr().err
    return rc, err


_STUDY = ["exp1", "--seeds", "2", "--set", "learning.epoch_cap=6", "--chunk-steps", "3000"]


def _with(flag, value):
    argv = list(_STUDY)
    if flag in argv:
        argv[argv.index(flag) + 1] = value
    else:
        argv += [flag, value]
    return argv


@pytest.mark.parametrize("argv,expect", [
    (_with("--seeds", "3"), "seeds: 2 (checkpoint) vs 3 (now)"),
    (_with("--seed", "5"), "seed: 0 (checkpoint) vs 5 (now)"),
    (_with("--set", "learning.epoch_cap=7"), "learning.epoch_cap: 6 (checkpoint) vs 7 (now)"),
    (_with("--condition", "with_ico"), "conditions: ['with_ico', 'without_ico'] (checkpoint) vs ['with_ico']"),
    (_with("--chunk-steps", "2000"), "--chunk-steps 3000"),
], ids=["seeds", "seed", "config", "conditions", "chunk_steps"])
def test_resume_refuses_a_different_study(runs, capsys, argv, expect):
    ck = runs["base"] / "b_ck"
    before = ckpt.all_steps(ck)
    rc, err = _main_rc(capsys, argv + ["--checkpoint-dir", ck, "--resume", "--quiet"])
    assert rc == 2, err
    assert err.startswith("error: --resume:") and expect in err and "Traceback" not in err
    assert len(err.strip().splitlines()) == 1
    assert ckpt.all_steps(ck) == before


def test_fresh_run_refuses_a_used_checkpoint_dir(runs, capsys, tmp_path):
    rc, err = _main_rc(capsys, ["exp1", *TINY, "--checkpoint-dir", runs["base"] / "b_ck", "--out", tmp_path / "o"])
    assert rc == 2 and "already holds checkpoints" in err and "--resume" in err
    assert not (tmp_path / "o").exists()


def test_resume_without_a_checkpoint(capsys, tmp_path):
    rc, err = _main_rc(capsys, ["exp1", *TINY, "--checkpoint-dir", tmp_path / "nope", "--resume"])
    assert rc == 2 and "no such directory" in err and not (tmp_path / "nope").exists()
    (tmp_path / "empty").mkdir()
    rc, err = _main_rc(capsys, ["exp1", *TINY, "--checkpoint-dir", tmp_path / "empty", "--resume"])
    assert rc == 2 and "no checkpoint" in err


def _data_files(step_dir: Path) -> list[str]:
    return sorted(glob.glob(str(step_dir / "state" / "**" / "d" / "*"), recursive=True), key=os.path.getsize)


def _flip(path):
    b = bytearray(Path(path).read_bytes())
    b[len(b) // 2] ^= 0xFF
    Path(path).write_bytes(bytes(b))


def _truncate(path):
    b = Path(path).read_bytes()
    Path(path).write_bytes(b[: len(b) // 2])


@pytest.mark.parametrize("how", ["flip_data", "truncate_data", "truncate_meta", "delete_data"])
def test_corrupt_checkpoint_is_reported_not_used(runs, capsys, tmp_path, how):
    ck = tmp_path / "ck"
    shutil.copytree(runs["base"] / "b_ck", ck)
    newest = ck / str(ckpt.latest_step(ck))
    data = _data_files(newest)
    assert data
    if how == "flip_data":
        for f in data:  # every data file, so whatever leaf is read first is damaged
            _flip(f)
    elif how == "truncate_data":
        _truncate(data[-1])
    elif how == "truncate_meta":
        _truncate(newest / "meta" / "metadata")
    else:
        os.unlink(data[-1])
    with pytest.raises(ckpt.CheckpointError), quiet_async_noise():
        ckpt.restore(ck, _target())
    capsys.readouterr()
    rc, err = _main_rc(capsys, ["exp1", *TINY, "--checkpoint-dir", ck, "--resume", "--quiet", "--out", tmp_path / "o"])
    assert rc == 2, err
    assert "corrupt" in err and "Traceback" not in err and "Event loop" not in err
    assert len(err.strip().splitlines()) == 1
    assert "older checkpoints exist" in err  # says how to fall back
    assert not (tmp_path / "o").exists()


def test_flipped_value_with_valid_container_fails_checksum(runs, tmp_path):
    """A checkpoint whose arrays were replaced by other valid arrays (e.g. files of another
    chunk copied over) is caught by the per-leaf sha256, not just by orbax."""
    ck = tmp_path / "ck"
    shutil.copytree(runs["base"] / "b_ck", ck)
    steps = ckpt.all_steps(ck)
    new, old = ck / str(steps[-1]), ck / str(steps[-2])
    shutil.rmtree(new / "state")
    shutil.copytree(old / "state", new / "state")  # the arrays of chunk k-1 under the metadata of chunk k
    with pytest.raises(ckpt.CheckpointError, match="checksum"), quiet_async_noise():
        ckpt.restore(ck, _target())
