"""lmnav tasks as brax Envs (lmnav.envs.brax_adapter), and the learner's step on the MJX body."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

pytest.importorskip("brax")

from brax.envs.wrappers.training import AutoResetWrapper, EpisodeWrapper, VmapWrapper  # noqa: E402

from lmnav.config import config_from_dict, config_to_dict, load_config  # noqa: E402
from lmnav.envs.brax_adapter import BraxNavEnv  # noqa: E402
from lmnav.params import static_from_config  # noqa: E402


def _config(landmarks=None, boxes=None):
    d = config_to_dict(load_config("exp1"))
    if landmarks is not None:
        for lm, xy in zip(d["arena"]["landmarks"], landmarks):
            lm["position"] = list(xy)
    if boxes is not None:
        d["arena"]["boxes"] = boxes
    return config_from_dict(d)


def _drive(env, n, u=0.0, key=0):
    """Unwrapped env driven with constant u for n steps: (rewards, done, sd metric, obs) per step."""
    def f(s, _):
        s = env.step(s, jnp.array([u], jnp.float32))
        return s, (s.reward, s.done, s.metrics["subgoal"], s.obs)

    s0 = env.reset(jax.random.PRNGKey(key))
    return jax.tree_util.tree_map(np.asarray, jax.jit(lambda s: jax.lax.scan(f, s, None, length=n)[1])(s0))


def _check_wrapped(env, batch=3, steps=5):
    """EpisodeWrapper -> VmapWrapper -> AutoResetWrapper (brax's training stack) under jit."""
    wrapped = AutoResetWrapper(VmapWrapper(EpisodeWrapper(env, episode_length=50, action_repeat=1),
                                           batch_size=batch))
    reset, step = jax.jit(wrapped.reset), jax.jit(wrapped.step)
    s = reset(jax.random.PRNGKey(1))
    assert s.obs.shape == (batch, env.observation_size)
    key = jax.random.PRNGKey(2)
    for _ in range(steps):
        key, k = jax.random.split(key)
        s = step(s, jax.random.uniform(k, (batch, env.action_size), minval=-1.0, maxval=1.0))
    assert s.obs.shape == (batch, env.observation_size)
    assert np.all(np.isfinite(np.asarray(s.obs)))
    assert s.reward.shape == (batch,) and s.done.shape == (batch,)
    assert s.reward.dtype == jnp.float32 and s.done.dtype == jnp.float32
    np.testing.assert_array_equal(np.asarray(s.info["steps"]), steps)
    return s


def test_kinematic_env_under_brax_wrappers():
    env = BraxNavEnv("exp1", backend="kinematic")
    assert (env.observation_size, env.action_size, env.backend) == (4, 1, "kinematic")
    assert env.action_scale == pytest.approx(0.4)
    s = _check_wrapped(env)
    # observation = [bearing S1, bearing S2, bearing G3, SD]: initial bearings (spec §2.1:
    # -0.611, 0.257, -0.245 rad) low-passed with gain 0.95 for 6 readings, SD = 0
    obs = np.asarray(s.obs[0])
    assert obs[3] == 0.0
    np.testing.assert_allclose(obs[:3] / (1 - 0.95 ** 6), [-0.611, 0.257, -0.245], atol=0.03)


def test_subgoal_rewards_and_final_done():
    """Three landmarks on the path north of the start: 71 rewards each, SD advances, done."""
    env = BraxNavEnv(_config(landmarks=[(5, -18), (5, -15), (5, -12)]))
    rew, done, sd, obs = _drive(env, 700)
    # S1 is within the reward radius (h < 3.29 m) from the start: +1 on steps 1..71, the 72nd
    # step switches to S2 with reward 0 (spec §1.8)
    np.testing.assert_array_equal(rew[:71], 1.0)
    assert rew[71] == 0.0 and sd[70] == 0.0 and sd[71] == 1.0 and obs[71, 3] == 1.0
    first_done = int(np.argmax(done > 0))
    assert done[first_done] == 1.0 and np.all(done[:first_done] == 0.0)
    assert rew[: first_done + 1].sum() == 3 * 71
    assert sd[first_done] == 3.0  # final goal reached
    assert np.all(rew >= 0.0)


def test_ir_failure_ends_episode():
    """Driving straight at a box: the IR side sum low-pass passes 0.8 and ends the episode."""
    boxes = [{"centre": [5.0, -16.0], "size": [4.0, 1.0], "yaw_deg": 0.0, "height": 1.0}]
    env = BraxNavEnv(_config(boxes=boxes))
    rew, done, sd, obs = _drive(env, 600)
    first_done = int(np.argmax(done > 0))
    assert done[first_done] == 1.0 and 100 < first_done < 600
    no_box = BraxNavEnv("exp1")
    assert not np.any(_drive(no_box, 600)[1] > 0)  # the same drive without the box runs on


def test_mjx_env_under_brax_wrappers():
    pytest.importorskip("mujoco.mjx")
    env = BraxNavEnv("exp1", backend="mjx")
    assert env.backend == "mjx"
    s = _check_wrapped(env, batch=2, steps=3)
    x, y, psi = jax.vmap(env.pose)(s)
    assert np.all(np.abs(np.asarray(x) - 5.0) < 0.2) and np.all(np.abs(np.asarray(y) + 21.0) < 0.2)


def test_learner_step_on_mjx_body():
    """jax.jit(jax.vmap(make_step(static, mjx_body))) runs on a batch of 2 learner states."""
    pytest.importorskip("mujoco.mjx")
    from lmnav.envs.mjx_nimm import make_mjx_nimm_body
    from lmnav.loop import init_state, make_step
    from lmnav.params import params_from_config

    cfg = load_config("exp1")
    static, params = static_from_config(cfg), params_from_config(cfg)
    body = make_mjx_nimm_body(static)
    keys = jax.random.split(jax.random.PRNGKey(0), 2)
    s = jax.vmap(lambda k: init_state(static, body, k, params))(keys)
    step = jax.jit(jax.vmap(make_step(static, body), in_axes=(0, None)))
    for _ in range(40):  # the motors are held for the first 11 steps of a trial
        s, metrics = step(s, params)
    x, y, psi = jax.vmap(body.pose)(s.body)
    assert np.all(np.isfinite(np.asarray(metrics["x"])))
    assert np.all(np.asarray(s.task.total_steps) == 40)
    # trial 0 is a test trial with zero weights (u = a = 0): both robots drove straight north
    # from (5, -21) once the motors started at step 12 (~0.2 m in 0.29 s from standstill)
    assert np.all(np.asarray(y) > -21.0 + 0.15), y
    assert np.all(np.abs(np.asarray(x) - 5.0) < 0.01) and np.all(np.abs(np.asarray(psi) - math.pi / 2) < 0.01)


def test_eval_wrapper_keeps_metrics_and_counts_episodes():
    """brax's EvalWrapper (what brax PPO evaluates with) over the training stack: the metrics it
    adds survive our step, and its per-episode sums equal the rewards summed by hand."""
    from brax.envs.wrappers.training import EvalWrapper

    env = BraxNavEnv(_config(landmarks=[(5, -18), (5, -15), (5, -12)]))
    wrapped = EvalWrapper(AutoResetWrapper(VmapWrapper(EpisodeWrapper(env, episode_length=1000, action_repeat=1),
                                                       batch_size=2)))
    s0 = jax.jit(wrapped.reset)(jax.random.PRNGKey(0))
    assert "reward" in s0.metrics and "eval_metrics" in s0.info

    def f(s, _):
        s = wrapped.step(s, jnp.zeros((2, 1), jnp.float32))
        return s, (s.reward, s.done)

    s, (rew, done) = jax.jit(lambda s: jax.lax.scan(f, s, None, length=700))(s0)
    rew, done, em = np.asarray(rew), np.asarray(done), s.info["eval_metrics"]
    # both robots drive north through the three landmarks: one episode each, ended after the final goal
    end = np.argmax(done > 0, axis=0)
    assert np.all(done[end, [0, 1]] == 1.0) and np.all(np.asarray(em.active_episodes) == 0.0)
    for i in range(2):
        assert float(em.episode_metrics["reward"][i]) == rew[: end[i] + 1, i].sum() == 3 * 71
        assert float(em.episode_metrics["rewarded"][i]) == 3 * 71
    np.testing.assert_array_equal(np.asarray(em.episode_steps), end + 1)


def test_params_in_state_vmap_over_hyperparameters():
    """reset(rng, params) puts the EnvParams into the state; a vmapped batch of reward radii gives
    each lane its own reward count without a recompilation per value."""
    env = BraxNavEnv(_config(landmarks=[(5, -18), (5, -15), (5, -12)]))
    # S1 is 3 m north of the start: d = 0.001 h sqrt(h^2 + 3.2^2) = 0.0132 there, 0.012 at h = 2.8 m
    radii = jnp.array([0.015, 0.012, 0.005], jnp.float32)
    pb = jax.vmap(lambda r: env.params.replace(reward_radius=r))(radii)
    keys = jax.random.split(jax.random.PRNGKey(0), 3)

    def run(k, p):
        def f(s, _):
            s = env.step(s, jnp.zeros((1,), jnp.float32))
            return s, s.reward
        return jax.lax.scan(f, env.reset(k, p), None, length=60)[1].sum()

    got = np.asarray(jax.jit(jax.vmap(run))(keys, pb))
    assert got[0] == 60 and 0 < got[1] < 60 and got[2] == 0, got
    one = jax.jit(run)(keys[1], env.params.replace(reward_radius=radii[1]))
    assert float(one) == got[1]
    s = env.reset(jax.random.PRNGKey(0), env.params.replace(reward_radius=jnp.float32(1.0)))
    assert float(env.step(s, jnp.zeros((1,))).info["env_params"].reward_radius) == 1.0


def test_wrong_action_shape_is_refused():
    env = BraxNavEnv("exp1")
    s = env.reset(jax.random.PRNGKey(0))
    for bad in (jnp.zeros((2,)), jnp.zeros((1, 1)), jnp.zeros(())):
        with pytest.raises(ValueError, match=r"action: expected shape \(1,\)"):
            env.step(s, bad)
