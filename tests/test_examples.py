"""The examples in examples/ run, at a tiny size."""

import importlib.util
from pathlib import Path

import numpy as np
import pytest

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def _load(name):
    spec = importlib.util.spec_from_file_location(f"example_{name}", EXAMPLES / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_own_scan():
    """A user's lax.scan over make_step from init_state: 2 seeds x 2 zetas, 600 steps. Trial 0 is a
    test trial (zero weights, no exploration): u = 0 and the robot drives straight north."""
    out = _load("own_scan").run("exp1", steps=600, seeds=2, zetas=(0.1, 0.3))
    assert out["reward"].shape == (2, 2) and out["trials_ended"].shape == (2, 2)
    assert np.all(out["first_trial_u"] == 0.0)
    assert np.all(out["trials_ended"] == 0)  # the first trial lasts longer than 600 steps
    x, y = out["pose"][..., 0], out["pose"][..., 1]
    np.testing.assert_allclose(x, 5.0, atol=1e-3)  # start (5, -21), heading north
    assert np.all(y > -21.0 + 2.0)


def test_brax_ppo_runs_a_few_iterations():
    pytest.importorskip("brax")
    mod = _load("brax_ppo")
    records = []
    _, params, recs = mod.train("exp1", timesteps=80, num_envs=4, episode_length=30, unroll_length=5, batch_size=4,
                                num_minibatches=2, num_updates_per_batch=1, num_evals=2, num_eval_envs=2,
                                log=records.append)
    assert len(recs) == 2 and recs[-1]["env_steps"] >= 80
    for r in recs:
        assert np.isfinite(r["reward"]) and r["length"] == 30.0  # no episode ends within 30 steps
    import jax
    assert all(np.all(np.isfinite(np.asarray(leaf))) for leaf in jax.tree_util.tree_leaves(params))
