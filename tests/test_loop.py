"""Algorithm 2 bookkeeping: reward counter, phase switch, test trials, re-opening, the
trials-to-convergence count, determinism, and vmap == single run (spec §1.5, §1.8-§1.11)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from lmnav import experiment, loop
from lmnav.config import load_config
from lmnav.params import params_from_config, static_from_config


@pytest.fixture(scope="module")
def exp1():
    cfg = load_config("exp1")
    st, p = static_from_config(cfg), params_from_config(cfg)
    body = loop.make_body(st)
    k = loop._Kernel(st, body)
    s0 = loop.init_state(st, body, jax.random.PRNGKey(0), p)
    return cfg, st, p, body, k, s0


def test_reward_counter_and_phase_switch(exp1):
    cfg, st, p, body, k, s = exp1
    # park the robot on S1 (motors off) so that every step is inside the reward radius
    s = s.replace(body=s.body.replace(x=jnp.float32(-2.0), y=jnp.float32(-11.0)),
                  task=s.task.replace(stepnumber=jnp.int32(50)))
    ctrl = jax.jit(k.control)
    rewards = []
    for _ in range(st.reward_steps + 3):
        s, m = ctrl(s, p)
        rewards.append(float(m["r"]))
        if int(s.task.sd) == 1:
            break
    # A + 1 = 71 rewarded steps, then the switch on the next step (with no reward)
    assert rewards[: st.reward_steps + 1] == [1.0] * (st.reward_steps + 1)
    assert rewards[st.reward_steps + 1] == 0.0
    assert int(s.task.sd) == 1 and int(s.task.counter) == 0 and int(s.task.phase_steps) == 0


def _ended(s, epoch, sd, final):
    return s.replace(task=s.task.replace(reset_pending=jnp.asarray(True), epoch=jnp.int32(epoch),
                                         sd=jnp.int32(sd), final=jnp.asarray(final)))


def test_test_trial_flags_reopening_and_count(exp1):
    cfg, st, p, body, k, s = exp1
    start = jax.jit(k.trial_start)
    # a failed test (reached phase 1 of 3): phase 0 off, phases 1, 2 on
    s1 = start(_ended(s, 10, 1, False), p)
    assert list(np.asarray(s1.task.explore_on)) == [False, True, True]
    assert int(s1.task.epoch) == 11 and not bool(s1.task.converged)
    assert int(s1.task.sd) == 0 and not bool(s1.task.reset_pending) and int(s1.task.stepnumber) == 0
    # a non-test trial never changes the flags
    s2 = start(_ended(s1, 13, 2, True), p)
    assert list(np.asarray(s2.task.explore_on)) == [False, True, True]
    # a worse test re-opens a learned phase
    s3 = start(_ended(s1, 20, 0, False), p)
    assert list(np.asarray(s3.task.explore_on)) == [True, True, True]
    # the successful test (final goal reached in test trial E = 30): "Epochs Number" = E + 1 = 31
    s4 = start(_ended(s1, 30, 3, True), p)
    assert bool(s4.task.converged) and int(s4.task.trials) == 31
    assert not np.asarray(s4.task.explore_on).any()
    assert bool(loop.is_done(st, s4))


@pytest.mark.parametrize("name,over,kept", [
    ("exp1", [], True), ("exp2", [], True), ("exp3", [], False),
    ("exp2", ["learning.reset_value_prev=true"], False), ("exp3", ["learning.reset_value_prev=false"], True)])
def test_value_prev_at_trial_start(name, over, kept):
    # spec §1.10 does not reset V_{t-1} for the NIMM; §4.4 sets it to 0 for the AMOS. The kept
    # value is the one the first step's exploration amplitude m and the phase-0 extrema see
    cfg = load_config(name, over)
    st, p = static_from_config(cfg), params_from_config(cfg)
    body = loop.make_body(st)
    k = loop._Kernel(st, body)
    s = loop.init_state(st, body, jax.random.PRNGKey(0), p)
    s = s.replace(agent=s.agent.replace(v_prev=jnp.float32(37.5), e_prev=jnp.float32(0.02)))
    s1 = jax.jit(k.trial_start)(_ended(s, 5, 1, False), p)
    assert float(s1.agent.v_prev) == (37.5 if kept else 0.0)
    assert float(s1.agent.e_prev) == 0.0 and int(s1.task.stepnumber) == 0
    v = float(p.exploration.value_scale) * 37.5  # step 0 sees V/100 = 0.375 above phase 0's Vmax (0.001)
    s2, m = jax.jit(k.control)(s1, p)
    assert float(s2.agent.expl.vmax[0]) == pytest.approx(v if kept else 0.001)


def test_batch_update_applies_pending_at_trial_end_only():
    cfg = load_config("exp1", ["learning.update=batch"])  # the spec's frozen batch update
    st, p = static_from_config(cfg), params_from_config(cfg)
    body = loop.make_body(st)
    k = loop._Kernel(st, body)
    s = loop.init_state(st, body, jax.random.PRNGKey(0), p)
    pend = jnp.zeros_like(s.agent.pend).at[0, 3].set(2.0).at[1, 5].set(-1.0)
    s = s.replace(agent=s.agent.replace(pend=pend))
    s1 = jax.jit(k.trial_start)(_ended(s, 5, 0, False), p)
    assert float(s1.agent.w[0, 3]) == pytest.approx(2.0 * 0.05)  # lambda
    assert float(s1.agent.w[1, 5]) == pytest.approx(-1.0 * 0.02)  # eta
    assert float(jnp.abs(s1.agent.pend).sum()) == 0.0
    # no trial end -> nothing applied
    s2 = jax.jit(k.trial_start)(s, p)
    assert float(jnp.abs(s2.agent.w).sum()) == 0.0


def test_weights_frozen_within_a_trial_and_warmup():
    cfg = load_config("exp1", ["learning.update=batch"])
    st, p = static_from_config(cfg), params_from_config(cfg)
    body = loop.make_body(st)
    s = loop.init_state(st, body, jax.random.PRNGKey(0), p)
    step = jax.jit(loop.make_step(st, body))
    w0 = s.agent.w
    learned = []
    for _ in range(30):
        s, m = step(s, p)
        learned.append(bool(m["learn"]))
    assert np.array_equal(np.asarray(s.agent.w), np.asarray(w0))
    assert learned[:11] == [False] * 11 and all(learned[11:])  # 11-step warm-up


def test_first_trial_is_a_zero_weight_test_driving_straight(exp1):
    cfg, st, p, body, k, s = exp1
    step = jax.jit(loop.make_step(st, body))
    for _ in range(300):
        s, m = step(s, p)
        assert float(m["u"]) == 0.0
    assert float(s.body.x) == pytest.approx(5.0, abs=1e-4) and float(s.body.y) > -21.0 + 2.5


def test_same_key_same_result_and_vmap_equals_single():
    cfg = load_config("exp1", ["learning.epoch_cap=12"])
    batch = experiment.prepare(cfg, seeds=2)
    run1 = jax.jit(loop.make_run(batch.static))
    lane = 1
    p = jax.tree_util.tree_map(lambda a: a[lane], batch.params)
    a = run1(batch.keys[lane], p)
    b = run1(batch.keys[lane], p)
    assert np.array_equal(np.asarray(a.agent.w), np.asarray(b.agent.w))
    _, _, run_b = loop.make_batch(batch.static)
    # a batch of one is bit-identical to the single run
    one = jax.tree_util.tree_map(lambda x: x[lane:lane + 1], batch.params)
    s1 = jax.jit(run_b)(batch.keys[lane:lane + 1], one)
    np.testing.assert_array_equal(np.asarray(s1.agent.w[0]), np.asarray(a.agent.w))
    # wider batches: the same trajectory (trial lengths, phases reached); weights equal up to
    # float rounding (XLA fuses/vectorises the loop body differently for other batch widths)
    sb = jax.jit(run_b)(batch.keys, batch.params)
    sv = jax.jit(jax.vmap(loop.make_run(batch.static)))(batch.keys, batch.params)
    for s in (sb, sv):
        np.testing.assert_array_equal(np.asarray(s.hist.steps[lane]), np.asarray(a.hist.steps))
        np.testing.assert_array_equal(np.asarray(s.hist.reached[lane]), np.asarray(a.hist.reached))
        np.testing.assert_allclose(np.asarray(s.agent.w[lane]), np.asarray(a.agent.w), rtol=1e-2, atol=1e-4)
    assert int(a.task.epoch) == 12  # capped, not converged
    assert not bool(a.task.converged) and int(a.task.trials) == -1


def test_sequential_replay_equals_in_order_replay_of_stored_samples():
    """replay=sequential: the shadow weights at trial end equal replaying the trial's samples in
    order against the weights being updated (errors re-evaluated per sample)."""
    from lmnav import rbf

    cfg = load_config("exp1", ["learning.update=batch", "learning.replay=sequential", "reward.phase_timeout=150"])
    st, p = static_from_config(cfg), params_from_config(cfg)
    body = loop.make_body(st)
    k = loop._Kernel(st, body)
    s = loop.init_state(st, body, jax.random.PRNGKey(3), p)
    rng = np.random.default_rng(0)
    w0 = jnp.asarray(rng.normal(0, 0.1, size=s.agent.w.shape), jnp.float32)
    s = s.replace(agent=s.agent.replace(w=w0, pend=w0), task=s.task.replace(epoch=jnp.int32(3)))
    ctrl = jax.jit(k.control)
    samples = []
    while not bool(s.task.reset_pending):
        x_prev, u_prev, v_prev = np.asarray(s.agent.x_prev), float(s.agent.u_prev), float(s.agent.v_prev)
        s, m = ctrl(s, p)
        if bool(m["learn"]):
            samples.append((x_prev, u_prev, float(m["r"]), float(m["v"]), v_prev))
    assert len(samples) > 100
    w = np.asarray(w0, np.float64).copy()
    for x_prev, u_prev, r, v_t, v_prev in samples:
        phi = np.asarray(rbf.features(st.grid, jnp.asarray(x_prev), s.agent.centre0), np.float64)
        target = r + 0.9999 * v_t
        dv = target - w[0] @ phi
        gate = (r + v_t - v_prev) > 0
        ea = u_prev - w[1] @ phi
        w[0] += 0.05 * dv * phi
        if gate:
            w[1] += 0.02 * ea * phi
    np.testing.assert_allclose(np.asarray(s.agent.pend), w, atol=2e-5)
    s2 = jax.jit(k.trial_start)(s, p)
    np.testing.assert_allclose(np.asarray(s2.agent.w), w, atol=2e-5)


def test_online_sparse_sgd_equals_dense_optax_path():
    """The window-only SGD update equals the optax sgd transformation on the dense increment."""
    cfg = load_config("exp1", ["learning.epoch_cap=3"])
    st, p = static_from_config(cfg), params_from_config(cfg)
    body = loop.make_body(st)
    outs = []
    for sparse in (True, False):
        k = loop._Kernel(st, body)
        k.agent.plain_sgd = sparse

        def step(s, k=k):
            s = jax.lax.cond(s.task.reset_pending, k.trial_start, lambda a, b: a, s, p)
            return k.control(s, p)[0]

        s = loop.init_state(st, body, jax.random.PRNGKey(5), p)
        w0 = jnp.asarray(np.random.default_rng(1).normal(0, 0.2, size=s.agent.w.shape), jnp.float32)
        s = s.replace(agent=s.agent.replace(w=w0), task=s.task.replace(epoch=jnp.int32(1)))
        s = jax.jit(lambda s: jax.lax.fori_loop(0, 4000, lambda i, c: step(c), s))(s)
        outs.append(np.asarray(s.agent.w))
        assert np.abs(outs[-1] - np.asarray(w0)).max() > 1e-4  # it learned
    np.testing.assert_allclose(outs[0], outs[1], rtol=0, atol=1e-6)
