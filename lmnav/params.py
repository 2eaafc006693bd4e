"""Split a Config into static settings (shapes, loop lengths, switches: hashable) and traced
parameters (every number a sweep may vary: a pytree of float32 scalars, vmappable).

:class:`Params` groups the traced parameters per unit, under the config's own names::

    params.env              robot.*, sensors.*, reward.* numbers   lmnav.envs.nav.EnvParams
    params.learning.gamma   learning.gamma, critic_lr, actor_lr, ...  lmnav.learner.agent
    params.exploration.zeta exploration.zeta, gain, s0, ...          lmnav.learner.exploration
    params.ico.mu           ico.mu, predictive_range, ...            lmnav.learner.ico
    params.bind.final_clip  bind.*_clip                              lmnav.learner.policy

Each group is declared by its unit (:mod:`lmnav.traced`), so adding a traced parameter is a
config key and a field in its unit. :data:`TRACED` ({dotted config key: leaf path}) and
:data:`ALIASES` are derived from those declarations; :func:`get`, :func:`replace` and
:func:`grid` address a leaf by its config key (or alias).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from typing import Mapping, Sequence

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from lmnav import traced
from lmnav.config import Config, ConfigError
from lmnav.envs import geometry
from lmnav.envs.nav import EnvParams
from lmnav.envs.robots import RayLayout, ray_layout
from lmnav.learner import exploration, ico, policy
from lmnav.learner.agent import LearningParams
from lmnav.rbf import Grid, make_grid


@struct.dataclass
class Params:
    """The traced numbers of a task, one group per unit (see the module docstring)."""

    env: EnvParams
    learning: LearningParams
    exploration: exploration.Params
    ico: ico.Params
    bind: policy.Params


_GROUP_CLS = dict(env=EnvParams, learning=LearningParams, exploration=exploration.Params, ico=ico.Params,
                  bind=policy.Params)

# dotted config key -> leaf path in Params ("exploration.zeta" -> "exploration.zeta",
# "reward.radius" -> "env.reward_radius"): what a sweep may vary; derived from the units' declarations
TRACED = {k: f"{g}.{name}" for g, cls in _GROUP_CLS.items() for k, name in traced.keys(cls).items()}
# short names used in the docs and CLIs (eta, lambda, zeta, mu), declared next to their fields
ALIASES = {a: k for cls in _GROUP_CLS.values() for a, k in traced.aliases(cls).items()}


def params_from_config(cfg: Config) -> Params:
    return Params(**{g: traced.build(cls, cfg) for g, cls in _GROUP_CLS.items()})


def leaf_path(key: str) -> str:
    """The leaf path in Params of a dotted config key or alias (ConfigError if not traced)."""
    k = ALIASES.get(key, key)
    if k not in TRACED:
        raise ConfigError(f"{key}: not a traced parameter (traced: {', '.join(sorted(TRACED))})")
    return TRACED[k]


def get(params: Params, key: str):
    """The leaf of ``params`` at a config key (``"exploration.zeta"``, ``"reward.radius"``, ``"mu"``)."""
    group, name = leaf_path(key).split(".")
    return getattr(getattr(params, group), name)


def replace(params: Params, values: Mapping[str, object]) -> Params:
    """``params`` with the leaves at these config keys (or aliases) set (as float32 arrays, any
    shape: a batch axis included). No config validation and no static switch is checked here:
    a value that would switch a code path in :class:`Static` (e.g. robot.speed_lag or robot.turn_lag from 0 to > 0)
    needs a new config (``apply_overrides``) instead."""
    groups = {}
    for key, v in values.items():
        group, name = leaf_path(key).split(".")
        groups.setdefault(group, {})[name] = jnp.asarray(v, jnp.float32)
    return params.replace(**{g: getattr(params, g).replace(**kv) for g, kv in groups.items()})


def grid(params: Params, axes: Mapping[str, Sequence[float]]) -> tuple[Params, dict[str, np.ndarray]]:
    """Batched params over the cartesian product of ``axes`` ({config key or alias: values}; the
    last key varies fastest) -> (params with a leading axis of G = prod(len(values)) on every leaf,
    {canonical key: (G,) float32 coordinates}). For a grid x seeds batch, repeat each point for
    its seeds (``jnp.repeat(leaf, n_seeds, axis=0)``) or vmap twice.

        pg, coords = grid(params, {"exploration.zeta": [0.1, 0.5], "ico.mu": [0.2, 0.4, 0.8]})
        run = jax.vmap(jax.vmap(make_run(static), in_axes=(0, None)), in_axes=(None, 0))
        final = run(keys, pg)                        # (G, seeds) lanes
    """
    if not axes:
        raise ConfigError("grid: no axes")
    keys = [ALIASES.get(k, k) for k in axes]
    for k in axes:
        leaf_path(k)
    if len(set(keys)) < len(keys):
        raise ConfigError(f"grid: a key appears twice ({', '.join(axes)})")
    vals = [np.asarray(v, np.float32).reshape(-1) for v in axes.values()]
    for k, v in zip(keys, vals):
        if v.size == 0:
            raise ConfigError(f"grid: {k}: no values")
    pts = np.asarray(list(itertools.product(*vals)), np.float32).reshape(-1, len(keys))
    batched = jax.tree_util.tree_map(lambda x: jnp.broadcast_to(x, (len(pts),) + jnp.shape(x)), params)
    coords = {k: pts[:, i] for i, k in enumerate(keys)}
    return replace(batched, coords), coords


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
    contact_depth: float  # the kinematic body's collision disc sits this far (m) behind its centre
    ray_inside: str  # "zero" | "exit": what a ray starting inside an obstacle sees (sensors.ray_inside)
    collision: str  # "stop" | "slide"
    contact_turn: bool  # the kinematic body turns towards an obstacle it pushes into (robot.contact_turn_rate > 0)
    speed_lag: bool  # the kinematic body's drive follows the command with a lag (robot.speed_lag > 0)
    turn_lag: bool  # the kinematic body's yaw rate follows the command with a lag (robot.turn_lag > 0)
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
        contact_depth=cfg.robot.contact_depth,
        ray_inside=cfg.sensors.ray_inside,
        collision=cfg.robot.collision,
        contact_turn=cfg.robot.contact_turn_rate > 0,
        speed_lag=cfg.robot.speed_lag > 0,
        turn_lag=cfg.robot.turn_lag > 0,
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

