"""Saved policies and experiments.replay; the exp2 figures of experiments.stats --out (the exp1
figures are checked in test_resume.py on its uninterrupted run).

One tiny exp2 study (2 seeds, epoch cap 6) feeds the checks; replay runs once as a subprocess,
the other replays and every error case in-process.
"""

from __future__ import annotations

import shutil

import jax
import numpy as np
import pytest

from conftest import TINY, nontrivial_png, run_module
from report_check import check_report

from experiments import replay
from lmnav import experiment, loop
from lmnav.config import load_config
from lmnav.io import checkpoint as ckpt





def run(env, module, *args, timeout=400):
    return run_module(env, module, *args, timeout=timeout)


@pytest.fixture(scope="module")
def exp2(tmp_path_factory, env):
    base = tmp_path_factory.mktemp("exp2")
    r = run(env, "experiments.stats", "exp2", *TINY, "--progress-every", "0", "--out", base / "out",
            "--checkpoint-dir", base / "ck")
    assert r.returncode == 0, r.stderr
    return base, r



# --------------------------------------------------------------------------------------------
# Figures
# --------------------------------------------------------------------------------------------


def test_exp2_figures_and_progress(exp2):
    base, r = exp2
    out = base / "out"
    for name in ("hist_with_ico.png", "actor_weights.png", "ico_weight.png", "arena_greedy.png"):
        nontrivial_png(out / name)
    assert not (out / "conditions.png").exists()  # one condition: no bar chart
    lines = [ln for ln in r.stderr.splitlines() if "trials min/med/max" in ln]
    assert lines and lines[-1].startswith("exp2: trials min/med/max 6/6/6 (cap 6)") and lines[-1].endswith("ETA 0:00")
    assert "figures: re-running with_ico seed 0 to record its weights" in r.stderr


# --------------------------------------------------------------------------------------------
# Saved policies
# --------------------------------------------------------------------------------------------


def test_exp2_report_html(exp2):
    out = exp2[0] / "out"
    pngs = sorted(p.name for p in out.glob("*.png"))
    page = check_report(out / "report.html", n_images=len(pngs), per_seed_rows=2,
                        sections=("Trials to convergence", "Figures", "Per seed", "Provenance"))
    assert sorted(i["alt"] for i in page.images) == pngs
    stats = [t for t in page.tables if t["head"][:4] == ["", "ours", "paper", "authors' files"]]
    rows = {r[0]: r[1:] for r in stats[0]["rows"]}
    assert rows["n"][0] == "2" and rows["mean"][1] == "258.00" and rows["sd"][2] == "161.05"  # paper, authors
    seeds = next(t for t in page.tables if "sortable" in t["cls"])
    assert [r[:3] for r in seeds["rows"]] == [["with_ico", "0", "epoch cap"], ["with_ico", "1", "epoch cap"]]
    prov = dict(r[:2] for t in page.tables if "prov" in t["cls"] for r in t["rows"])
    assert prov["overrides (--set)"] == "learning.epoch_cap=6" and prov["device"].startswith("cpu")
    assert "python -m experiments.stats exp2" in prov["command"]


def test_replay_animate_gif_of_the_test_trials(exp2, tmp_path, capsys):
    from PIL import Image, ImageSequence

    base, _ = exp2
    gif = tmp_path / "learn.gif"
    rc = replay.main(["exp2", "--checkpoint", str(base / "out"), "--seed", "1", "--out", str(tmp_path / "r"),
                      "--animate", str(gif)])
    out = capsys.readouterr().out
    assert rc == 0, out
    tests = [ln.split(",") for ln in (base / "out/tests.csv").read_text().splitlines()[1:]]
    mine = [t for t in tests if t[0] == "1"]  # seed 1's test trials (E = 0 at this cap)
    frames = list(ImageSequence.Iterator(Image.open(gif)))
    assert len(frames) == len(mine) >= 1
    assert "the re-run reproduces the saved weights bitwise" in out
    assert f"{len(mine)} test trials" in out
    img = np.asarray(frames[0].convert("RGB"))
    assert img.shape[0] > 300 and img.std() > 10


def test_policies_hold_weights_and_centre0_of_every_lane(exp2):
    base, _ = exp2
    w, meta = ckpt.load_policies(base / "out/policies")
    cfg = load_config("exp2", ["learning.epoch_cap=6"])
    batch = experiment.prepare(cfg, 2, 0)
    target = jax.eval_shape(loop.make_batch(batch.static)[0], batch.keys, batch.params)
    final, _ = ckpt.restore(base / "ck", target)
    assert np.array_equal(w, np.asarray(final.agent.w))
    assert np.array_equal(np.asarray(meta["centre0"], np.float32), np.asarray(final.agent.centre0))
    assert meta["experiment"] == "exp2" and meta["conditions"] == ["with_ico"] * 2 and meta["seeds"] == [0, 1]
    assert meta["config"]["learning"]["epoch_cap"] == 6  # the --set is saved with the policies


# --------------------------------------------------------------------------------------------
# Replay
# --------------------------------------------------------------------------------------------


def test_replay_cli_writes_figure_and_path(exp2, env):
    base, _ = exp2
    r = run(env, "experiments.replay", "exp2", "--checkpoint", base / "out")
    assert r.returncode == 0, r.stderr
    assert "exp2 with_ico seed 0" in r.stdout and "reached" in r.stdout
    png, csv = base / "out/replay/replay_with_ico_seed0.png", base / "out/replay/replay_with_ico_seed0.csv"
    nontrivial_png(png)
    rows = csv.read_text().splitlines()
    assert rows[0] == "step,x,y,psi,u,sd" and len(rows) > 10
    x, y = map(float, rows[1].split(",")[1:3])
    assert (x, y) == (27.0, -23.0)  # the start pose of exp2
    # the same lane and noise key as the stats figure: the same greedy path
    assert csv.read_text() == (base / "out/greedy_path.csv").read_text()


def test_replay_policies_subdir_other_seed_custom_out(exp2, tmp_path, capsys):
    base, _ = exp2
    rc = replay.main(["exp2", "--checkpoint", str(base / "out/policies"), "--seed", "1", "--condition", "with_ico",
                      "--out", str(tmp_path / "r"), "--max-steps", "300"])
    assert rc == 0, capsys.readouterr().err
    nontrivial_png(tmp_path / "r/replay_with_ico_seed1.png")
    rows = (tmp_path / "r/replay_with_ico_seed1.csv").read_text().splitlines()
    assert 2 <= len(rows) <= 301


def _bad(exp2, tmp_path):
    out = str(exp2[0] / "out")
    return [
        (["exp2", "--checkpoint", str(tmp_path / "nope")], "no such directory"),
        (["exp2", "--checkpoint", out, "--seed", "2"], "--seed 2: out of range"),
        (["exp2", "--checkpoint", out, "--seed", "-1"], "out of range"),
        (["exp1", "--checkpoint", out], "learned on 'exp2', not 'exp1'"),
        (["exp9", "--checkpoint", out], "unknown experiment"),
        (["exp2", "--checkpoint", out, "--condition", "without_ico"], "--condition 'without_ico'"),
        (["exp2", "--checkpoint", str(tmp_path / "empty")], "no readable policies"),
        (["exp2", "--checkpoint", out, "--out", str(tmp_path / "afile")], "not a directory"),
        (["exp2", "--checkpoint", out, "--max-steps", "0"], "--max-steps"),
        (["exp2", "--checkpoint", out, "--animate", str(tmp_path / "a.png")], "--animate"),
        (["exp2", "--checkpoint", out, "--video", str(tmp_path / "v.gif")], "--video needs --physics mjx"),
        (["exp2", "--checkpoint", out, "--physics", "mjx", "--video", str(tmp_path / "v.avi")], "give a .gif or .mp4"),
        (["exp2", "--checkpoint", out, "--video-size", "big"], "--video-size"),
    ]


def test_replay_errors_exit_2_with_one_line(exp2, tmp_path, capsys):
    (tmp_path / "empty").mkdir()
    (tmp_path / "afile").write_text("x")
    before = sorted(p.name for p in (exp2[0] / "out").iterdir())
    for argv, expect in _bad(exp2, tmp_path):
        rc = replay.main(argv)
        err = capsys.readouterr().err
        assert rc == 2, (argv, err)
        assert err.startswith("error: ") and expect in err, (argv, err)
        assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["afile", "empty"]
    assert sorted(p.name for p in (exp2[0] / "out").iterdir()) == before


def test_replay_refuses_diverged_and_corrupt_policies(exp2, tmp_path, capsys):
    w, meta = ckpt.load_policies(exp2[0] / "out/policies")
    w = w.copy()
    w[0, 1, 3] = np.nan
    meta = dict(meta, diverged=[True, False])
    ckpt.save_policies(tmp_path / "div/policies", w, meta)
    assert replay.main(["exp2", "--checkpoint", str(tmp_path / "div")]) == 2
    assert "diverged during learning" in capsys.readouterr().err
    bad = tmp_path / "bad"
    shutil.copytree(exp2[0] / "out/policies", bad / "policies")
    for f in (bad / "policies").rglob("*"):
        if f.is_file() and f.parent.name == "d":
            f.write_bytes(f.read_bytes()[: f.stat().st_size // 2])
    assert replay.main(["exp2", "--checkpoint", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "no readable policies" in err and "Traceback" not in err and len(err.strip().splitlines()) == 1
    assert not (bad / "replay").exists()
