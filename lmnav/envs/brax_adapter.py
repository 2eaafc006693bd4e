"""Any lmnav navigation task as a brax ``Env`` (for RL libraries that speak brax).

    env = BraxNavEnv("exp1", backend="mjx")          # or backend="kinematic" (default)
    env = EpisodeWrapper(env, episode_length=3000, action_repeat=1)
    env = VmapWrapper(env, batch_size=16)
    state = jax.jit(env.reset)(jax.random.PRNGKey(0))
    state = jax.jit(env.step)(state, actions)        # actions: (16, 1) in [-1, 1]

Interface (units as in the rest of lmnav: m, s, rad; distances in the original sensor units):

* action: shape (1,), the steering u in [-1, 1] (clipped), scaled by the config's final clip
  (``bind.final_clip``, 0.4 for NIMM Exp. 1; 1 if the config has none). u > 0 turns right.
  Each ``step`` is one control period of ``static.dt`` seconds (the body runs its physics
  substeps inside).
* observation: the RL input vector x of the config (``inputs``: low-passed bearings (rad),
  distances, ...) with the subgoal index SD last, exactly as :func:`lmnav.loop.build_input`
  builds it from :mod:`lmnav.envs.sensors` (noise and filters included); size
  ``len(config.inputs)``. SD is the subgoal being sought after this step's reward update.
* reward (spec §1.8, the same bookkeeping as :mod:`lmnav.loop`): +1 on each step inside the
  reward radius of the current subgoal while the subgoal counter is <= A (``reward.steps``);
  the step after the (A+1)-th rewarded step advances to the next subgoal (SD + 1; reward 0);
  reaching a subgoal out of order gives nothing. Where the config has an obstacle punishment
  (``reward.punish_threshold``), a step with a low-passed ray side sum above it gives -1 (every
  such step, or only the first of a run where the config punishes on entry) and skips the
  subgoal logic. Configs with the paper's one-shot reward pay +1 once and switch at once.
* done (1.0): the final goal was reached, the phase step counter exceeded
  ``reward.phase_timeout``, a low-passed ray side sum exceeded ``reward.failure_threshold``
  (unless a subgoal is within ``reward.failure_exempt_radius``), or the trial exceeded
  ``reward.trial_step_cap`` steps (spec §1.9).
* metrics: ``subgoal`` (SD), ``rewarded`` (1 on +1 steps), ``punished`` (1 on -1 steps).

The whole environment state (body, sensor filters, task counters, PRNG key) is the brax
``pipeline_state`` (a :class:`NavState`), so brax's ``AutoResetWrapper`` resets all of it.
The learner's own controller details (the 11-step motor warm-up, the learning samples) are not
part of the environment.
"""

from __future__ import annotations

import math
from typing import Any, Optional, Union

import jax
import jax.numpy as jnp
import numpy as np
from brax.envs.base import Env, State
from flax import struct

from lmnav import task as task_mod
from lmnav.config import Config, ConfigError, apply_overrides, load_config
from lmnav.envs import sensors as sensors_mod
from lmnav.envs.physics import BACKENDS, make_body
from lmnav.loop import build_input
from lmnav.params import landmark_arrays, params_from_config, static_from_config

F32, I32 = jnp.float32, jnp.int32


@struct.dataclass
class NavState:
    """brax ``pipeline_state`` of :class:`BraxNavEnv`."""

    body: Any  # the physics backend's state (KinState or mjx.Data ...)
    sensors: sensors_mod.SensorState
    sd: jnp.ndarray  # current subgoal index (int32)
    counter: jnp.ndarray  # rewarded steps in the current phase
    phase_steps: jnp.ndarray  # control steps in the current phase
    steps: jnp.ndarray  # control steps since reset
    final: jnp.ndarray  # final goal reached (bool)
    above: jnp.ndarray  # a ray low-pass was above the punishment threshold on the last step
    key: jnp.ndarray  # PRNG key of the sensor noise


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
        self.static = st = static_from_config(cfg)
        self.params = params_from_config(cfg)
        self.body = body if body is not None else make_body(st, backend)
        self._backend = backend
        clip = cfg.bind.final_clip
        self.action_scale = float(clip) if clip is not None and math.isfinite(clip) else 1.0
        self._seq = jnp.asarray(np.array(st.seq), I32)
        self._lm_xy, self._lm_dz = landmark_arrays(st)
        self._ranges = jnp.asarray(st.rays.ranges, F32)
        self._n_noise = 2 * st.n_landmarks + len(st.rays.ranges)

    # -- brax Env interface ----------------------------------------------------------------------
    @property
    def observation_size(self) -> int:
        return len(self.static.inputs)

    @property
    def action_size(self) -> int:
        return 1

    @property
    def backend(self) -> str:
        return self._backend

    @property
    def dt(self) -> float:
        """Control period (s) of one ``step``."""
        return self.static.dt

    def reset(self, rng: jax.Array) -> State:
        """The robot at the config's start pose, SD = 0, fresh filters; obs from a first reading."""
        k_body, k_sense, key = jax.random.split(rng, 3)
        st = self.static
        z = jnp.zeros((), I32)
        nav = NavState(body=self.body.init(k_body),
                       sensors=sensors_mod.init(st.n_landmarks, len(st.rays.ranges), len(st.rays.groups)),
                       sd=z, counter=z, phase_steps=z, steps=z, final=jnp.zeros((), bool),
                       above=jnp.zeros((), bool), key=key)
        sens, obs = self._sense(nav.sensors, nav.body, k_sense)
        nav = nav.replace(sensors=sens)
        zero = jnp.zeros((), F32)
        return State(pipeline_state=nav, obs=build_input(st, obs, nav.sd), reward=zero, done=zero,
                     metrics=dict(subgoal=zero, rewarded=zero, punished=zero))

    def step(self, state: State, action: jax.Array) -> State:
        """One control period with steering u = clip(action[0], -1, 1) * action_scale."""
        st, p, nav = self.static, self.params, state.pipeline_state
        u = jnp.clip(jnp.asarray(action, F32).reshape(-1)[0], -1.0, 1.0) * self.action_scale
        go = jnp.where(nav.final, 0.0, 1.0).astype(F32)
        body = self.body.step(nav.body, u, go, p)
        key, k_sense = jax.random.split(nav.key)
        sens, obs = self._sense(nav.sensors, body, k_sense)
        nph = st.n_phases
        d_seq = obs.d[self._seq]
        phase_steps = nav.phase_steps + 1
        steps = nav.steps + 1
        # reward and termination: the same functions as the learner loop (spec §1.8, §1.9)
        rw = task_mod.reward_step(st, p, d_seq, obs.rays, nav.sd, nav.counter, nav.final, nav.above)
        sd, counter, final, above, reward = rw.sd, rw.counter, rw.final, rw.above, rw.r
        inside, punish = rw.inside, rw.punish
        phase_steps = jnp.where(rw.advance, 0, phase_steps)
        done = task_mod.failure(st, p, d_seq, obs.rays, final, phase_steps, steps)
        nav = NavState(body=body, sensors=sens, sd=sd, counter=counter, phase_steps=phase_steps,
                       steps=steps, final=final, above=above, key=key)
        metrics = dict(subgoal=sd.astype(F32), rewarded=inside.astype(F32), punished=punish.astype(F32))
        return state.replace(pipeline_state=nav, obs=build_input(st, obs, jnp.minimum(sd, nph - 1)),
                             reward=reward, done=done.astype(F32), metrics=metrics)

    # -- helpers -----------------------------------------------------------------------------------
    def _sense(self, sens, body_state, key):
        """One sensor reading (noise, bearings, distances, ray side sums, low-passes)."""
        st = self.static
        raw = sensors_mod.landmark_channels(self.body.pose(body_state), self._lm_xy, self._lm_dz, st.kind)
        ray_vals = jnp.maximum(0.0, (self._ranges - self.body.ray_lengths(body_state)) / self._ranges)
        noise = jax.random.uniform(key, (self._n_noise,), F32, -1.0, 1.0)
        return sensors_mod.update(sens, raw, ray_vals, noise, st.rays.groups, self.params, st.kind)

    def pose(self, state: State):
        """(x, y, psi) of the robot in a (single, unbatched) env state."""
        return self.body.pose(state.pipeline_state.body)
