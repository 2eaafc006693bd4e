"""Several control steps per inner loop iteration (``unroll``) run the same sequence of steps:
the loop stops at the same step (max_steps, trial ends) and each lane's state is the same."""

import jax
import jax.numpy as jnp
import numpy as np

from lmnav import experiment, loop
from lmnav.config import load_config


def test_unrolled_chunk_stops_at_the_same_step():
    cfg = load_config("exp1", ["learning.epoch_cap=40", "reward.phase_timeout=150"])  # short trials
    b = experiment.prepare(cfg, seeds=1)
    outs = {}
    for u in (1, 3):
        vinit, chunk, _ = loop.make_batch(b.static, unroll=u)
        s = jax.jit(vinit)(b.keys, b.params)
        f = jax.jit(chunk)
        for n in (7, 500, 1301):  # 1301 is not a multiple of 3; the window holds trial ends
            s = f(s, b.params, jnp.asarray(n, jnp.int32))
        outs[u] = s
    a, c = outs[1], outs[3]
    np.testing.assert_array_equal(np.asarray(a.task.total_steps), np.asarray(c.task.total_steps))
    np.testing.assert_array_equal(np.asarray(a.task.epoch), np.asarray(c.task.epoch))
    assert int(np.asarray(a.task.epoch - b.static.first_epoch).min()) > 0  # trials did end
    assert int(np.asarray(a.task.total_steps).max()) == 7 + 500 + 1301
    # same sequence of steps; the unrolled copies may be fused differently (last-bit rounding on CPU)
    for x, y in zip(jax.tree_util.tree_leaves(a), jax.tree_util.tree_leaves(c)):
        np.testing.assert_allclose(np.asarray(x, float), np.asarray(y, float), rtol=1e-4, atol=1e-5)


def test_default_unroll_is_one_on_cpu(monkeypatch):
    monkeypatch.delenv("LMNAV_UNROLL", raising=False)
    assert jax.default_backend() != "cpu" or loop.default_unroll() == 1
    monkeypatch.setenv("LMNAV_UNROLL", "4")
    assert loop.default_unroll() == 4


def test_default_unroll_per_backend_and_body(monkeypatch):
    # GPU_UNROLL for the kinematic step off the CPU; 1 for an MJX body and on the CPU; env wins
    from lmnav import nested_loop

    monkeypatch.delenv("LMNAV_UNROLL", raising=False)
    monkeypatch.setattr(nested_loop.jax, "default_backend", lambda: "gpu")
    assert nested_loop.default_unroll(True) == nested_loop.GPU_UNROLL == 4
    assert nested_loop.default_unroll(False) == 1
    monkeypatch.setenv("LMNAV_UNROLL", "2")
    assert nested_loop.default_unroll(False) == 2
    monkeypatch.delenv("LMNAV_UNROLL")
    monkeypatch.setattr(nested_loop.jax, "default_backend", lambda: "cpu")
    assert nested_loop.default_unroll(True) == 1
