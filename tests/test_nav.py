"""lmnav.envs.nav.NavEnv: the environment apart from the learner, in the gymnax shape."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from lmnav.config import config_from_dict, config_to_dict, load_config
from lmnav.envs.nav import EnvParams, NavEnv, env_params
from lmnav.envs.spaces import Box
from lmnav.params import params_from_config


def _near_landmarks():
    d = config_to_dict(load_config("exp1"))
    for lm, xy in zip(d["arena"]["landmarks"], [(5, -18), (5, -15), (5, -12)]):
        lm["position"] = list(xy)
    return config_from_dict(d)


def test_gymnax_shapes_and_spaces():
    env = NavEnv.from_config("exp1")
    p = env.default_params
    assert isinstance(p, EnvParams) and env.num_actions == 1 and env.action_scale == pytest.approx(0.4)
    obs, s = jax.jit(env.reset)(jax.random.PRNGKey(0), p)
    assert obs.shape == (4,) and obs.dtype == jnp.float32 and int(s.steps) == 0
    osp, asp = env.observation_space(p), env.action_space(p)
    assert isinstance(osp, Box) and osp.shape == (4,) and asp.shape == (1,)
    np.testing.assert_allclose(osp.high, [np.pi, np.pi, np.pi, 2.0])
    assert bool(osp.contains(obs)) and not bool(osp.contains(jnp.zeros((3,))))
    a = asp.sample(jax.random.PRNGKey(1))
    assert a.shape == (1,) and bool(asp.contains(a))
    obs2, s2, r, done, info = jax.jit(env.step)(jax.random.PRNGKey(2), s, a, p)
    assert obs2.shape == (4,) and r.shape == () and done.dtype == jnp.bool_ and int(s2.steps) == 1
    assert set(info) == {"subgoal", "rewarded", "punished"}
    with pytest.raises(ValueError, match=r"action: expected shape \(1,\)"):
        env.step(jax.random.PRNGKey(2), s, jnp.zeros((2,)), p)


def test_params_from_learner_params():
    cfg = load_config("exp1")
    p = env_params(params_from_config(cfg))
    assert float(p.reward_radius) == pytest.approx(cfg.reward.radius)
    assert float(p.noise) == pytest.approx(cfg.robot.noise)


def test_episode_ends_after_the_final_goal_and_resets():
    """Straight north through three landmarks: 71 rewards each, done on the step after the final
    goal's last rewarded step; step() then starts a fresh episode (step_env() would not)."""
    env = NavEnv.from_config(_near_landmarks())
    p = env.default_params

    def f(c, k):
        obs, s, r, done, info = env.step(k, c, jnp.zeros((1,)), p)
        return s, (r, done, s.steps, info["subgoal"])

    _, s = env.reset(jax.random.PRNGKey(0), p)
    _, (r, done, steps, sd) = jax.jit(lambda s: jax.lax.scan(f, s, jax.random.split(jax.random.PRNGKey(1), 800)))(s)
    r, done, steps, sd = map(np.asarray, (r, done, steps, sd))
    end = int(np.argmax(done))
    assert r[: end + 1].sum() == 3 * 71 and np.all(r[:end + 1] >= 0)
    assert steps[end] == 0 and steps[end - 1] == end  # reset in the same step
    assert sd[end - 1] == 3.0 and r[end] == 0.0  # the final goal was reached on the step before


def test_vmap_over_keys_and_params():
    env = NavEnv.from_config(_near_landmarks())
    radii = jnp.array([0.015, 0.005], jnp.float32)
    pb = jax.vmap(lambda r: env.default_params.replace(reward_radius=r))(radii)

    def run(key, p):
        _, s = env.reset(key, p)

        def f(c, k):
            obs, c, r, done, info = env.step(k, c, jnp.zeros((1,)), p)
            return c, r
        return jax.lax.scan(f, s, jax.random.split(key, 40))[1].sum()

    got = np.asarray(jax.jit(jax.vmap(run))(jax.random.split(jax.random.PRNGKey(0), 2), pb))
    np.testing.assert_array_equal(got, [40.0, 0.0])
