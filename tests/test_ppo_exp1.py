"""experiments.ppo_exp1 (brax PPO on Exp. 1 vs the paper's learner), at a tiny size."""

import json

import jax.numpy as jnp
import numpy as np
import pytest

pytest.importorskip("brax")

from experiments import ppo_exp1  # noqa: E402
from lmnav.config import config_from_dict, config_to_dict, load_config  # noqa: E402
from lmnav.envs.brax_adapter import BraxNavEnv  # noqa: E402


def _straight(obs, key):
    return jnp.zeros(obs.shape[:-1] + (1,), jnp.float32), {}


def test_evaluator_counts_success_in_order():
    """Targets on the straight path north of the start: a u = 0 policy reaches all three in order
    (success 1, 3 x 71 reward); on Exp. 1's own arena it misses S1 (success 0, phase timeout)."""
    d = config_to_dict(load_config("exp1"))
    for lm, xy in zip(d["arena"]["landmarks"], [(5, -18), (5, -15), (5, -12)]):
        lm["position"] = list(xy)
    final, phases, ret, length = map(np.asarray, ppo_exp1.make_evaluator(BraxNavEnv(config_from_dict(d)), 2, 2000)(
        _straight))
    np.testing.assert_array_equal(final, True)
    np.testing.assert_array_equal(phases, 3.0)
    np.testing.assert_array_equal(ret, 213.0)
    assert np.all(length < 2000)
    final, phases, ret, length = map(np.asarray, ppo_exp1.make_evaluator(BraxNavEnv("exp1"), 2, 3500)(_straight))
    np.testing.assert_array_equal(final, False)
    np.testing.assert_array_equal(phases, 0.0)
    np.testing.assert_array_equal(ret, 0.0)
    np.testing.assert_array_equal(length, 3001.0)  # the phase timeout (3000) ends the episode


def test_learner_steps_from_the_lanes_file():
    out = ppo_exp1.learner_steps(ppo_exp1.LEARNER_LANES)
    assert out["with_ico"]["n"] == out["without_ico"]["n"] == 60
    assert out["with_ico"]["steps_mean"] < out["without_ico"]["steps_mean"]
    assert 2 * ppo_exp1.first_step([dict(env_steps=5, s=0.0), dict(env_steps=9, s=0.5)], "s", 0.5) == 18


def test_tiny_run_writes_json(tmp_path):
    out = tmp_path / "ppo.json"
    rc = ppo_exp1.main(["--timesteps", "64", "--num-envs", "4", "--episode-length", "30", "--unroll-length", "4",
                        "--batch-size", "4", "--num-minibatches", "2", "--updates-per-batch", "1", "--num-evals", "2",
                        "--eval-episodes", "2", "--hidden", "8", "--json", str(out),
                        "--figure", str(tmp_path / "a.png")])
    assert rc == 0
    d = json.loads(out.read_text())
    assert d["complete"] and d["settings"]["seeds"] == [0] and "commit" in d and "device" in d
    curve = d["runs"][0]["curve"]
    assert [r["env_steps"] for r in curve][0] == 0 and curve[-1]["env_steps"] >= 64
    assert all(r["length"] <= 30 and np.isfinite(r["ret"]) for r in curve)
    assert (tmp_path / "a.png").read_bytes()[:4] == b"\x89PNG"
    assert ppo_exp1.main(["--from-json", str(out), "--figure", str(tmp_path / "b.png")]) == 0
    assert (tmp_path / "b.png").stat().st_size > 1000


def test_from_json_refuses_another_file(tmp_path, capsys):
    bad = tmp_path / "bad.json"
    bad.write_text('{"runs": 3}')
    assert ppo_exp1.main(["--from-json", str(bad), "--figure", str(tmp_path / "f.png")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "not a results file" in err[0] and not (tmp_path / "f.png").exists()


@pytest.mark.parametrize("argv, expect", [
    (["--num-envs", "0"], "--num-envs"),
    (["--timesteps", "-5"], "--timesteps"),
    (["--discounting", "1.5"], "--discounting"),
    (["--num-envs", "48"], "multiple of --num-envs"),
    (["--config", "nope"], "nope"),
])
def test_bad_input_exits_2(argv, expect, tmp_path, capsys):
    out = tmp_path / "x.json"
    assert ppo_exp1.main(argv + ["--json", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and expect in err[0] and not out.exists()
