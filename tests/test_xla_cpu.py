"""The unrolled CPU lowering of jax.random's Threefry hash gives the same numbers as JAX's own."""

import jax
import jax.numpy as jnp
import numpy as np

from lmnav import _xla_cpu


def _draws():
    key = jax.random.PRNGKey(1234)

    @jax.jit
    def f(k):
        a, b = jax.random.split(k)
        return (jax.random.uniform(a, (257,)), jax.random.normal(b, (3, 5)),
                jax.vmap(lambda kk: jax.random.uniform(kk, (7,)))(jax.random.split(b, 60)))

    return jax.device_get(f(key))


def test_threefry_known_answer_vector():
    # Random123 known-answer test for threefry2x32_20 (the vector JAX's own tests use)
    from jax._src.random import threefry2x32 as tf

    assert _xla_cpu.use_unrolled_threefry()
    jax.clear_caches()
    key = (np.uint32(0x13198A2E), np.uint32(0x03707344))
    x = jax.jit(lambda c: tf.threefry_2x32(key, c))(jnp.asarray([0x243F6A88, 0x85A308D3], jnp.uint32))
    np.testing.assert_array_equal(np.asarray(x), np.array([0xC4923A9C, 0x483DF7A0], np.uint32))


def test_unrolled_equals_rolled_lowering():
    try:
        assert _xla_cpu.use_rolled_threefry()
        jax.clear_caches()
        rolled = _draws()
        assert _xla_cpu.use_unrolled_threefry()
        jax.clear_caches()
        unrolled = _draws()
    finally:
        _xla_cpu.use_unrolled_threefry()
        jax.clear_caches()
    for r, u in zip(rolled, unrolled):
        np.testing.assert_array_equal(r, u)


def test_lowering_changes_the_compiled_program():
    # guards against the rule silently not applying (the speed-up would vanish unnoticed)
    def n_while(txt):
        return txt.count(" while(")

    f = lambda k: jax.random.uniform(k, (44,))  # noqa: E731
    try:
        _xla_cpu.use_rolled_threefry()
        jax.clear_caches()
        rolled = jax.jit(f).lower(jax.random.PRNGKey(0)).compile().as_text()
    finally:
        _xla_cpu.use_unrolled_threefry()
        jax.clear_caches()
    unrolled = jax.jit(f).lower(jax.random.PRNGKey(0)).compile().as_text()
    assert n_while(rolled) >= 1 and n_while(unrolled) == 0


def test_compile_options_apply_on_cpu_and_keep_results():
    w = jnp.arange(2 * 50, dtype=jnp.float32).reshape(2, 50) / 7.0
    i = jnp.tile(jnp.arange(0, 41, dtype=jnp.int32)[None], (60, 1))
    phi = jnp.linspace(0.0, 1.0, 60 * 41, dtype=jnp.float32).reshape(60, 41)
    lo = jax.jit(jax.vmap(lambda ii, pp: jnp.sum(w[:, ii] * pp[None, :], axis=-1))).lower(i, phi)
    fast = _xla_cpu.compile(lo)
    assert "__ynn_fusion" not in fast.as_text()
    np.testing.assert_allclose(np.asarray(fast(i, phi)), np.asarray(lo.compile()(i, phi)), rtol=1e-6)


def test_lane_results_do_not_depend_on_batch_layout():
    # A lane's arithmetic is the same at every batch width >= 2 and every position in the batch
    # (with the default emitters XLA rounds the tail of a vectorised loop differently: lanes past
    # the last full 16-float vector differed from the others within a few steps).
    from lmnav import experiment
    from lmnav.config import load_config

    cfg = load_config("exp2")
    batch = experiment.prepare(cfg, seeds=20)
    ref = experiment.lane_after(batch, 3, 17, 0, 8000)
    assert int(ref.task.epoch) > 3  # several trials ended (the trial-start path ran)
    for width, pos in ((17, 16), (3, 2), (2, 0)):
        got = experiment.lane_after(batch, 3, width, pos, 8000)
        for a, b in zip(jax.tree_util.tree_leaves(ref), jax.tree_util.tree_leaves(got)):
            np.testing.assert_array_equal(a, b, err_msg=f"width {width} position {pos}")
    assert _xla_cpu.layout_independent()


def test_gpu_compile_options_choice(monkeypatch):
    # command buffers for the kinematic step, deterministic ops for an MJX body; each off on
    # request or where XLA_FLAGS names it
    from lmnav import _xla_gpu

    monkeypatch.delenv("LMNAV_GPU_COMMAND_BUFFERS", raising=False)
    monkeypatch.delenv("LMNAV_GPU_DETERMINISTIC", raising=False)
    monkeypatch.setenv("XLA_FLAGS", "--xla_force_host_platform_device_count=2")
    assert _xla_gpu.compile_options(True) == {"xla_gpu_enable_command_buffer": _xla_gpu.COMMAND_BUFFER_TYPES,
                                              "xla_gpu_graph_min_graph_size": 1}
    assert "WHILE" in _xla_gpu.COMMAND_BUFFER_TYPES.split(",") and "+" not in _xla_gpu.COMMAND_BUFFER_TYPES
    assert _xla_gpu.compile_options(False) == {"xla_gpu_deterministic_ops": True}
    monkeypatch.setenv("LMNAV_GPU_DETERMINISTIC", "0")
    assert _xla_gpu.compile_options(False) == {}
    monkeypatch.delenv("LMNAV_GPU_DETERMINISTIC")
    monkeypatch.setenv("LMNAV_GPU_COMMAND_BUFFERS", "0")
    assert _xla_gpu.compile_options(True) == {}
    monkeypatch.delenv("LMNAV_GPU_COMMAND_BUFFERS")
    monkeypatch.setenv("XLA_FLAGS", "--xla_gpu_enable_command_buffer=FUSION")
    assert _xla_gpu.compile_options(True) == {}


def test_gpu_options_leave_a_cpu_compile_alone():
    # on the CPU the runner's GPU options are not passed to XLA: the same program as without them
    from lmnav import _xla_gpu, runner
    from lmnav.config import load_config
    from lmnav import experiment

    lo = jax.jit(lambda x: jnp.cumsum(jnp.sin(x) * 3.0)).lower(jnp.ones(40))
    opts = {"xla_gpu_enable_command_buffer": _xla_gpu.COMMAND_BUFFER_TYPES, "xla_gpu_graph_min_graph_size": 1}
    assert _xla_cpu.compile(lo, opts).as_text() == _xla_cpu.compile(lo).as_text()
    batch = experiment.prepare(load_config("exp1"), seeds=2)
    ex = runner.executor(batch.static, 1)
    assert ex.gpu_options == _xla_gpu.compile_options(True) != {}
