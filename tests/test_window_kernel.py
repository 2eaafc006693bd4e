"""The Pallas window kernels (lmnav.learner.window_kernel) against the XLA ops they replace.

On the CPU the kernels run in Pallas's interpreter (XLA ops again, but in scalar form, which XLA:CPU
rounds differently in the last bit); the unit indices must be exact, the window add within 1 ulp,
the features and the readout within a few ulp. The GPU comparison is bit for bit, by
``experiments.latency``'s ``pallas`` variant (docs/benchmarks_latency.md).
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from lmnav import rbf
from lmnav.learner import window_kernel as wk

GRID = rbf.make_grid([(0, 2.5), (0, 2.5), (-np.pi - 0.2, np.pi + 0.2), (0, 5)], [5, 5, 5, 7])  # Exp. 2's


def _inputs(n, seed=0):
    k = jax.random.split(jax.random.PRNGKey(seed), 3)
    lo = jnp.array([0.0, 0.0, -np.pi, 0.0])
    x = jax.random.uniform(k[0], (n, 4)) * jnp.array([2.5, 2.5, 2 * np.pi, 5.0]) + lo
    x = x.at[0].set(jnp.asarray(GRID.centre_of(0)))  # unit 0 inside the window (its slot doubled)
    x = x.at[1].set(jnp.array([-1.0, 9.0, 4.0, -3.0]))  # outside every range
    w = jax.random.normal(k[1], (n, 2, GRID.size))
    c0 = jnp.asarray(GRID.centre_of(0))[None] + 0.05 * jax.random.normal(k[2], (n, 4))
    return x, w, c0


def _reference(x, w, c0):
    ix, phi = rbf.window_features(GRID, x, c0)
    return ix, phi, rbf.ordered_sum(w[:, ix] * phi[None, :], axis=-1)


@pytest.mark.parametrize("quirk", [True, False])
def test_features_readout_matches_the_window(quirk):
    x, w, c0 = _inputs(12)
    kern = jax.jit(jax.vmap(lambda a, b, c: wk.features_readout(GRID, a, b, c if quirk else None)))
    ref = jax.jit(jax.vmap(lambda a, b, c: _reference(a, b, c if quirk else None)))
    (ki, kp, ko), (ri, rp, ro) = kern(x, w, c0), ref(x, w, c0)
    assert ki.shape == (12, rbf.window_size(GRID)) and ki.dtype == jnp.int32
    np.testing.assert_array_equal(ki, ri)
    np.testing.assert_allclose(kp, rp, rtol=2e-6, atol=0)  # CPU: jnp.sum, not the chain
    np.testing.assert_allclose(ko, ro, rtol=1e-5, atol=1e-6)
    assert float(jnp.abs(kp - rp).max()) < 1e-6 < float(jnp.abs(kp).max())
    # the doubled slot of unit 0 carries 0, the last slot unit 0's value
    assert int(ki[0, 0]) == 0 and float(kp[0, 0]) == 0.0 and float(kp[0, -1]) > 0.0


def test_window_add_is_the_scatter_add():
    x, w, c0 = _inputs(9, seed=1)
    ix, phi, _ = jax.vmap(_reference)(x, w, c0)
    coef = jax.random.normal(jax.random.PRNGKey(5), (9, 2))
    lr = jnp.array([0.06, 0.025])
    gate = jnp.arange(9) % 3 != 2
    target = jax.random.normal(jax.random.PRNGKey(6), (9, 2, GRID.size))

    def scatter(t, i, p, c, g, scale):
        inc = c[:, None] * p[None, :]
        if scale is not None:
            inc = scale[:, None] * inc
        return t.at[:, i].add(jnp.where(g, inc, -0.0))

    for scale in (lr, None):
        got = jax.jit(jax.vmap(lambda t, i, p, c, g: wk.window_add(t, i, p, c, scale, g)))(target, ix, phi, coef, gate)
        want = jax.vmap(lambda t, i, p, c, g: scatter(t, i, p, c, g, scale))(target, ix, phi, coef, gate)
        np.testing.assert_allclose(got, want, rtol=2.5e-7, atol=3e-7)  # ~1 ulp of the operands (XLA:CPU rounds the fused add differently)
        assert int((got != want).sum()) <= got.size // 100
        np.testing.assert_array_equal(got[2], target[2])  # gated off: bitwise unchanged
        assert not np.array_equal(got[0], target[0])
        # unit 0 (inside lane 0's window and its last slot) got exactly one increment
        inc0 = coef[0] * phi[0, -1] * (lr if scale is not None else 1.0)
        np.testing.assert_allclose(got[0, :, 0], target[0, :, 0] + inc0, rtol=2.5e-7, atol=0)


def test_enabled_reads_the_environment(monkeypatch):
    monkeypatch.setenv("LMNAV_PALLAS", "1")
    assert wk.enabled()
    monkeypatch.setenv("LMNAV_PALLAS", "0")
    assert not wk.enabled()
    monkeypatch.delenv("LMNAV_PALLAS")
    assert wk.enabled() == (jax.default_backend() == "gpu")


def test_the_agent_step_with_the_kernels(monkeypatch):
    """One short batch of the Exp. 2 loop (batch update) and of Exp. 1's (online SGD) with the
    kernels: the same trajectory as the XLA step, up to the last bits."""
    from experiments import bench
    from lmnav import loop
    from lmnav.envs.physics import make_body
    from lmnav.learner import agent as agent_mod

    for exp in ("exp1", "exp2"):
        cfg = bench.bench_cfg(exp, {}, 2000)
        static, params, keys = bench.lanes_batch(cfg, 2)
        body = make_body(static, "kinematic")
        init, chunk = loop.make_batch(static, body)[:2]
        s0 = jax.jit(init)(keys, params)
        # weights that are not zero, so that the first trial's samples already carry an error
        w0 = 0.1 * jax.random.normal(jax.random.PRNGKey(3), s0.agent.w.shape)
        s0 = s0.replace(agent=s0.agent.replace(w=w0))
        k = jnp.asarray(600, jnp.int32)
        monkeypatch.setattr(agent_mod, "PALLAS", False)
        ref = jax.jit(chunk)(s0, params, k)
        monkeypatch.setattr(agent_mod, "PALLAS", True)
        init_p, chunk_p = loop.make_batch(static, body)[:2]
        got = jax.jit(chunk_p)(s0, params, k)
        monkeypatch.setattr(agent_mod, "PALLAS", False)
        np.testing.assert_array_equal(got.task.total_steps, ref.task.total_steps)
        np.testing.assert_array_equal(got.agent.idx_prev, ref.agent.idx_prev)
        np.testing.assert_allclose(got.agent.phi_prev, ref.agent.phi_prev, rtol=1e-5, atol=1e-7)
        np.testing.assert_allclose(got.agent.w, ref.agent.w, rtol=1e-4, atol=1e-6)
        np.testing.assert_allclose(got.agent.pend, ref.agent.pend, rtol=1e-4, atol=1e-6)
        learned = ref.agent.pend if exp == "exp2" else ref.agent.w - s0.agent.w  # batch / online
        assert float(jnp.abs(learned).max()) > 1e-4
