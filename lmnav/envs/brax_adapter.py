"""Any lmnav navigation task as a brax ``Env`` (for RL libraries that speak brax): a thin wrapper
over :class:`lmnav.envs.nav.NavEnv`, whose docstring defines action, observation, reward and done.

    env = BraxNavEnv("exp1", backend="mjx")          # or backend="kinematic" (default)
    env = EpisodeWrapper(env, episode_length=3000, action_repeat=1)
    env = VmapWrapper(env, batch_size=16)
    state = jax.jit(env.reset)(jax.random.PRNGKey(0))
    state = jax.jit(env.step)(state, actions)        # actions: (16, 1) in [-1, 1]

* ``pipeline_state`` is the :class:`lmnav.envs.nav.NavState` (body, sensor filters, subgoal
  bookkeeping), so brax's ``AutoResetWrapper`` resets all of it.
* ``info["env_params"]`` carries the :class:`lmnav.envs.nav.EnvParams` and ``info["noise_key"]``
  the PRNG key of the sensor noise; ``reset(rng, params)`` takes other parameters, so that
  ``jax.vmap(env.reset)(keys, params_batch)`` runs a batch of tasks that ``step`` keeps (traced:
  no recompilation). The noise key is not rewound by an automatic reset.
* ``metrics``: ``subgoal`` (SD), ``rewarded`` (1 on +1 steps), ``punished`` (1 on -1 steps); metrics
  that wrappers added (brax's ``EvalWrapper`` adds ``reward``) are kept.
* an action of another shape than ``(action_size,)`` is refused with a ValueError.
"""

from __future__ import annotations

from typing import Optional, Union

import jax
import jax.numpy as jnp
from brax.envs.base import Env, State

from lmnav.config import Config, ConfigError, apply_overrides, load_config
from lmnav.envs.nav import EnvParams, NavEnv, NavState  # noqa: F401  (NavState: the pipeline_state)
from lmnav.envs.physics import BACKENDS

F32 = jnp.float32


class BraxNavEnv(Env):
    """An lmnav task (config name / path or :class:`lmnav.config.Config`) as a brax Env.

    backend: 'kinematic' (pure-JAX unicycle) or 'mjx' (MuJoCo MJX robot of the config's kind).
    condition: optional name of one of the config's ``conditions`` (e.g. 'without_ico'),
    applied like the experiment runner does; overrides: extra ``key=value`` config overrides.
    body: use this Body instead of building one from ``backend``.
    """

    def __init__(self, config: Union[str, Config] = "exp1", backend: str = "kinematic",
                 condition: Optional[str] = None, overrides=(), body=None):
        cfg = config if isinstance(config, Config) else load_config(config)
        if condition is not None:
            from lmnav.experiment import condition_configs

            named = dict(condition_configs(cfg))
            if condition not in named:
                raise ConfigError(f"condition: {condition!r} is not a condition of {cfg.name} "
                                  f"(have: {', '.join(named)})")
            cfg = named[condition]
        if overrides:
            cfg = apply_overrides(cfg, list(overrides))
        if body is None and backend not in BACKENDS:
            raise ConfigError(f"backend: unknown physics backend {backend!r} (have: {', '.join(BACKENDS)})")
        self.config = cfg
        self.nav = NavEnv.from_config(cfg, backend, body)
        self.static, self.body, self.params = self.nav.static, self.nav.body, self.nav.default_params
        self.action_scale = self.nav.action_scale
        self._backend = backend

    # -- brax Env interface ----------------------------------------------------------------------
    @property
    def observation_size(self) -> int:
        return len(self.static.inputs)

    @property
    def action_size(self) -> int:
        return self.nav.num_actions

    @property
    def backend(self) -> str:
        return self._backend

    @property
    def dt(self) -> float:
        """Control period (s) of one ``step``."""
        return self.static.dt

    def reset(self, rng: jax.Array, params: Optional[EnvParams] = None) -> State:
        """The robot at the config's start pose, SD = 0, fresh filters; obs from a first reading."""
        params = self.params if params is None else params
        k_reset, key = jax.random.split(rng)
        obs, nav = self.nav.reset(k_reset, params)
        zero = jnp.zeros((), F32)
        return State(pipeline_state=nav, obs=obs, reward=zero, done=zero,
                     metrics=dict(subgoal=zero, rewarded=zero, punished=zero),
                     info=dict(env_params=params, noise_key=key))

    def step(self, state: State, action: jax.Array) -> State:
        """One control period with steering u = clip(action[0], -1, 1) * action_scale."""
        key, k = jax.random.split(state.info["noise_key"])
        obs, nav, reward, done, info = self.nav.step_env(k, state.pipeline_state, action, state.info["env_params"])
        metrics = {**state.metrics, **info}
        return state.replace(pipeline_state=nav, obs=obs, reward=reward, done=done.astype(F32), metrics=metrics,
                             info={**state.info, "noise_key": key})

    def pose(self, state: State):
        """(x, y, psi) of the robot in a (single, unbatched) env state."""
        return self.body.pose(state.pipeline_state.body)
