"""Split a Config into static settings (shapes, loop lengths, switches: hashable) and traced
parameters (every number a sweep may vary: a pytree of float32 scalars, vmappable).

``TRACED`` maps the dotted config keys a user may sweep to the Params fields.
"""

from __future__ import annotations

from dataclasses import dataclass

import jax.numpy as jnp
import numpy as np
from flax import struct

from lmnav.config import Config
from lmnav.envs import geometry
from lmnav.envs.robots import RayLayout, ray_layout
from lmnav.rbf import Grid, make_grid

INF = float("inf")


@struct.dataclass
class Params:
    gamma: jnp.ndarray
    critic_lr: jnp.ndarray
    actor_lr: jnp.ndarray
    actor_clip: jnp.ndarray
    zeta: jnp.ndarray
    expl_gain: jnp.ndarray
    expl_gain_min: jnp.ndarray  # < 0: fixed gain
    s0: jnp.ndarray
    v1_scale: jnp.ndarray
    v0_scale: jnp.ndarray
    value_scale: jnp.ndarray
    expl_clip: jnp.ndarray
    ico_enabled: jnp.ndarray
    mu: jnp.ndarray
    ico_P: jnp.ndarray
    ico_R: jnp.ndarray
    ico_L: jnp.ndarray
    theta_min: jnp.ndarray
    w0: jnp.ndarray
    ico_clip: jnp.ndarray
    reward_radius: jnp.ndarray
    failure_threshold: jnp.ndarray
    punish_threshold: jnp.ndarray
    failure_exempt_radius: jnp.ndarray
    final_clip: jnp.ndarray
    explore_only_clip: jnp.ndarray
    explore_add_clip: jnp.ndarray
    speed: jnp.ndarray
    turn_rate: jnp.ndarray
    speed_drop: jnp.ndarray
    speed_lag: jnp.ndarray
    contact_turn_rate: jnp.ndarray
    noise: jnp.ndarray
    noise_coef: jnp.ndarray
    bearing_filter: jnp.ndarray
    ray_filter: jnp.ndarray
    component_filter: jnp.ndarray
    distance_filter: jnp.ndarray
    # Exp. 4 keys (issue 22); their defaults leave Exp. 1-3 bitwise unchanged
    punishment: jnp.ndarray  # r = -punishment on a punished step
    vmax_init: jnp.ndarray  # initial running extrema of the scaled V, per phase
    vmin_init: jnp.ndarray
    sample_clip: jnp.ndarray  # e = clip(u_unclipped - a, +-sample_clip) where Static.sample_unclipped


def _opt(v, default):
    return default if v is None else v


def _values(cfg: Config) -> dict:
    lr, ex, ico, rw, b, rb, se = cfg.learning, cfg.exploration, cfg.ico, cfg.reward, cfg.bind, cfg.robot, cfg.sensors
    return dict(
        gamma=lr.gamma, critic_lr=lr.critic_lr, actor_lr=lr.actor_lr, actor_clip=_opt(lr.actor_clip, INF),
        zeta=ex.zeta, expl_gain=ex.gain, expl_gain_min=_opt(ex.gain_min, -1.0), s0=ex.s0,
        v1_scale=ex.v1_scale, v0_scale=ex.v0_scale, value_scale=ex.value_scale, expl_clip=ex.clip,
        ico_enabled=1.0 if ico.enabled else 0.0, mu=ico.mu, ico_P=ico.predictive_range,
        ico_R=ico.reflex_range, ico_L=ico.lock_range, theta_min=ico.theta_min, w0=ico.w0, ico_clip=ico.clip,
        reward_radius=rw.radius, failure_threshold=rw.failure_threshold,
        punish_threshold=_opt(rw.punish_threshold, INF), failure_exempt_radius=_opt(rw.failure_exempt_radius, 0.0),
        final_clip=_opt(b.final_clip, INF), explore_only_clip=_opt(b.explore_only_clip, INF),
        explore_add_clip=_opt(b.explore_add_clip, INF),
        speed=rb.speed, turn_rate=rb.turn_rate, speed_drop=rb.speed_drop, speed_lag=rb.speed_lag,
        contact_turn_rate=rb.contact_turn_rate,
        noise=rb.noise, noise_coef=rb.noise_coef,
        bearing_filter=se.bearing_filter, ray_filter=se.ray_filter, component_filter=se.component_filter,
        distance_filter=se.distance_filter,
        punishment=rw.punishment, vmax_init=ex.vmax_init, vmin_init=ex.vmin_init,
        sample_clip=_opt(lr.sample_clip, INF),
    )


def params_from_config(cfg: Config) -> Params:
    return Params(**{k: jnp.asarray(v, jnp.float32) for k, v in _values(cfg).items()})


# dotted config key -> Params field (what a sweep may vary)
TRACED = {
    "learning.gamma": "gamma", "learning.critic_lr": "critic_lr", "learning.actor_lr": "actor_lr",
    "learning.actor_clip": "actor_clip", "exploration.zeta": "zeta", "exploration.gain": "expl_gain",
    "exploration.gain_min": "expl_gain_min", "exploration.s0": "s0", "exploration.v1_scale": "v1_scale",
    "exploration.v0_scale": "v0_scale", "exploration.value_scale": "value_scale", "exploration.clip": "expl_clip",
    "ico.enabled": "ico_enabled", "ico.mu": "mu", "ico.predictive_range": "ico_P", "ico.reflex_range": "ico_R",
    "ico.lock_range": "ico_L", "ico.theta_min": "theta_min", "ico.w0": "w0", "ico.clip": "ico_clip",
    "reward.radius": "reward_radius", "reward.failure_threshold": "failure_threshold",
    "reward.punish_threshold": "punish_threshold", "reward.failure_exempt_radius": "failure_exempt_radius",
    "bind.final_clip": "final_clip", "bind.explore_only_clip": "explore_only_clip",
    "bind.explore_add_clip": "explore_add_clip", "robot.speed": "speed", "robot.turn_rate": "turn_rate",
    "robot.speed_drop": "speed_drop", "robot.speed_lag": "speed_lag", "robot.contact_turn_rate": "contact_turn_rate", "robot.noise": "noise",
    "robot.noise_coef": "noise_coef",
    "sensors.bearing_filter": "bearing_filter", "sensors.ray_filter": "ray_filter",
    "sensors.component_filter": "component_filter", "sensors.distance_filter": "distance_filter",
    "reward.punishment": "punishment", "exploration.vmax_init": "vmax_init", "exploration.vmin_init": "vmin_init",
    "learning.sample_clip": "sample_clip",
}
# Alias names used in the docs and CLIs
ALIASES = {"eta": "learning.actor_lr", "lambda": "learning.critic_lr", "zeta": "exploration.zeta", "mu": "ico.mu"}


@dataclass(frozen=True)
class Static:
    """Everything that fixes shapes, loop structure or code paths (hashable: a jit static)."""

    kind: str
    grid: Grid
    rays: RayLayout
    obstacles: geometry.Obstacles
    lm_xy: tuple[tuple[float, float], ...]
    lm_dz: tuple[float, ...]
    bearing_reset: tuple[bool, ...]
    seq: tuple[int, ...]  # landmark index of each subgoal, in order
    inputs: tuple[tuple[str, int], ...]  # (signal, landmark index or -1)
    start: tuple[float, float, float]
    reset_pose: tuple[float, float, float]  # pose of every teleport (robot.reset, else robot.start)
    input_scale: tuple[float, ...]  # per input: x_d = scale * signal (1.0: the signal itself, no multiply)
    sample_unclipped: bool  # the actor sample e is clip(u - a, +-sample_clip) with u before the final clip
    reset_step_evaluations: int  # exploration evaluations in a trial's first step (2: the NIMM reset branch)
    dt: float
    body_radius: float
    collision: str  # "stop" | "slide"
    contact_turn: bool  # the kinematic body turns towards an obstacle it pushes into (robot.contact_turn_rate > 0)
    speed_lag: bool  # the kinematic body's drive follows the command with a lag (robot.speed_lag > 0)
    distance_filter_reset: bool  # zero d~ at each trial start
    control_interval: int
    reward_steps: int
    phase_timeout: int
    trial_step_cap: int
    epoch_cap: int
    test_every: int
    first_epoch: int
    learn_from_step: int
    reset_value_prev: bool  # V_{t-1} = 0 at each trial start
    motor_hold_steps: int
    skip_first_trial: bool
    td_previous_reward: bool
    centre_quirk: bool
    online: bool
    reward_once: bool
    punish_on_entry: bool
    learn_in_test: bool
    learn_when_explore_off: bool
    sequential_replay: bool
    critic_opt: tuple
    actor_opt: tuple
    expl_form: str
    expl_update_before: bool
    expl_white: bool
    ico_lock_release: str
    ico_old_input: str
    ico_learn_in_test: bool
    ico_blackout: int
    ico_rule: str
    ico_learn_gate: str
    bearing_sign: float  # +1: bearings positive right (NIMM); -1: positive left (AMOS)
    parity: str

    @property
    def n_phases(self) -> int:
        return len(self.seq)

    @property
    def n_landmarks(self) -> int:
        return len(self.lm_xy)


def static_from_config(cfg: Config) -> Static:
    a = cfg.arena
    names = [lm.name for lm in a.landmarks]
    lay = ray_layout(cfg.robot.kind)
    grid = make_grid([i.range for i in cfg.inputs], [i.bases for i in cfg.inputs],
                     width=cfg.learning.rbf_width, threshold=cfg.learning.activation_threshold)
    body_h = 0.3 if cfg.robot.kind == "nimm" else 0.0
    opt = lambda o: (o.name, o.momentum, o.b1, o.b2, o.eps)  # noqa: E731
    return Static(
        kind=cfg.robot.kind,
        grid=grid,
        rays=lay,
        obstacles=geometry.obstacles_from_arena(a),
        lm_xy=tuple(tuple(lm.position) for lm in a.landmarks),
        lm_dz=tuple(lm.height - body_h for lm in a.landmarks),
        bearing_reset=tuple(lm.bearing_reset for lm in a.landmarks),
        seq=tuple(names.index(n) for n in a.sequence),
        inputs=tuple((i.signal, names.index(i.landmark) if i.landmark else -1) for i in cfg.inputs),
        start=tuple(cfg.robot.start),
        reset_pose=tuple(cfg.robot.reset if cfg.robot.reset is not None else cfg.robot.start),
        input_scale=tuple(i.scale for i in cfg.inputs),
        sample_unclipped=cfg.learning.sample_clip is not None,
        reset_step_evaluations=cfg.exploration.reset_step_evaluations,
        dt=cfg.robot.dt,
        body_radius=cfg.robot.body_radius,
        collision=cfg.robot.collision,
        contact_turn=cfg.robot.contact_turn_rate > 0,
        speed_lag=cfg.robot.speed_lag > 0,
        distance_filter_reset=cfg.sensors.distance_filter_reset,
        control_interval=cfg.robot.control_interval,
        reward_steps=cfg.reward.steps,
        phase_timeout=cfg.reward.phase_timeout,
        trial_step_cap=cfg.reward.trial_step_cap or 2**31 - 1,
        epoch_cap=cfg.learning.epoch_cap,
        test_every=cfg.learning.test_every,
        first_epoch=cfg.learning.first_epoch,
        learn_from_step=cfg.learning.learn_from_step,
        reset_value_prev=(cfg.robot.kind == "amos" if cfg.learning.reset_value_prev is None
                          else cfg.learning.reset_value_prev),
        motor_hold_steps=cfg.bind.motor_hold_steps,
        skip_first_trial=cfg.learning.skip_first_trial,
        td_previous_reward=cfg.learning.td_reward == "previous",
        centre_quirk=cfg.learning.centre_quirk,
        online=cfg.learning.update == "online",
        reward_once=cfg.reward.mode == "once",
        punish_on_entry=cfg.reward.punish_mode == "on_entry",
        learn_in_test=cfg.learning.learn_in_test,
        learn_when_explore_off=cfg.learning.learn_when_explore_off,
        sequential_replay=cfg.learning.update == "batch" and cfg.learning.replay == "sequential",
        critic_opt=opt(cfg.learning.critic_optimizer),
        actor_opt=opt(cfg.learning.actor_optimizer),
        expl_form=cfg.exploration.form,
        expl_update_before=cfg.exploration.update_extrema == "before",
        expl_white=cfg.exploration.noise == "white",
        ico_lock_release=cfg.ico.lock_release,
        ico_old_input=cfg.ico.old_input,
        ico_learn_in_test=cfg.ico.learn_in_test,
        ico_blackout=cfg.ico.blackout_steps,
        ico_rule=cfg.ico.rule,
        ico_learn_gate=cfg.ico.learn_gate,
        bearing_sign=1.0 if cfg.robot.kind == "nimm" else -1.0,
        parity=cfg.bind.parity,
    )


def landmark_arrays(st: Static):
    return jnp.asarray(np.array(st.lm_xy), jnp.float32), jnp.asarray(np.array(st.lm_dz), jnp.float32)

