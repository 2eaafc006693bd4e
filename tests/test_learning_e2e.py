"""End-to-end learning: the learner improves on Exp. 1, and a user-written arena learns (issues 2, 3)."""

import jax
import numpy as np

from lmnav import experiment, loop
from lmnav.config import load_config


def _run(cfg, lanes, seeds):
    batch = experiment.prepare(cfg, seeds=seeds)
    idx = np.asarray(lanes)
    p = jax.tree_util.tree_map(lambda a: a[idx], batch.params)
    _, _, run = loop.make_batch(batch.static)
    return jax.jit(run)(batch.keys[idx], p)


def test_exp1_learner_improves_within_60_trials():
    cfg = load_config("exp1", ["learning.epoch_cap=60"])
    s = _run(cfg, [0, 1], 2)  # with ICO, seeds 0 and 1
    reached = np.asarray(s.hist.reached)
    ep = np.asarray(s.task.epoch)
    for lane in range(2):
        n = int(ep[lane])
        early = reached[lane, 1:11].mean()
        late = reached[lane, max(1, n - 10):n].mean()
        assert late > early + 0.5, (lane, early, late, reached[lane, :n])
    w = np.asarray(s.agent.w)
    assert np.isfinite(w).all() and np.abs(w[:, 1]).max() < 5.0


def test_user_written_minimal_arena_learns():
    cfg = load_config("configs/examples/minimal.yaml")
    s = _run(cfg, [1, 2], 4)
    trials = np.asarray(s.task.trials)
    assert np.asarray(s.task.converged).all(), trials
    assert (trials <= 300).all() and trials.min() <= 150
    # the first (zero-weight) test trial fails: the straight path misses both targets
    assert int(np.asarray(s.hist.reached)[0, 0]) == 0
