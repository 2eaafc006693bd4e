"""Sweeps (lmnav.sweep, experiments.sweep): a grid sweep in one batched call equals separate runs,
sharded equals unsharded, bad specs fail with the key named, and the CLI writes its files.

Runs use Exp. 1 with ``learning.epoch_cap=6`` so that every lane ends by the cap (10k-20k
control steps per lane): a compile of the batched chunk (~7-15 s on CPU) dominates.

Floating point: XLA vectorises a batch differently for different (per-device) widths, so final
weights may differ at ~1e-6 between a 16-lane sweep and a 4-lane run. The tests therefore compare
the trial-level results EXACTLY (trials, epochs, per-trial history ``hist.steps`` and
``hist.reached``, total control steps) and the weights (critic/actor w, final w1) with allclose.
On the CPU, compiled with ``lmnav._xla_cpu.CPU_COMPILE_OPTIONS``, a lane's arithmetic does not depend
on the batch, so the separate CPU runs here are compiled the same way and also compared bitwise.
"""

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path
from types import SimpleNamespace

import jax
import numpy as np
import pytest

from lmnav import _xla_cpu, experiment, loop
from lmnav import sweep as sw
from lmnav.config import ConfigError, apply_overrides, load_config

ROOT = Path(__file__).resolve().parent.parent
CAP = 6
GRID = ["zeta=0.3,0.6", "mu=0.2:0.5:2"]
SEEDS = 4


@pytest.fixture(scope="module")
def cfg():
    return load_config("exp1", [f"learning.epoch_cap={CAP}"])


@pytest.fixture(scope="module")
def swept(cfg):
    return sw.sweep(cfg, GRID, seeds=SEEDS, condition="with_ico")


def _lane_results(trials, conv, epochs, steps, reached, total, w, w1):
    return dict(trials=np.asarray(trials), converged=np.asarray(conv), epochs=np.asarray(epochs),
                steps=np.asarray(steps), reached=np.asarray(reached), total_steps=np.asarray(total),
                w=np.asarray(w), w1=np.asarray(w1))


def _of_sweep(r):
    return _lane_results(r.trials, r.converged, r.epochs, r.history["steps"], r.history["reached"],
                         r.total_steps, r.weights, r.w1)


def _assert_same(a, b):
    for k in ("trials", "converged", "epochs", "steps", "reached", "total_steps"):
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)
    np.testing.assert_allclose(a["w"], b["w"], rtol=1e-5, atol=1e-6, err_msg="weights")
    np.testing.assert_allclose(a["w1"], b["w1"], rtol=1e-5, atol=1e-6, err_msg="w1")


# --------------------------------------------------------------------------------------------
# specs
# --------------------------------------------------------------------------------------------


def test_parse_grid_forms():
    assert sw.parse_grid("exploration.zeta=0.1:1.0:5") == ("exploration.zeta", (0.1, 0.325, 0.55, 0.775, 1.0))
    assert sw.parse_grid("ico.mu=0.1,0.3,0.9") == ("ico.mu", (0.1, 0.3, 0.9))
    assert sw.parse_grid("mu=0.4") == ("ico.mu", (0.4,))
    assert sw.parse_grid("zeta=0.2:0.2:1") == ("exploration.zeta", (0.2,))
    assert sw.parse_grid("eta=0.01,0.02")[0] == "learning.actor_lr"
    assert sw.parse_grid("lambda=0.05")[0] == "learning.critic_lr"
    assert sw.parse_grid("predictive_range=0.05")[0] == "ico.predictive_range"
    assert sw.parse_grid("reflex_range=0.02")[0] == "ico.reflex_range"
    assert sw.parse_grid("ico.enabled=true,false") == ("ico.enabled", (1.0, 0.0))
    g = sw.grid(*GRID)
    assert g.keys == ("exploration.zeta", "ico.mu") and g.shape == (2, 2) and len(g) == 4
    assert g.points()[1] == {"exploration.zeta": 0.3, "ico.mu": 0.5}  # last key fastest


@pytest.mark.parametrize("spec, key, words", [
    ("foo.bar=1,2", "foo.bar", "unknown parameter"),
    ("zetta=1", "zetta", "unknown parameter"),
    ("inputs.0.bases=3,5", "inputs.0.bases", "static setting"),
    ("inputs[0].bases=3,5", "inputs[0].bases", "static setting"),
    ("reward.phase_timeout=100:200:2", "reward.phase_timeout", "static setting"),
    ("learning.epoch_cap=10,20", "learning.epoch_cap", "static setting"),
    ("ico.lock_release=1", "ico.lock_release", "static setting"),
    ("exploration.zeta=", "exploration.zeta", "empty range"),
    ("zeta=", "exploration.zeta", "empty range"),
    ("zeta=0.1:1.0:0", "exploration.zeta", "empty range"),
    ("zeta=0.1:1.0:-3", "exploration.zeta", "empty range"),
    ("zeta=0.1:1.0", "exploration.zeta", "START:STOP:NUM"),
    ("zeta=0.1:1.0:2.5", "exploration.zeta", "whole number"),
    ("mu=a,b", "ico.mu", "expected a number"),
    ("mu=0.1,,0.2", "ico.mu", "empty value"),
    ("mu=nan", "ico.mu", "finite"),
    ("ico.enabled=0,2", "ico.enabled", "switch"),
])
def test_bad_grid_specs_raise_config_error_naming_the_key(spec, key, words):
    with pytest.raises(ConfigError) as e:
        sw.parse_grid(spec)
    msg = str(e.value)
    assert key in msg and words in msg, msg
    if words == "static setting":
        assert "cannot be swept; traced parameters:" in msg and "exploration.zeta" in msg


def test_bad_sweep_values_and_configurations(cfg):
    with pytest.raises(ConfigError, match="exploration.zeta"):  # the config rejects zeta < 0
        sw.plan(cfg, ["zeta=-0.5,0.5"], seeds=2)
    with pytest.raises(ConfigError, match="given twice"):
        sw.grid("zeta=0.1", "exploration.zeta=0.2")
    with pytest.raises(ConfigError, match="no configurations"):
        sw.configurations([])
    with pytest.raises(ConfigError, match="same parameters"):
        sw.configurations([{"zeta": 0.1, "mu": 0.2}, {"zeta": 0.3}])
    with pytest.raises(ConfigError, match="learning.epoch_cap"):
        sw.configurations([{"learning.epoch_cap": 3}])
    with pytest.raises(ConfigError, match="condition"):
        sw.plan(cfg, GRID, seeds=2, condition="nope")
    with pytest.raises(ConfigError, match="seeds"):
        sw.plan(cfg, GRID, seeds=0)
    with pytest.raises(ConfigError, match="ico.mu"):
        sw.sample(3, {"mu": (0.5, 0.1)})
    with pytest.raises(ConfigError, match="reward.steps"):
        sw.sample(3, {"reward.steps": (1, 2)})
    with pytest.raises(ConfigError, match="n must be"):
        sw.sample(0, {"mu": (0.1, 0.5)})


def test_sample_and_explicit_lists(cfg):
    s = sw.sample(5, {"zeta": (0.1, 1.0), "mu": "0.2:0.8"}, seed=3)
    assert s.keys == ("exploration.zeta", "ico.mu") and len(s) == 5
    pts = s.points()
    assert all(0.1 <= p["exploration.zeta"] <= 1.0 and 0.2 <= p["ico.mu"] <= 0.8 for p in pts)
    assert sw.sample(5, {"zeta": (0.1, 1.0), "mu": (0.2, 0.8)}, seed=3).points() == pts  # reproducible
    c = sw.configurations([{"zeta": 0.2, "mu": 0.4}, {"mu": 0.1, "exploration.zeta": 0.5}])
    assert c.keys == ("exploration.zeta", "ico.mu")
    assert c.points() == [{"exploration.zeta": 0.2, "ico.mu": 0.4}, {"exploration.zeta": 0.5, "ico.mu": 0.1}]


def test_plan_lanes_keys_and_params(cfg):
    pl = sw.plan(cfg, GRID, seeds=3)  # both conditions: 2 x 4 configurations
    assert pl.n_configs == 8 and pl.n_lanes == 24
    assert pl.conditions == ["with_ico"] * 4 + ["without_ico"] * 4
    keys = np.asarray(experiment.seed_keys(0, 3))
    for g in range(pl.n_configs):
        np.testing.assert_array_equal(pl.lane_keys[g * 3:(g + 1) * 3], keys)  # seed i: the plain run's key
    np.testing.assert_allclose(pl.params.exploration.zeta, np.float32([0.3, 0.3, 0.6, 0.6] * 2))
    np.testing.assert_allclose(pl.params.ico.mu, np.float32([0.2, 0.5, 0.2, 0.5] * 2))
    np.testing.assert_array_equal(pl.params.ico.enabled, np.float32([1] * 4 + [0] * 4))
    # untouched traced values keep the config's
    np.testing.assert_allclose(pl.params.learning.actor_lr, np.float32([cfg.learning.actor_lr] * 8))


def test_tables_statistics():
    pl = SimpleNamespace(n_configs=2, seeds=4, conditions=["a", "a"],
                         points=[{"exploration.zeta": 0.1}, {"exploration.zeta": 0.2}])
    trials = np.array([10, 20, 40, -1, -1, -1, -1, 7])
    conv = np.array([1, 1, 1, 0, 0, 0, 1, 1], bool)
    div = np.array([0, 0, 0, 0, 0, 0, 1, 0], bool)  # a diverged lane never counts as converged
    epochs = np.array([10, 20, 40, 50, 50, 50, 3, 7])
    w1 = np.array([1, 2, 3, 4, 0, 0, 0, 4], np.float32)
    table, per_seed = sw._tables(pl, trials, conv, div, epochs, w1)
    r0, r1 = table.iloc[0], table.iloc[1]
    assert r0["n"] == 4 and r0["converged"] == 3 and r0["converged_fraction"] == 0.75
    assert r0["mean"] == pytest.approx(70 / 3) and r0["median"] == 20
    assert r0["sd"] == pytest.approx(np.std([10, 20, 40]))  # population sd (ddof=0)
    assert r0["w1_mean"] == pytest.approx(2.5) and r0["diverged"] == 0
    assert r1["converged"] == 1 and r1["diverged"] == 1 and r1["mean"] == 7 and r1["sd"] == 0
    assert len(per_seed) == 8 and np.isnan(per_seed["trials"][3]) and np.isnan(per_seed["trials"][6])
    assert list(per_seed["seed"]) == [0, 1, 2, 3] * 2 and per_seed["exploration.zeta"][5] == 0.2


# --------------------------------------------------------------------------------------------
# runs
# --------------------------------------------------------------------------------------------


def test_sweep_equals_separate_batched_runs(cfg, swept):
    """A 2 x 2 grid x 4 seeds in one 16-lane call == 4 separate 4-lane runs with the same keys."""
    # sharded over every (host) device, as a user gets it: lmnav makes one per core on the CPU
    assert swept.lanes == 16 and swept.padded_lanes == 16 and swept.n_devices == jax.device_count()
    assert len(swept.table) == 4 and len(swept.per_seed) == 16
    assert list(swept.table["exploration.zeta"]) == [0.3, 0.3, 0.6, 0.6]
    assert list(swept.table["ico.mu"]) == [0.2, 0.5, 0.2, 0.5]
    assert (swept.epochs == CAP).all() or swept.converged.any()
    assert swept.wall_s > 0 and swept.lane_steps_per_s > 0 and swept.device.startswith("cpu")
    parts = None
    run = None
    for g, pt in enumerate(swept.points):
        c = apply_overrides(cfg, [f"{k}={v}" for k, v in pt.items()])
        batch = experiment.prepare(c, SEEDS, 0, ["with_ico"])
        assert batch.static == sw.plan(cfg, GRID, SEEDS, condition="with_ico").static
        if run is None:  # compiled like the sweep's chunks (lmnav._xla_cpu): the same arithmetic
            run = _xla_cpu.compile(jax.jit(loop.make_batch(batch.static)[2]).lower(batch.keys, batch.params))
        s = run(batch.keys, batch.params)
        conv, div = np.asarray(s.task.converged), np.asarray(s.task.diverged)
        one = _lane_results(np.where(conv & ~div, np.asarray(s.task.trials), -1), conv & ~div,
                            np.asarray(s.task.epoch), s.hist.steps, s.hist.reached, s.task.total_steps,
                            s.agent.w, s.agent.ico.w1)
        parts = one if parts is None else {k: np.concatenate([parts[k], one[k]]) for k in one}
    _assert_same(_of_sweep(swept), parts)
    # on the CPU a lane's arithmetic does not depend on the batch (lmnav._xla_cpu): bitwise equal
    np.testing.assert_array_equal(_of_sweep(swept)["w"], parts["w"])
    # the configurations really differ (the sweep is not 4 copies of one run)
    assert len({float(x) for x in swept.table["w1_mean"]}) == 4


_SHARDED = textwrap.dedent("""
    import sys
    import numpy as np
    import jax
    from lmnav import sweep as sw
    from lmnav.config import load_config
    assert jax.device_count() == 8, jax.devices()
    cfg = load_config("exp1", ["learning.epoch_cap={cap}"])
    # 6 of the 8 devices: 16 lanes padded to 18; small chunks: several chunks and a compaction
    r = sw.sweep(cfg, {grid!r}, seeds={seeds}, condition="with_ico", devices=6, chunk_steps=8000)
    np.savez(sys.argv[1], trials=r.trials, converged=r.converged, epochs=r.epochs,
             steps=r.history["steps"], reached=r.history["reached"], total_steps=r.total_steps,
             w=r.weights, w1=r.w1, meta=np.array([r.n_devices, r.lanes, r.padded_lanes, r.chunks,
                                                  min(r.widths), max(r.widths)]))
    r.table.to_csv(sys.argv[2], index=False)
""")


def test_sharded_equals_unsharded(swept, tmp_path):
    """The same sweep sharded over 6 (forced host) CPU devices, in a subprocess (the device count
    must be set before jax is imported), equals the single-device sweep."""
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=8", JAX_PLATFORMS="cpu")
    out, csv = tmp_path / "sharded.npz", tmp_path / "sharded.csv"
    code = _SHARDED.format(cap=CAP, grid=GRID, seeds=SEEDS)
    p = subprocess.run([sys.executable, "-c", code, str(out), str(csv)], cwd=ROOT, env=env,
                       capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr[-3000:]
    d = np.load(out)
    n_dev, lanes, padded, chunks, wmin, wmax = d["meta"]
    assert (n_dev, lanes, padded) == (6, 16, 18)
    assert chunks > 1 and wmax == 18 and wmin < 18 and wmin % 6 == 0  # compaction kept a multiple of 6
    sharded = {k: d[k] for k in ("trials", "converged", "epochs", "steps", "reached", "total_steps", "w", "w1")}
    _assert_same(sharded, _of_sweep(swept))
    import pandas as pd

    t = pd.read_csv(csv)
    np.testing.assert_array_equal(t["converged"], swept.table["converged"])
    np.testing.assert_allclose(t["w1_mean"], swept.table["w1_mean"], rtol=1e-5, atol=1e-6)


def test_heatmap_png(swept, tmp_path):
    p = sw.plot_heatmap(swept, "zeta", "mu", "converged_fraction", tmp_path / "a" / "conv.png")
    q = sw.plot_heatmap(swept, "exploration.zeta", "ico.mu", "mean", tmp_path / "mean.png")
    for f in (p, q):
        assert f.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert not [f for f in os.listdir(tmp_path) if f.startswith(".")]  # no temp files left
    with pytest.raises(ValueError, match="no column"):
        sw.plot_heatmap(swept, "zeta", "mu", "nope", tmp_path / "x.png")


# --------------------------------------------------------------------------------------------
# CLI
# --------------------------------------------------------------------------------------------


def _cli(args, **kw):
    env = dict(os.environ, JAX_PLATFORMS="cpu")
    return subprocess.run([sys.executable, "-m", "experiments.sweep", *args], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=600, **kw)


def test_cli_writes_outputs(tmp_path):
    out = tmp_path / "sw"
    p = _cli(["exp1", "--grid", "exploration.zeta=0.3:0.6:2", "--grid", "ico.mu=0.2,0.5", "--seeds", "2",
              "--set", "learning.epoch_cap=4", "--condition", "with_ico", "--out", str(out), "--quiet"])
    assert p.returncode == 0, p.stderr[-3000:]
    names = sorted(os.listdir(out))
    assert names == ["heatmap_converged_zeta_mu.png", "heatmap_trials_zeta_mu.png", "manifest.json", "report.html",
                     "sweep.csv", "sweep.json", "sweep_seeds.csv"]
    from report_check import check_report

    page = check_report(out / "report.html", n_images=2, per_seed_rows=8, sections=("Table", "Figures", "Per seed",
                                                                                    "Provenance"))
    table = next(t for t in page.tables if "sortable" in t["cls"] and len(t["rows"]) == 4)
    assert table["head"][:3] == ["condition", "exploration.zeta", "ico.mu"]
    import pandas as pd

    t = pd.read_csv(out / "sweep.csv")
    assert len(t) == 4 and {"exploration.zeta", "ico.mu", "n", "converged_fraction", "mean", "sd", "median",
                            "w1_mean", "diverged"} <= set(t.columns)
    assert (t["n"] == 2).all()
    j = json.loads((out / "sweep.json").read_text())
    m = j["metadata"]
    assert m["lanes"] == 8 and m["epoch_cap"] == 4 and m["keys"] == ["exploration.zeta", "ico.mu"]
    assert m["wall_s"] > 0 and m["compile_s"] > 0 and m["lane_steps_per_s"] > 0 and m["device"].startswith("cpu")
    assert len(j["table"]) == 4 and len(j["per_seed"]) == 8
    for png in names[:2]:
        assert (out / png).read_bytes()[:4] == b"\x89PNG"
    assert "lane-steps/s" in p.stdout


@pytest.mark.parametrize("args, words", [
    (["--grid", "inputs.0.bases=3,5"], "inputs.0.bases is a static setting"),
    (["--grid", "nope=1,2"], "nope: unknown parameter"),
    (["--grid", "zeta=0.1:1:0"], "exploration.zeta: empty range"),
    (["--grid", "zeta=0.1", "--condition", "nope"], "condition"),
    (["--sample", "3"], "--range"),
    ([], "--grid"),
])
def test_cli_errors_in_process(tmp_path, capsys, args, words):
    from experiments.sweep import main

    out = tmp_path / "never"
    assert main(["exp1", *args, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and words in err and "Traceback" not in err
    assert not out.exists()


def test_cli_bad_spec_exit_code(tmp_path):
    out = tmp_path / "never"
    p = _cli(["exp1", "--grid", "reward.phase_timeout=100,200", "--seeds", "2", "--out", str(out)])
    assert p.returncode == 2
    assert p.stderr.startswith("error: reward.phase_timeout is a static setting") and "Traceback" not in p.stderr
    assert not out.exists()
