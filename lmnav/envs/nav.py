"""The navigation task as an environment on its own, apart from the learner (gymnax-shaped).

    from lmnav.envs.nav import NavEnv
    env = NavEnv.from_config("exp1")                  # or NavEnv(static, body)
    params = env.default_params                       # EnvParams: a pytree of float32 scalars
    obs, state = env.reset(key, params)
    obs, state, reward, done, info = env.step(key, state, action, params)   # action: (1,) in [-1, 1]

``step`` resets a finished episode at once (gymnax's convention); ``step_env`` does not.
``jax.vmap`` over keys runs a batch of robots, over an ``EnvParams`` batch a batch of tasks (the
parameters are traced: no recompilation).

Interface (units as in the rest of lmnav: m, s, rad; distances in the original sensor units):

* action: shape (1,), the steering u in [-1, 1] (clipped), times ``action_scale`` (the config's
  ``bind.final_clip``, 0.4 for NIMM Exp. 1; 1 if the config has none). u > 0 turns right. One
  ``step`` is one control period of ``static.dt`` seconds (the body runs its physics substeps).
  Another shape is refused with a ValueError.
* observation: the config's RL input vector x (``inputs``: low-passed bearings (rad), distances,
  ...; :func:`build_input`) from a sensor reading after the move (noise and filters included),
  with SD the subgoal being sought after this step's reward update (clipped to the last one).
* reward (spec §1.8): +1 on each step inside the reward radius of the current subgoal while the
  subgoal counter is <= A (``reward.steps``); the step after the (A+1)-th rewarded step switches
  to the next subgoal (reward 0); a subgoal reached out of order gives nothing. With an obstacle
  punishment (``reward.punish_threshold``) a step with a low-passed ray side sum above it gives -1
  (every such step, or the first of a run with ``punish_mode: on_entry``) and skips the subgoal
  logic. ``reward.mode: once`` pays +1 once and switches at once.
* done (spec §1.9, the learner loop's trial end): the final goal was reached on an earlier step,
  the phase step counter exceeded ``reward.phase_timeout``, a low-passed ray side sum exceeded
  ``reward.failure_threshold`` (unless a subgoal is within ``reward.failure_exempt_radius``), or
  the episode exceeded ``reward.trial_step_cap`` steps.
* info: ``subgoal`` (SD after the step), ``rewarded`` (1 on +1 steps), ``punished`` (1 on -1 steps).

The learner loop (:mod:`lmnav.loop`) runs the same three pieces, :meth:`NavEnv.sense`,
:meth:`NavEnv.judge` and :meth:`NavEnv.move`, around the agent within one control step
(sense and judge the current pose, act, move or teleport on a trial end); this class is the one
copy of them. The learner's own controller details (the motor warm-up of the first steps of a
trial, learning samples, test trials) are not part of the environment.
"""

from __future__ import annotations

import math
from typing import Any, Optional, Union

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from lmnav import task as task_mod, traced
from lmnav.envs import sensors as sensors_mod
from lmnav.envs.spaces import Box

F32, I32 = jnp.float32, jnp.int32


@struct.dataclass
class EnvParams:
    """The environment's traced parameters (float32 scalars; vmappable), each declared with its
    config key (:func:`lmnav.traced.field`); ``params.env`` of :class:`lmnav.params.Params`."""

    # robot (kinematic body; the MJX bodies read none of them)
    speed: jnp.ndarray = traced.field("robot.speed")
    turn_rate: jnp.ndarray = traced.field("robot.turn_rate")
    speed_drop: jnp.ndarray = traced.field("robot.speed_drop")
    speed_lag: jnp.ndarray = traced.field("robot.speed_lag")
    turn_lag: jnp.ndarray = traced.field("robot.turn_lag")
    contact_turn_rate: jnp.ndarray = traced.field("robot.contact_turn_rate")
    # sensors
    noise: jnp.ndarray = traced.field("robot.noise")
    noise_coef: jnp.ndarray = traced.field("robot.noise_coef")
    bearing_filter: jnp.ndarray = traced.field("sensors.bearing_filter")
    ray_filter: jnp.ndarray = traced.field("sensors.ray_filter")
    component_filter: jnp.ndarray = traced.field("sensors.component_filter")
    distance_filter: jnp.ndarray = traced.field("sensors.distance_filter")
    # reward and trial end
    reward_radius: jnp.ndarray = traced.field("reward.radius")
    failure_threshold: jnp.ndarray = traced.field("reward.failure_threshold")
    punish_threshold: jnp.ndarray = traced.field("reward.punish_threshold", none=math.inf)
    failure_exempt_radius: jnp.ndarray = traced.field("reward.failure_exempt_radius", none=0.0)
    # r = -punishment on a punished step (1 but in Exp. 4)
    punishment: jnp.ndarray = traced.field("reward.punishment")


def env_params(p) -> EnvParams:
    """The EnvParams of ``p`` (an :class:`lmnav.params.Params`: its ``env``; or EnvParams)."""
    return p if isinstance(p, EnvParams) else p.env


@struct.dataclass
class NavState:
    """Environment state: the body, the sensor filters and the subgoal bookkeeping."""

    body: Any  # the physics backend's state (KinState, mjx.Data, ...)
    sensors: sensors_mod.SensorState
    sd: jnp.ndarray  # current subgoal index (int32)
    counter: jnp.ndarray  # rewarded steps in the current phase
    phase_steps: jnp.ndarray  # control steps in the current phase
    steps: jnp.ndarray  # control steps since the reset
    final: jnp.ndarray  # final goal reached (bool)
    above: jnp.ndarray  # a ray low-pass was above the punishment threshold on the last step


@struct.dataclass
class Judgement:
    """What one sensor reading means for the task (:meth:`NavEnv.judge`)."""

    reward: task_mod.RewardOut  # r, inside, punish, advance, above, sd, counter, final after the step
    failure: jnp.ndarray  # the trial / episode ends on this step
    phase_steps: jnp.ndarray  # phase step counter after the step (0 where the phase switched)
    d_seq: jnp.ndarray  # (n_phases,) distances to the subgoals in order


def build_input(static, obs: sensors_mod.Observation, sd):
    """x_t: one entry per configured input (bearing / distance / distance_filtered / subgoal)."""
    vals = []
    for (signal, li), scale in zip(static.inputs, static.input_scale):
        if signal == "subgoal":
            v = sd.astype(F32)
        elif signal == "bearing":
            v = obs.theta[li]
        elif signal == "distance":
            v = obs.d[li]
        else:
            v = obs.d_f[li]
        vals.append(v if scale == 1.0 else F32(scale) * v)  # inputs[i].scale (Exp. 4: 0.1 d~)
    return jnp.stack(vals)


class NavEnv:
    """One lmnav navigation task (a :class:`lmnav.params.Static` and a physics Body) as a
    gymnax-shaped environment. ``body`` defaults to the kinematic backend of ``static``."""

    def __init__(self, static, body=None, action_scale: float = 1.0, default_params: Optional[EnvParams] = None):
        if body is None:
            from lmnav.envs.physics import make_body

            body = make_body(static)
        self.static, self.body, self.action_scale = static, body, float(action_scale)
        self._default_params = default_params
        self._seq = jnp.asarray(np.array(static.seq), I32)
        self._lm_xy = jnp.asarray(np.array(static.lm_xy), F32)
        self._lm_dz = jnp.asarray(np.array(static.lm_dz), F32)
        self._ranges = jnp.asarray(static.rays.ranges, F32)
        self.n_noise = 2 * static.n_landmarks + len(static.rays.ranges)

    @classmethod
    def from_config(cls, config: Union[str, Any] = "exp1", backend: str = "kinematic", body=None) -> "NavEnv":
        """The task of a config (name, path or :class:`lmnav.config.Config`) on a physics backend."""
        from lmnav.config import Config, load_config
        from lmnav.envs.physics import make_body
        from lmnav.params import params_from_config, static_from_config

        cfg = config if isinstance(config, Config) else load_config(config)
        static = static_from_config(cfg)
        clip = cfg.bind.final_clip
        scale = float(clip) if clip is not None and math.isfinite(clip) else 1.0
        return cls(static, body if body is not None else make_body(static, backend), scale,
                   env_params(params_from_config(cfg)))

    # -- the three pieces of a control step (also run by lmnav.loop) -----------------------------
    def sense(self, sensors: sensors_mod.SensorState, body_state, noise, p):
        """One sensor reading at the body's pose: noise (U(-1, 1), shape (n_noise,)), bearings,
        distances, ray side sums and low-passes -> (sensor state, Observation)."""
        st = self.static
        raw = sensors_mod.landmark_channels(self.body.pose(body_state), self._lm_xy, self._lm_dz, st.kind)
        ray_vals = jnp.maximum(0.0, (self._ranges - self.body.ray_lengths(body_state)) / self._ranges)
        return sensors_mod.update(sensors, raw, ray_vals, noise, st.rays.groups, p, st.kind)

    def judge(self, p, obs: sensors_mod.Observation, sd, counter, final, above, phase_steps, steps) -> Judgement:
        """Reward and trial end of one reading, given the bookkeeping before it (``steps``: steps
        of the trial before this one). The trial-end test sees the state before this step's
        reward update (spec §1.9 as the authors' loop runs it)."""
        st = self.static
        phase_steps = phase_steps + 1
        d_seq = obs.d[self._seq]
        failure = task_mod.failure(st, p, d_seq, obs.rays, final, phase_steps, steps + 1)
        rw = task_mod.reward_step(st, p, d_seq, obs.rays, sd, counter, final, above)
        return Judgement(reward=rw, failure=failure, phase_steps=jnp.where(rw.advance, 0, phase_steps), d_seq=d_seq)

    def move(self, body_state, u, go, p, teleport=None):
        """One control period with steering u held (go = 0: motors stopped); where ``teleport``,
        the body goes back to its start pose instead."""
        moved = self.body.step(body_state, u, go, p)
        if teleport is None:
            return moved
        return jax.tree_util.tree_map(lambda a, b: jnp.where(teleport, a, b), self.body.reset(body_state), moved)

    def noise(self, key):
        """U(-1, 1) sensor noise inputs of one reading."""
        return 2.0 * jax.random.uniform(key, (self.n_noise,), F32) - 1.0

    # -- gymnax interface -------------------------------------------------------------------------
    @property
    def name(self) -> str:
        return "lmnav-nav"

    @property
    def num_actions(self) -> int:
        return 1

    @property
    def default_params(self) -> EnvParams:
        if self._default_params is None:
            raise ValueError("NavEnv: no default parameters (build it with NavEnv.from_config or pass default_params)")
        return self._default_params

    def action_space(self, params: Optional[EnvParams] = None) -> Box:
        return Box(-1.0, 1.0, (1,))

    def observation_space(self, params: Optional[EnvParams] = None) -> Box:
        lo, hi = [], []
        for signal, _ in self.static.inputs:
            if signal == "subgoal":
                lo.append(0.0), hi.append(self.static.n_phases - 1.0)
            elif signal == "bearing":
                lo.append(-math.pi), hi.append(math.pi)
            else:
                lo.append(0.0), hi.append(math.inf)
        return Box(np.array(lo), np.array(hi), (len(lo),))

    def steering(self, action):
        """u from an action of shape (1,): clip to [-1, 1], times action_scale."""
        a = jnp.asarray(action, F32)
        if a.shape != (1,):
            raise ValueError(f"action: expected shape (1,) (the steering in [-1, 1]), got {a.shape}")
        return jnp.clip(a[0], -1.0, 1.0) * self.action_scale

    def reset(self, key: jax.Array, params: Optional[EnvParams] = None):
        """The robot at the config's start pose, SD = 0, fresh filters; obs from a first reading."""
        p = self.default_params if params is None else params
        st = self.static
        k_body, k_sense = jax.random.split(key)
        z = jnp.zeros((), I32)
        sens = sensors_mod.init(st.n_landmarks, len(st.rays.ranges), len(st.rays.groups))
        body = self.body.init(k_body)
        sens, obs = self.sense(sens, body, self.noise(k_sense), p)
        state = NavState(body=body, sensors=sens, sd=z, counter=z, phase_steps=z, steps=z,
                         final=jnp.zeros((), bool), above=jnp.zeros((), bool))
        return build_input(st, obs, state.sd), state

    def step_env(self, key: jax.Array, state: NavState, action, params: Optional[EnvParams] = None):
        """One control period without the automatic reset: (obs, state, reward, done, info)."""
        p = self.default_params if params is None else params
        st = self.static
        u = self.steering(action)
        body = self.move(state.body, u, jnp.where(state.final, 0.0, 1.0).astype(F32), p)
        sens, obs = self.sense(state.sensors, body, self.noise(key), p)
        j = self.judge(p, obs, state.sd, state.counter, state.final, state.above, state.phase_steps, state.steps)
        rw = j.reward
        new = NavState(body=body, sensors=sens, sd=rw.sd, counter=rw.counter, phase_steps=j.phase_steps,
                       steps=state.steps + 1, final=rw.final, above=rw.above)
        info = dict(subgoal=rw.sd.astype(F32), rewarded=rw.inside.astype(F32), punished=rw.punish.astype(F32))
        x = build_input(st, obs, jnp.minimum(rw.sd, st.n_phases - 1))
        return x, new, rw.r, j.failure, info

    def step(self, key: jax.Array, state: NavState, action, params: Optional[EnvParams] = None):
        """One control period; a finished episode is replaced by a fresh reset (gymnax convention):
        (obs, state, reward, done, info), reward and done those of the step that ended it."""
        k_step, k_reset = jax.random.split(key)
        obs, new, reward, done, info = self.step_env(k_step, state, action, params)
        obs_r, state_r = self.reset(k_reset, params)
        pick = lambda a, b: jax.tree_util.tree_map(lambda x, y: jnp.where(done, x, y), a, b)  # noqa: E731
        return pick(obs_r, obs), pick(state_r, new), reward, done, info
